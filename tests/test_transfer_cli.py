"""``fxlab transfer`` on the command line: a run with landmark files, and bad input of every kind."""
import numpy as np
import pytest

import fxlab
from fxlab.cli import main
from fxlab.core.images import read_image, write_image
from fxlab.landmarks import LandmarkResult, write_landmarks
from fxlab.transfer.synthetic import synthetic_pair


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    model = fxlab.load_model()
    p = synthetic_pair(model, 5, width=256, height=256)
    write_image(d / "source.png", p.source)
    write_image(d / "target.png", p.target)
    for name, par in (("source", p.source_params), ("target", p.target_params)):
        pts = par.camera.project(model.landmark_geometry(par.alpha, par.beta))
        write_landmarks(d / f"{name}.json", LandmarkResult(pts, image_size=(256, 256)))
    return d, p


def _lm(d):
    return ["--landmarks-source", str(d / "source.json"), "--landmarks-target", str(d / "target.json")]


def test_cli_transfer_writes_output_and_figure(files, capsys):
    d, p = files
    out, fig = d / "out.png", d / "fig.png"
    rc = main(["transfer", str(d / "source.png"), str(d / "target.png"), "-o", str(out), "--figure", str(fig),
               "--regions", "mouth", "--intensity", "0.8"] + _lm(d))
    text = capsys.readouterr().out
    assert rc == 0
    for label in ("Camera fit", "Shape + expression fit", "Colour fit", "Rendering and compositing", "Total"):
        assert label in text
    img = read_image(out)
    assert img.shape == p.target.shape
    target = read_image(d / "target.png")
    changed = np.abs(img - target).max(-1) > 2 / 255
    assert 100 < changed.sum() < 0.5 * changed.size  # the face changed, not the whole image
    f = read_image(fig)
    assert f.shape[0] == 384 and f.shape[1] >= 4 * 384 * 0.9


def test_cli_missing_and_unreadable_files(files, tmp_path, capsys):
    d, _ = files
    out = tmp_path / "o.png"
    assert main(["transfer", str(tmp_path / "nope.png"), str(d / "target.png"), "-o", str(out)] + _lm(d)) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"this is not an image")
    assert main(["transfer", str(bad), str(d / "target.png"), "-o", str(out)] + _lm(d)) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not out.exists()


def test_cli_no_face(files, tmp_path, capsys):
    d, _ = files
    noise = tmp_path / "noise.png"
    write_image(noise, np.random.default_rng(0).uniform(0, 1, (200, 200, 3)))
    out = tmp_path / "o.png"
    rc = main(["transfer", str(noise), str(d / "target.png"), "-o", str(out),
               "--landmarks-target", str(d / "target.json")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "face" in err.lower() and "Traceback" not in err
    assert not out.exists()
    assert not list(tmp_path.glob(".o.*"))  # no temporary file left behind


def test_cli_bad_landmark_file_and_output_name(files, tmp_path, capsys):
    d, _ = files
    bad = tmp_path / "l.json"
    bad.write_text('{"landmarks": [[1, 2]]}')
    rc = main(["transfer", str(d / "source.png"), str(d / "target.png"), "-o", str(tmp_path / "o.png"),
               "--landmarks-source", str(bad), "--landmarks-target", str(d / "target.json")])
    assert rc == 2 and "68" in capsys.readouterr().err
    rc = main(["transfer", str(d / "source.png"), str(d / "target.png"), "-o", str(tmp_path / "o.txt")] + _lm(d))
    assert rc == 2 and "must end in .png" in capsys.readouterr().err
    rc = main(["transfer", str(d / "source.png"), str(d / "target.png"), "-o", str(tmp_path / "o.png"),
               "--intensity", "-1"] + _lm(d))
    assert rc == 2 and "intensity" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["gray", "rgba", "16bit"])
def test_cli_handles_gray_rgba_and_16bit_targets(files, tmp_path, kind):
    import cv2
    d, p = files
    t8 = (np.clip(p.target, 0, 1) * 255 + 0.5).astype(np.uint8)
    path = tmp_path / f"t_{kind}.png"
    if kind == "gray":
        cv2.imwrite(str(path), cv2.cvtColor(t8[..., ::-1], cv2.COLOR_BGR2GRAY))
    elif kind == "rgba":
        cv2.imwrite(str(path), np.dstack([t8[..., ::-1], np.full(t8.shape[:2], 255, np.uint8)]))
    else:
        cv2.imwrite(str(path), (np.clip(p.target, 0, 1)[..., ::-1] * 65535 + 0.5).astype(np.uint16))
    out = tmp_path / "o.png"
    rc = main(["transfer", str(d / "source.png"), str(path), "-o", str(out), "--quiet"] + _lm(d))
    assert rc == 0
    from PIL import Image
    with Image.open(out) as im:  # the target's colour mode is kept
        assert im.mode == ("L" if kind == "gray" else "RGB"), im.mode
    img = read_image(out)
    assert img.shape == (256, 256, 3)
    ref = read_image(path)
    outside = np.abs(img - ref).max(-1) < 1.5 / 255
    assert outside.mean() > 0.5  # the background came through unchanged


def test_cli_huge_image_is_refused(files, tmp_path, capsys, monkeypatch):
    import fxlab.core.images as images
    d, _ = files
    monkeypatch.setattr(images, "MAX_PIXELS", 10_000)  # the 256^2 target counts as "huge" now
    out = tmp_path / "o.png"
    rc = main(["transfer", str(d / "source.png"), str(d / "target.png"), "-o", str(out)] + _lm(d))
    assert rc == 2 and "pixels" in capsys.readouterr().err
    assert not out.exists()


def test_cli_target_above_the_render_limit_is_refused_before_the_fit(files, tmp_path, capsys, monkeypatch):
    import fxlab.transfer.formation as formation
    d, _ = files
    monkeypatch.setattr(formation, "MAX_IMAGE_PIXELS", 60_000)  # the 256^2 target is above it, the source too
    out = tmp_path / "o.png"
    rc = main(["transfer", str(d / "source.png"), str(d / "target.png"), "-o", str(out)] + _lm(d))
    cap = capsys.readouterr()
    assert rc == 2 and "MP fxlab renders; downscale it first" in cap.err, cap.err
    assert "model:" not in cap.out  # refused before the model was loaded and the photos fitted
    assert not out.exists()
