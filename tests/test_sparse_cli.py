"""`fxlab fit-landmarks`: a fit file on good input; a clear error, exit 2 and no file on bad input."""
import json

import numpy as np
import pytest

import fxlab
from fxlab.cli import main
from fxlab.fitting import SparseFit, check_landmarks, synthetic_face
from fxlab.core.errors import LandmarkFileError, InvalidInputError


@pytest.fixture(scope="module")
def landmarks():
    return synthetic_face(fxlab.load_model(), 7, noise_px=1.0)


def _write(path, obj):
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return str(path)


def test_cli_writes_fit(tmp_path, landmarks, capsys):
    L = _write(tmp_path / "L.json", {"landmarks": landmarks.noisy.tolist()})
    out = tmp_path / "FIT.json"
    rc = main(["fit-landmarks", "--landmarks", L, "--image-size", "512", "512", "--out", str(out),
               "--landmark-sigma", "1.0", "--jaw", "fixed"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert np.asarray(d["camera"]["R"]).shape == (3, 3)
    assert np.asarray(d["landmarks_fit"]).shape == (68, 2)
    assert len(d["beta"]) == len(d["expression_names"]) == 57
    assert d["rmse_px"] < 1.5  # 1 px noise per coordinate
    assert d["settings"]["landmark_sigma"] == 1.0 and d["settings"]["jaw"] == "fixed"
    fit = SparseFit.load(out)
    assert fit.rmse_px == pytest.approx(d["rmse_px"])


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    ({"landmarks": [[1.0, 2.0]] * 67}, "68"),
    ({"landmarks": [[1.0, float("nan")]] + [[100.0, 100.0]] * 67}, "not finite"),
    ({"landmarks": [[5000.0, 5000.0]] * 68}, "outside"),
    ({"points": []}, "landmarks"),
    ({"landmarks": [[100.0, 100.0]] * 68, "weights": [1.0] * 10}, "weights"),
])
def test_cli_bad_input(tmp_path, content, message, capsys, landmarks):
    if isinstance(content, dict) and "landmarks" in content and len(content["landmarks"]) == 68 \
            and "weights" in content:
        content = dict(content, landmarks=landmarks.noisy.tolist())
    text = content if isinstance(content, str) else json.dumps(content).replace("NaN", "NaN")
    L = _write(tmp_path / "L.json", text)
    out = tmp_path / "FIT.json"
    rc = main(["fit-landmarks", "--landmarks", L, "--image-size", "512", "512", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err
    assert "Traceback" not in err
    assert not out.exists()


def test_cli_missing_file_and_bad_size(tmp_path, capsys, landmarks):
    out = tmp_path / "FIT.json"
    assert main(["fit-landmarks", "--landmarks", str(tmp_path / "none.json"), "--image-size", "512", "512",
                 "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    L = _write(tmp_path / "L.json", {"landmarks": landmarks.noisy.tolist()})
    assert main(["fit-landmarks", "--landmarks", L, "--image-size", "0", "512", "--out", str(out)]) == 2
    assert main(["fit-landmarks", "--landmarks", L, "--image-size", "512", "512", "--out", str(out),
                 "--landmark-sigma", "-1"]) == 2
    assert not out.exists()


def test_check_landmarks_api_errors():
    good = np.random.default_rng(0).uniform(100, 400, size=(68, 2))
    L, w = check_landmarks(good, (512, 512))
    assert L.shape == (68, 2) and np.all(w == 1)
    with pytest.raises(LandmarkFileError):
        check_landmarks(good[:60], (512, 512))
    with pytest.raises(LandmarkFileError):
        check_landmarks(good / 512.0, (512, 512))  # normalised coordinates
    with pytest.raises(InvalidInputError):
        check_landmarks(good, (512, 512), weights=-np.ones(68))


def test_cli_reads_pts(tmp_path, landmarks):
    from fxlab.landmarks import write_pts
    write_pts(tmp_path / "L.pts", landmarks.noisy)
    out = tmp_path / "FIT.json"
    assert main(["fit-landmarks", "--landmarks", str(tmp_path / "L.pts"), "--image-size", "512", "512",
                 "--out", str(out), "--jaw", "fixed", "--landmark-sigma", "1"]) == 0
    d = json.loads(out.read_text())
    np.testing.assert_allclose(d["landmarks"], landmarks.noisy, atol=1e-5)  # 1-based in the file, 0-based here


def test_cli_small_face_in_large_image(tmp_path, landmarks, capsys):
    """A ~200 px face in a 4000 px image: the PnP start must not fail (SQPnP's variance bound)."""
    p = np.asarray(landmarks.noisy, np.float64)
    s = 200.0 / np.ptp(p[:, 0])
    q = (p - p.mean(0)) * s + 2000.0
    L = _write(tmp_path / "L.json", {"landmarks": q.tolist()})
    out = tmp_path / "FIT.json"
    rc = main(["fit-landmarks", "--landmarks", L, "--image-size", "4000", "4000", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    d = json.loads(out.read_text())
    # the points' noise (1 px, scaled by s ~ 0.7) and the model's misfit stay below 2 px
    assert d["rmse_px"] < 2.0


def test_cli_image_size_from_file(tmp_path, landmarks, capsys):
    """--image-size defaults to the file's stored image_size; an explicit other size is refused."""
    L = _write(tmp_path / "L.json", {"landmarks": landmarks.noisy.tolist(), "image_size": [640, 560]})
    out = tmp_path / "FIT.json"
    assert main(["fit-landmarks", "--landmarks", L, "--out", str(out)]) == 0
    cam = json.loads(out.read_text())["camera"]
    assert cam["principal_point"] == pytest.approx([319.5, 279.5])
    out.unlink()
    rc = main(["fit-landmarks", "--landmarks", L, "--image-size", "512", "512", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "640x560" in err and not out.exists()


def test_cli_image_size_needed_without_stored_size(tmp_path, landmarks, capsys):
    L = _write(tmp_path / "L.json", {"landmarks": landmarks.noisy.tolist()})
    out = tmp_path / "FIT.json"
    rc = main(["fit-landmarks", "--landmarks", L, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "--image-size" in err and not out.exists()
