"""Rendering the transferred face into the target photo, keeping the photo's own pixels.

The photo itself is the face texture. For every output pixel covered by the *new* mesh (target
identity and camera, transferred expression), the rasteriser gives ``(triangle, barycentrics)``;
the same surface point on the *old* mesh (the target's fitted expression) projects to a point
``q`` in the target photo, which is sampled bilinearly there. This backward warp moves the photo's
pixels with the mesh's change of shape and keeps their full detail (no texture resampling onto
vertices). Then:

* **shading change**: the warped colour (linear RGB) is multiplied by the ratio of SH shading with
  the new and the old normals, ``Y(s(n_new)) / Y(s(n_old))`` per vertex (``Y``: luminance, so a
  coloured light does not tint the skin), with a floor on both shadings (:data:`RATIO_FLOOR`),
  on the skin only, clamped to ``ratio_range``, interpolated per pixel and smoothed over the skin
  (``ratio_smooth_mm``), so that creases and folds appear and flattened areas lose theirs without
  faceted or blown-out patches.
  The target fit's ``sh_coeffs`` are used; a fit without lighting (sparse only) gets
  :func:`frontal_lighting`.
* **uncovered regions**: a surface point of the mouth interior or the eyes that the old view does
  not show (it is occluded in the old render -- mouth interior behind closed lips, eyeball under
  a lid -- or falls outside the photo) has no photo colour. (Hidden *skin* -- under the jaw,
  behind a cheek -- takes the photo's colour where it projects: skin occludes skin.) It is filled
  from the model: albedo (``gamma``) x shading with the
  target's lighting, times an occlusion factor for the mouth interior that grows with how far the
  lips part (and a constant one for the eyeballs, shadowed by lids and lashes), colour-matched to the photo by a per-channel gain fitted on the visible skin. With
  ``mouth_fill="source"`` the mouth interior is taken instead from the *source* photo through the
  source fit (where the source shows it), colour-matched by the ratio of the two photos' skin
  colours. Then the photo's own references take over where it has them: a newly visible eyeball
  gets the colour of the sclera the photo shows (never brighter than its brightest), a newly
  visible mouth interior the colour of the teeth the photo shows (never brighter), and a narrow
  mouth gap (a barely parted mouth, its corners) stays in the lips' shadow (``lip_shadow_mm``);
  so do, by the same width rule, a thin newly visible strip of eyeball (under the lid) and skin
  that the old view hid in a narrow fold (an eyelid crease, a nostril), which would otherwise take
  the colour of the fold's lit rim.
* **face outline** (``outline``): samples falling outside the target's landmark outline are
  mirrored back inside it about a contour inset on the sides (the contour pixels there are
  silhouette: hair, background), and the change fades out over a ramp inside the moved outline.
* **covered regions** disappear by themselves: the new render's z-buffer decides what is seen.

The mesh rendered is the face, head and neck, mouth interior (teeth, gums and tongue, mouth
socket) and eyes (eyeballs, eye sockets); eyelashes and the ICT transparent overlays are left out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InvalidInputError
from ..core.images import as_rgb_float
from ..render.sh import ambient, shade
from .params import FaceParams

#: Region groups of the rendered mesh (ICT names; a model without them renders all triangles as skin).
SKIN_REGIONS = ("face", "head_and_neck")
MOUTH_REGIONS = ("teeth", "gums_and_tongue", "mouth_socket")
EYE_REGIONS = ("eyeball_left", "eyeball_right", "eye_socket_left", "eye_socket_right")
#: Kind codes of :func:`render_mesh`.
SKIN, MOUTH, EYE = 0, 1, 2
#: Light transport the local SH model ignores inside the mouth: fraction of unoccluded shading.
MOUTH_OCCLUSION = {"teeth": 0.7, "gums_and_tongue": 0.4, "mouth_socket": 0.2}
#: Lip gap (mm, inner lip landmarks) at which the mouth interior gets its full :data:`MOUTH_OCCLUSION`.
FULL_OPENING_MM = 20.0
#: The occlusion factor of a barely parted mouth, relative to a fully open one.
MIN_OPENING_GATE = 0.35
#: Fraction of the unoccluded shading a newly visible eyeball gets (the lids and lashes shadow it).
EYE_OCCLUSION = {"eyeball_left": 0.65, "eyeball_right": 0.65, "eye_socket_left": 0.3, "eye_socket_right": 0.3}

#: Floor of the shading in the shading ratio, as a fraction of the median old shading.
RATIO_FLOOR = 0.25
#: Gaussian sigma (mm on the face, converted with the face's depth) of the image-space smoothing
#: of the shading ratio: per-vertex normals of a coarse mesh give faceted ratios, and a ratio that
#: changes within a few pixels reads as paint, not as a fold.
RATIO_SMOOTH_MM = 2.5

#: Inset (fraction of the outer-eye-corner distance) of the jaw contour that bounds the samples.
OUTLINE_INSET = 0.08
#: Its profile along the jaw contour 0..16: full on the sides, none at the chin (points 7-9).
_INSET_PROFILE = np.clip(np.abs(np.arange(17) - 8.0) - 1.0, 0.0, 3.0) / 3.0
#: Gaussian sigma (mm) of the ramp inside the moved face outline over which the change fades out.
OUTLINE_RAMP_MM = 1.5
#: Half-width (mm) of a mouth gap below which the lips shadow it, and the darkest factor.
LIP_SHADOW_MM = 2.0
LIP_SHADOW_FLOOR = 0.2
#: The darkest factor of skin newly seen in a narrow fold (same width rule as the lips' shadow).
CREASE_SHADOW_FLOOR = 0.55
#: The darkest factor of a thin newly visible strip of eyeball (under the lid and lashes).
LID_SHADOW_FLOOR = 0.4
#: Visible-sclera reference: the brightest, least saturated fraction of the old render's eye pixels.
SCLERA_FRACTION = 0.3

_MESH_CACHE = {}
_LUMA = np.array([0.2126, 0.7152, 0.0722])


def render_mesh(model):
    """The triangles rendered by the transfer and what each is.

    Returns
    -------
    triangles : (T', 3) int64, a subset of ``model.triangles``.
    kind : (T',) int8, :data:`SKIN`, :data:`MOUTH` or :data:`EYE`.
    vertex_occlusion : (N,) float64, mouth-interior occlusion factor per vertex (1 elsewhere).
    """
    key = id(model)
    hit = _MESH_CACHE.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    regions = model.triangle_regions
    if all(r in regions for r in SKIN_REGIONS):
        groups = [(SKIN, SKIN_REGIONS), (MOUTH, MOUTH_REGIONS), (EYE, EYE_REGIONS)]
        kind_t = np.full(model.n_triangles, -1, np.int8)
        for code, names in groups:
            for nm in names:
                if nm in regions:
                    kind_t[np.asarray(regions[nm], np.int64)] = code
        keep = np.nonzero(kind_t >= 0)[0]
    else:
        kind_t = np.zeros(model.n_triangles, np.int8)
        keep = np.arange(model.n_triangles)
    occ = np.ones(model.n_vertices)
    for nm, f in MOUTH_OCCLUSION.items():
        if nm in model.vertex_regions:
            occ[np.asarray(model.vertex_regions[nm], np.int64)] = f
    eye = np.ones(model.n_vertices)
    for nm, f in EYE_OCCLUSION.items():
        if nm in model.vertex_regions:
            eye[np.asarray(model.vertex_regions[nm], np.int64)] = f
    out = (np.ascontiguousarray(model.triangles[keep], np.int64), kind_t[keep].copy(), occ)
    _MESH_CACHE[key] = (model, out)
    _EYE_OCC[key] = eye
    _USED[key] = np.unique(out[0])
    skin_v = np.zeros(model.n_vertices, bool)
    skin_v[np.unique(out[0][out[1] == SKIN])] = True
    _NONSKIN_V[key] = ~skin_v
    return out


_USED = {}
_EYE_OCC = {}
_NONSKIN_V = {}


def _normals(V, F):
    """Area-weighted unit vertex normals (N, 3) (as :func:`fxlab.model.vertex_normals`, via bincount)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    idx = F.ravel()
    n = np.empty_like(V)
    for c in range(3):
        n[:, c] = np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(V))
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 0, ln, 1.0)


