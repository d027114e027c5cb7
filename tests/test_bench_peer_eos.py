"""eos as a peer of the sparse fit: the adapter's conventions, and the benchmark (slow, printed).

Run the benchmark with ``python3 -m pytest -m slow -s tests/test_bench_peer_eos.py``; it needs
eos-py (dev extras) and is skipped without it.
"""
import numpy as np
import pytest

import fxlab
from fxlab.bench import peer_eos
from fxlab.bench.report import to_text
from fxlab.camera import Camera
from fxlab.fitting import synthetic_face
from fxlab.model.correspondence import load_correspondence


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def test_nearest_corner_vertices(model):
    corr = load_correspondence("mediapipe478", model)
    ids = peer_eos.nearest_corner_vertices(model, corr)
    assert ids.shape == (478,)
    assert np.all(np.any(corr.vertex_ids == ids[:, None], axis=1))  # one of the triangle's corners
    P = corr.points(model.mean)
    d = np.linalg.norm(model.mean[ids] - P, axis=1)
    dmin = np.linalg.norm(model.mean[corr.vertex_ids] - P[:, None], axis=2).min(axis=1)
    assert np.allclose(d, dmin)


def test_faces_share_truth_across_schemes(model):
    corr = load_correspondence("mediapipe478", model)
    a = peer_eos.make_faces(model, 2, seed=7, noise_px=1.0)
    b = peer_eos.make_faces(model, 2, seed=7, noise_px=1.0, corr=corr)
    for fa, fb in zip(a, b):
        assert np.array_equal(fa["alpha"], fb["alpha"]) and np.array_equal(fa["beta"], fb["beta"])
        assert fb["noisy"].shape == (478, 2)
        # noise of 1 px per coordinate: the RMS point offset is sqrt(2) px, within 10 % for 478 points
        assert np.sqrt(np.mean(np.sum((fb["noisy"] - fb["points"]) ** 2, 1))) == pytest.approx(np.sqrt(2), rel=0.1)


@pytest.mark.slow  # building the eos model from the 26719-vertex one takes ~10 s here
def test_eos_adapter_reprojects_the_mean_face(model):
    """A nearly orthographic camera (50 m away) and the mean face: eos must put its fitted landmarks
    on the input points, in fxlab's image frame (a flipped y or a half-pixel shift would show)."""
    pytest.importorskip("eos")
    em = peer_eos.eos_model(model)
    cam = Camera.from_pose(10.0, -5.0, 3.0, distance=50000.0, fov_deg=0.3, width=512, height=512)
    f = synthetic_face(model, 0, camera=cam, alpha=np.zeros(model.n_identity), beta=np.zeros(model.n_expression))
    alpha, beta, proj, ms, _ = peer_eos.fit_eos_once(em, f.landmarks, model.landmark_ids)
    # perspective vs orthographic at 50 m: ~|x| dz / Z = 150 px * 60 mm / 50000 mm ~ 0.2 px
    rms = np.sqrt(np.mean(np.sum((proj - f.landmarks) ** 2, 1)))
    print(f"\neos on the mean face, 50 m away: landmark RMS {rms:.3f} px, max |alpha| {np.max(np.abs(alpha)):.3f}")
    assert rms < 0.3
    assert np.max(np.abs(alpha)) < 0.2 and ms > 0


@pytest.mark.slow
def test_bench_peer_eos(model):
    """Prints the table; fxlab must be faster than eos and at least as accurate on both schemes."""
    pytest.importorskip("eos")
    res = peer_eos.run_peer_benchmark(model, n_faces=20)
    print("\n" + to_text(peer_eos.peer_table(res)))
    for scheme in peer_eos.SCHEMES:
        r = res[scheme]
        fx = {k: np.median(v) for k, v in r["fxlab fixed"].items()}
        for m in ("eos blendshapes", "eos PCA expr"):
            e = {k: np.median(v) for k, v in r[m].items()}
            assert e["ms"] > fx["ms"]
            assert fx["rms_true_px"] < e["rms_true_px"] and fx["face_mm"] < e["face_mm"]
            assert fx["expression_rel"] < e["expression_rel"]
