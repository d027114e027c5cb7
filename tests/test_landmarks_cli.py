"""``fxlab landmarks`` through fxlab.cli.main: outputs, messages, and errors without leftovers."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fxlab.cli import main
from fxlab.core.images import read_image
from fxlab.landmarks import auto_backend, read_landmarks, read_pts

ANNOTATED = Path(__file__).resolve().parents[1].parent / "shared" / "photos" / "annotated"
needs_photos = pytest.mark.skipif(not ANNOTATED.is_dir(), reason=f"development photos not found at {ANNOTATED}")


def _files(folder):
    return sorted(p.name for p in Path(folder).iterdir())


@needs_photos
def test_writes_json_and_drawing(tmp_path, capsys):
    out, draw = tmp_path / "l.json", tmp_path / "d.png"
    assert main(["landmarks", str(ANNOTATED / "lenna.png"), "-o", str(out), "--draw", str(draw)]) == 0
    text = capsys.readouterr().out
    assert "1 face found; using face 0 (the largest)" in text
    d = json.loads(out.read_text())
    assert len(d["landmarks"]) == 68 and d["image_size"] == [512, 512] and d["backend"] == auto_backend()
    assert d["scheme"] == "ibug68"
    res = read_landmarks(out)
    img, ann = read_image(ANNOTATED / "lenna.png"), read_image(draw)
    assert ann.shape == img.shape
    # the drawing changed the pixels under the points, and only near the face
    diff = np.abs(ann - img).sum(2) > 0.1
    x, y = np.round(res.points[30]).astype(int)
    assert diff[y, x]
    assert not diff[:150].any()
    assert _files(tmp_path) == ["d.png", "l.json"]


@needs_photos
def test_face_index_and_pts_output(tmp_path, capsys):
    out = tmp_path / "second.pts"
    assert main(["landmarks", str(ANNOTATED / "einstein.jpg"), "--merge-levels", "--face-index", "1",
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 faces found; using face 1 (chosen with --face-index)" in text
    p = read_pts(out)
    assert p.shape == (68, 2) and p[:, 1].mean() > 600  # the seated man, low in the photo


@needs_photos
def test_file_backend_round_trip(tmp_path, capsys):
    img = tmp_path / "takeo.ppm"
    shutil.copy(ANNOTATED / "takeo.ppm", img)
    out = tmp_path / "takeo_out.json"
    assert main(["landmarks", str(img), "--backend", "file", "--landmarks-file", str(ANNOTATED / "takeo.pts"),
                 "-o", str(out)]) == 0
    assert "read from file" in capsys.readouterr().out
    assert np.allclose(read_landmarks(out).points, read_pts(ANNOTATED / "takeo.pts"))


def _noise(tmp_path):
    from PIL import Image
    p = tmp_path / "noise_only.png"
    Image.fromarray(np.random.default_rng(1).integers(0, 256, (120, 160, 3), dtype=np.uint8)).save(p)
    return p


@pytest.mark.parametrize("case", ["no-face", "missing-image", "onnx-without-model", "bad-onnx", "face-index",
                                  "draw-not-image", "landmarks-file-wrong-backend", "bad-landmarks-file",
                                  "output-is-image", "output-in-a-file", "box-outside", "mediapipe-dir-missing"])
def test_bad_input_exit_2_with_message_and_no_output(tmp_path, capsys, case):
    work = tmp_path / "out"
    work.mkdir()
    out, draw = work / "l.json", work / "d.png"
    noise = _noise(tmp_path)
    photo = ANNOTATED / "lenna.png" if ANNOTATED.is_dir() else noise
    args = {
        "no-face": ([str(noise)], "no face found in .*noise_only.png"),
        "missing-image": ([str(tmp_path / "nope.jpg")], "not found"),
        "onnx-without-model": ([str(photo), "--backend", "onnx"], "--onnx-model"),
        "bad-onnx": ([str(photo), "--backend", "onnx", "--onnx-model", str(noise)], "ONNX"),
        "face-index": ([str(photo), "--face-index", "3"], "face 3"),
        "draw-not-image": ([str(photo), "--draw", str(work / "d.json")], r"--draw .*must end in \.png"),
        "landmarks-file-wrong-backend": ([str(photo), "--landmarks-file", str(noise)], "--backend file"),
        "bad-landmarks-file": ([str(photo), "--backend", "file", "--landmarks-file", str(noise)], "landmark file"),
        "output-is-image": ([str(photo), "-o", str(work / "x.png")], r"must end in \.json or \.pts"),
        "output-in-a-file": ([str(photo), "-o", str(noise / "x.json")], "is a file"),
        "box-outside": ([str(photo), "--box", "5000", "5000", "5100", "5100"], "outside"),
        "mediapipe-dir-missing": ([str(photo), "--backend", "mediapipe", "--mediapipe-dir", str(tmp_path / "none")],
                                  "(?s)MediaPipe face landmarker files not found.*none.*tf2onnx"),
    }[case]
    if case in ("bad-onnx", "face-index") and not ANNOTATED.is_dir():
        pytest.skip("needs the development photos")
    own_output = case in ("output-is-image", "output-in-a-file")
    rc = main(["landmarks"] + args[0] + ([] if own_output else ["-o", str(out)])
              + (["--draw", str(draw)] if case != "draw-not-image" else []))
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("fxlab landmarks: error: ")
    assert "Traceback" not in err
    import re
    assert re.search(args[1], err), err
    assert _files(work) == []  # nothing written, no temporary files left


def test_argparse_rejects_unknown_backend(capsys):
    with pytest.raises(SystemExit) as e:
        main(["landmarks", "x.png", "--backend", "magic"])
    assert e.value.code == 2


@needs_photos
def test_dense_scheme_json_holds_478_points_and_blendshapes(tmp_path, capsys):
    from fxlab.landmarks.mediapipe_backend import available
    if not available():
        pytest.skip("MediaPipe's ONNX files not found")
    out = tmp_path / "l478.json"
    assert main(["landmarks", str(ANNOTATED / "lenna.png"), "--scheme", "mediapipe478", "-o", str(out)]) == 0
    assert "strongest blendshapes" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["scheme"] == "mediapipe478" and len(d["landmarks"]) == 478 and len(d["landmarks_z"]) == 478
    assert len(d["blendshapes"]) == 52 and 0.5 <= d["presence"] <= 1.0
    res = read_landmarks(out)
    assert res.scheme == "mediapipe478" and res.to_ibug68().points.shape == (68, 2)
