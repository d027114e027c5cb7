"""The ONNX backend, checked with tiny models built here with onnx.helper.

The models are simple enough that the exact pixels each must produce follow from the contract in
``fxlab.landmarks.onnx_backend``: crop region, resampling (pixel centres), channel order,
normalisation and the output mapping.
"""
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper  # noqa: E402

from fxlab.core import InvalidInputError  # noqa: E402
from fxlab.landmarks import LandmarkModelError, OnnxLandmarkModel, detect_landmarks  # noqa: E402

ANNOTATED = Path(__file__).resolve().parents[1].parent / "shared" / "photos" / "annotated"
#: fixed "model output": normalised crop coordinates of 68 points
UV = np.random.default_rng(3).uniform(0.05, 0.95, size=(68, 2)).astype(np.float32)


def _save(graph, path):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="fxlab-test")
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def constant_model(path, out_shape=(1, 136), in_shape=(1, 3, 64, 48), values=UV):
    """Outputs ``values`` whatever the input (a term 0 * mean(input) keeps the input used)."""
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, list(in_shape))
    y = helper.make_tensor_value_info("landmarks", TensorProto.FLOAT, list(out_shape))
    const = helper.make_tensor("c", TensorProto.FLOAT, list(out_shape), np.asarray(values, np.float32).reshape(-1).tolist())
    zero = helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])
    nodes = [helper.make_node("ReduceMean", ["image"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["m0"]),
             helper.make_node("Add", ["c", "m0"], ["landmarks"])]
    return _save(helper.make_graph(nodes, "const", [x], [y], initializer=[const, zero]), path)


def probe_model(path, mode, in_shape=(1, 3, 48, 64)):
    """All 68 points = (channel 0, channel 1) of the crop: its pixel (0, 0) or its mean."""
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, list(in_shape))
    y = helper.make_tensor_value_info("landmarks", TensorProto.FLOAT, [1, 68, 2])
    inits = [helper.make_tensor("starts", TensorProto.INT64, [4], [0, 0, 0, 0]),
             helper.make_tensor("ends", TensorProto.INT64, [4], [1, 2, 1, 1]),
             helper.make_tensor("shape", TensorProto.INT64, [3], [1, 1, 2]),
             helper.make_tensor("full", TensorProto.INT64, [3], [1, 68, 2])]
    nodes = []
    src = "image"
    if mode == "mean":
        nodes.append(helper.make_node("GlobalAveragePool", ["image"], ["pooled"]))
        src = "pooled"
    nodes += [helper.make_node("Slice", [src, "starts", "ends"], ["s"]),
              helper.make_node("Reshape", ["s", "shape"], ["r"]),
              helper.make_node("Expand", ["r", "full"], ["landmarks"])]
    return _save(helper.make_graph(nodes, "probe", [x], [y], initializer=inits), path)


def ramp_image(W=400, H=300):
    """Float image with R = x / 1000, G = y / 1000 (x, y pixel-centre coordinates), B = 0.25."""
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    return np.dstack([xs / 1000, ys / 1000, np.full_like(xs, 0.25)]).astype(np.float32)


@pytest.mark.parametrize("out_shape", [(1, 136), (1, 68, 2), (68, 2), (136,)])
def test_constant_output_mapped_to_box_pixels(tmp_path, out_shape):
    m = constant_model(tmp_path / "c.onnx", out_shape=out_shape)
    box = (10.5, 20.5, 110.5, 160.5)  # 100 x 140 pixels
    res = detect_landmarks(np.zeros((200, 150, 3), np.uint8), backend="onnx", model_path=m, box=box)
    expected = np.column_stack([10.5 + UV[:, 0].astype(np.float64) * 100, 20.5 + UV[:, 1].astype(np.float64) * 140])
    assert np.allclose(res.points, expected, atol=1e-4)
    assert res.backend == "onnx" and res.n_faces == 1 and np.array_equal(res.box, box)


