"""Expression transfer: parameter modes, the photo-texture renderer, compositing and quality measures.

Synthetic pairs are rendered with fxlab's rasteriser from known parameters
(:mod:`fxlab.transfer.synthetic`), so the true output (target wearing the source's expression) is
known; the "oracle" tests transfer with the true fits, which isolates the renderer and compositor
from fitting errors.
"""
import os

import numpy as np
import pytest

import fxlab
from fxlab.core.errors import InvalidInputError
import fxlab.transfer.composite as comp
from fxlab.transfer.params import (FaceParams, expression_mask, normalise_regions, transfer_beta,
                                   transfer_parameters)
from fxlab.transfer.pipeline import transfer_fits
from fxlab.metrics import psnr, seam_score, speckle_count, ssim
from fxlab.transfer.formation import render_transfer
from fxlab.transfer.mesh import MOUTH
from fxlab.transfer.quality import expression_distance, vertex_error
from fxlab.transfer.synthetic import synthetic_pair


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


@pytest.fixture(scope="module")
def pair(model):
    return synthetic_pair(model, 0)


def changed_region(pair, thr=0.03):
    """Pixels where the true answer differs from the target photo (the expression changed), dilated."""
    import cv2
    d = np.abs(pair.truth - pair.target).max(-1) > thr
    return cv2.dilate(d.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0


# -- parameters ---------------------------------------------------------------------------------
def test_replace_mode_interpolates_between_target_and_source(model):
    rng = np.random.default_rng(1)
    bt, bs = rng.uniform(0, 0.5, model.n_expression), rng.uniform(0, 1, model.n_expression)
    assert np.allclose(transfer_beta(model, bt, bs, intensity=0.0), bt)
    assert np.allclose(transfer_beta(model, bt, bs, intensity=1.0), bs)
    assert np.allclose(transfer_beta(model, bt, bs, intensity=0.5), 0.5 * (bt + bs))
    b2 = transfer_beta(model, bt, bs, intensity=3.0)
    assert b2.min() >= 0 and b2.max() <= 1  # blendshape weights stay in [0, 1]


def test_regions_select_blendshapes_by_prefix(model):
    names = np.array(model.expression_names)
    brows = expression_mask(model, ["brows"])
    assert set(names[brows]) == {n for n in names if n.startswith("brow")} and brows.sum() == 6
    mouth = expression_mask(model, ["jaw"])  # alias of mouth
    assert all(n.lower().startswith(("jaw", "mouth", "cheek", "nose")) for n in names[mouth])
    assert "jawOpen" in names[mouth] and "mouthSmile_L" in names[mouth] and "noseSneer_L" in names[mouth]
    eyes = expression_mask(model, "eyes")
    assert "eyeBlink_L" in names[eyes] and "PupilDilate_L" in names[eyes]
    assert (brows | mouth | eyes).all() and not (brows & mouth).any() and not (eyes & mouth).any()
    bt, bs = np.zeros(model.n_expression), np.ones(model.n_expression)
    b = transfer_beta(model, bt, bs, regions=["brows"])
    assert np.array_equal(b, brows.astype(float))
    with pytest.raises(InvalidInputError, match="unknown expression region"):
        normalise_regions(["nostrils"])


def test_relative_mode_adds_the_source_change(model):
    rng = np.random.default_rng(2)
    bt = rng.uniform(0, 0.3, model.n_expression)
    bs = rng.uniform(0.2, 0.6, model.n_expression)
    b0 = rng.uniform(0.0, 0.2, model.n_expression)
    got = transfer_beta(model, bt, bs, mode="relative", source_neutral=b0, intensity=0.7)
    assert np.allclose(got, np.clip(bt + 0.7 * (bs - b0), 0, 1))
    # a source that equals its neutral changes nothing
    assert np.allclose(transfer_beta(model, bt, b0, mode="relative", source_neutral=b0), bt)
    with pytest.raises(InvalidInputError):
        transfer_beta(model, bt, bs, mode="swap")
    with pytest.raises(InvalidInputError):
        transfer_beta(model, bt, bs, intensity=-1)


def test_transfer_parameters_keeps_target_identity_camera_and_colour(model, pair):
    p = transfer_parameters(model, pair.target_params, pair.source_params)
    t = pair.target_params
    assert p.camera is t.camera and np.array_equal(p.alpha, t.alpha)
    assert np.array_equal(p.gamma, t.gamma) and np.array_equal(p.sh_coeffs, t.sh_coeffs)
    assert np.allclose(p.beta, pair.source_params.beta)
    with pytest.raises(InvalidInputError, match="not a face fit"):
        FaceParams.from_fit(object())


# -- rendering ----------------------------------------------------------------------------------
def test_self_transfer_returns_the_photo(model, pair):
    t = pair.target_params
    out, rend, dil, _, _ = transfer_fits(model, pair.target, t, t)
    # nothing moved: no pixel is changed, the output is the photo bit for bit
    assert rend.mask.sum() == 0 and np.array_equal(out, pair.target)
    assert rend.filled.sum() == 0 and rend.flow_px.max() < 1e-2


def test_oracle_transfer_beats_the_unchanged_target(model, pair):
    """With the true fits, the output is much closer to the truth than the input photo is.

    The remaining error comes mostly from the model-filled mouth interior (darkened for the
    occlusion a real mouth has, which this renderer's truth lacks), then from the per-vertex (not
    per-pixel) shading ratio and resampling. Measured (seed 0): 27.1 dB vs 25.3 dB over the
    changed region; 34.7 dB vs 27.2 dB over the changed region without the filled pixels;
    SSIM 0.92 vs 0.85 over the face.
    """
    import cv2
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    rend = render_transfer(model, pair.target, pair.target_params, new)
    out, dil = comp.composite(pair.target, rend.image, rend.mask)
    ch = changed_region(pair)
    gain = psnr(out, pair.truth, ch) - psnr(pair.target, pair.truth, ch)
    assert gain > 1.0, gain
    near_fill = cv2.dilate(rend.filled.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    warped = ch & ~near_fill
    gain_w = psnr(out, pair.truth, warped) - psnr(pair.target, pair.truth, warped)
    assert gain_w > 5.0, gain_w
    assert ssim(out, pair.truth, rend.mask) > ssim(pair.target, pair.truth, rend.mask) + 0.03
    # the opened mouth was filled from the model, and the fill sits where the truth shows mouth
    filled_mouth = rend.filled & (rend.kind == MOUTH)
    assert filled_mouth.sum() > 200
    assert np.array_equal(out[~dil], pair.target[~dil])


def test_warp_moves_texture_with_the_surface(model, pair):
    """Away from shading changes, the backward warp reproduces the truth's skin texture."""
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    rend = render_transfer(model, pair.target, pair.target_params, new, shading=False)
    moved = rend.warped & (rend.flow_px > 1.5) & (np.abs(rend.shading_ratio - 1).max(-1) < 0.01)
    # (pixels that moved by more than 1.5 px where the shading did not change)
    if moved.sum() < 100:
        pytest.skip("too few moved pixels without shading change in this pair")
    err_out = np.abs(rend.image - pair.truth)[moved].mean()
    err_in = np.abs(pair.target - pair.truth)[moved].mean()
    assert err_out < 0.5 * err_in, (err_out, err_in)


def test_intensity_zero_changes_nothing(model, pair):
    new = transfer_parameters(model, pair.target_params, pair.source_params, intensity=0.0)
    out, rend, dil, _, _ = transfer_fits(model, pair.target, pair.target_params, pair.source_params,
                                         intensity=0.0)
    assert np.allclose(new.beta, pair.target_params.beta)
    assert psnr(out, pair.target) > 40.0


def test_face_partly_outside_the_image(model):
    """A face cut by the right and bottom image borders: no NaN, background exact, still better."""
    p = synthetic_pair(model, 3, width=320, height=320)
    cam = p.target_params.camera
    cam.t = cam.t + np.array([120.0, 110.0, -150.0])  # shift towards the corner and closer
    from fxlab.transfer.synthetic import render_face, uv_texture
    tex = uv_texture(7)
    target, cov = render_face(model, p.target_params, background=p.background, texture=tex)
    truth, _ = render_face(model, p.truth_params, background=p.background, texture=tex)
    assert cov[-1].max() > 0 and cov[:, -1].max() > 0  # the face does touch both borders
    out, rend, dil, _, _ = transfer_fits(model, target, p.target_params, p.source_params)
    assert out.shape == target.shape and np.isfinite(out).all()
    assert np.array_equal(out[~dil], target[~dil])
    import cv2
    ch = cv2.dilate((np.abs(truth - target).max(-1) > 0.03).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert psnr(out, truth, ch) > psnr(target, truth, ch) + 1.0


def test_mouth_fill_from_the_source_photo(model, pair):
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    a = render_transfer(model, pair.target, pair.target_params, new)
    b = render_transfer(model, pair.target, pair.target_params, new, mouth_fill="source",
                        source_image=pair.source, source_fit=pair.source_params)
    import cv2
    m = a.filled & (a.kind == MOUTH)
    assert m.sum() > 200
    # the source shows its open mouth: those pixels now come from it; away from them (beyond
    # the soft fill transition) nothing changes
    assert np.abs(a.image - b.image)[m].max() > 0.05
    near = cv2.dilate(m.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    assert np.array_equal(a.image[~near], b.image[~near])


def test_render_rejects_a_fit_of_another_resolution(model, pair):
    small = pair.target[::2, ::2]
    with pytest.raises(InvalidInputError, match="camera is for"):
        render_transfer(model, small, pair.target_params, pair.target_params)


# -- compositing --------------------------------------------------------------------------------
def _disc_scene(seed=0, size=256):
    import cv2
    rng = np.random.default_rng(seed)
    photo = cv2.GaussianBlur(rng.uniform(0, 1, (size, size, 3)).astype(np.float32), (0, 0), 2)
    yy, xx = np.mgrid[:size, :size]
    mask = (yy - size / 2) ** 2 + (xx - size / 2) ** 2 < (size / 4) ** 2
    face = photo.copy()
    face[mask] = np.clip(photo[mask] * 0.7 + 0.25, 0, 1)  # a brighter face: a seam if pasted hard
    return photo, face, mask


@pytest.mark.parametrize("method", ["pyramid", "poisson", "alpha"])
def test_composite_touches_only_the_dilated_mask(method):
    photo, face, mask = _disc_scene()
    out, dil = comp.composite(photo, face, mask, method=method)
    assert out.shape == photo.shape and out.dtype == np.float32
    assert np.array_equal(out[~dil], photo[~dil])
    assert dil[mask].all() and dil.sum() > mask.sum()
    w = comp.face_blend_mask(mask)[0]
    assert w[mask].min() == 1.0 and w[~dil].max() == 0.0 and 0 < w[dil & ~mask].mean() < 1
    # deep inside the face the new face wins (Poisson: the face's gradients, 8-bit)
    core = w > 0.999
    if method != "poisson":  # Poisson keeps the face's gradients, not its mean colour
        assert np.abs(out[core] - face[core]).mean() < 0.01


def test_composite_of_identical_images_is_exact():
    photo, _, mask = _disc_scene(1)
    for method in comp.METHODS:
        out, _ = comp.composite(photo, photo, mask, method=method)
        if method == "poisson":  # 8-bit round trip inside the mask
            assert np.abs(out - photo).max() <= 2.0 / 255 + 1e-6
        else:
            assert np.abs(out - photo).max() < 1e-5


def test_blending_lowers_the_seam_score():
    photo, face, mask = _disc_scene(2)
    hard = np.where(mask[..., None], face, photo)
    out, _ = comp.composite(photo, face, mask, method="pyramid", inner_px=12)
    s_hard, s_blend = seam_score(hard, photo, mask), seam_score(out, photo, mask)
    assert s_hard > 1.5 and s_blend < 0.75 * s_hard, (s_hard, s_blend)
    assert abs(seam_score(photo, photo, mask) - 1.0) < 1e-6


def test_composite_at_the_image_border_and_empty_mask():
    photo, face, mask = _disc_scene(3)
    m = np.zeros_like(mask)
    m[:40, -30:] = True  # a region in the corner
    f = photo.copy()
    f[m] = 1.0
    out, dil = comp.composite(photo, f, m)
    assert np.array_equal(out[~dil], photo[~dil]) and out[5, -5].min() > 0.9
    out, dil = comp.composite(photo, face, np.zeros_like(mask))
    assert not dil.any() and np.array_equal(out, photo)
    with pytest.raises(InvalidInputError):
        comp.composite(photo, face, mask, method="magic")


# -- quality ------------------------------------------------------------------------------------
def test_quality_measures():
    a = np.zeros((8, 8, 3))
    assert psnr(a, a) == float("inf") and abs(psnr(a, a + 0.01) - 40.0) < 1e-9
    rng = np.random.default_rng(0)
    P = rng.uniform(100, 200, (68, 2))
    th = np.radians(20)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    assert expression_distance(1.7 * P @ R.T + 30, P) < 1e-9  # similarity drops out
    Q = P.copy()
    Q[48:68] += rng.normal(scale=3.0, size=(20, 2))
    assert expression_distance(Q, P) > 0.5
    v = rng.normal(size=(10, 3))
    e = vertex_error(v + [3.0, 4.0, 0.0], v)
    assert abs(e["mean_mm"] - 5.0) < 1e-12 and abs(e["max_mm"] - 5.0) < 1e-12


# -- the image formation, one module at a time ---------------------------------------------------
def test_warp_of_an_unchanged_mesh_is_the_identity(model, pair):
    """q(x) = x for every covered pixel when old and new mesh coincide (to 1e-3 px)."""
    from fxlab.render import rasterize
    from fxlab.transfer.mesh import render_mesh
    from fxlab.transfer.warp import backward_warp
    t = pair.target_params
    cam = t.camera
    F = render_mesh(model).triangles
    V = cam.to_camera(model.geometry(t.alpha, t.beta))
    r = rasterize(V, F, camera=cam)
    wp = backward_warp(r, r, V, F, cam, lambda q: q)
    d = np.hypot(wp["q"][:, 0] - wp["cols"], wp["q"][:, 1] - wp["rows"])
    assert d.max() < 1e-3 and wp["seen"].mean() > 0.99


def test_shading_ratio_of_identical_normals_is_one_and_clamped():
    from fxlab.transfer.shading import frontal_lighting, shading_ratio
    rng = np.random.default_rng(0)
    n = rng.normal(size=(500, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[:, 2] = -np.abs(n[:, 2])  # facing the camera
    L = frontal_lighting()
    assert np.allclose(shading_ratio(n, n, L), 1.0, atol=1e-12)
    m = -n
    r = shading_ratio(n, m, L, ratio_range=(0.8, 1.25))
    assert r.min() >= 0.8 - 1e-12 and r.max() <= 1.25 + 1e-12 and np.abs(r - 1).max() > 0.1
    keep = np.zeros(500, bool)
    keep[:10] = True
    assert np.all(shading_ratio(n, m, L, apply=keep)[10:] == 1.0)


def test_fill_invalid_keeps_valid_pixels_and_fills_smoothly():
    from fxlab.transfer.warp import fill_invalid
    yy, xx = np.mgrid[0:64, 0:80].astype(np.float32)
    img = np.dstack([xx / 80, yy / 64, 0.5 + 0 * xx]).astype(np.float32)
    valid = np.ones((64, 80), bool)
    valid[20:40, 30:50] = False
    bad = img.copy()
    bad[~valid] = [1.0, 0.0, 1.0]  # what must not leak
    out = fill_invalid(bad, valid)
    assert np.array_equal(out[valid], bad[valid])
    # the hole gets a continuation of its surroundings: within the ramp's range, no magenta
    assert np.abs(out[~valid] - img[~valid]).max() < 0.15
    # no speckle: neighbours in the hole differ by at most ~3x the image's own step (1/80)
    assert np.abs(np.diff(out[20:40, 30:50], axis=1)).max() < 3 / 80


def test_noise_estimate_and_grayscale_detection():
    from fxlab.transfer import interior as itr
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:200, 0:200].astype(np.float32)
    smooth = 0.3 + 0.4 * xx / 200
    for sigma in (0.005, 0.02):
        g = smooth + rng.normal(0, sigma, smooth.shape).astype(np.float32)
        assert itr.noise_sigma(g) == pytest.approx(sigma, rel=0.1)
    grey = np.repeat(smooth[..., None], 3, axis=2)
    assert itr.is_grayscale(grey) and not itr.is_grayscale(grey * np.array([1.0, 0.75, 0.6], np.float32))
    c = itr.colour_mode(np.array([[0.5, 0.2, 0.1]]), [1.0, 1.0, 1.0])
    assert c[0, 0] == c[0, 1] == c[0, 2]


def test_lip_map_carries_the_inner_lip_contour(model, pair):
    """The thin-plate spline maps one face's lip landmarks exactly onto the other's."""
    from fxlab.transfer.interior import lip_map
    p = pair.target_params
    a = p.camera.project(model.landmark_geometry(p.alpha, p.beta))
    b = 1.3 * a + np.array([12.0, -7.0])
    f = lip_map(a, b)
    assert np.allclose(f(a[60:68]), b[60:68], atol=1e-6)


def test_lip_map_is_scipys_thin_plate_spline():
    """The NumPy spline equals scipy's RBFInterpolator (thin plate, degree 1) for a non-affine map."""
    from scipy.interpolate import RBFInterpolator

    from fxlab.transfer.interior import lip_map
    rng = np.random.default_rng(7)
    a = rng.uniform(100.0, 300.0, (68, 2))
    b = 1.2 * a + rng.normal(0.0, 5.0, (68, 2)) + np.array([10.0, -4.0])
    q = rng.uniform(50.0, 350.0, (400, 2))
    ref = RBFInterpolator(a[48:68], b[48:68], kernel="thin_plate_spline", degree=1)(q)
    assert np.abs(lip_map(a, b)(q) - ref).max() < 1e-6  # px; both solve the same 23 x 23 system


def test_grayscale_target_gets_a_grayscale_output(model, pair):
    """A gray target (and a coloured source) gives an output whose three channels are equal."""
    g = pair.target @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    gray = np.repeat(g[..., None], 3, axis=2).astype(np.float32)
    out, rend, dil, _, _ = transfer_fits(model, gray, pair.target_params, pair.source_params,
                                         mouth_fill="source", source_image=pair.source)
    assert rend.grayscale and rend.filled.sum() > 200
    assert np.abs(out[..., 0] - out[..., 1]).max() < 1e-5 and np.abs(out[..., 1] - out[..., 2]).max() < 1e-5


def test_bounded_working_grid_keeps_the_photo_outside_the_change(model, pair):
    """On a grid 4x coarser than the face box the output is still the photo outside the changed
    pixels, bit for bit, and close to the full-resolution render inside them."""
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    full = render_transfer(model, pair.target, pair.target_params, new)
    y0, y1, x0, x1 = full.box
    coarse = render_transfer(model, pair.target, pair.target_params, new,
                             work_max_side=max(y1 - y0, x1 - x0) // 4)
    assert coarse.scale < 0.3
    assert np.array_equal(coarse.image[~coarse.mask], pair.target[~coarse.mask])
    both = coarse.mask & full.mask
    assert psnr(coarse.image, full.image, both) > 25.0


def test_too_large_photo_is_refused(model, pair, monkeypatch):
    import fxlab.transfer.formation as fm
    monkeypatch.setattr(fm, "MAX_IMAGE_PIXELS", 1000)
    with pytest.raises(InvalidInputError, match="MP"):
        render_transfer(model, pair.target, pair.target_params, pair.target_params)


def test_speckle_and_seam_metrics_on_known_images():
    from fxlab.metrics import outlier_pixels
    rng = np.random.default_rng(0)
    import cv2
    photo = cv2.GaussianBlur(rng.uniform(0, 1, (64, 64, 3)).astype(np.float32), (0, 0), 3)
    out = photo.copy()
    out[10, 10] = 1.0 - out[10, 10]
    out[30, 40] = [0.0, 0.0, 0.0]
    assert outlier_pixels(photo).sum() == 0
    assert speckle_count(out, photo) == 2
    assert speckle_count(photo, photo) == 0
    mask = np.zeros((64, 64), bool)
    mask[16:48, 16:48] = True
    assert seam_score(photo, photo, mask) == pytest.approx(1.0)
    pasted = photo.copy()
    pasted[mask] += 0.2
    assert seam_score(pasted, photo, mask) > 1.5


def test_speckle_at_the_source_point_excuses_a_dot_the_warp_carried():
    """A photo's own dot moved by a warp is speckle at the same place, not at its source point."""
    import cv2
    rng = np.random.default_rng(1)
    photo = cv2.GaussianBlur(rng.uniform(0, 1, (64, 64, 3)).astype(np.float32), (0, 0), 3)
    photo[20, 20] = 0.0                                 # the photo's own dot
    out = photo.copy()
    out[20, 20] = photo[20, 19]
    out[20, 25] = photo[20, 20]                         # ... carried 5 px to the right
    out[40, 40] = 1.0                                   # a dot the render added
    yy, xx = np.mgrid[0:64, 0:64].astype(np.float32)
    q = np.stack([xx, yy], -1)
    q[20, 25] = (20.0, 20.0)
    q[40, 40] = np.nan                                  # from nowhere: only the same place excuses
    assert speckle_count(out, photo) == 2
    assert speckle_count(out, photo, source_xy=q) == 1
    with pytest.raises(InvalidInputError):
        speckle_count(out, photo, source_xy=q[:10])


def test_extended_flow_continues_the_face_displacement_and_decays():
    """Known displacements are kept, the rest is a smooth continuation that is 0 on the grid's
    ring and beyond max|u| / EXTEND_SLOPE, with a slope of about EXTEND_SLOPE."""
    from fxlab.transfer.formation import EXTEND_SLOPE, _extended_flow
    h = w = 96
    yy, xx = np.mgrid[0:h, 0:w]
    disc = (yy - 48) ** 2 + (xx - 48) ** 2 < 20 ** 2
    rows, cols = np.nonzero(disc)
    q = np.column_stack([cols, rows + 4.0])             # the face reads 4 px lower: it moved up
    u, r, known = _extended_flow(rows, cols, q, np.full(len(rows), 0.8), (h, w))
    assert np.allclose(r[disc], 0.8) and r[0].min() == 1.0 and np.all(r >= 0.8 - 1e-6)
    assert np.array_equal(known, disc)
    assert np.allclose(u[disc, 1], 4.0) and np.allclose(u[disc, 0], 0.0)
    d = np.hypot(yy - 48, xx - 48) - 20
    assert np.all(u[d > 4.0 / EXTEND_SLOPE + 1.0] == 0.0)
    assert u[0].max() == 0.0 and u[:, -1].max() == 0.0
    near = (d > 0) & (d < 2)
    assert u[near, 1].mean() > 2.0                       # continued, not cut
    g = np.abs(np.diff(u[..., 1], axis=0))
    assert g.max() < 1.5 * EXTEND_SLOPE                  # a stretch of about EXTEND_SLOPE, no fold


# -- bounded cost (slow benchmark: python3 -m pytest -m slow -s tests/test_transfer.py) ----------
def _scaled_pair(model, megapixels, seed=11):
    """A synthetic pair whose target is upscaled to ``megapixels`` (fit camera scaled with it)."""
    import cv2
    from fxlab.transfer.params import FaceParams
    p = synthetic_pair(model, seed, width=512, height=512)
    side = int(round((megapixels * 1e6) ** 0.5))
    s = side / 512
    big = np.clip(cv2.resize(p.target, (side, side), interpolation=cv2.INTER_CUBIC), 0.0, 1.0)
    t = p.target_params
    ft = FaceParams(t.camera.scaled(s), t.alpha, t.beta, t.gamma, t.sh_coeffs)
    lm = ft.camera.project(model.landmark_geometry(ft.alpha, ft.beta))
    return p, big, ft, lm


@pytest.mark.slow
def test_benchmark_render_composite_sizes(model):
    """Render + composite: two 512x512 photos (target <= 150 ms), 24 MP (<= 5 s warm, <= 2 GB
    peak), 80 MP (finishes); prints wall and CPU time (the median of 5 runs at 512^2, one run
    above; CPU time is what matters on a loaded machine), the 512^2 time again with the render's
    shape cache cleared before each run (a new target), and peak traced memory (tracemalloc:
    NumPy's buffers). ``FXLAB_BENCH_80MP=0`` skips the 80 MP case."""
    import time
    import tracemalloc
    import fxlab.transfer.formation as formation
    import fxlab.transfer.interior as itr
    rows = []
    for mp in (0.262144, 6.0, 24.0, 80.0):
        if mp > 30 and os.environ.get("FXLAB_BENCH_80MP", "1") == "0":
            continue
        p, big, ft, lm = _scaled_pair(model, mp)
        run = lambda: transfer_fits(model, big, ft, p.source_params, mouth_fill="source",  # noqa: E731
                                    source_image=p.source, outline=lm)
        run()  # warm
        times = {}
        for cold in ((False, True) if mp < 1 else (False,)):
            ts, cs = [], []
            for _ in range(5 if mp < 1 else 1):
                if cold:
                    formation._MESH_CACHE.clear()
                    itr._PREPARED.clear()
                t0, c0 = time.perf_counter(), time.process_time()
                out, rend, dil, _, _ = run()
                ts.append(time.perf_counter() - t0)
                cs.append(time.process_time() - c0)
            times[cold] = (float(np.median(ts)), float(np.median(cs)))
        tracemalloc.start()
        run()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert np.array_equal(out[~dil], big[~dil])
        rows.append((big.shape[1], big.shape[0], times, peak / 2 ** 30, rend.scale))
        big = out = rend = dil = run = None  # freed before the next size is made
    print("\n=== render + composite (transfer_fits), warm; peak: tracemalloc during one more run ===")
    for w, h, times, gb, s in rows:
        (t, c), extra = times[False], ""
        if True in times:
            extra = f"; shape cache cleared: {times[True][0] * 1e3:.0f} ms wall, {times[True][1] * 1e3:.0f} ms CPU"
        print(f"{w}x{h} ({w * h / 1e6:5.1f} MP): {t * 1e3:8.0f} ms wall, {c * 1e3:8.0f} ms CPU, peak {gb:5.2f} GB, "
              f"working grid scale {s:.3f}{extra}", flush=True)
    print("targets: 512^2 <= 150 ms, 24 MP <= 5 s and <= 2 GB, 80 MP finishes")
    # linear beyond the face box: CPU time per megapixel from 6 to 24 MP grows by less than 2x
    c6, c24 = rows[1][2][False][1] / 6.0, rows[2][2][False][1] / 24.0
    assert c24 < 2.0 * c6, (c6, c24)


def test_mouth_only_transfer_changes_only_around_the_mouth(model, pair):
    """regions=['mouth']: no pixel around the brows changes (the full transfer changes them), and
    fewer pixels change than in the full transfer."""
    import cv2
    t, s = pair.target_params, pair.source_params
    full, rf, *_ = transfer_fits(model, pair.target, t, s)
    mouth, rm, *_ = transfer_fits(model, pair.target, t, s, regions=["mouth"])
    L = t.camera.project(model.landmark_geometry(t.alpha, t.beta))
    iod = np.linalg.norm(L[45] - L[36])
    brow = np.zeros(pair.target.shape[:2], np.uint8)
    cv2.fillPoly(brow, [np.round(np.vstack([L[17:27], L[17:27][::-1] - [0, 0.15 * iod]])).astype(np.int32)], 1)
    brow = brow > 0
    ch_full, ch_mouth = np.any(full != pair.target, -1), np.any(mouth != pair.target, -1)
    assert ch_full[brow].mean() > 0.5
    assert not ch_mouth[brow].any()
    assert ch_mouth.sum() < 0.8 * ch_full.sum()
    lips = np.zeros_like(brow, np.uint8)
    cv2.fillPoly(lips, [np.round(L[48:60]).astype(np.int32)], 1)
    assert ch_mouth[lips > 0].mean() > 0.9


def test_a_lid_that_opens_uncovers_the_eyeball_in_place(model):
    """Eyes widened: inside the photo's eye openings (its landmarks' lid polygons) the eyeball is
    the photo's, in place (nothing is painted over it); the newly uncovered strip takes the
    colours of the eyeball the photo shows (its continuation), not a flat fill."""
    import cv2
    from fxlab.transfer.mesh import EYE
    from fxlab.transfer.warp import fill_polygon
    bs = model.expression_vector(eyeWide_L=1.0, eyeWide_R=1.0)
    p = synthetic_pair(model, 3, source_beta=bs, target_beta=np.zeros(model.n_expression))
    t = p.target_params
    new = t.with_beta(bs)
    L = t.camera.project(model.landmark_geometry(t.alpha, t.beta))
    r = render_transfer(model, p.target, t, new, outline=L)
    poly = fill_polygon(L[36:42], r.mask.shape) | fill_polygon(L[42:48], r.mask.shape)
    eye_new = r.kind == EYE
    inside = poly & eye_new
    assert inside.sum() > 50
    # in place: the photo's own eyeball pixels (away from the moving lid's anti-aliased edge and
    # the opening's rim, the lid margin, where the uncovered strip's soft edge begins)
    edge = cv2.dilate((~eye_new).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    edge |= cv2.erode(poly.astype(np.uint8), np.ones((7, 7), np.uint8)) == 0
    assert np.abs(r.image[inside & ~edge] - p.target[inside & ~edge]).max() < 2e-3  # (< 1/2 level)
    # uncovered: outside the polygon, eyeball the photo did not show, filled from the eyeball it does
    new_strip = r.filled & eye_new & ~poly
    assert new_strip.sum() > 10
    seen = p.target[poly].mean(0)
    assert np.abs(r.image[new_strip].mean(0) - seen).max() < 0.15


def test_frontal_lighting_adds_its_lights_where_they_face():
    """The shading of :func:`frontal_lighting`: ``level`` on a normal facing sideways, plus
    ``directional`` facing the camera (-z) and ``above`` facing up (-y), exactly (linear SH)."""
    from fxlab.render.sh import shade
    from fxlab.transfer.shading import frontal_lighting
    n = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0]])
    s = shade(n, frontal_lighting(0.35, 0.75, above=0.25))
    np.testing.assert_allclose(s, np.repeat([[0.35], [1.1], [0.6]], 3, axis=1), atol=1e-12)
    assert np.allclose(shade(n, frontal_lighting())[:, 0], [1.0, 1.35, 1.0], atol=1e-12)


def test_teeth_beside_the_inner_lip_points_are_no_valid_source_for_lips():
    """The detector's inner-lip points of a wide open mouth lie on the teeth: the rows of teeth
    between them and the lips are part of the photo's opening (``photo_mouth_opening``), so lips
    that close never read them, while the lips themselves stay valid.

    A synthetic mouth: red lips (an ellipse ring, with per-pixel noise), white teeth filling the
    true opening (semi-axes 14 x 7 px), the landmarks' inner-lip polygon on the teeth (10 x 3 px).
    The old mask (landmark polygon only) let every tooth pixel outside that polygon be read."""
    from types import SimpleNamespace
    from fxlab.transfer.mesh import SKIN
    from fxlab.transfer.warp import fill_polygon, photo_mouth_opening, valid_source_mask
    H = W = 64
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    e = lambda a, b: ((xx - 32) / a) ** 2 + ((yy - 32) / b) ** 2 <= 1  # noqa: E731
    rng = np.random.default_rng(0)
    img = np.empty((H, W, 3), np.float32)
    img[:] = (0.9, 0.7, 0.6)  # skin
    img[e(22, 13)] = (0.85, 0.3, 0.35)  # lips
    img += rng.normal(0, 0.02, img.shape).astype(np.float32)
    teeth = e(14, 7)
    img[teeth] = (0.95, 0.93, 0.9)
    L = np.zeros((68, 2))
    t = np.linspace(np.pi, -np.pi, 12, endpoint=False)  # outer lip 48-59 on the lips' outer edge
    L[48:60] = np.column_stack([32 + 21 * np.cos(t), 32 - 12 * np.sin(t)])
    t = np.linspace(np.pi, -np.pi, 8, endpoint=False)
    L[60:68] = np.column_stack([32 + 10 * np.cos(t), 32 - 3 * np.sin(t)])
    raster = SimpleNamespace(shape=(H, W), triangle_id=np.zeros((H, W), np.int64))
    kind = np.array([SKIN], np.int8)
    old = valid_source_mask(raster, kind, L, bound_by_outline=False)
    new = valid_source_mask(raster, kind, L, bound_by_outline=False, photo=img)
    assert np.count_nonzero(old & teeth) > 150  # the old mask: most teeth were valid places
    assert np.count_nonzero(new & teeth) == 0
    # the lips stay valid (the colour model calls 1 % of them not lip, chi-square's 99 %
    # quantile; they must not be reached from the opening)
    far = e(22, 13) & ~e(16, 9)
    assert np.count_nonzero(new & far) >= 0.97 * np.count_nonzero(far)
    # a dark rim of the upper lip beside the teeth is not lip-coloured, and touches the opening,
    # but it is lip: the growth takes only what is brighter than the lips (a colour-only growth
    # took such rims and ate dark upper lips)
    dark = img.copy()
    rim = e(17, 10) & ~teeth & (yy < 32)
    dark[rim] = (0.35, 0.12, 0.14) + rng.normal(0, 0.02, (int(rim.sum()), 3))
    grown = photo_mouth_opening(dark, L, fill_polygon(L[60:68], (H, W)))
    assert np.count_nonzero(grown & teeth) >= 0.97 * np.count_nonzero(teeth)
    assert np.count_nonzero(grown & rim) == 0


def test_a_lid_moves_with_full_weight_up_to_the_eyeball_it_slides_over(model):
    """Eyes half closed, with the outline: the change fades in only where the mesh ends (the moved
    silhouette), not at the unchanged eyeball inside the face. Checked: the moving lid pixels
    beside the unchanged eyeball keep the whole change (c = 1); the changed skin at the silhouette
    has c < 1."""
    import cv2
    from fxlab.transfer.mesh import EYE, SKIN
    bs = model.expression_vector(eyeBlink_L=0.5, eyeBlink_R=0.5)
    p = synthetic_pair(model, 3, source_beta=bs, target_beta=np.zeros(model.n_expression))
    t = p.target_params
    L = t.camera.project(model.landmark_geometry(t.alpha, t.beta))
    r = render_transfer(model, p.target, t, t.with_beta(bs), outline=L)
    eye_kept = (r.work_kind == EYE) & ~r.work_change
    near = cv2.dilate(eye_kept.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    lid = near & (r.work_kind == SKIN) & r.work_change
    assert lid.sum() > 20 and eye_kept.sum() > 20
    assert np.all(r.work_weight[lid] == 1.0)
    # the silhouette still fades in: changed skin within a pixel of where the mesh ends has c < 1
    covered = r.work_kind >= 0
    rim = covered & (cv2.dilate((~covered).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
    rim &= (r.work_kind == SKIN) & r.work_change
    assert rim.sum() >= 10
    assert np.all(r.work_weight[rim] < 1)


def test_pale_seam_count_finds_a_pale_line_between_closed_lips_and_spares_plain_lips():
    """:func:`fxlab.transfer.quality.pale_seam_count` on a synthetic closed mouth: lips of one
    colour with a texture spread of 0.04 per channel, the meeting line a horizontal segment.
    Plain lips: the 99 % test flags about 1 % of the band's pure-lip pixels (bound
    0.01 N + 3 sqrt(0.01 N), three Poisson deviations); a pale line (lip mixed half with teeth,
    one pixel wide, along the meeting line) is found wholly; an excluded region is not counted;
    with too few lip pixels left to fit their colour the count is NaN."""
    from fxlab.transfer.quality import pale_seam_count
    H = W = 64
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    rng = np.random.default_rng(1)
    img = np.empty((H, W, 3), np.float32)
    img[:] = (0.9, 0.7, 0.6)
    lips = ((xx - 32) / 22) ** 2 + ((yy - 32) / 12) ** 2 <= 1
    lip, tooth = np.array([0.85, 0.3, 0.35]), np.array([0.95, 0.93, 0.9])
    img[lips] = lip
    img += rng.normal(0, 0.04, img.shape).astype(np.float32)
    L = np.zeros((68, 2))
    t = np.linspace(np.pi, -np.pi, 12, endpoint=False)
    L[48:60] = np.column_stack([32 + 21 * np.cos(t), 32 - 11 * np.sin(t)])
    L[60:68] = np.column_stack([np.linspace(14, 50, 8), np.full(8, 32.0)])  # the closed lips' line
    n, band = pale_seam_count(img, L, L)
    bound = 0.01 * band + 3 * np.sqrt(0.01 * band)
    assert band > 100 and n <= bound
    pale = img.copy()
    line = (yy == 32) & (xx >= 16) & (xx <= 48)
    pale[line] = 0.5 * (lip + tooth)
    n_pale, _ = pale_seam_count(pale, L, L)
    assert n_pale >= int(line.sum()) and n_pale <= int(line.sum()) + bound
    n_ex, _ = pale_seam_count(pale, L, L, exclude=line)
    assert n_ex <= bound
    # every lip pixel off the meeting line left out: no colour to compare with, no count
    n_un, band_un = pale_seam_count(pale, L, L, exclude=lips & ~line)
    assert np.isnan(n_un) and band_un == int(line.sum())


# -- the carried mouth interior ------------------------------------------------------------------
def test_shown_interior_gain_is_the_teeth_means_ratio_or_none():
    """Teeth against teeth: the ratio of the two sets' mean colours, clamped to GAIN_RANGE; no
    calibration where either side has fewer than CALIBRATION_PIXELS teeth."""
    import fxlab.transfer.interior as itr
    rng = np.random.default_rng(0)
    src = np.clip(np.array([0.9, 0.9, 0.88]) * rng.normal(1, 0.02, (400, 3)), 0, None)
    tgt = np.clip(np.array([0.5, 0.42, 0.28]) * rng.normal(1, 0.02, (60, 3)), 0, None)
    np.testing.assert_allclose(itr.shown_interior_gain(src, tgt), tgt.mean(0) / src.mean(0), rtol=1e-12)
    n = itr.CALIBRATION_PIXELS
    assert itr.shown_interior_gain(src, tgt[: n - 1]) is None
    assert itr.shown_interior_gain(src[: n - 1], tgt) is None
    assert itr.shown_interior_gain(src, tgt[:n]) is not None
    assert np.allclose(itr.shown_interior_gain(src * 100, tgt), itr.GAIN_RANGE[0])
    # the teeth compared are away from their set's edge (a slit's pixels mix in the lips and gap)
    m = np.zeros((7, 12), bool)
    m[2:5, 1:11] = True
    u = itr.unmixed(m)
    assert u[3, 2:10].all() and u.sum() == 8


@pytest.fixture(scope="module")
def half_open(model):
    """A synthetic pair whose target's mouth is half as open as the source's (its old opening
    shows in the new one), with the target's inner-lip polygon (photo px)."""
    from fxlab.transfer.synthetic import strong_expression, synthetic_pair
    beta = strong_expression(model, np.random.default_rng(3))
    p = synthetic_pair(model, 5, width=512, height=512, source_beta=beta, target_beta=0.7 * beta)
    t = p.target_params
    L = t.camera.project(model.landmark_geometry(t.alpha, t.beta))
    return p, L


def _render_painted(model, half_open, colour_srgb):
    from fxlab.transfer.warp import fill_polygon
    p, L = half_open
    img = p.target.copy()
    img[fill_polygon(L[60:68], img.shape[:2])] = colour_srgb
    new = transfer_parameters(model, p.target_params, p.source_params)
    return render_transfer(model, img, p.target_params, new, mouth_fill="source", source_image=p.source,
                           source_fit=p.source_params).info["source"]


def test_carried_interior_is_calibrated_on_the_targets_teeth_only(model, half_open):
    """Where the target's old opening still shows, its teeth (not the lips' colour, brighter than
    them) calibrate the carried interior; a target showing only its dark gap, or only lip colour
    (a closed mouth's inner-lip polygon), has no teeth: the light-ratio path, uncalibrated. The
    brightest tenth of the shown pixels gave a gain on the gap or on the lips."""
    import fxlab.transfer.interior as itr
    from fxlab.core.images import srgb_to_linear
    from fxlab.transfer.warp import fill_polygon, inner_lip, lip_colour
    p, L = half_open
    assert itr.mouth_is_open(L)
    lips = p.target[fill_polygon(L[48:60], p.target.shape[:2]) & ~fill_polygon(inner_lip(L), p.target.shape[:2])]
    lip_mean = lip_colour(lips)[0]
    gap = _render_painted(model, half_open, (0.03, 0.02, 0.02))
    lip = _render_painted(model, half_open, lip_mean)
    for inf in (gap, lip):
        assert "shown_gain" not in inf
        np.testing.assert_allclose(inf["gain"], gap["gain"], rtol=1e-6)  # the light ratio's
    # teeth: the gain follows the target's teeth colour, channel by channel (the source's teeth
    # and the aperture's light cancel in the ratio of two)
    t1, t2 = np.array([0.92, 0.9, 0.85]), np.array([0.85, 0.75, 0.6])
    g1 = _render_painted(model, half_open, t1)["shown_gain"]
    g2 = _render_painted(model, half_open, t2)["shown_gain"]
    np.testing.assert_allclose(g2 / g1, srgb_to_linear(t2) / srgb_to_linear(t1), rtol=1e-4)


def test_enclosed_marks_only_regions_no_border_touches():
    from fxlab.transfer.formation import _enclosed
    h, w = 20, 30
    g = np.zeros((h, w), bool)
    g[2:5, 3:27] = True   # a strip under the upper lip (row 1)
    g[12:14, 10:18] = True  # a sliver inside the new interior
    border = np.zeros((h, w), bool)
    border[1, :] = True
    rows, cols = np.mgrid[:h, :w]
    flat = (rows * w + cols).ravel()
    e = _enclosed(g.ravel(), border.ravel(), flat, (h, w)).reshape(h, w)
    assert e[12:14, 10:18].all() and not e[2:5].any() and not e[~g].any()


def test_carried_interior_shows_the_source_interior_not_its_lips():
    """Points mapped just past the source's inner lip read the source's interior continued, not its
    (here magenta) lips: the carried layer ends at the source's mouth opening."""
    import cv2
    import fxlab.transfer.interior as itr
    size = 200
    img = np.full((size, size, 3), (0.8, 0.6, 0.5), np.float32)  # skin
    t = np.linspace(0, 2 * np.pi, 13)[:-1]
    c = np.array([100.0, 120.0])
    outer = c + np.column_stack([40 * np.cos(t), 24 * np.sin(t)])
    t8 = np.linspace(0, 2 * np.pi, 9)[:-1]
    inner = c + np.column_stack([30 * np.cos(t8), 14 * np.sin(t8)])
    cv2.fillPoly(img, [np.round(outer).astype(np.int32)], (0.85, 0.1, 0.6))  # magenta lips
    cv2.fillPoly(img, [np.round(inner).astype(np.int32)], (0.25, 0.12, 0.1))  # a dark cavity
    L = np.zeros((68, 2))
    L[:48] = c + [0, -60]
    L[48:60], L[60:68] = outer, inner
    # the target's points: a ring 1.5-3 px outside the inner lip (the new lips' feathered edge)
    d = inner - c
    ring = np.vstack([c + d * f for f in (1.05, 1.1, 1.15)])
    col, info = itr.source_interior(img, L, L, ring, target_skin_lin=np.array([0.5, 0.3, 0.25]),
                                    target_detail_ratio=float("nan"), scale=1.0,
                                    light_ratio=np.ones((len(ring), 3), np.float32))
    from fxlab.core.images import linear_to_srgb
    srgb = linear_to_srgb(col)
    assert np.abs(srgb - np.array([0.25, 0.12, 0.1])).max() < 0.05, srgb


def test_prepared_source_is_kept_for_its_patch_only():
    """:func:`prepare_source` returns its kept result for the same patch and arguments (read-only,
    the same values as computed anew), and computes anew once the photo's patch changes in place."""
    import cv2
    import fxlab.transfer.interior as itr
    rng = np.random.default_rng(3)
    img = np.clip(0.6 + 0.05 * rng.standard_normal((200, 200, 3)), 0, 1).astype(np.float32)
    t = np.linspace(0, 2 * np.pi, 13)[:-1]
    c = np.array([100.0, 120.0])
    outer = c + np.column_stack([40 * np.cos(t), 24 * np.sin(t)])
    t8 = np.linspace(0, 2 * np.pi, 9)[:-1]
    inner = c + np.column_stack([30 * np.cos(t8), 14 * np.sin(t8)])
    cv2.fillPoly(img, [np.round(outer).astype(np.int32)], (0.85, 0.1, 0.6))
    cv2.fillPoly(img, [np.round(inner).astype(np.int32)], (0.9, 0.9, 0.85))  # teeth
    L = np.zeros((68, 2))
    L[:48] = c + [0, -60]
    L[48:60], L[60:68] = outer, inner
    Lt = (L - c) * 0.8 + c
    args = dict(target_detail_ratio=0.3, scale=1.0)
    a = itr.prepare_source(img, L, Lt, **args)
    b = itr.prepare_source(img, L, Lt, **args)
    assert b["patch"] is a["patch"] and not b["patch"].flags.writeable  # the kept result
    itr._PREPARED.clear()
    fresh = itr.prepare_source(img, L, Lt, **args)
    for k in a:
        assert np.array_equal(a[k], fresh[k]) and np.array_equal(b[k], fresh[k]), k
    img[100:140, 80:120] = 0.1  # the cavity darkened in place: the kept result no longer holds
    c2 = itr.prepare_source(img, L, Lt, **args)
    assert c2["patch"] is not a["patch"] and not np.array_equal(c2["patch"], a["patch"])
    assert len(c2["teeth_linear"]) < len(a["teeth_linear"])


def test_upscaled_target_gives_the_same_mouth_after_downscaling(model, pair):
    """A target upscaled 3x (bicubic), rendered on the same working grid as the original, gives
    after area downscaling the original's output: the full-resolution assembly adds no stair steps
    of the working grid's cells at the carried interior's lip edge (where the warp jumps) nor
    elsewhere. The discontinuities' mask upsampled by nearest neighbour with a one-output-pixel
    footprint gave 35.9 dB on the edge ring and 45.9 dB on the rest of the change; a working
    cell's footprint under a bilinear mask gives 37.4 and 47.4 (deterministic: seeded grain)."""
    import cv2
    k = 3
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    kw = dict(mouth_fill="source", source_image=pair.source, source_fit=pair.source_params)
    one = render_transfer(model, pair.target, pair.target_params, new, **kw)
    y0, y1, x0, x1 = one.box
    H, W = pair.target.shape[:2]
    big = np.clip(cv2.resize(pair.target, (W * k, H * k), interpolation=cv2.INTER_CUBIC), 0.0, 1.0)

    def scaled(p):
        return FaceParams(p.camera.scaled(k), p.alpha, p.beta, p.gamma, p.sh_coeffs)

    r = render_transfer(model, big, scaled(pair.target_params), scaled(new), work_max_side=max(y1 - y0, x1 - x0), **kw)
    assert abs(r.scale - 1.0 / k) < 0.01
    down = cv2.resize(r.image, (W, H), interpolation=cv2.INTER_AREA)
    m = (one.filled & (one.kind == MOUTH)).astype(np.uint8)
    assert m.sum() > 200
    ring = (cv2.dilate(m, np.ones((7, 7), np.uint8)) - cv2.erode(m, np.ones((7, 7), np.uint8))) > 0
    rest = one.mask & ~(cv2.dilate(m, np.ones((15, 15), np.uint8)) > 0)
    # 1 dB above the nearest-neighbour mask's figures, 0.5 dB below what the model gives
    assert psnr(down, one.image, ring) > 36.9
    assert psnr(down, one.image, rest) > 46.9


def test_discontinuity_footprint_is_a_cell_tent():
    """One output px per cell: the 1/4, 1/2, 1/4 tent; r px per cell: a tent of half-width 2 r
    (sums to 1), weighed in by a float mask (0: untouched, 1: the filtered value)."""
    from fxlab.transfer.warp import antialias_discontinuities
    img = np.zeros((21, 21, 3), np.float32)
    img[10, 10] = 1.0
    a = antialias_discontinuities(img.copy(), np.ones((21, 21), bool))
    assert np.allclose(a[9:12, 10, 0], [0.125, 0.25, 0.125])
    b = antialias_discontinuities(img.copy(), np.ones((21, 21), bool), radius=2.5)
    t = np.maximum(0, 1 - np.abs(np.arange(-4, 5)) / 5.0)
    t /= t.sum()
    assert np.allclose(b[10, 6:15, 0], t * t[4], atol=1e-6) and abs(b[..., 0].sum() - 1.0) < 1e-5
    w = np.full((21, 21), 0.5, np.float32)
    c = antialias_discontinuities(img.copy(), w, radius=2.5)
    assert np.allclose(c, 0.5 * img + 0.5 * b, atol=1e-6)
