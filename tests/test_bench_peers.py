"""fxlab's sparse fit against eos (optional peer): same faces, same model."""
import numpy as np
import pytest

from fxlab.bench import peers


def test_aligned_rmse_ignores_similarity_transforms():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(50, 3))
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    assert peers.aligned_rmse(A, 2.5 * A @ R.T + [1, 2, 3]) < 1e-9
    B = A + 0.01 * rng.normal(size=A.shape)
    assert 0.005 < peers.aligned_rmse(B, A) < 0.02


@pytest.mark.slow
def test_bench_against_eos():
    """Prints the time per fit and both accuracies; fxlab must be faster and more accurate."""
    pytest.importorskip("eos")
    import fxlab
    from fxlab.bench import report
    res = peers.compare_eos(fxlab.load_model(), n_faces=12, noise_px=1.0, seed=0)
    print("\n" + report.to_text(peers.eos_table(res)))
    assert res["ratio"] > 1.0
    assert np.median(res["fxlab"]["landmark_px"]) < np.median(res["eos"]["landmark_px"])
    assert np.median(res["fxlab"]["face_mm"]) < np.median(res["eos"]["face_mm"])
