"""Dense fit accuracy on exact-formation synthetic photos (fxlab.fitting.dense).

The photos (:func:`fxlab.fitting.dense.synthetic_photo`) use the dense fit's own image formation,
so on noise-free data the re-rendered face must match the photo up to the pixel grid, and with
1 px landmark noise the photometric term must recover the geometry and expression that 68
landmarks leave undetermined.

Errors are :mod:`fxlab.metrics` over the face region, in the model frame; "aligned" removes a
similarity (pose and scale: a bigger face farther away gives nearly the same image).

Margins (256 px, default settings, measured while writing this test): noise-free face PSNR
45-48 dB (threshold 36 dB). With 1 px landmark noise, over seeds 0-8 the dense/sparse ratios were:
geometry 0.32-1.07 (mean 0.55; the one case above 1 is the scale ambiguity: aligned it is 0.48),
aligned geometry 0.33-0.64 (mean 0.45), expression displacement 0.17-0.85 (mean 0.47). On the
three seeds tested here (0-2): geometry <= 0.64, aligned <= 0.43, expression <= 0.46. We require
every ratio below 0.8 for each of these seeds and below 0.65 on their mean.
Re-measured with the robust refinement defaults (self-shadow weights, trust region; no blur on
these noise-free images) and the sparse fit of 5ebe6ce, seeds 0-8: geometry 0.35-0.99 (mean
0.56), expression 0.34-0.62 (0.45), aligned 0.38-0.90 (0.51); seeds 0-2 at most 0.58.
"""
import numpy as np
import pytest

import fxlab
from fxlab.core.errors import InvalidInputError
from fxlab.data.synthetic import synthetic_photo
from fxlab.fitting.colour import ColourSettings
from fxlab.fitting.dense import DenseFit, fit_dense, residual_image
from fxlab.fitting.sparse import fit_landmarks


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def errors(model, ph, alpha, beta, align=None):
    """RMS per-vertex geometry error and expression-displacement error (mm) over the face region
    (:mod:`fxlab.metrics`), model frame (``align="similarity"``: after removing pose and scale)."""
    from fxlab.metrics import expression_displacement_error, geometry_error
    g = geometry_error(model, model.geometry(alpha, beta), ph.vertices, region="face", align=align)["rmse"]
    e = expression_displacement_error(model, beta, ph.face.beta, region="face")["rmse"]
    return g, e


def test_noise_free_psnr(model):
    ph = synthetic_photo(model, 0, size=256)
    sp = fit_landmarks(model, ph.face.landmarks, (256, 256))
    fit = fit_dense(model, ph.image, sp)
    _, _, _, psnr_true_mask, _ = residual_image(model, fit, ph.image, mask=ph.skin_mask)
    start = fit_dense(model, ph.image, sp, refine=False)
    print(f"noise-free: PSNR {fit.psnr_db:.1f} dB (true skin mask {psnr_true_mask:.1f}); colour-only on "
          f"the sparse geometry {start.psnr_db:.1f} dB; timings {fit.timings_ms}")
    assert fit.psnr_db > 36.0 and psnr_true_mask > 36.0
    assert fit.psnr_db > start.psnr_db + 5.0
    assert fit.refined and len(fit.energy_history) > 5
    # the energy decreases within each pyramid level
    for lev in fit.levels:
        assert lev["E_end"] <= lev["E_start"]
    assert fit.residual_image.shape == (256, 256, 3) and fit.skin_mask.sum() > 3000


