"""Transfer with fitted (not true) parameters on synthetic pairs with ground truth.

The landmarks are the true projected model landmarks plus 1 px Gaussian noise; both photos are
fitted with fxlab's sparse fit (and the colour/lighting fit for "dense"), then transferred. The
truth is the target rendered with the source's expression (:mod:`fxlab.transfer.synthetic`).

Measured (seeds 0 and 1), output vs unchanged target against the truth (SSIM over the face: the
pixels the target or the truth show of the head):

======  ======  =====================  ===================  ==============
seed    fit     PSNR changed region    PSNR warped part     SSIM face
======  ======  =====================  ===================  ==============
0       sparse  26.5 vs 24.6 dB        30.8 vs 26.8 dB      0.948 vs 0.853
1       sparse  25.9 vs 24.3 dB        30.9 vs 26.5 dB      0.939 vs 0.871
1       dense   26.2 vs 24.3 dB        31.6 vs 26.5 dB      0.940 vs 0.871
======  ======  =====================  ===================  ==============

(Before the image-formation redesign: 25.5 vs 25.3, 25.6 vs 24.6, 26.2 vs 24.6 dB over the
changed region.) The model-filled mouth interior (dimmed by the lips' occlusion, which this
renderer's truth lacks) dominates the error over the whole changed region; over the warped part
(the photo's own pixels moved) the gain is 4-5 dB. "expr. mm": mean per-vertex error (face region) of the transferred
expression displacement ``E_exp beta`` vs the truth's.
"""
import cv2
import numpy as np
import pytest

import fxlab
from fxlab.transfer.pipeline import fit_photo, transfer_fits
from fxlab.metrics import psnr, ssim
from fxlab.transfer.quality import vertex_error
from fxlab.transfer.synthetic import synthetic_pair

fitting = pytest.importorskip("fxlab.fitting")
if not hasattr(fitting, "fit_landmarks"):  # pragma: no cover - the sparse fit has not landed
    pytest.skip("fxlab.fitting.fit_landmarks not available", allow_module_level=True)


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def _run(model, seed, dense):
    p = synthetic_pair(model, seed)
    rng = np.random.default_rng(100 + seed)

    def lmk(par):
        return par.camera.project(model.landmark_geometry(par.alpha, par.beta)) + rng.normal(scale=1.0, size=(68, 2))

    fs, _, _ = fit_photo(model, p.source, lmk(p.source_params), dense=dense)
    ft, _, _ = fit_photo(model, p.target, lmk(p.target_params), dense=dense)
    out, rend, dil, par, _ = transfer_fits(model, p.target, ft, fs)
    ch = cv2.dilate((np.abs(p.truth - p.target).max(-1) > 0.03).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    warped = ch & ~(cv2.dilate(rend.filled.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)
    face = (np.abs(p.target - p.background).max(-1) > 0) | (np.abs(p.truth - p.background).max(-1) > 0)
    fv = model.region_vertices("face")
    tp = p.truth_params
    e_expr = vertex_error(model.expression_displacement(par.beta), model.expression_displacement(tp.beta), fv)
    e_mesh = vertex_error(model.geometry(par.alpha, par.beta), model.geometry(tp.alpha, tp.beta), fv)
    res = {
        "psnr_changed": (psnr(out, p.truth, ch), psnr(p.target, p.truth, ch)),
        "psnr_warped": (psnr(out, p.truth, warped), psnr(p.target, p.truth, warped)),
        "ssim_face": (ssim(out, p.truth, face), ssim(p.target, p.truth, face)),
        "expr_mm": e_expr["mean_mm"], "mesh_mm": e_mesh["mean_mm"],
    }
    print(f"seed {seed} {'dense' if dense else 'sparse'}: " +
          ", ".join(f"{k} {v}" for k, v in res.items()))
    assert np.array_equal(out[~dil], p.target[~dil])
    return res


@pytest.mark.parametrize("seed,dense", [(0, False), (1, False), (1, True)])
def test_fitted_transfer_beats_the_unchanged_target(model, seed, dense):
    r = _run(model, seed, dense)
    out, base = r["psnr_warped"]
    assert out > base + 2.0, r
    out, base = r["ssim_face"]
    assert out > base + 0.04, r
    out, base = r["psnr_changed"]
    assert out > base + 1.0, r  # measured +1.6 to +1.9 dB (was: base - 0.5 accepted)
    assert r["expr_mm"] < 2.5, r
    assert r["mesh_mm"] < 6.0, r
