"""Per-sample accuracy evaluation on a tiny data_synth set.

The metric plumbing is checked by feeding the evaluation the **true** parameters as its "fit":
every error must then vanish (up to rendering differences), so a wrong comparison (wrong
frame, wrong sample, wrong coefficients) fails. The real fits run in the slow benchmark.
"""
import numpy as np
import pytest

from fxlab.bench import accuracy
from fxlab.core import InvalidInputError


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    from data_synth.dataset import generate
    root = tmp_path_factory.mktemp("synth")
    generate(root, 2, 3, 128, spp=4, mode="exact", pairs=True, progress=False)
    return root


def test_items_and_settings(synth):
    faces = accuracy.list_samples(synth, kind="faces")
    pairs = accuracy.list_samples(synth, kind="pairs")
    assert [p.rsplit("/", 1)[1] for p in faces] == ["face_0000.json", "face_0001.json"]
    assert [p.rsplit("/", 1)[1] for p in pairs] == ["pair_0000_transfer.json"]
    assert accuracy.list_samples(synth) == faces + pairs
    assert accuracy.list_samples(synth, kind="faces", limit=1) == faces[:1]
    assert accuracy.split_item(faces[1]) == (str(synth), "face_0001")
    with pytest.raises(InvalidInputError, match="not a sample"):
        accuracy.split_item(synth / "manifest.json")
    with pytest.raises(InvalidInputError, match="kind"):
        accuracy.list_samples(synth, kind="everything")
    with pytest.raises(InvalidInputError, match="unknown accuracy settings"):
        accuracy.evaluate_sample(faces[0], {"refin": True})
    with pytest.raises(InvalidInputError, match="'truth' or 'detect'"):
        accuracy.evaluate_sample(faces[0], {"landmarks": "human"})


class _Sparse:
    def __init__(self, rmse_px):
        self.rmse_px = rmse_px


@pytest.fixture
def truth_fit(monkeypatch):
    """Replace the fit by the ground truth of the photo being fitted (looked up by its image)."""
    from fxlab.data import load_dataset
    from fxlab.transfer import FaceParams

    def fake_fit(model, image, landmarks, s):
        ds = fake_fit.ds
        sample = next(x for x in ds if x.image is image)
        p = FaceParams(camera=sample.camera, alpha=sample.alpha_id, beta=sample.beta, gamma=sample.gamma,
                       sh_coeffs=sample.lighting)
        uv = sample.camera.project(model.landmark_geometry(sample.alpha_id, sample.beta))
        rmse = float(np.sqrt(np.mean(np.sum((uv - sample.landmarks_fixed) ** 2, axis=1))))
        return p, {"camera": 1.0, "shape_expression": 2.0, "colour": 3.0}, [_Sparse(rmse)]

    def install(root):
        accuracy._dataset.cache_clear()
        fake_fit.ds = accuracy._dataset(str(root))
        monkeypatch.setattr(accuracy, "_fit", fake_fit)

    yield install
    accuracy._dataset.cache_clear()


def test_face_metrics_vanish_for_the_true_parameters(synth, truth_fit):
    truth_fit(synth)
    item = accuracy.list_samples(synth, kind="faces")[0]
    m = accuracy.evaluate_sample(item, {"detect": False})
    assert m["kind"] == "face" and m["id"] == "face_0000" and "error" not in m
    assert m["vertex_rmse_mm"] == pytest.approx(0.0, abs=1e-3)
    assert m["expression_mae"] == pytest.approx(0.0, abs=1e-9)
    assert m["rotation_err_deg"] == pytest.approx(0.0, abs=1e-4)
    assert m["identity_rmse"] == pytest.approx(0.0, abs=1e-12) and m["fov_err_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["albedo_rmse"] == pytest.approx(0.0, abs=1e-6)
    # the true camera reprojects the model's landmark vertices onto the data set's fixed landmarks
    assert m["fit_landmark_px"] < 0.05
    # fxlab's rasteriser redraws the 'exact' Mitsuba render of the same parameters: only
    # anti-aliasing at the silhouette, 8-bit quantisation and Monte Carlo noise remain
    assert m["photometric_rmse"] < 0.03
    pose = accuracy._dataset(str(synth))["face_0000"].camera.pose_angles()
    assert m["yaw_deg"] == pytest.approx(pose[0]) and m["time_ms"]["colour"] == 3.0
    assert "landmark_nme" not in m  # detector switched off


def test_pair_transfer_error_of_the_true_fits(synth, truth_fit):
    truth_fit(synth)
    item = accuracy.list_samples(synth, kind="pairs")[0]
    m = accuracy.evaluate_sample(item, None)
    assert m["kind"] == "pair" and (m["source"], m["target"]) == ("face_0000", "face_0001")
    assert 0.0 <= m["transfer_rmse"] < 0.25 and m["transfer_rmse_unchanged"] > 0.0
    assert m["time_ms"]["camera"] == 2.0  # both photos' fits are summed


def test_a_missing_sample_file_is_reported_not_crashed(synth, tmp_path):
    import shutil
    from fxlab.bench.parallel import map_samples
    bad = tmp_path / "copy"
    shutil.copytree(synth, bad)
    (bad / "images" / "face_0001.png").unlink()
    accuracy._dataset.cache_clear()
    out = map_samples(accuracy.evaluate_sample, [str(bad / "gt" / "face_0001.json")], {"detect": False},
                      scheduler="serial", progress=False)
    assert "DatasetError" in out[0]["error"] and "face_0001.png" in out[0]["error"]
