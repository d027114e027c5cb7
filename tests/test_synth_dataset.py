"""data_synth datasets: determinism, read-back, visibility vs depth, contour landmarks, refusals."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fxlab.core.errors import FxlabError, InvalidInputError
from fxlab.data import load_dataset
from fxlab.data.synthetic import DatasetError

from data_synth.dataset import generate
from data_synth.expressions import PRESETS, sample_expression
from data_synth.render import NON_OCCLUDING_REGIONS
from data_synth.sampler import SamplerSettings, face_rng, sample_face

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    st = SamplerSettings(yaw=(-45, 45))
    a = tmp_path_factory.mktemp("ds_a")
    b = tmp_path_factory.mktemp("ds_b")
    generate(a, 4, seed=5, size=64, spp=2, pairs=True, sampler_settings=st, progress=False)
    generate(b, 4, seed=5, size=64, spp=2, pairs=True, sampler_settings=st, progress=False)
    return a, b


def _files(root):
    return sorted(p.relative_to(root) for p in Path(root).rglob("*") if p.is_file())


def test_same_seed_same_bytes(datasets):
    a, b = datasets
    fa, fb = _files(a), _files(b)
    assert fa == fb and len(fa) == 1 + 6 * 7  # manifest + 7 files per render (4 faces + 2 transfers)
    for f in fa:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f"{f} differs between two identical runs"


def test_face_seed_depends_only_on_seed_and_index(model):
    p1 = sample_face(model, face_rng(5, 3), 64)
    p2 = sample_face(model, face_rng(5, 3), 64)
    p3 = sample_face(model, face_rng(5, 4), 64)
    assert np.array_equal(p1.alpha, p2.alpha) and np.array_equal(p1.beta, p2.beta)
    assert np.array_equal(p1.camera.rvec, p2.camera.rvec) and p1.render_seed == p2.render_seed
    assert not np.array_equal(p1.alpha, p3.alpha)


def test_read_back(datasets, model):
    a, _ = datasets
    ds = load_dataset(a)
    assert len(ds) == 6 and len(ds.faces()) == 4 and len(ds.pairs) == 2
    s = ds["face_0001"]
    assert s.image.shape == (64, 64, 3) and s.image.dtype == np.float32
    assert s.face_mask.shape == (64, 64) and s.skin_mask.dtype == bool
    assert np.all(s.face_mask[s.skin_mask])  # skin is part of the face
    assert s.depth.shape == (64, 64) and s.triangle_id.dtype == np.int32
    assert s.landmarks.shape == (68, 2) and s.visible.shape == (68,)
    assert s.camera.width == 64 and 15 <= s.camera.fov_deg <= 40
    assert s.beta.shape == (model.n_expression,) and s.beta_names == model.expression_names
    assert np.all((s.beta >= 0) & (s.beta <= 1))
    # landmarks in the gt are the camera projection of the posed landmark vertices
    lm = s.camera.project(model.landmark_geometry(s.alpha_id, s.beta))
    assert np.max(np.abs(lm - s.landmarks_fixed)) < 1e-6
    assert np.allclose(s.landmarks[17:], s.landmarks_fixed[17:]) and np.allclose(s.landmarks[:17], s.landmarks_contour)
    # the triangle map agrees with the depth map and the camera: Z of the hit triangle's plane
    ys, xs = np.nonzero(s.triangle_id >= 0)
    V = s.camera.to_camera(s.geometry(model))
    tri = V[model.triangles[s.triangle_id[ys, xs]]]
    z = s.depth[ys, xs]
    assert np.all((z >= tri[:, :, 2].min(1) - 0.01) & (z <= tri[:, :, 2].max(1) + 0.01))
    p = ds.pairs[0]
    assert p.source.id == "face_0000" and p.target.id == "face_0001" and p.transfer.id == "pair_0000_transfer"
    assert np.array_equal(p.transfer.beta, p.source.beta)
    assert np.array_equal(p.transfer.alpha_id, p.target.alpha_id)
    assert np.array_equal(p.transfer.gamma, p.target.gamma)
    assert p.transfer.camera.to_dict() == p.target.camera.to_dict()
    assert np.array_equal(p.transfer.lighting, p.target.lighting)
    # the transfer render differs from the target only where the face moved
    diff = np.abs(p.transfer.image - p.target.image).max(-1) > 0.1
    assert diff.sum() > 0 and not diff[~(p.target.face_mask | p.transfer.face_mask)].any() or \
        diff[~(p.target.face_mask | p.transfer.face_mask)].mean() < 0.02
    lf = json.loads((a / "landmarks" / "face_0001.json").read_text())
    assert len(lf["landmarks"]) == 68 and lf["image_size"] == [64, 64]


def test_load_dataset_refusals(tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "nope")
    with pytest.raises(DatasetError, match="manifest"):
        load_dataset(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format_version": 99, "samples": []}')
    with pytest.raises(DatasetError, match="version"):
        load_dataset(tmp_path)


def test_sampler_ranges(model):
    poses, fovs = [], []
    for i in range(40):
        p = sample_face(model, face_rng(1, i), 128)
        poses.append(p.camera.pose_angles())
        fovs.append(p.camera.fov_deg)
        assert np.all((p.beta >= 0) & (p.beta <= 1))
        lm = p.camera.project(model.landmark_geometry(p.alpha, p.beta))
        assert lm.min() > 0 and lm.max() < 127  # the face is in the picture
        h = lm[:, 1].max() - lm[:, 1].min()
        assert 0.2 * 128 < h < 0.7 * 128
        assert abs(p.camera.cx - 63.5) <= 3.0 * 128 / 512 + 1e-9
    poses = np.array(poses)
    assert np.all(np.abs(poses[:, 0]) <= 45 + 1e-6) and np.all(np.abs(poses[:, 1]) <= 15 + 1e-6)
    assert np.all(np.abs(poses[:, 2]) <= 10 + 1e-6)
    assert np.ptp(poses[:, 0]) > 50  # the yaw range is really used
    assert np.all((np.array(fovs) >= 15 - 1e-9) & (np.array(fovs) <= 40 + 1e-9))


def test_expression_presets(model):
    for name, w in PRESETS.items():
        model.expression_vector(**w)  # all names exist in the ICT model
    rng = np.random.default_rng(0)
    names = {sample_expression(model, rng)[1] for _ in range(200)}
    assert {"smile", "surprise", "anger", "open_mouth", "disgust", "smirk_left", "smirk_right"} <= names
    b, name = sample_expression(model, np.random.default_rng(1), presets=["smile"])
    i, j = model.expression_names.index("mouthSmile_L"), model.expression_names.index("mouthSmile_R")
    assert b[i] > 0.2 and b[j] > 0.2 and b[i] != b[j]  # both sides, not exactly equal


@pytest.fixture(scope="module")
def turned_faces(model):
    from data_synth.landmarks import landmark_ground_truth
    from data_synth.render import FaceRenderer, RenderSettings
    r = FaceRenderer(model, RenderSettings(spp=1))
    out = []
    for i, yaw in enumerate((-40.0, 38.0, 8.0)):
        st = SamplerSettings(yaw=(yaw, yaw))
        p = sample_face(model, face_rng(21, i), 160, settings=st)
        res = r.render(p)
        out.append((p, res, landmark_ground_truth(r, r._last_scene, p, res.vertices_cam), r))
    return out


def test_visibility_agrees_with_depth(turned_faces):
    agree = total = occluded = 0
    for p, res, lm, r in turned_faces:
        skip = {k for k, reg in enumerate(r.regions) if reg["name"] in NON_OCCLUDING_REGIONS}
        for j in range(68):
            x, y = np.rint(lm["fixed"][j]).astype(int)
            if not (1 <= x < 159 and 1 <= y < 159):
                continue
            win = res.depth[y - 1:y + 2, x - 1:x + 2]
            tid = res.triangle_id[y, x]
            if tid < 0 or np.ptp(win) > 4.0 or r.region_of_triangle[tid] in skip:
                continue  # silhouette pixel or eyelash/eyeball in front: no clear depth answer
            in_front = res.depth[y, x] < lm["depth_mm"][j] - 1.5
            total += 1
            agree += bool(lm["visible"][j]) == (not in_front)
            occluded += in_front
    print(f"visibility vs depth map: {agree}/{total} agree, {occluded} occluded")
    assert total >= 50 and occluded >= 6
    assert agree / total >= 0.97


def test_jaw_far_side_hidden_and_contour_on_silhouette(turned_faces):
    for p, res, lm, r in turned_faces:
        yaw = p.camera.pose_angles()[0]
        vis = np.asarray(lm["visible"])
        if yaw > 30:   # nose towards image right: the subject's left jaw (points 9-16) turns away
            assert vis[11:17].sum() <= 1
        elif yaw < -30:
            assert vis[0:6].sum() <= 1
        # a contour point is the fixed point where that is visible and the outermost of its line (the
        # chin of a near-frontal face: on the jaw line, never down on the under-chin or the neck) ...
        moved = np.linalg.norm(lm["contour"] - lm["fixed"][:17], axis=1) > 1e-6
        if abs(yaw) < 10:  # the lower jaw and chin keep their vertices (measured: the sides move 1-3 px)
            assert not np.any((moved & vis[:17])[5:12]), (yaw, moved)
        assert np.all(moved[~vis[:17]]), yaw
        # ... where it moved, on the outline of the narrow face's pixels (within 3 px, about two edges) ...
        nf = np.zeros(r.model.n_triangles, bool)
        nf[r.model.region_triangles("narrow_face")] = True
        inside = (res.triangle_id >= 0) & nf[np.maximum(res.triangle_id, 0)]
        ys, xs = np.nonzero(~inside)
        for j in np.nonzero(moved)[0]:
            q = lm["contour"][j]
            dmin = np.min(np.hypot(xs - q[0], ys - q[1]))
            assert dmin < 3.0, (yaw, j, dmin)
        # ... and where the fixed point is hidden, on a true silhouette: background or a surface well
        # behind (>= 10 mm) within 2.5 px
        yy, xx = np.mgrid[0:res.depth.shape[0], 0:res.depth.shape[1]]
        for j in np.nonzero(~vis[:17])[0]:
            q = lm["contour"][j]
            near = np.hypot(xx - q[0], yy - q[1]) < 2.5
            assert np.any((res.depth[near] == 0) | (res.depth[near] > res.depth[near].min() + 10)), (yaw, j)
        # and the contour differs from the fixed points on a turned head, mostly on the hidden side
        shift = np.linalg.norm(lm["contour"] - lm["fixed"][:17], axis=1)
        if abs(yaw) > 30:
            assert shift.max() > 3.0


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "data_synth", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.parametrize("args,msg", [
    (["--size", "0"], "must be > 0"), (["--n", "-3"], "must be >= 0"), (["--fov-min", "0.5"], r"\(1, 120\)"),
    (["--fov-max", "130"], r"\(1, 120\)"), (["--spp", "0"], "must be > 0"),
    (["--fov-min", "30", "--fov-max", "20"], "larger than"),
    (["--size", "1"], "smaller than 64"), (["--size", "63"], "smaller than 64"),
    (["--n", "3", "--pairs"], "must be even"), (["--dof", "1.5"], r"--dof must be a probability"),
])
def test_cli_refuses_impossible_settings(tmp_path, args, msg):
    r = _cli("generate", "--out", str(tmp_path / "x"), *args)
    assert r.returncode == 2
    assert pytest.importorskip("re").search(msg, r.stderr), r.stderr
    assert not (tmp_path / "x").exists()


def test_cli_missing_model(tmp_path):
    r = _cli("generate", "--n", "1", "--size", "64", "--out", str(tmp_path / "x"), "--model", str(tmp_path / "no.h5"))
    assert r.returncode == 2 and "model file not found" in r.stderr and "Traceback" not in r.stderr


def test_api_refusals(tmp_path):
    with pytest.raises(InvalidInputError, match="positive"):
        generate(tmp_path, 1, size=0, progress=False)
    with pytest.raises(InvalidInputError, match="non-negative"):
        generate(tmp_path, -1, size=64, progress=False)
    with pytest.raises(InvalidInputError, match=r"\(1, 120\)"):
        generate(tmp_path, 1, size=64, sampler_settings=SamplerSettings(fov=(0.5, 30)), progress=False)
    with pytest.raises(InvalidInputError, match=r"\(1, 120\)"):
        generate(tmp_path, 1, size=64, sampler_settings=SamplerSettings(fov=(30, 120)), progress=False)
    with pytest.raises(FxlabError, match="not found"):
        generate(tmp_path, 1, size=64, model_path=tmp_path / "missing.h5", progress=False)
    assert not any(tmp_path.iterdir())


def test_directional_light_adds_light(model):
    from data_synth.render import FaceRenderer, RenderSettings
    p = sample_face(model, face_rng(2, 0), 48, settings=SamplerSettings(directional_prob=1.0))
    assert p.directional is not None and p.directional["direction"][2] > 0
    r = FaceRenderer(model, RenderSettings(spp=4))
    with_sun = r.render(p)
    p.directional = None
    without = r.render(p)
    m = with_sun.face_mask
    gain = with_sun.linear[m].mean() - without.linear[m].mean()
    assert gain > 0.02, gain


def test_cli_generates(tmp_path):
    r = _cli("generate", "--n", "2", "--size", "64", "--spp", "1", "--seed", "4", "--mode", "exact",
             "--out", str(tmp_path / "ds"))
    assert r.returncode == 0, r.stderr
    assert "rendering faces" in r.stderr and "2/2" in r.stderr  # tqdm progress bar
    ds = load_dataset(tmp_path / "ds")
    assert len(ds) == 2 and ds.mode == "exact" and ds[0].image.shape == (64, 64, 3)
    assert ds.manifest["seed"] == 4 and ds.manifest["render"]["spp"] == 1


def test_rerender_from_ground_truth(datasets, model):
    """A face re-rendered alone from its ground-truth JSON gives the stored image, byte for byte."""
    from fxlab.core.images import to_uint8
    from data_synth.render import FaceRenderer, RenderSettings
    from data_synth.sampler import SyntheticFace
    a, _ = datasets
    s = load_dataset(a)["face_0002"]
    p = SyntheticFace.from_dict(s.gt["params"])
    r = FaceRenderer(model, RenderSettings(mode=s.mode, spp=s.gt["render"]["spp"]))
    out = r.render(p)
    assert np.array_equal(to_uint8(out.image), to_uint8(s.image))
    assert np.array_equal(out.triangle_id, s.triangle_id)
