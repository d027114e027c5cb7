"""Colour / albedo + SH lighting solve (fxlab.fitting.colour) on exact-formation renders.

The test images use exactly the model the solve fits (per-vertex albedo * SH shading, Gouraud,
sRGB), with the true geometry and camera, so the only errors are the pixel grid (a vertex's
colour versus the bilinear sample of the Gouraud-shaded pixels around its projection) and the
inherent albedo/light ambiguity. Tolerances: measured over seeds 0-3 at 256 px (product error
0.4-0.6 %, albedo after the per-channel scale 0.5-0.8 %, fit RMS 0.004-0.012 linear) with a
margin of about 2-3x.
"""
import numpy as np
import pytest

import fxlab
from fxlab.core.errors import InvalidInputError
from fxlab.fitting import colour as C
from fxlab.data.synthetic import synthetic_photo
from fxlab.render import sh


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def _scale_fit(true, fit):
    """Per-channel scale k minimising |k fit - true| and the relative residual after it."""
    k = (true * fit).sum(0) / (fit * fit).sum(0)
    rel = np.sqrt(np.mean((fit * k - true) ** 2)) / np.sqrt(np.mean(true ** 2))
    return k, rel


@pytest.mark.parametrize("seed", [0, 3])
def test_albedo_and_light_up_to_scale(model, seed):
    ph = synthetic_photo(model, seed, size=256)
    cam = ph.face.camera
    fit = C.solve_colour(model, ph.image, ph.vertices, cam)
    ids = fit.vertex_ids
    assert len(ids) > 1500
    assert fit.rmse < 0.025
    nc = C.camera_normals(model, ph.vertices, cam)[ids]
    a_true = C.albedo_unclipped(model, ph.gamma)[ids]
    a_fit = fit.albedo(model)[ids]
    s_true, s_fit = sh.shade(nc, ph.sh_coeffs), sh.shade(nc, fit.sh_coeffs)
    prod_rel = np.sqrt(np.mean((a_fit * s_fit - a_true * s_true) ** 2)) / np.sqrt(np.mean((a_true * s_true) ** 2))
    k, alb_rel = _scale_fit(a_true, a_fit)
    shade_rel = np.sqrt(np.mean((s_fit / k - s_true) ** 2)) / np.sqrt(np.mean(s_true ** 2))
    print(f"seed {seed}: product {prod_rel:.4f}, scale {k}, albedo {alb_rel:.4f}, shading {shade_rel:.4f}")
    assert prod_rel < 0.015
    assert alb_rel < 0.02 and shade_rel < 0.02
    # the ambiguity is a moderate global scale, not a degenerate solution
    assert np.all((k > 0.7) & (k < 1.4))
    # and without the albedo prior / scale it is not a perfect albedo: the scale is really there
    assert np.max(np.abs(k - 1)) > 1e-3


def test_alternating_start_matches_linear_solves(model):
    """With the light fixed to the truth, the albedo solve is linear and recovers gamma closely."""
    ph = synthetic_photo(model, 1, size=256)
    cam = ph.face.camera
    vis, r, _, nc = C.visibility(model, ph.vertices, cam, min_cos=0.2)
    ids = C.skin_vertex_ids(model)
    ids = ids[vis[ids]]
    samples, ok = C.sample_vertices(C.linearize(ph.image), cam, ph.vertices, ids, r)
    ids, samples = ids[ok], samples[ok]
    abar, A = C._albedo_rows(model, ids)
    g = C.solve_albedo(abar, A, sh.shade(nc[ids], ph.sh_coeffs), samples, w_albedo=1e-8)
    a_true = C.albedo_unclipped(model, ph.gamma)[ids]
    a_fit = abar + np.einsum("kcl,l->kc", A, g)
    assert np.sqrt(np.mean((a_fit - a_true) ** 2)) < 0.01
    # the same separable and general paths agree
    g2 = C.solve_albedo(abar, A, sh.shade(nc[ids], ph.sh_coeffs), samples, w_albedo=1e-8, separable=False)
    np.testing.assert_allclose(g, g2, atol=1e-6)
    L = C.solve_lighting(a_true, sh.sh_basis(nc[ids]), samples, w_light=1e-9)
    s_fit, s_true = sh.shade(nc[ids], L), sh.shade(nc[ids], ph.sh_coeffs)
    assert np.sqrt(np.mean((s_fit - s_true) ** 2)) / np.sqrt(np.mean(s_true ** 2)) < 0.01


def test_seed_variant_samples_the_photo(model):
    ph = synthetic_photo(model, 2, size=128)
    cam = ph.face.camera
    fit = C.fit_vertex_colours(model, ph.image, ph.vertices, cam)
    assert fit.variant == "seed"
    np.testing.assert_allclose(fit.sh_coeffs, sh.ambient(1.0))
    vis = np.nonzero(fit.visible)[0]
    assert len(vis) > 1000
    # visible vertices carry the bilinear sample of the (linearised) photo at their projection
    from fxlab.render import sample_bilinear
    s, _ = sample_bilinear(C.linearize(ph.image), cam.project(ph.vertices[vis]))
    np.testing.assert_allclose(fit.vertex_colours[vis], s, atol=1e-5)
    # on clean skin samples they are close to the true shaded colours (pixel-grid error only)
    err = np.abs(fit.vertex_colours[fit.vertex_ids] - ph.colours[fit.vertex_ids]).max(axis=1)
    assert np.median(err) < 0.01