def _to_linear(c):
    c = np.asarray(c, np.float32)
    return np.where(c <= 0.04045, c / np.float32(12.92), ((c + np.float32(0.055)) / np.float32(1.055)) ** np.float32(2.4))


def _to_srgb(c):
    c = np.clip(np.asarray(c, np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * np.float32(12.92),
                    np.float32(1.055) * c ** np.float32(1 / 2.4) - np.float32(0.055))


def frontal_lighting(level=1.0, directional=0.35):
    """Generic SH shading (9, 3): ambient ``level`` plus a light from the camera's direction.

    Used for the shading ratio when a fit has no lighting; white, camera frame.
    """
    L = ambient(level)
    L[2] = -directional * level / 0.488602511902920  # Y10 ~ z: light towards -z (from the camera)
    return L


def mouth_opening_mm(model, vertices):
    """Mean inner-lip gap (mm) of a mesh: landmark pairs 61-67, 62-66, 63-65."""
    if model.landmark_ids is None:
        return 0.0
    ids = model.landmark_ids
    v = np.asarray(vertices)
    return float(np.mean([np.linalg.norm(v[ids[a]] - v[ids[b]]) for a, b in ((61, 67), (62, 66), (63, 65))]))


@dataclass
class TransferRender:
    """The re-rendered face and everything that explains it (all images (H, W[, C]) float32).

    Attributes
    ----------
    image : the target photo (sRGB [0, 1]) with the covered pixels replaced by the new face;
        pixels outside ``mask`` are the photo's, bit for bit.
    mask : bool, pixels covered by the new or the old mesh (what compositing may change).
    covered : bool, pixels covered by the new mesh.
    warped : bool, covered pixels whose colour comes from the target photo (backward warp).
    filled : bool, covered pixels filled from the model (or the source photo): newly uncovered.
    kind : int8, :data:`SKIN`/:data:`MOUTH`/:data:`EYE` of the visible triangle, -1 if empty.
    source_xy : (H, W, 2) float32, where each covered pixel was sampled in the photo (NaN elsewhere).
    shading_ratio : (H, W, 3) float32, applied shading change (1 where not covered).
    flow_px : (H, W) float32, length of the backward warp (pixels; 0 where not covered).
    model_render : (H, W, 3) float32, the colour-matched model render (sRGB) on covered pixels.
    colour_gain : (3,) per-channel gain matching the model render to the photo.
    vertices_old, vertices_new : (N, 3) camera-frame vertices (mm).
    raster_old, raster_new : the two :class:`fxlab.render.Raster`.
    opening_mm : inner-lip gap of the new mesh.
    sclera : the visible-sclera reference of the eye fill (dict ``mean`` (3,) linear RGB,
        ``max_luma``, ``n`` pixels), None when no eye was newly uncovered.
    mouth_ref : the photo's visible mouth interior the mouth fill was matched to (dict ``teeth``
        (3,) linear RGB, ``max_luma``, ``gain``), None when the photo shows none or none is filled.
    timings_ms : dict of step timings.
    """

    image: np.ndarray
    mask: np.ndarray
    covered: np.ndarray
    warped: np.ndarray
    filled: np.ndarray
    kind: np.ndarray
    source_xy: np.ndarray
    shading_ratio: np.ndarray
    flow_px: np.ndarray
    model_render: np.ndarray
    colour_gain: np.ndarray
    vertices_old: np.ndarray
    vertices_new: np.ndarray
    raster_old: object = None
    raster_new: object = None
    opening_mm: float = 0.0
    lighting: str = "fit"
    sclera: dict = None
    mouth_ref: dict = None
    timings_ms: dict = field(default_factory=dict)


def _albedo(model, p: FaceParams):
    if p.albedo is not None and np.shape(p.albedo) == (model.n_vertices, 3):
        return np.clip(np.asarray(p.albedo, np.float64), 0, 1)
    if model.albedo_mean is not None:
        return model.albedo(p.gamma)
    return np.full((model.n_vertices, 3), 0.5)


def _project(cam, X):
    z = np.maximum(X[:, 2], 1e-6)
    return np.stack([cam.focal_px * X[:, 0] / z + cam.cx, cam.focal_px * X[:, 1] / z + cam.cy], 1)


def _seen(raster, cam, X, tri, q):
    """Does the old render show the surface point ``X`` (camera frame) of triangle ``tri`` at ``q``?"""
    H, W = raster.shape
    qi = np.rint(q).astype(np.int64)
    inside = (qi[:, 0] >= 0) & (qi[:, 0] < W) & (qi[:, 1] >= 0) & (qi[:, 1] < H) & np.isfinite(q).all(1)
    qi[:, 0] = np.clip(qi[:, 0], 0, W - 1)
    qi[:, 1] = np.clip(qi[:, 1], 0, H - 1)
    t_old = raster.triangle_id[qi[:, 1], qi[:, 0]]
    d_old = raster.depth[qi[:, 1], qi[:, 0]].astype(np.float64)
    # the nearest pixel sample may lie up to sqrt(2)/2 px away on a slanted surface (see
    # fxlab.render.vertex_visibility): relative tolerance for 75 deg incidence, plus 0.5 mm
    tol = (math.sqrt(2) / 2) * math.tan(math.radians(75.0)) * X[:, 2] / cam.focal_px + 0.5
    return inside & ((t_old == tri) | (X[:, 2] <= d_old + tol)), inside


def _blur(a, sigma):
    import cv2
    k = int(2 * math.ceil(3 * sigma) + 1)
    return cv2.GaussianBlur(a, (k, k), sigma, borderType=cv2.BORDER_REPLICATE)


def _smooth_ratio(ratio_px, rows, cols, skin, H, W, sigma):
    """Gaussian-smoothed log shading ratio over the skin pixels (normalised convolution), (M, 1)."""
    if sigma < 0.5 or not skin.any():
        return ratio_px
    y0, y1, x0, x1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    pad = int(math.ceil(3 * sigma))
    h, w = y1 - y0 + 2 * pad, x1 - x0 + 2 * pad
    num = np.zeros((h, w), np.float32)
    den = np.zeros((h, w), np.float32)
    rr, cc = rows[skin] - y0 + pad, cols[skin] - x0 + pad
    num[rr, cc] = np.log(np.maximum(ratio_px[skin, 0], 1e-6))
    den[rr, cc] = 1.0
    num, den = _blur(num, sigma), _blur(den, sigma)
    out = ratio_px.copy()
    out[skin, 0] = np.exp(num[rr, cc] / np.maximum(den[rr, cc], 1e-6))
    return out


def _eye_fill(fill_lin, model_lin, new_eye, apply, img, r_old, kind_t):
    """Colour of newly visible eyeball pixels from the photo's visible sclera.

    The reference is the brightest, least saturated :data:`SCLERA_FRACTION` of the photo's pixels
    that the old render shows as eye; a filled pixel gets its mean colour modulated by the model's
    relative shading, and no filled pixel is brighter (luminance) than the brightest reference.

    ``new_eye`` (M,) bool: the newly visible eye pixels (the statistics); ``apply`` (M,) bool: the
    pixels whose fill colour is set (all eye pixels: the soft transition blends it in around).

    Returns
    -------
    fill_lin (M, 3) float32; sclera : dict ``mean`` (3,), ``max_luma``, ``n`` (linear RGB), or None.
    """
    if not new_eye.any():
        return fill_lin, None
    ref = _region_pixels(img, r_old, kind_t, EYE)
    if len(ref) < 10:
        return fill_lin, None
    y = ref @ _LUMA
    score = y - 0.5 * (ref.max(1) - ref.min(1))  # sclera: bright and grey
    k = max(5, int(round(SCLERA_FRACTION * len(ref))))
    top = ref[np.argsort(score)[-k:]]
    mean = top.mean(0)
    ymax = float((top @ _LUMA).max())
    ym_new = model_lin[new_eye].astype(np.float64) @ _LUMA
    ym = model_lin[apply].astype(np.float64) @ _LUMA
    g = np.clip(ym / max(float(np.mean(ym_new)), 1e-6), 0.5, 1.25)[:, None]
    col = g * mean
    yc = col @ _LUMA
    col *= np.minimum(1.0, ymax / np.maximum(yc, 1e-9))[:, None]
    out = fill_lin.copy()
    out[apply] = col.astype(np.float32)
    return out, {"mean": mean, "max_luma": ymax, "n": int(k)}


def _region_pixels(img, raster, kind_t, code):
    """Linear RGB (K, 3) float64 of the photo's pixels that ``raster`` shows as kind ``code``."""
    tid = raster.triangle_id
    m = tid >= 0
    m[m] = kind_t[tid[m]] == code
    return _to_linear(img[m]).astype(np.float64)


def _mouth_match(fill_lin, mouth_new, apply, img, r_old, kind_t):
    """Match a newly visible mouth interior to the one the photo already shows, if it shows one.

    The teeth of another photo (or the model's) are usually brighter and whiter than this
    photo's: the brightest :data:`SCLERA_FRACTION` of the fill are given the mean colour of the
    brightest fraction of the photo's visible mouth interior (per-channel gain, 0.2-5), and no
    filled pixel is brighter (luminance) than the brightest visible one.

    Returns
    -------
    fill_lin (M, 3) float32; ref : dict ``teeth`` (3,), ``max_luma``, ``gain`` (3,), or None.
    """
    if not mouth_new.any():
        return fill_lin, None
    ref = _region_pixels(img, r_old, kind_t, MOUTH)
    if len(ref) < 20:
        return fill_lin, None
    y = ref @ _LUMA
    k = max(5, int(round(SCLERA_FRACTION * len(ref))))
    top = ref[np.argsort(y)[-k:]]
    teeth, ymax = top.mean(0), float(y.max())
    f = fill_lin[mouth_new].astype(np.float64)
    yf = f @ _LUMA
    kf = max(1, int(round(SCLERA_FRACTION * len(f))))
    ftop = f[np.argsort(yf)[-kf:]].mean(0)
    gain = np.clip(teeth / np.maximum(ftop, 1e-6), 0.2, 5.0)
    f = fill_lin[apply].astype(np.float64) * gain
    f *= np.minimum(1.0, ymax / np.maximum(f @ _LUMA, 1e-9))[:, None]
    out = fill_lin.copy()
    out[apply] = f.astype(np.float32)
    return out, {"teeth": teeth, "max_luma": ymax, "gain": gain}


def _lip_shadow(fill_lin, mouth_new, rows, cols, H, W, reach_px, floor=None):
    """Darken the pixels of narrow newly visible gaps (see ``lip_shadow_mm``); ``floor``: the
    darkest factor (default :data:`LIP_SHADOW_FLOOR`)."""
    floor = LIP_SHADOW_FLOOR if floor is None else float(floor)
    import cv2
    if reach_px < 0.5:
        return fill_lin
    r, c = rows[mouth_new], cols[mouth_new]
    y0, x0 = r.min() - 1, c.min() - 1
    m = np.zeros((r.max() - y0 + 2, c.max() - x0 + 2), np.uint8)
    m[r - y0, c - x0] = 1
    dist = cv2.distanceTransform(m, cv2.DIST_L2, 3)
    # the local half-width of the gap: the largest distance within 2 reaches
    k = 2 * int(math.ceil(2 * reach_px)) + 1
    d = cv2.dilate(dist, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))[r - y0, c - x0]
    x = np.clip(d / reach_px, 0.0, 1.0)
    f = floor + (1 - floor) * x * x * (3 - 2 * x)
    out = fill_lin.copy()
    out[mouth_new] *= f[:, None].astype(np.float32)
    return out