@pytest.mark.parametrize("output_range, values, to_unit", [
    ("signed", UV * 2 - 1, lambda v: (v + 1) / 2),
    ("pixels", UV * [48, 64] - 0.5, lambda v: (v + 0.5) / [48, 64]),  # input W=48, H=64
])
def test_output_ranges_and_crop_scale(tmp_path, output_range, values, to_unit):
    m = constant_model(tmp_path / "c.onnx", values=values)
    model = OnnxLandmarkModel(m, output_range=output_range, crop_scale=1.5)
    box = (40.5, 30.5, 120.5, 130.5)  # 80 x 100, centre (80.5, 80.5)
    X0, Y0, rw, rh = model.region(box)
    assert (X0, Y0, rw, rh) == (80.5 - 60, 80.5 - 75, 120.0, 150.0)
    pts = model.predict(np.zeros((200, 200, 3), np.float32), box)
    uv = to_unit(np.asarray(values, np.float32).astype(np.float64))
    assert np.allclose(pts, np.column_stack([X0 + uv[:, 0] * rw, Y0 + uv[:, 1] * rh]), atol=1e-3)


@pytest.mark.parametrize("box", [(100.5, 50.5, 260.5, 170.5),   # 2.5 image px per crop px: anti-aliased
                                 (150.0, 100.0, 214.0, 148.0),   # exactly the input size (64 x 48)
                                 (120.25, 90.75, 152.25, 114.75)])  # enlarged 2x
def test_crop_follows_the_documented_sampling(tmp_path, box):
    img = ramp_image()
    x0, y0, x1, y1 = box
    a, b = (x1 - x0) / 64, (y1 - y0) / 48
    # crop pixel (0, 0) has its centre at (x0 + a/2, y0 + b/2): the probe reads R, G there
    corner = OnnxLandmarkModel(probe_model(tmp_path / "corner.onnx", "corner"))
    uv = (corner.predict(img, box)[0] - [x0, y0]) / [x1 - x0, y1 - y0]  # undo the output mapping
    assert np.allclose(uv * 1000, [x0 + a / 2, y0 + b / 2], atol=2e-3)
    # the mean of a linear ramp over the crop is the value at the region's centre
    mean = OnnxLandmarkModel(probe_model(tmp_path / "mean.onnx", "mean"))
    uv = (mean.predict(img, box)[0] - [x0, y0]) / [x1 - x0, y1 - y0]
    assert np.allclose(uv * 1000, [(x0 + x1) / 2, (y0 + y1) / 2], atol=2e-3)
    # the crop itself, as the model sees it (before mean/std)
    c = corner.crop(img, box)
    assert c.shape == (48, 64, 3) and c.dtype == np.float32
    assert np.allclose(c[5, 7, :2] * 1000, [x0 + 7.5 * a, y0 + 5.5 * b], atol=2e-3)


def test_channel_order_and_normalisation(tmp_path):
    img = ramp_image()
    box = (150.0, 100.0, 214.0, 148.0)
    bgr = OnnxLandmarkModel(probe_model(tmp_path / "p.onnx", "corner"), channel_order="BGR")
    uv = (bgr.predict(img, box)[0] - [150, 100]) / [64, 48]
    assert np.allclose(uv, [0.25, (100 + 0.5) / 1000], atol=1e-5)  # channel 0 is now B
    norm = OnnxLandmarkModel(probe_model(tmp_path / "p.onnx", "corner"), mean=[0.1, 0.2, 0.3], std=[0.5, 0.25, 1.0])
    uv = (norm.predict(img, box)[0] - [150, 100]) / [64, 48]
    assert np.allclose(uv, [(0.1505 - 0.1) / 0.5, (0.1005 - 0.2) / 0.25], atol=1e-5)


def test_outside_the_image_is_black(tmp_path):
    img = ramp_image() + 0.5
    box = (-100.0, -80.0, -36.0, -32.0)  # entirely outside
    uv = (OnnxLandmarkModel(probe_model(tmp_path / "p.onnx", "corner")).predict(img, box)[0] - [-100, -80]) / [64, 48]
    assert np.allclose(uv, 0.0)


def test_dynamic_input_needs_input_size(tmp_path):
    m = constant_model(tmp_path / "dyn.onnx", in_shape=("N", 3, "H", "W"))
    with pytest.raises(LandmarkModelError, match="input_size"):
        OnnxLandmarkModel(m)
    model = OnnxLandmarkModel(m, input_size=(32, 40))
    assert model.input_size == (32, 40)
    pts = model.predict(np.zeros((100, 100, 3), np.float32), (0, 0, 50, 50))
    assert np.allclose(pts, UV * 50 - 0.0, atol=1e-4)