def test_skin_excludes_eyes_and_mouth(model):
    skin = C.skin_vertex_ids(model)
    lm = model.mean[model.landmark_ids]
    xy = model.mean[skin][:, :2]
    for a, b in ((36, 39), (42, 45)):  # eye corners: the eye centre is far from any skin vertex
        centre = 0.5 * (lm[a, :2] + lm[b, :2])
        assert np.min(np.linalg.norm(xy - centre, axis=1)) > 4.0
    mouth = lm[60:68, :2].mean(axis=0)
    assert np.min(np.linalg.norm(xy - mouth, axis=1)) > 1.0
    assert 3000 < len(skin) < model.vertex_regions["narrow_face"].size


def test_bad_inputs(model):
    ph = synthetic_photo(model, 0, size=64)
    cam = ph.face.camera
    with pytest.raises(InvalidInputError, match="camera is for"):
        C.solve_colour(model, ph.image[:32], ph.vertices, cam)
    with pytest.raises(InvalidInputError, match="vertices must have shape"):
        C.solve_colour(model, ph.image, ph.vertices[:10], cam)
    with pytest.raises(InvalidInputError, match="no albedo"):
        C.solve_colour(model.copy_with(albedo_mean=None, albedo_basis=None), ph.image, ph.vertices, cam)
    away = cam.copy()
    away.t = np.array([0.0, 0.0, -500.0])  # the face is behind the camera
    with pytest.raises(InvalidInputError, match="visible"):
        C.solve_colour(model, ph.image, ph.vertices, away)


def test_ambient_occlusion(model):
    """Cosine-weighted sky visibility of the mean shape: 1 on open convex skin, low in the
    nostrils; independent of the mesh's scale (everything scales with it) and, up to the direction
    sampling, of its orientation. Measured: nose tip 0.999, glabella 0.96, nostril landmarks
    0.74-0.76, lip corners 0.79; a 40-degree rotation changes the skin values by 0.007 (median; mean 0.011)."""
    from fxlab.camera.rotation import rodrigues

    ao = C.ambient_occlusion(model)
    assert C.ambient_occlusion(model) is ao                      # cached per model
    ids = C.skin_vertex_ids(model)
    lm = model.landmark_ids
    assert ao.shape == (model.n_vertices,) and ao.min() >= 0.0 and ao.max() <= 1.0
    assert ao[lm[30]] > 0.97 and ao[lm[27]] > 0.9                # nose tip, glabella
    assert ao[lm[31]] < 0.85 and ao[lm[35]] < 0.85               # nostrils
    assert np.median(ao[ids]) > 0.9
    V = model.mean.astype(np.float64)
    assert np.allclose(C.ambient_occlusion(model, 2.0 * V), ao, atol=1e-9)
    Rm = rodrigues(np.radians([0.0, 40.0, 0.0]))
    aor = C.ambient_occlusion(model, V @ Rm.T)
    assert np.median(np.abs(aor - ao)[ids]) < 0.03
    assert np.mean(np.abs(aor - ao)[ids]) < 0.06


def test_per_channel_path_equals_the_full_solve(model, monkeypatch):
    """The skin-coloured generic basis mixes each mode's three columns with a fixed 3x3 matrix;
    solving per channel in the unmixed coefficients (with the prior transformed) must give the
    same optimum as the full, channel-coupled solve -- to solver precision, not approximately."""
    from fxlab.fitting.sparse import fit_landmarks
    assert C._mixing(model) is not None and not C._channel_separable(model)
    ph = synthetic_photo(model, 3, size=192, noise_px=1.0)
    sp = fit_landmarks(model, ph.face.noisy, (192, 192))
    V = sp.geometry(model)
    fast = C.solve_colour(model, ph.image, V, sp.camera)
    fast_seed = C.fit_vertex_colours(model, ph.image, V, sp.camera)
    monkeypatch.setattr(C, "_mixing", lambda m: None)
    full = C.solve_colour(model, ph.image, V, sp.camera)
    full_seed = C.fit_vertex_colours(model, ph.image, V, sp.camera)
    scale = 1 + np.abs(full.gamma).max()
    assert np.abs(fast.gamma - full.gamma).max() < 1e-5 * scale
    assert np.abs(fast.sh_coeffs - full.sh_coeffs).max() < 1e-5 * (1 + np.abs(full.sh_coeffs).max())
    assert np.abs(fast_seed.gamma - full_seed.gamma).max() < 1e-5 * (1 + np.abs(full_seed.gamma).max())