def render_transfer(model, image, target_fit, new_params, *, shading=True, ratio_range=(0.67, 1.5),
                    mouth_fill="model", source_image=None, source_fit=None, fill_softness_px=1.0,
                    stretch_skin=True, outline=None, ratio_smooth_mm=RATIO_SMOOTH_MM,
                    lip_shadow_mm=LIP_SHADOW_MM, backend="numba"):
    """Render the target photo's face with a new expression (backward warp + shading change + fill).

    Parameters
    ----------
    model : MorphableModel
    image : (H, W, 3) float32 sRGB in [0, 1], the target photo at the resolution of its fit.
    target_fit : fit of ``image`` (camera, alpha, beta, optional gamma / sh_coeffs).
    new_params : fit-like with the new ``beta`` (e.g. :func:`fxlab.transfer.transfer_parameters`);
        its camera, alpha and lighting should be the target's.
    shading : bool, apply the shading ratio (default True).
    ratio_range : (lo, hi), clamp of the per-vertex shading ratio (unitless). A fitted SH lighting
        is only a low-order guess of the real light, so strong ratios are not trusted.
    ratio_smooth_mm : Gaussian sigma (mm, converted to pixels with the face's depth) of the
        smoothing of the shading ratio over the skin (in the log domain, so the clamp still holds);
        0: the raw interpolated per-vertex ratio.
    mouth_fill : ``"model"`` (default) or ``"source"``: how to fill a newly visible mouth interior.
    source_image, source_fit : the source photo and its fit, for ``mouth_fill="source"``.
    fill_softness_px : Gaussian sigma (pixels) of the transition between warped and filled pixels.
    stretch_skin : skin (face, head, neck) hidden in the old view takes the photo's colour where it
        projects (default) instead of the model's; mouth interior and eyes are always filled.
    outline : (68, 2) px, optional: the target's detected landmarks. They mark where the face
        really is (a fitted mesh is often wider than the face, and would drag background along):
        samples that fall outside the target's face outline (jaw contour, closed above the brows)
        are mirrored back inside it about its nearest point on the outline inset by
        :data:`OUTLINE_INSET` on the sides (warped samples in that band move too, as far as they
        were warped), and outside the *moved* outline (the same points displaced by the mesh's
        landmark motion) the photo stays as it is, with a ramp of :data:`OUTLINE_RAMP_MM` inside.
    lip_shadow_mm : half-width (mm) below which a newly visible mouth gap is in the lips' shadow:
        a filled mouth pixel whose gap's local half-width (the largest distance to a non-filled
        pixel within two reaches) is ``d`` gets the factor
        ``LIP_SHADOW_FLOOR + (1 - LIP_SHADOW_FLOOR) * smoothstep(d / reach)``, so a narrow gap (a
        barely parted mouth, its corners) stays dark and a wide open mouth is unchanged; 0: off.
    backend : rasteriser backend (see :func:`fxlab.render.rasterize`).

    Returns
    -------
    TransferRender

    Examples
    --------
    >>> new = transfer_parameters(model, fit_t, fit_s)                  # doctest: +SKIP
    >>> r = render_transfer(model, photo_t, fit_t, new)                 # doctest: +SKIP
    >>> r.image.shape == photo_t.shape                                  # doctest: +SKIP
    True
    """
    import time
    from ..render import rasterize
    from ..render.sampling import sample_bilinear

    t0 = time.perf_counter()
    timings = {}
    img = as_rgb_float(image)
    H, W = img.shape[:2]
    old = FaceParams.from_fit(target_fit, model)
    new = FaceParams.from_fit(new_params, model)
    cam = old.camera
    if (cam.width, cam.height) != (W, H):
        raise InvalidInputError(f"the target fit's camera is for a {cam.width}x{cam.height} image but the "
                                f"photo is {W}x{H}; fit the photo at this resolution (or use camera.scaled)")
    if mouth_fill not in ("model", "source"):
        raise InvalidInputError(f"mouth_fill must be 'model' or 'source', got {mouth_fill!r}")
    lo, hi = float(ratio_range[0]), float(ratio_range[1])
    if not (0 < lo <= 1 <= hi):
        raise InvalidInputError(f"ratio_range must satisfy 0 < lo <= 1 <= hi, got {ratio_range}")
    F, kind_t, occ_v = render_mesh(model)
    R, tvec = cam.R, cam.t
    Vo = model.geometry(old.alpha, old.beta) @ R.T + tvec
    if np.array_equal(new.beta, old.beta) and np.array_equal(new.alpha, old.alpha):
        Vn = Vo
    else:
        Vn = model.geometry(new.alpha, new.beta) @ R.T + tvec
    kw = dict(focal_px=cam.focal_px, cx=cam.cx, cy=cam.cy, width=W, height=H, backend=backend)
    r_new = rasterize(Vn, F, **kw)
    r_old = r_new if Vn is Vo else rasterize(Vo, F, **kw)
    timings["rasterise"] = (time.perf_counter() - t0) * 1e3

    t1 = time.perf_counter()
    rows, cols, tri, bary = r_new.pixels()
    Fv = F[tri]
    b = bary.astype(np.float64)
    used = _USED[id(model)]
    lighting = "fit" if old.sh_coeffs is not None else "frontal"
    L = old.sh_coeffs if old.sh_coeffs is not None else frontal_lighting()
    s_new = np.zeros((model.n_vertices, 3))
    changed = Vn is not Vo
    n_new = _normals(Vn, F)
    s_new[used] = shade(n_new[used], L)
    # per-pixel interpolation: old positions in float64 (sub-pixel exact projection), the grey
    # shading ratio and the model colour in float32 (one gather)
    attrs = np.empty((model.n_vertices, 4), np.float32)
    if shading and changed:
        n_old = _normals(Vo, F)
        s_old = np.zeros_like(s_new)
        s_old[used] = shade(n_old[used], L)
        # a grey ratio (of the luminance of the shading): coloured light must not tint the skin
        yn, yo = np.maximum(s_new @ _LUMA, 0), np.maximum(s_old @ _LUMA, 0)
        # a floor on the shading (a fraction of the typical skin shading): near grazing normals
        # both are small and their ratio is noise that would blow the photo out or black it
        eps = RATIO_FLOOR * max(float(np.median(yo[used])), 1e-3)
        r_v = np.clip((yn + eps) / (yo + eps), lo, hi)
        # eyeballs are rigid (their shading does not change with the lids), and a newly visible
        # mouth interior has its own shading: the ratio is for skin only
        r_v[_NONSKIN_V[id(model)]] = 1.0
        attrs[:, 0] = r_v
    else:
        attrs[:, 0] = 1.0
    opening = mouth_opening_mm(model, (Vn - tvec) @ R)  # model frame (rotation is orthonormal)
    gate = MIN_OPENING_GATE + (1 - MIN_OPENING_GATE) * min(1.0, opening / FULL_OPENING_MM)
    occ = np.where(occ_v < 1, occ_v * gate, 1.0) * _EYE_OCC[id(model)]
    attrs[:, 1:4] = _albedo(model, old) * np.maximum(s_new, 0) * occ[:, None]
    X_old = np.einsum("mk,mkc->mc", b, Vo[Fv])
    px = np.einsum("mk,mkc->mc", bary, attrs[Fv])
    ratio_px, model_lin = px[:, :1], px[:, 1:4]
    px_per_mm = cam.focal_px / max(float(np.median(Vn[used, 2])), 1e-6)
    if shading and changed and ratio_smooth_mm > 0:
        ratio_px = _smooth_ratio(ratio_px, rows, cols, kind_t[tri] == SKIN, H, W, ratio_smooth_mm * px_per_mm)
    q = _project(cam, X_old)
    seen, inside = _seen(r_old, cam, X_old, tri, q)
    # skin the old view hides (under the jaw, behind a cheek) takes the photo's colour where the
    # point projects, i.e. the texture is stretched over it: skin occludes skin, and that matches
    # the surroundings far better than the model's albedo does
    kind_px = kind_t[tri]
    hidden_skin = None
    if stretch_skin:
        hidden_skin = ~seen & inside & (kind_px == SKIN)
        seen = seen | hidden_skin
    keep = None
    if outline is not None and model.landmark_ids is not None:
        q, keep = _outline_limits(model, cam, Vo, Vn, outline, q, rows, cols, H, W,
                                  max(fill_softness_px, OUTLINE_RAMP_MM * px_per_mm))
    lin_photo = _to_linear(sample_bilinear(img, q)[0])
    warped_lin = lin_photo * ratio_px
    if hidden_skin is not None and hidden_skin.any() and changed and lip_shadow_mm > 0:
        # skin the old view hid in a narrow fold (an eyelid crease, a nostril, the ala's edge)
        # would otherwise take the colour of the fold's lit rim; it lies in the fold's shadow
        warped_lin = _lip_shadow(warped_lin, hidden_skin, rows, cols, H, W, lip_shadow_mm * px_per_mm,
                                 floor=CREASE_SHADOW_FLOOR)

    # model colour (matched to the photo) for what the photo does not show
    skin_seen = seen & (kind_px == SKIN)
    gain = np.ones(3)
    if skin_seen.sum() > 50 and changed:
        mp, pp = model_lin[skin_seen], lin_photo[skin_seen]
        gain = np.clip((mp * pp).sum(0, dtype=np.float64) / np.maximum((mp * mp).sum(0, dtype=np.float64), 1e-12),
                       0.2, 5.0)
    model_lin = model_lin * gain.astype(np.float32)
    fill_lin = model_lin
    if mouth_fill == "source" and source_image is not None and source_fit is not None:
        fill_lin = _source_mouth(model, fill_lin, source_image, source_fit, tri, b[:, :, None], Fv, kind_px,
                                 lin_photo[skin_seen], backend)
    # newly visible eyeball: the photo's own visible sclera colour (the model's albedo, matched on
    # the skin, is far too bright for an eye in the shadow of brows and lids); and a newly visible
    # mouth interior darkens towards the lips, more so where they barely part
    # (the fill colour of *every* eye / mouth pixel changes: the soft transition mixes it into
    # the warped pixels next to the newly visible ones)
    fill_lin, sclera = _eye_fill(fill_lin, model_lin, ~seen & (kind_px == EYE), kind_px == EYE, img, r_old,
                                 kind_t)
    eye_new = ~seen & (kind_px == EYE)
    if eye_new.any() and lip_shadow_mm > 0:
        # a thin newly visible strip of eyeball lies in the shadow of the lid and lashes above it
        fill_lin = _lip_shadow(fill_lin, eye_new, rows, cols, H, W, lip_shadow_mm * px_per_mm,
                               floor=LID_SHADOW_FLOOR)
    mouth_new = ~seen & (kind_px == MOUTH)
    fill_lin, mouth_ref = _mouth_match(fill_lin, mouth_new, kind_px == MOUTH, img, r_old, kind_t)
    if mouth_new.any() and lip_shadow_mm > 0:
        fill_lin = _lip_shadow(fill_lin, mouth_new, rows, cols, H, W, lip_shadow_mm * px_per_mm)
    timings["warp_shade"] = (time.perf_counter() - t1) * 1e3

    t2 = time.perf_counter()
    w = np.zeros((H, W), np.float32)
    w[rows, cols] = (~seen).astype(np.float32)
    if fill_softness_px > 0 and not seen.all():
        w = np.clip(_blur(w, fill_softness_px), 0, 1)
        wp = np.maximum(w[rows, cols], (~seen).astype(np.float32))
    else:
        wp = w[rows, cols]
    wp = wp.astype(np.float32)[:, None]
    out_lin = (1 - wp) * warped_lin + wp * fill_lin
    if keep is not None:  # outside the moved face outline the photo stays
        k = np.where(kind_px == SKIN, keep, 1.0).astype(np.float32)[:, None]
        out_lin = k * out_lin + (1 - k) * _to_linear(img[rows, cols])
    # a pixel the old mesh already showed, unchanged, must stay the photo's own value exactly
    same = seen & (np.abs(q[:, 0] - cols) < 2e-3) & (np.abs(q[:, 1] - rows) < 2e-3) & \
        (np.abs(ratio_px[:, 0] - 1) < 1e-5) & (wp[:, 0] == 0)
    if keep is not None:
        same |= (keep == 0) & (kind_px == SKIN)
    out = img.copy()
    vals = _to_srgb(out_lin)
    vals[same] = img[rows[same], cols[same]]
    out[rows, cols] = vals

    covered = r_new.mask.copy()
    mask = covered | r_old.mask
    warped_m = np.zeros((H, W), bool)
    warped_m[rows, cols] = seen
    filled = covered & ~warped_m
    kind_img = np.full((H, W), -1, np.int8)
    kind_img[rows, cols] = kind_px
    sxy = np.full((H, W, 2), np.nan, np.float32)
    sxy[rows, cols] = q
    ratio_img = np.ones((H, W, 3), np.float32)
    ratio_img[rows, cols] = ratio_px  # grey: the same in the three channels
    flow = np.zeros((H, W), np.float32)
    flow[rows, cols] = np.hypot(q[:, 0] - cols, q[:, 1] - rows)
    mr = np.zeros((H, W, 3), np.float32)
    mr[rows, cols] = _to_srgb(model_lin)
    timings["fill_assemble"] = (time.perf_counter() - t2) * 1e3
    timings["total"] = (time.perf_counter() - t0) * 1e3
    return TransferRender(image=out, mask=mask, covered=covered, warped=warped_m, filled=filled,
                          kind=kind_img, source_xy=sxy, shading_ratio=ratio_img, flow_px=flow,
                          model_render=mr, colour_gain=gain, vertices_old=Vo, vertices_new=Vn,
                          raster_old=r_old, raster_new=r_new, opening_mm=opening, lighting=lighting,
                          sclera=sclera, mouth_ref=mouth_ref, timings_ms=timings)