def test_bad_models(tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"this is not a model")
    with pytest.raises(LandmarkModelError, match="junk.onnx"):
        detect_landmarks(np.zeros((50, 50, 3), np.uint8), backend="onnx", model_path=junk, box=(0, 0, 10, 10))
    with pytest.raises(LandmarkModelError, match="not found"):
        OnnxLandmarkModel(tmp_path / "none.onnx")
    wrong = constant_model(tmp_path / "wrong.onnx", out_shape=(1, 10), values=np.zeros(10))
    with pytest.raises(LandmarkModelError, match="68"):
        OnnxLandmarkModel(wrong).predict(np.zeros((50, 50, 3), np.float32), (0, 0, 10, 10))
    gray_in = constant_model(tmp_path / "gray.onnx", in_shape=(1, 1, 64, 48))
    with pytest.raises(LandmarkModelError, match="NCHW"):
        OnnxLandmarkModel(gray_in)
    with pytest.raises(InvalidInputError):
        OnnxLandmarkModel(constant_model(tmp_path / "c.onnx")).predict(np.zeros((50, 50, 3), np.float32), (5, 5, 1, 1))


@pytest.mark.skipif(not ANNOTATED.is_dir(), reason=f"development photos not found at {ANNOTATED}")
def test_onnx_backend_uses_the_detected_face_box(tmp_path):
    m = constant_model(tmp_path / "c.onnx")
    photo = ANNOTATED / "einstein.jpg"
    ref = detect_landmarks(photo)
    for k in range(ref.n_faces):
        res = detect_landmarks(photo, backend="onnx", model_path=m, face_index=k)
        assert res.n_faces == ref.n_faces and res.face_index == k
        assert np.allclose(res.faces, ref.faces) and res.confidence == pytest.approx(ref.scores[k])
        x0, y0, x1, y1 = res.box
        assert np.allclose(res.points, np.column_stack([x0 + UV[:, 0] * (x1 - x0), y0 + UV[:, 1] * (y1 - y0)]), atol=1e-3)


# -- the optimised-graph cache (fxlab.landmarks.onnx_backend.ort_session) ------------------------
MP_DETECTOR = Path(__file__).resolve().parents[1].parent / "shared" / "models" / "mediapipe" / "face_detector.onnx"


def test_optimised_graph_cache(tmp_path, monkeypatch):
    import onnxruntime as ort

    from fxlab.landmarks import onnx_backend as ob

    monkeypatch.setenv("FXLAB_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(ob.CACHE_ENV_VAR, raising=False)
    # a network with convolutions (where onnxruntime's layout optimisations apply), else a tiny model
    path = MP_DETECTOR if MP_DETECTOR.is_file() else constant_model(tmp_path / "c.onnx")
    entry = ob.optimized_model_path(path, ort.__version__)
    assert entry.parent == tmp_path / "cache" / ob.CACHE_NAMESPACE and not entry.exists()
    # the key follows the onnxruntime version and the file's bytes
    assert ob.optimized_model_path(path, "0.0.0") != entry
    other = tmp_path / "same_name" / path.name
    other.parent.mkdir()
    other.write_bytes(path.read_bytes() + b"\0")  # not a valid model any more, but a different digest
    assert ob.optimized_model_path(other, ort.__version__) != entry

    inp = None

    def run(session):
        nonlocal inp
        i = session.get_inputs()[0]
        if inp is None:
            shape = [d if isinstance(d, int) else 1 for d in i.shape]
            inp = np.random.default_rng(0).random(shape).astype(np.float32)
        return [np.asarray(o) for o in session.run(None, {i.name: inp})]

    plain = run(ob.ort_session(path, threads=1, cache=False))
    assert not entry.exists()  # cache=False writes nothing
    first = ob.ort_session(path, threads=1)  # optimises the graph and stores it
    assert entry.is_file() and entry.stat().st_size > 0
    assert not list(entry.parent.glob(".*.tmp"))
    again = ob.ort_session(path, threads=1)  # opened from the stored graph, optimisations off
    for a, b, c in zip(plain, run(first), run(again)):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    # a damaged entry is replaced, and the session still gives the same outputs
    entry.write_bytes(b"not an onnx graph")
    for a, b in zip(plain, run(ob.ort_session(path, threads=1))):
        assert np.array_equal(a, b)
    assert entry.stat().st_size > 100
    # switched off by the environment variable
    entry.unlink()
    monkeypatch.setenv(ob.CACHE_ENV_VAR, "0")
    ob.ort_session(path, threads=1)
    assert not entry.exists()
    # a file that is not a model still gets the backend's own message, not a cache error
    monkeypatch.delenv(ob.CACHE_ENV_VAR)
    with pytest.raises(LandmarkModelError, match="cannot load"):
        ob.ort_session(other)
