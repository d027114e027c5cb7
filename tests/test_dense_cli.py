"""``fxlab reconstruct``: outputs, their contents, and clean errors."""
import json

import numpy as np
import pytest

import fxlab
from fxlab.cli import main
from fxlab.core.images import read_image, write_image
from fxlab.data.synthetic import synthetic_photo
from fxlab.fitting.dense import DenseFit


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    model = fxlab.load_model()
    ph = synthetic_photo(model, 5, size=160)
    d = tmp_path_factory.mktemp("rec")
    write_image(d / "face.png", ph.image)
    (d / "face.json").write_text(json.dumps({"landmarks": ph.face.landmarks.tolist()}))
    return model, ph, d


def test_reconstruct_outputs(photo, capsys):
    model, ph, d = photo
    out = d / "out"
    rc = main(["reconstruct", str(d / "face.png"), "--landmarks", str(d / "face.json"), "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    for name in ("fit.json", "face.obj", "face.mtl", "face.ply", "landmarks.png", "blend.png", "geometry.png",
                 "colour.png", "figure.png", "residual.png"):
        assert (out / name).is_file(), name
    fit = DenseFit.load(out / "fit.json")
    assert fit.rmse_px < 3.0 and fit.psnr_db > 30.0
    assert fit.gamma.shape == (model.n_albedo,) and fit.sh_coeffs.shape == (9, 3)
    d_json = json.loads((out / "fit.json").read_text())
    for key in ("camera", "alpha", "beta", "landmarks_fit", "rmse_px", "timings_ms", "gamma", "sh_coeffs",
                "energy_history"):
        assert key in d_json
    fig = read_image(out / "figure.png")
    from fxlab.cli.reconstruct import face_box
    y0, y1, x0, x1 = face_box(fit.landmarks, (160, 160))
    assert fig.shape == (y1 - y0, 4 * (x1 - x0), 3)
    assert read_image(out / "blend.png").shape == (160, 160, 3)
    from fxlab.model.export import read_obj, read_ply
    obj = read_obj(out / "face.obj")
    assert obj.uv is not None and obj.texture is not None and obj.texture.exists()
    # the texture coordinates put each vertex where it projects in the photo
    V = fit.geometry(model)
    uv = fit.camera.project(V)
    np.testing.assert_allclose(obj.uv[:, 0] * 160 - 0.5, uv[:, 0], atol=1e-3)
    np.testing.assert_allclose((1 - obj.uv[:, 1]) * 160 - 0.5, uv[:, 1], atol=1e-3)
    ply = read_ply(out / "face.ply")
    assert ply.colors is not None and ply.colors.shape == (model.n_vertices, 3)
    # seen skin vertices carry the photo's colour (sRGB, 8 bit)
    from fxlab.fitting import colour as C
    ids = C.skin_vertex_ids(model)[:200]
    vis = C.visibility(model, V, fit.camera)[0]
    ids = ids[vis[ids]]
    cols = ph.image[np.round(uv[ids, 1]).astype(int), np.round(uv[ids, 0]).astype(int)]
    assert np.median(np.abs(ply.colors[ids] / 255.0 - cols)) < 0.05


def test_reconstruct_errors(photo, tmp_path, capsys):
    model, ph, d = photo
    rc = main(["reconstruct", str(tmp_path / "missing.png"), "--landmarks", str(d / "face.json"), "-o", str(tmp_path)])
    assert rc == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"landmarks": [[0, 0]] * 5}))
    rc = main(["reconstruct", str(d / "face.png"), "--landmarks", str(bad), "-o", str(tmp_path / "o")])
    assert rc == 2
    assert "68" in capsys.readouterr().err
    assert not (tmp_path / "o" / "fit.json").exists()
    # no landmarks given: the detector runs and, on a blank image, reports that there is no face
    blank = tmp_path / "blank.png"
    write_image(blank, np.zeros((64, 64, 3), np.float32))
    rc = main(["reconstruct", str(blank), "-o", str(tmp_path / "o2")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err