def face_outline(landmarks, forehead=0.9):
    """Polygon (K, 2) px of a face from 68 landmarks: the jaw contour 0-16, closed above the brows.

    The brow points 26..17 are pushed away from the nose tip (30) by ``forehead`` times their
    distance to it, so the polygon holds the forehead too.
    """
    L = np.asarray(landmarks, np.float64)
    c = L[30]
    top = L[26:16:-1] + forehead * (L[26:16:-1] - c)
    return np.concatenate([L[0:17], top])


def _fill_polygon(poly, H, W):
    import cv2
    m = np.zeros((H, W), np.uint8)
    cv2.fillPoly(m, [np.round(poly * 4).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=2)
    return m.astype(bool)


def _outline_limits(model, cam, Vo, Vn, landmarks, q, rows, cols, H, W, soft):
    """Clamp samples into the target's face outline; weight (M,) of the change inside the moved outline."""
    import cv2
    L = np.asarray(landmarks, np.float64)
    if L.shape != (68, 2) or not np.all(np.isfinite(L)):
        raise InvalidInputError(f"outline must be 68 finite landmarks (x, y), got shape {L.shape}")
    ids = model.landmark_ids
    moved = _project(cam, Vn[ids]) - _project(cam, Vo[ids])
    inside_n = _fill_polygon(face_outline(L + moved), H, W)
    # samples are kept off the sides of the outline: there the landmark contour is the face's
    # silhouette, whose pixels mix skin with hair or background (at the chin it is the chin's own
    # edge, whose shadow should move with it)
    c = L[30]
    inset = OUTLINE_INSET * float(np.linalg.norm(L[45] - L[36])) * _INSET_PROFILE[:, None]
    Lin = L.copy()
    Lin[:17] = L[:17] - inset * (L[:17] - c) / np.maximum(np.linalg.norm(L[:17] - c, axis=1, keepdims=True), 1e-9)
    inside_t = _fill_polygon(face_outline(Lin), H, W)
    qi = np.rint(q).astype(np.int64)
    qx, qy = np.clip(qi[:, 0], 0, W - 1), np.clip(qi[:, 1], 0, H - 1)
    out_t = ~inside_t[qy, qx]
    # samples in the band between the inset and the outline move as far as they were warped
    # (a sample that stays where it is keeps its pixel: a self-transfer stays exact)
    band = out_t & _fill_polygon(face_outline(L), H, W)[qy, qx]
    x = np.clip(np.hypot(q[:, 0] - cols, q[:, 1] - rows) / 2.0, 0.0, 1.0)
    wt = np.where(band, x * x * (3 - 2 * x), 1.0)
    if out_t.any() and inside_t.any():
        # nearest inside pixel of every outside pixel (labels count the zero pixels in scan order)
        src = (~inside_t).astype(np.uint8)
        _, lab = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
        zy, zx = np.nonzero(src == 0)
        k = lab[qy[out_t], qx[out_t]] - 1
        ok = (k >= 0) & (k < len(zx))
        idx = np.nonzero(out_t)[0][ok]
        q = q.copy()
        # reflect into the outline about the nearest inside point: the nearest point alone maps a
        # whole band onto one contour pixel (streaks along the jaw); the mirror keeps the texture
        px_, py_ = zx[k[ok]].astype(np.float64), zy[k[ok]].astype(np.float64)
        rx, ry = 2 * px_ - q[idx, 0], 2 * py_ - q[idx, 1]
        rxi, ryi = np.clip(np.rint(rx).astype(np.int64), 0, W - 1), np.clip(np.rint(ry).astype(np.int64), 0, H - 1)
        good = inside_t[ryi, rxi]
        a = wt[idx]
        q[idx, 0] = (1 - a) * q[idx, 0] + a * np.where(good, rx, px_)
        q[idx, 1] = (1 - a) * q[idx, 1] + a * np.where(good, ry, py_)
    w = inside_n.astype(np.float32)
    if soft > 0:
        # a ramp inside the moved outline, 0 on it and beyond: the change fades into the photo
        # over ~soft px instead of ending in a step (a hard chin or cheek line)
        w = np.clip(2.0 * _blur(w, max(1.0, soft)) - 1.0, 0, 1)
        w[~inside_n] = 0.0
    return q, w[rows, cols].astype(np.float64)


def _source_mouth(model, fill_lin, source_image, source_fit, tri, b, Fv, kind_px, target_skin_lin,
                  backend):
    """Replace the model colour of mouth pixels by the source photo's, where the source shows them."""
    from ..render import rasterize
    from ..render.sampling import sample_bilinear

    src = as_rgb_float(source_image)
    s = FaceParams.from_fit(source_fit, model)
    cam = s.camera
    Hs, Ws = src.shape[:2]
    if (cam.width, cam.height) != (Ws, Hs):
        raise InvalidInputError("the source fit's camera does not match the source photo's size")
    F, _, _ = render_mesh(model)
    Vs = model.geometry(s.alpha, s.beta) @ cam.R.T + cam.t
    r = rasterize(Vs, F, focal_px=cam.focal_px, cx=cam.cx, cy=cam.cy, width=Ws, height=Hs, backend=backend)
    m = kind_px == MOUTH
    if not m.any():
        return fill_lin
    X = (b[m] * Vs[Fv[m]]).sum(1)
    q = _project(cam, X)
    seen, _ = _seen(r, cam, X, tri[m], q)
    if not seen.any():
        return fill_lin
    vals = _to_linear(sample_bilinear(src, q)[0])
    # colour-match: ratio of the two photos' mean skin colours (visible skin of the source render)
    rows, cols, tri_s, bary_s = r.pixels()
    kind_t = render_mesh(model)[1]
    skin = kind_t[tri_s] == SKIN
    gain = np.ones(3)
    if skin.sum() > 50 and len(target_skin_lin) > 50:
        src_skin = _to_linear(src[rows[skin], cols[skin]]).mean(0)
        gain = np.clip(np.mean(target_skin_lin, 0) / np.maximum(src_skin, 1e-4), 0.2, 5.0)
    out = fill_lin.copy()
    idx = np.nonzero(m)[0][seen]
    out[idx] = vals[seen] * gain.astype(np.float32)
    return out


def draw_fit(model, image, params, colour=(0.3, 0.9, 0.4), opacity=0.65):
    """The photo with a fitted face mesh drawn over it, shaded by a head light (for figures).

    Parameters
    ----------
    model : MorphableModel; image : (H, W, 3) sRGB float; params : a fit of ``image``.
    colour : RGB of the mesh; opacity : in [0, 1].

    Returns
    -------
    (H, W, 3) float32 sRGB.
    """
    from ..render import rasterize

    p = FaceParams.from_fit(params, model)
    cam = p.camera
    img = as_rgb_float(image)
    F, kind, _ = render_mesh(model)
    F = F[kind == SKIN]
    V = cam.to_camera(model.geometry(p.alpha, p.beta))
    r = rasterize(V, F, focal_px=cam.focal_px, cx=cam.cx, cy=cam.cy, width=cam.width, height=cam.height)
    s = np.clip(shade(_normals(V, F), frontal_lighting(0.7, 0.5)), 0, 1).astype(np.float32)
    g = r.interpolate(s)
    out = img.copy()
    m = r.mask
    out[m] = (1 - opacity) * img[m] + opacity * g[m] * np.asarray(colour, np.float32)
    return out
