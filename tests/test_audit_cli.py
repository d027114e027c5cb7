"""Command-line audit cases: the same face search everywhere (dlib where MediaPipe finds no face),
advice that names only the command's own options, gallery skips, one-line model errors, outputs
that would overwrite an input, one --regions list."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from fxlab.cli import build_parser, main
from fxlab.core.images import read_image, write_image

PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "photos"
FACE = PHOTOS / "d3d_000002.jpg"


@pytest.fixture(scope="module")
def small_face(tmp_path_factory):
    """An 80-px face in a 900-px gray photo: too small for MediaPipe's detector, found by dlib's."""
    if not FACE.is_file():
        pytest.skip("the shared photos are not here")
    img = read_image(FACE)
    s = 200.0 / max(img.shape[:2])
    face = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    canvas = np.full((900, 900, 3), 0.5, np.float32)
    canvas[300:300 + face.shape[0], 300:300 + face.shape[1]] = face
    p = tmp_path_factory.mktemp("small") / "small_face.png"
    write_image(p, canvas)
    return p


def _noise_photo(folder, name, seed):
    p = folder / name
    write_image(p, np.random.default_rng(seed).uniform(0, 1, (200, 200, 3)))
    return p


@pytest.fixture(scope="module")
def noise(tmp_path_factory):
    return _noise_photo(tmp_path_factory.mktemp("noise"), "noise.png", 0)


def test_transfer_falls_back_to_dlib_like_landmarks(small_face, pair_files, tmp_path, capsys):
    from fxlab.landmarks import detect_landmarks
    from fxlab.core.errors import NoFaceError

    with pytest.raises(NoFaceError):  # the premise: MediaPipe alone finds nothing
        detect_landmarks(str(small_face), backend="mediapipe")
    assert main(["landmarks", str(small_face), "-o", str(tmp_path / "l.json")]) == 0
    assert "dlib" in capsys.readouterr().out
    out = tmp_path / "o.png"
    rc = main(["transfer", str(small_face), str(pair_files / "target.png"), "-o", str(out),
               "--landmarks-target", str(pair_files / "target.json"), "--sparse-only", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert read_image(out).shape == (256, 256, 3)


def _err(capsys):
    return capsys.readouterr().err.strip()


def test_no_face_advice_names_only_the_commands_options(noise, pair_files, tmp_path, capsys):
    assert main(["landmarks", str(noise), "-o", str(tmp_path / "l.json")]) == 2
    err = _err(capsys)
    assert "--box" in err and "--backend file" in err and "box=" not in err
    assert main(["transfer", str(noise), str(pair_files / "target.png"), "-o", str(tmp_path / "o.png"),
                 "--landmarks-target", str(pair_files / "target.json")]) == 2
    err = _err(capsys)
    assert "--landmarks-source" in err and "--backend" not in err and "box=" not in err
    assert main(["reconstruct", str(noise), "-o", str(tmp_path / "rec")]) == 2
    err = _err(capsys)
    assert "--landmarks L.json" in err and "--backend" not in err and "box=" not in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "rec").exists()


def test_gallery_skips_a_photo_without_a_face_and_leaves_no_empty_folder(noise, pair_files, tmp_path, capsys):
    out = tmp_path / "g"
    photos = [str(noise), str(pair_files / "target.png"), str(pair_files / "source.png")]
    rc = main(["transfer-gallery", *photos, "-o", str(out), "--height", "64", "--regions", "jaw"])
    cap = capsys.readouterr()
    # the noise photo's 4 pairs are skipped with a message; the exit status counts them
    assert rc == 4, cap.err
    assert "error: noise photo: no face found" in cap.err and "skipping its 4 pairs" in cap.err
    assert "--box" not in cap.err and "--backend" not in cap.err
    assert sorted(p.name for p in out.iterdir()) == ["index.md", "pair_source__target.png", "pair_target__source.png"]
    # nothing written (every pair skipped, or a bad model): no folder
    empty = tmp_path / "g2"
    noise2 = _noise_photo(tmp_path, "noise2.png", 1)
    rc = main(["transfer-gallery", str(noise), str(noise2), "-o", str(empty)])
    cap = capsys.readouterr()
    assert rc == 2, cap.err  # two faceless photos: their 2 pairs, each counted once
    assert "skipping its 2 pairs" in cap.err and "its pairs are already skipped" in cap.err
    assert "no pair figure written (2 pairs skipped)" in cap.out and not empty.exists()
    wrong = tmp_path / "wrong.h5"
    import h5py
    with h5py.File(wrong, "w") as f:
        f["data"] = np.zeros(3)
    assert main(["transfer-gallery", *photos[1:], "-o", str(empty), "--model", str(wrong)]) == 2
    assert "mesh/vertices" in _err(capsys)
    assert not empty.exists()


def test_model_errors_are_one_line(pair_files, tmp_path, capsys):
    import h5py
    wrong = tmp_path / "wrong.h5"
    with h5py.File(wrong, "w") as f:
        f["data"] = np.zeros(3)
    base = ["fit-landmarks", "--landmarks", str(pair_files / "target.json"), "--out", str(tmp_path / "f.json")]
    for model, needle in ((wrong, "not an fxlab/ICT model file: it has no mesh/vertices dataset"),
                          (tmp_path, "is a folder, give the .h5 file")):
        assert main(base + ["--model", str(model)]) == 2
        err = _err(capsys)
        assert needle in err and len(err.splitlines()) == 1, err


def test_output_that_is_an_input_is_refused(pair_files, tmp_path, capsys):
    src, tgt = tmp_path / "s.png", tmp_path / "t.png"
    src.write_bytes((pair_files / "source.png").read_bytes())
    tgt.write_bytes((pair_files / "target.png").read_bytes())
    lm = ["--landmarks-source", str(pair_files / "source.json"), "--landmarks-target", str(pair_files / "target.json")]
    before = tgt.read_bytes()
    assert main(["transfer", str(src), str(tgt), "-o", str(tgt)] + lm) == 2
    assert "is the target photo" in _err(capsys)
    assert main(["transfer", str(src), str(tgt), "-o", str(tmp_path / "o.png"), "--figure", str(src)] + lm) == 2
    assert "is the source photo" in _err(capsys)
    pairs = tmp_path / "p.csv"
    pairs.write_text(f"{src},{tgt},{src}\n")
    assert main(["transfer", "--pairs", str(pairs), "-o", str(tmp_path / "out")]) == 2
    assert "source photo" in _err(capsys)
    assert tgt.read_bytes() == before and not (tmp_path / "out").exists()


def test_regions_are_one_list_for_both_commands():
    from fxlab.transfer.params import REGION_CHOICES

    for cmd in ("transfer", "transfer-gallery"):
        p = build_parser(only=cmd)
        sub = p._subparsers._group_actions[0].choices[cmd]
        act = next(a for a in sub._actions if a.dest == "regions")
        assert tuple(act.choices) == REGION_CHOICES and "jaw (same as mouth)" in act.help


def test_version_and_plain_help(capsys):
    import fxlab
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"fxlab {fxlab.__version__}"
    with pytest.raises(SystemExit):
        main(["build-correspondence", "--help"])
    assert "``" not in capsys.readouterr().out


def test_batch_that_writes_nothing_leaves_no_folder(noise, pair_files, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["transfer", str(noise), str(pair_files / "target.png"), str(pair_files / "source.png"),
               "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("no face found") == 2
    assert "--landmarks-source" in err and "box=" not in err  # the batch's own advice
    assert not out.exists()
