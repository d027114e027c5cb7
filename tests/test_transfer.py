"""Expression transfer: parameter modes, the photo-texture renderer, compositing and quality measures.

Synthetic pairs are rendered with fxlab's rasteriser from known parameters
(:mod:`fxlab.transfer.synthetic`), so the true output (target wearing the source's expression) is
known; the "oracle" tests transfer with the true fits, which isolates the renderer and compositor
from fitting errors.
"""
import numpy as np
import pytest

import fxlab
from fxlab.core.errors import InvalidInputError
import fxlab.transfer.composite as comp
from fxlab.transfer.params import (FaceParams, expression_mask, normalise_regions, transfer_beta,
                                   transfer_parameters)
from fxlab.transfer.pipeline import transfer_fits
from fxlab.transfer.quality import (expression_distance, psnr, seam_score, ssim, vertex_error)
from fxlab.transfer.render import MOUTH, render_transfer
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
    assert psnr(out, pair.target, rend.mask) > 40.0
    assert np.array_equal(out[~dil], pair.target[~dil])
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


def test_shading_ratio_is_clamped_and_neutral_without_change(model, pair):
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    raw = render_transfer(model, pair.target, pair.target_params, new, ratio_range=(0.8, 1.25),
                          ratio_smooth_mm=0)
    assert np.abs(raw.shading_ratio[raw.covered] - 1).max() > 0.05  # the expression changed the shading
    rend = render_transfer(model, pair.target, pair.target_params, new, ratio_range=(0.8, 1.25))
    r = rend.shading_ratio[rend.covered]
    assert r.min() >= 0.8 - 1e-5 and r.max() <= 1.25 + 1e-5  # smoothing in the log domain keeps the clamp
    assert np.abs(r - 1).max() > 0.01