def test_dense_beats_sparse_with_landmark_noise(model):
    ratios = []
    for seed in (0, 1, 2):
        ph = synthetic_photo(model, seed, size=256, noise_px=1.0)
        sp = fit_landmarks(model, ph.face.noisy, (256, 256))
        dense = fit_dense(model, ph.image, sp)
        seed_variant = fit_dense(model, ph.image, sp, colour="seed")
        gs, es = errors(model, ph, sp.alpha, sp.beta)
        gd, ed = errors(model, ph, dense.alpha, dense.beta)
        gsa, _ = errors(model, ph, sp.alpha, sp.beta, align="similarity")
        gda, _ = errors(model, ph, dense.alpha, dense.beta, align="similarity")
        print(f"seed {seed}: geometry sparse {gs:.2f} dense {gd:.2f} mm (aligned {gsa:.2f} / {gda:.2f}); "
              f"expression sparse {es:.2f} dense {ed:.2f} mm; PSNR dense {dense.psnr_db:.1f} dB, seed variant "
              f"{seed_variant.psnr_db:.1f} dB; refine {dense.timings_ms['refine']:.0f} ms")
        ratios.append((gd / gs, ed / es, gda / gsa))
        assert max(ratios[-1]) < 0.8, ratios[-1]
        assert dense.psnr_db > seed_variant.psnr_db - 3.0
    r = np.mean(ratios, axis=0)
    assert np.all(r < 0.65), ratios


def test_save_load_roundtrip(model, tmp_path):
    ph = synthetic_photo(model, 3, size=128)
    fit = fit_dense(model, ph.image, ph.face.landmarks, iterations=(2, 1))
    assert isinstance(fit, DenseFit)
    p = fit.save(tmp_path / "fit.json")
    back = DenseFit.load(p)
    np.testing.assert_allclose(back.gamma, fit.gamma)
    np.testing.assert_allclose(back.sh_coeffs, fit.sh_coeffs)
    np.testing.assert_allclose(back.alpha, fit.alpha)
    np.testing.assert_allclose(back.camera.t, fit.camera.t)
    assert back.rmse_px == pytest.approx(fit.rmse_px)
    assert back.psnr_db == pytest.approx(fit.psnr_db)
    assert back.energy_history == fit.energy_history
    # the sparse fit's loader reads a dense file too (same fields)
    from fxlab.fitting.result import SparseFit
    sp = SparseFit.load(p)
    np.testing.assert_allclose(sp.beta, fit.beta)
    img, mask = back.render(model)
    assert img.shape == (128, 128, 3) and mask.any()


def test_bad_input(model):
    ph = synthetic_photo(model, 0, size=64)
    with pytest.raises(InvalidInputError, match="colour must be"):
        fit_dense(model, ph.image, ph.face.landmarks, colour="rainbow")
    sp = fit_landmarks(model, ph.face.landmarks, (64, 64))
    with pytest.raises(InvalidInputError, match="sparse fit is for"):
        fit_dense(model, np.zeros((32, 32, 3), np.float32), sp)
    with pytest.raises(InvalidInputError, match="unknown photometric"):
        fit_dense(model, ph.image, sp, w_fhoto=3)


def test_copy_keeps_the_dense_fields_and_settings_are_recorded(model):
    ph = synthetic_photo(model, 2, size=128, noise_px=0.5)
    fit = fit_dense(model, ph.image, ph.face.noisy, refine=False, colour_settings={"huber": 0.1},
                    sparse_settings={"jaw": "fixed"})
    c = fit.copy()
    assert type(c) is DenseFit
    np.testing.assert_array_equal(c.gamma, fit.gamma)
    np.testing.assert_array_equal(c.sh_coeffs, fit.sh_coeffs)
    c.gamma[0] += 1.0
    c.sh_coeffs[0, 0] += 1.0
    assert c.gamma[0] != fit.gamma[0] and c.sh_coeffs[0, 0] != fit.sh_coeffs[0, 0]
    # the settings of every stage are recorded as plain values
    assert fit.settings["colour"]["huber"] == 0.1
    assert fit.settings["colour"]["w_albedo"] == ColourSettings().w_albedo
    assert fit.settings["sparse"]["jaw"] == "fixed"
    with pytest.raises(InvalidInputError, match="unknown colour setting"):
        fit_dense(model, ph.image, ph.face.noisy, refine=False, colour_settings={"w_albdo": 1.0})
    with pytest.raises(InvalidInputError, match="huber"):
        ColourSettings(huber=-1.0).validate()