def _max_log_gradient(rend):
    import cv2
    from fxlab.transfer.render import SKIN
    lr = np.log(rend.shading_ratio[..., 0].astype(np.float64))
    skin = cv2.erode((rend.kind == SKIN).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    gx = np.abs(np.diff(lr, axis=1))[skin[:, 1:] & skin[:, :-1]]
    gy = np.abs(np.diff(lr, axis=0))[skin[1:] & skin[:-1]]
    return max(gx.max(), gy.max())


def test_shading_ratio_is_smooth(model, pair):
    """The ratio is smoothed over the skin with a Gaussian of sigma = ratio_smooth_mm on the face.

    A Gaussian-smoothed field with values in [log lo, log hi] changes by at most
    (log hi - log lo) / (sigma sqrt(2 pi)) per pixel (the steepest case: a step). Measured (seed 0):
    0.0065 per px smoothed, 0.067 raw (per-vertex, faceted).
    """
    import math
    from fxlab.transfer.render import RATIO_SMOOTH_MM
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    lo, hi = 0.67, 1.5
    raw = render_transfer(model, pair.target, pair.target_params, new, ratio_range=(lo, hi), ratio_smooth_mm=0)
    sm = render_transfer(model, pair.target, pair.target_params, new, ratio_range=(lo, hi))
    px_mm = pair.target_params.camera.focal_px / np.median(sm.vertices_new[:, 2])
    sigma = RATIO_SMOOTH_MM * px_mm
    g_raw, g_sm = _max_log_gradient(raw), _max_log_gradient(sm)
    assert g_sm <= math.log(hi / lo) / (sigma * math.sqrt(2 * math.pi)), g_sm
    assert g_sm < 0.25 * g_raw, (g_sm, g_raw)


def test_newly_visible_eye_takes_the_photos_sclera(model):
    """Eyes that open wider are filled with the colour of the sclera the photo shows, never brighter."""
    from fxlab.transfer.render import EYE, _LUMA, _to_linear, render_mesh
    from fxlab.transfer.synthetic import render_face
    p = synthetic_pair(model, 0)
    names = list(model.expression_names)
    t = FaceParams.from_fit(p.target_params, model)
    bt = np.array(t.beta, float)
    for side in ("L", "R"):
        bt[names.index(f"eyeBlink_{side}")] = 0.55  # a squinting target
    t = FaceParams(t.camera, t.alpha, bt, t.gamma, t.sh_coeffs, t.albedo, t.meta)
    photo, _ = render_face(model, t, background=p.background)
    bn = bt.copy()
    for side in ("L", "R"):
        bn[names.index(f"eyeBlink_{side}")] = 0.0
        bn[names.index(f"eyeWide_{side}")] = 0.8
    new = FaceParams(t.camera, t.alpha, bn, t.gamma, t.sh_coeffs, t.albedo, t.meta)
    r = render_transfer(model, photo, t, new)
    eye_new = r.filled & (r.kind == EYE)
    assert eye_new.sum() > 30 and r.sclera is not None
    # the photo's eye pixels (the old render's eye triangles)
    kind_t = render_mesh(model)[1]
    tid = r.raster_old.triangle_id
    shown = tid >= 0
    shown[shown] = kind_t[tid[shown]] == EYE
    y_photo = _to_linear(photo[shown]).astype(np.float64) @ _LUMA
    y_fill = _to_linear(r.image[eye_new]).astype(np.float64) @ _LUMA
    # (the fill is blended with the warped pixels over fill_softness_px, so only the cores count)
    assert y_fill.max() <= y_photo.max() + 2e-3, (y_fill.max(), y_photo.max())
    import cv2
    core = eye_new & (cv2.erode(eye_new.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
    core = core if core.sum() > 10 else eye_new
    mean_fill = _to_linear(r.image[core]).astype(np.float64).mean(0)
    assert np.abs(mean_fill - r.sclera["mean"]).max() < 0.25 * r.sclera["mean"].max() + 0.02, \
        (mean_fill, r.sclera["mean"])


def test_lip_shadow_darkens_narrow_gaps_only():
    """A wedge-shaped mouth gap: dark where it is narrower than the reach, untouched where wide."""
    from fxlab.transfer.render import LIP_SHADOW_FLOOR, _lip_shadow
    H, W = 60, 200
    yy, xx = np.mgrid[0:H, 0:W]
    half = 0.1 * xx  # half-width grows from 0 (a corner at x = 0) to 20 px
    m = np.abs(yy - 30) <= half
    rows, cols = np.nonzero(m)
    fill = np.ones((len(rows), 3), np.float32)
    reach = 6.0
    out = _lip_shadow(fill, np.ones(len(rows), bool), rows, cols, H, W, reach)[:, 0]
    # half-width < 1 px (its local half-width, the distance transform's largest value within two
    # reaches, is < 3.2 px: smoothstep(0.53) = 0.55; measured at most 0.44 of the way) and > 10 px
    narrow, wide = cols < 10, cols > 100
    assert out[narrow].max() < LIP_SHADOW_FLOOR + 0.55 * (1 - LIP_SHADOW_FLOOR)
    assert out[narrow].min() >= LIP_SHADOW_FLOOR - 1e-6
    assert np.allclose(out[wide], 1.0)
    # darkness falls monotonically with the gap's width (the local half-width grows with x)
    means = [out[(cols >= a) & (cols < a + 10)].mean() for a in range(0, 100, 10)]
    assert all(b >= a - 1e-6 for a, b in zip(means, means[1:]))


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


def test_outline_bounds_the_change(model, pair):
    """With the target's landmarks, skin outside the moved face outline keeps the photo's pixels."""
    from fxlab.transfer.render import SKIN, _fill_polygon, face_outline
    t = pair.target_params
    L = t.camera.project(model.landmark_geometry(t.alpha, t.beta))
    same = render_transfer(model, pair.target, t, t, outline=L)
    assert np.array_equal(same.image, pair.target)
    new = transfer_parameters(model, t, pair.source_params)
    r = render_transfer(model, pair.target, t, new, outline=L)
    moved = new.camera.project(model.landmark_geometry(new.alpha, new.beta))
    inside = _fill_polygon(face_outline(moved), *pair.target.shape[:2])
    import cv2
    near = cv2.dilate(inside.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    skin_out = (r.kind == SKIN) & ~near
    assert skin_out.sum() > 1000
    assert np.array_equal(r.image[skin_out], pair.target[skin_out])
    # and the transfer still does its job inside the outline (measured, seed 0: 25.8 vs 24.6 dB,
    # and 36.7 vs 27.6 dB away from the filled mouth; without the outline 26.5 and 37.1 dB)
    out, _ = comp.composite(pair.target, r.image, r.mask)
    ch = changed_region(pair) & inside
    assert psnr(out, pair.truth, ch) > psnr(pair.target, pair.truth, ch) + 0.7


def test_mouth_fill_matches_the_visible_mouth_interior(model):
    """A mouth that opens wider: the new interior is no brighter than what the photo already shows."""
    from fxlab.transfer.render import MOUTH, _LUMA, _to_linear, render_mesh
    from fxlab.transfer.synthetic import render_face
    p = synthetic_pair(model, 0)
    names = list(model.expression_names)
    t = FaceParams.from_fit(p.target_params, model)
    bt = np.array(t.beta, float)
    bt[names.index("jawOpen")] = 0.3
    t = FaceParams(t.camera, t.alpha, bt, t.gamma, t.sh_coeffs, t.albedo, t.meta)
    photo, _ = render_face(model, t, background=p.background)
    bn = bt.copy()
    bn[names.index("jawOpen")] = 0.8
    new = FaceParams(t.camera, t.alpha, bn, t.gamma, t.sh_coeffs, t.albedo, t.meta)
    r = render_transfer(model, photo, t, new)
    m = r.filled & (r.kind == MOUTH)
    assert m.sum() > 200 and r.mouth_ref is not None
    kind_t = render_mesh(model)[1]
    tid = r.raster_old.triangle_id
    shown = tid >= 0
    shown[shown] = kind_t[tid[shown]] == MOUTH
    y_photo = _to_linear(photo[shown]).astype(np.float64) @ _LUMA
    y_fill = _to_linear(r.image[m]).astype(np.float64) @ _LUMA
    assert y_fill.max() <= y_photo.max() + 2e-3, (y_fill.max(), y_photo.max())
    assert abs(r.mouth_ref["max_luma"] - y_photo.max()) < 1e-6


def test_outline_mirrors_outside_samples_instead_of_collapsing_them(model, pair):
    """Samples outside the face outline come back inside it without piling up on the contour.

    Moving each one to its nearest inside pixel maps a whole band onto one contour line (streaks
    along the jaw when it opens); mirroring keeps them apart, about as far inside as they were
    outside.
    """
    from fxlab.transfer.render import _fill_polygon, _outline_limits, face_outline
    t = pair.target_params
    cam = FaceParams.from_fit(t, model).camera
    V = cam.to_camera(model.geometry(t.alpha, t.beta))
    L = t.camera.project(model.landmark_geometry(t.alpha, t.beta))
    H, W = pair.target.shape[:2]
    inside = _fill_polygon(face_outline(L), H, W)
    import cv2
    d_out = cv2.distanceTransform((~inside).astype(np.uint8), cv2.DIST_L2, 5)
    ring = (d_out > 2) & (d_out < 12)
    rows, cols = np.nonzero(ring)
    q = np.stack([cols, rows], 1).astype(np.float64)
    # the sample at each pixel is the pixel itself shifted by 20 px: "warped" outside samples
    q2, _ = _outline_limits(model, cam, V, V, L, q, rows - 20, cols, H, W, 1.0)
    qi = np.rint(q2).astype(int)
    assert inside[qi[:, 1], qi[:, 0]].mean() > 0.99
    distinct = len(np.unique(qi, axis=0)) / len(qi)
    assert distinct > 0.5, distinct  # nearest-point projection: 0.05 here


def test_skin_newly_seen_in_narrow_folds_is_shadowed(model, pair):
    """Skin the old view hid (a fold) takes the photo's colour where it projects, darkened where thin.

    Only those pixels and the newly visible eye / mouth (and their soft transition) change when the
    shadows are switched off; none gets brighter.
    """
    import cv2
    from fxlab.transfer.render import EYE, MOUTH, SKIN, CREASE_SHADOW_FLOOR
    new = transfer_parameters(model, pair.target_params, pair.source_params)
    kw = dict(shading=False)
    on = render_transfer(model, pair.target, pair.target_params, new, **kw)
    off = render_transfer(model, pair.target, pair.target_params, new, lip_shadow_mm=0, **kw)
    hid = render_transfer(model, pair.target, pair.target_params, new, stretch_skin=False, **kw)
    hidden = hid.filled & (hid.kind == SKIN)
    assert hidden.sum() > 20
    y_on, y_off = on.image.mean(-1), off.image.mean(-1)
    assert (y_on[hidden] <= y_off[hidden] + 1e-6).all()
    assert (y_on[hidden] < y_off[hidden] - 1e-3).any()
    # at most the crease floor darker (in linear light; the sRGB mean is a loose proxy: > 0.5x)
    assert (y_on[hidden] >= 0.5 * CREASE_SHADOW_FLOOR * y_off[hidden] - 1e-6).all()
    changed = np.abs(on.image - off.image).max(-1) > 0
    allowed = hidden | (on.filled & np.isin(on.kind, [EYE, MOUTH]))
    allowed = cv2.dilate(allowed.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    assert not (changed & ~allowed).any()
