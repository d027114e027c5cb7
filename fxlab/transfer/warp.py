"""Where each output pixel comes from in the target photo: the backward warp.

For an output pixel ``x`` covered by the *new* mesh (target identity and camera, new expression)
the rasteriser gives the surface point ``p`` (triangle, barycentrics). The same surface point on
the *old* mesh (the target's fitted expression), ``X_old(p)``, projects through the target's
camera (:meth:`fxlab.camera.Camera.project_camera`) to ``q(x)`` in the target photo: the photo
there is what that point looked like. Only some photo pixels are a valid place to read *skin*
from (:func:`valid_source_mask`): inside the photo, inside the face's outline (not across the
silhouette into hair or background), and outside the photo's own mouth opening (the old teeth
must not reappear on lips that now close). :func:`fill_invalid` gives every other pixel a
smooth continuation of the valid ones, so a sample that falls there reads a plausible colour
instead of a background pixel (smear) or an isolated outlier (speckle).
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from ..render.raster import MAX_INCIDENCE_DEG
from ..render.resample import remap_points
from .mesh import EYE, INNER_LIP, MOUTH
from .shading import LUMA


def face_outline(landmarks, forehead=0.9):
    """Polygon (K, 2) px of a face from 68 landmarks: the jaw contour 0-16, closed above the brows.

    The brow points 26..17 are pushed away from the nose tip (30) by ``forehead`` times their
    distance to it, so that the polygon holds the forehead too (0.9: the hairline lies about as
    far above the brows as the brows above the nose tip).
    """
    L = np.asarray(landmarks, np.float64)
    c = L[30]
    top = L[26:16:-1] + forehead * (L[26:16:-1] - c)
    return np.concatenate([L[0:17], top])


def fill_polygon(poly, shape):
    """(H, W) bool mask of a polygon (K, 2) px (sub-pixel vertices, pixel centres inside)."""
    m = np.zeros(shape, np.uint8)
    cv2.fillPoly(m, [np.round(np.asarray(poly) * 4).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=2)
    return m.astype(bool)


def seen_in(raster, X, tri, q):
    """Does ``raster`` show the surface point ``X`` (camera frame, mm) of triangle ``tri`` at ``q``?

    The occlusion rule of :func:`fxlab.render.vertex_visibility` for points: at the nearest pixel
    of ``q`` the raster shows ``tri`` itself, or a surface at most
    ``tol = (sqrt(2) / 2) tan(MAX_INCIDENCE_DEG) z / f`` in front of the point.

    Parameters
    ----------
    raster : fxlab.render.Raster (with its camera: ``focal_px``).
    X : (M, 3) camera-frame points (mm); tri : (M,) int triangle of each; q : (M, 2) px in raster.

    Returns
    -------
    seen : (M,) bool; inside : (M,) bool, ``q`` lies in the raster's image.
    """
    H, W = raster.shape
    ok = np.isfinite(q[:, 0]) & np.isfinite(q[:, 1])  # (per column: faster than .all(1))
    qi = np.rint(np.where(ok[:, None], q, -1)).astype(np.int64)
    inside = ok & (qi[:, 0] >= 0) & (qi[:, 0] < W) & (qi[:, 1] >= 0) & (qi[:, 1] < H)
    qx, qy = np.clip(qi[:, 0], 0, W - 1), np.clip(qi[:, 1], 0, H - 1)
    at = qy * W + qx  # flat index: np.take reads as [qy, qx] does, faster
    t_old = np.take(raster.triangle_id, at)
    d_old = np.take(raster.depth, at).astype(np.float64)
    tol = (math.sqrt(2.0) / 2.0) * math.tan(math.radians(MAX_INCIDENCE_DEG)) * X[:, 2] / raster.focal_px
    return inside & ((t_old == tri) | (X[:, 2] <= d_old + tol)), inside


#: Inset (fraction of the outer-eye-corner distance) of the face outline that bounds the valid
#: places: the contour's own pixels mix skin with hair or background, and the jaw contour's
#: landmark error on photos is about this size.
OUTLINE_INSET = 0.08


def face_region(landmarks, shape, *, inset=OUTLINE_INSET):
    """(H, W) bool, the face inside its outline (:func:`face_outline`), inset by ``inset`` times
    the outer-eye-corner distance (:data:`OUTLINE_INSET`): where skin may be read from."""
    L = np.asarray(landmarks, np.float64)
    face = fill_polygon(face_outline(L), shape).astype(np.uint8)
    b = int(round(inset * float(np.linalg.norm(L[45] - L[36]))))
    if b > 0:
        face = cv2.erode(face, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * b + 1, 2 * b + 1)))
    return face > 0


#: Squared Mahalanobis distance (sRGB) beyond which a photo pixel is not the lips' colour: the
#: 99 % quantile of chi-square with 3 degrees of freedom, so 1 % of the lips' own pixels are
#: taken for the interior (harmless: they are filled from the lips around them).
LIP_COLOUR_CHI2 = 11.34


#: Concentration steps of the lips' colour fit (Rousseeuw & Van Driessen's C-steps: each refits
#: the Gaussian on the pixels the last fit calls lip; a few reach the fixed point).
LIP_COLOUR_STEPS = 5


def lip_colour(x):
    """Robust Gaussian of the lips' colour: started on the pixels within 3 robust deviations
    (1.4826 MAD) of the median per channel, then refitted on the pixels within
    :data:`LIP_COLOUR_CHI2` of it (:data:`LIP_COLOUR_STEPS` concentration steps), so that the
    teeth or skin among the pixels do not widen it.

    Parameters
    ----------
    x : (M, 3) sRGB colours of pixels that are mostly lip.

    Returns
    -------
    (mean (3,), covariance (3, 3)) in sRGB, or None when fewer than 10 pixels support it.
    """
    x = np.asarray(x, np.float64)
    if len(x) < 10:
        return None
    med = np.median(x, 0)
    mad = 1.4826 * np.median(np.abs(x - med), 0) + 1e-3
    inl = np.all(np.abs(x - med) <= 3 * mad, 1)
    if int(inl.sum()) < 10:
        return None
    for _ in range(LIP_COLOUR_STEPS):  # concentration steps: refit on the pixels the fit calls lip
        med = x[inl].mean(0)
        cov = np.cov(x[inl].T) + 1e-6 * np.eye(3)
        nxt = _mahalanobis2(x - med, cov) <= LIP_COLOUR_CHI2
        if int(nxt.sum()) < 10 or np.array_equal(nxt, inl):
            break
        inl = nxt
    return med, cov


def _mahalanobis2(d, cov):
    """(m,) squared Mahalanobis distances of the (m, 3) offsets ``d`` under covariance ``cov``."""
    return np.einsum("mi,ij,mj->m", d, np.linalg.inv(cov), d)


def beyond_lip_colour(x, fit):
    """Which colours are not the lips' and brighter than theirs (the teeth, or a rim mixed with them).

    Parameters
    ----------
    x : (m, 3) float sRGB [0, 1], the pixels to test.
    fit : ``(mean, cov)`` of :func:`lip_colour` ((3,) sRGB and (3, 3) sRGB squared).

    Returns
    -------
    (m,) bool: squared Mahalanobis distance above :data:`LIP_COLOUR_CHI2` and Rec. 709 luma
    (:data:`fxlab.transfer.shading.LUMA`) above the mean's.
    """
    mu, cov = fit
    d = np.asarray(x, np.float64) - mu
    return (_mahalanobis2(d, cov) > LIP_COLOUR_CHI2) & (d @ LUMA > 0)


def photo_mouth_opening(photo, landmarks, base, *, teeth=False):
    """(H, W) bool, where the photo shows its mouth interior: ``base`` (the inner-lip polygon and
    the old mesh's mouth) grown, inside the outer-lip polygon 48-59, over every pixel connected to
    it whose colour is not the lips' (:data:`LIP_COLOUR_CHI2`) and is brighter than theirs: the
    teeth. (A rim darker than the lips is their own shading beside the cavity's shadow, and the
    lips that close should read it.)

    The detector's inner-lip points of a wide open mouth lie on the teeth, and the fit follows
    them: the rows of teeth beside them would count as lip, and lips that now close would read
    them. The lips' colour is a Gaussian fitted robustly to the lip band (outer less inner
    polygon): started on the pixels within 3 robust deviations (1.4826 MAD) of the median per
    channel, then refitted on the pixels it calls lip (:data:`LIP_COLOUR_STEPS`), so the teeth
    in the band do not widen it. The work is done on the outer-lip polygon's box.

    Parameters
    ----------
    photo : (H, W, 3) float32 sRGB on the grid; landmarks : (68, 2) px on the grid;
    base : (H, W) bool, the opening the landmarks and the mesh give.
    teeth : also return the opening's pixels brighter than the lips (:func:`beyond_lip_colour`).

    Returns
    -------
    (H, W) bool, ``base`` or more; with ``teeth``, also (H, W) bool, its teeth (none without a lip fit).
    """
    L = np.asarray(landmarks, np.float64)
    H, W = base.shape
    # on the outer-lip polygon's box (the growth stays inside the polygon)
    c0, r0 = np.clip(np.floor(L[48:60].min(0)).astype(int) - 1, 0, [W, H])
    c1, r1 = np.clip(np.ceil(L[48:60].max(0)).astype(int) + 2, 0, [W, H])
    none = (base, np.zeros_like(base)) if teeth else base
    if c1 <= c0 or r1 <= r0:
        return none
    sub = base[r0:r1, c0:c1]
    outer = fill_polygon(L[48:60] - [c0, r0], sub.shape)
    band = outer & ~sub
    if int(band.sum()) < 20 or not sub.any():
        return none
    pix = np.asarray(photo[r0:r1, c0:c1], np.float64)
    fit = lip_colour(pix[band])
    if fit is None:
        return none
    bright = np.zeros_like(sub)
    # brighter than the lips: the teeth (a lip rim darker than the lips is their own shading, next
    # to the cavity's shadow, and stays lip)
    bright[outer] = beyond_lip_colour(pix[outer], fit)
    cand = bright | sub
    n, lab = cv2.connectedComponents(cand.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[np.unique(lab[sub])] = True
    keep[0] = False
    out = base.copy()
    out[r0:r1, c0:c1] |= keep[lab]
    if not teeth:
        return out
    tee = np.zeros_like(base)
    tee[r0:r1, c0:c1] = keep[lab] & bright
    return out, tee


def valid_source_mask(raster_old, kind, landmarks, *, bound_by_outline=True, inset=OUTLINE_INSET, mouth_open=True,
                      face=None, photo=None):
    """Photo pixels a skin or eye sample may be read from, on the raster's grid.

    Parameters
    ----------
    raster_old : Raster of the old mesh.
    kind : (T',) int8 triangle kinds (:class:`fxlab.transfer.mesh.RenderMesh`).
    landmarks : (68, 2) px, the photo's landmarks in the raster's grid.
    bound_by_outline : the landmarks are the photo's own (detected): bound the valid places by
        their face outline; False: the mesh is trusted (its coverage is the face).
    inset : the outline's inset (:data:`OUTLINE_INSET`).
    mouth_open : the photo's mouth shows its interior (:func:`fxlab.transfer.interior.mouth_is_open`);
        False: the inner-lip polygon and the mesh's mouth are the line where the lips meet, part
        of their look, and skin may read them.
    face : (H, W) bool, optional: ``face_region(landmarks, raster_old.shape, inset=inset)`` when the
        caller has it already (computed here otherwise).
    photo : (H, W, 3) float32 sRGB on the grid, optional: the opening is grown over what the photo
        shows as interior beside it (:func:`photo_mouth_opening`).

    Returns
    -------
    (H, W) bool: covered by the old mesh with skin or eye (or, closed, its mouth); not in the
    photo's mouth opening (inner lip 60-67 and the mesh's mouth, grown by ``photo``); inside the face's outline, inset (:func:`face_outline`: a moved skin point
    read beyond it would drag hair or background into the face); not on the image's outermost
    pixel ring (a sample there would need neighbours the photo does not have: the stripe at the
    bottom edge).
    """
    H, W = raster_old.shape
    L = np.asarray(landmarks, np.float64)
    tid = raster_old.triangle_id
    v = tid >= 0
    if mouth_open:
        opening = fill_polygon(L[INNER_LIP], (H, W))
        on = tid >= 0
        opening[on] |= kind[tid[on]] == MOUTH
        if photo is not None:
            opening = photo_mouth_opening(photo, L, opening)
        v &= ~opening
    if bound_by_outline:
        v &= face_region(L, (H, W), inset=inset) if face is None else face
    v[0, :] = v[-1, :] = False
    v[:, 0] = v[:, -1] = False
    return v


def fill_invalid(image, valid):
    """Pull-push fill: every invalid pixel gets a smooth continuation of the valid ones.

    Valid pixels keep their values exactly; an invalid one gets the valid pixels' normalised
    average at the finest pyramid level where it has any (Gortler et al. 1996, "pull-push").

    Parameters
    ----------
    image : (H, W, C) float32; valid : (H, W) bool.

    Returns
    -------
    (H, W, C) float32.
    """
    img = np.asarray(image, np.float32)
    v = np.asarray(valid, np.float32)
    if v.all() or not v.any():
        return img.copy() if v.any() else np.broadcast_to(img.reshape(-1, img.shape[-1]).mean(0), img.shape).copy()
    cs, ws = [img * v[..., None]], [v]
    while min(ws[-1].shape) > 4:
        cs.append(cv2.pyrDown(cs[-1]))
        ws.append(cv2.pyrDown(ws[-1]))
    w = ws[-1][..., None]
    top = cs[-1] / np.maximum(w, 1e-6)
    mean = cs[-1].reshape(-1, img.shape[-1]).sum(0) / max(float(ws[-1].sum()), 1e-6)
    F = np.where(w > 1e-6, top, mean)
    for lv in range(len(cs) - 2, -1, -1):
        h, wd = ws[lv].shape
        up = cv2.pyrUp(F, dstsize=(wd, h))
        if up.ndim == 2:
            up = up[..., None]
        wl = ws[lv][..., None]
        if lv == 0:
            F = np.where((v > 0.5)[..., None], img, up)  # valid pixels keep theirs (faster than copyto's where)
        else:
            F = np.where(wl > 1e-3, cs[lv] / np.maximum(wl, 1e-6), up)
    return F.astype(np.float32, copy=False)


def sample_image(img, q):
    """Bilinear samples (M, C) of an (H, W, C) float32 image at points ``q`` (M, 2) px (x, y).

    Edges replicated (:func:`fxlab.render.resample.remap_points`).
    """
    q = np.asarray(q)
    return remap_points(img, q[:, 0], q[:, 1]).reshape(len(q), -1)


#: Prefilter levels (Gaussian sigma, px) for minifying warps, and the largest: a warp that
#: compresses the photo by a factor ``k`` along a direction samples it blurred along that direction
#: by ``0.5 sqrt(k^2 - 1)`` px (:func:`prefilter_covariance`), so thin edges (lid lines, spectacle
#: frames) do not break up into dots; beyond 2 px (k ~ 4) the footprint is an occlusion boundary,
#: not a compression.
PREFILTER_SIGMAS = (0.0, 0.5, 1.0, 2.0)


def warp_jacobian(q_grid, step=1.0):
    """Local Jacobian ``dq/dx`` of a warp field.

    Parameters
    ----------
    q_grid : (h, w, 2) source points (px of the sampled image, NaN where undefined).
    step : px of the sampled image per grid step of the output (1 at full resolution).

    Returns
    -------
    gx, gy : (h, w, 2) float32, ``d(qx, qy)/dx`` and ``d(qx, qy)/dy`` (px of the sampled image per
    output px; NaN where undefined). One-sided differences, the smaller of the two, so that a
    jump across an occlusion boundary does not count.
    """
    q = np.asarray(q_grid, np.float32)

    def d(axis):
        f = np.diff(q, axis=axis)
        # at pixel i: the forward difference a = f[i] and the backward one b = f[i - 1] (NaN past
        # the grid's edge), the smaller in magnitude (a on a tie, the finite one where one is NaN)
        af = np.abs(f)  # once: the forward and backward magnitudes are two views of it
        fa, fb = (f[:, 1:], f[:, :-1]) if axis == 1 else (f[1:], f[:-1])
        aa, ab = (af[:, 1:], af[:, :-1]) if axis == 1 else (af[1:], af[:-1])
        out = np.empty_like(q)
        if axis == 1:
            out[:, 0], out[:, -1], mid = f[:, 0], f[:, -1], out[:, 1:-1]
        else:
            out[0], out[-1], mid = f[0], f[-1], out[1:-1]
        pick_b = ab < aa
        pick_b |= np.isnan(aa)
        np.copyto(mid, np.where(pick_b, fb, fa))  # (np.where, then one plain copy: faster than copyto's where)
        return out

    gx, gy = d(1), d(0)
    if step != 1:  # (x / 1 is x)
        gx /= np.float32(step)
        gy /= np.float32(step)
    return gx, gy


def prefilter_covariance(q_grid, step=1.0, out=None):
    """Covariance of the anti-aliasing prefilter of a warp (elliptical weighted average).

    An output pixel's footprint, a Gaussian of 1/2 px standard deviation (the pixel's own
    sampling kernel), covers ``J J^T / 4`` px^2 of the sampled image (``J = dq/dx``,
    :func:`warp_jacobian`); the sampled image already carries its own 1/2-px footprint, so the
    prefilter adds the difference ``(J J^T - I) / 4`` where it is positive: along a direction the
    warp compresses by ``k`` a Gaussian of ``0.5 sqrt(k^2 - 1)`` px, none along a direction it
    keeps or magnifies (the negative eigenvalues are set to 0).

    Parameters
    ----------
    q_grid, step : see :func:`warp_jacobian`.
    out : (h, w, 3) float32 array (a view works) to write into, or None.

    Returns
    -------
    (h, w, 3) float32: ``(s_xx, s_xy, s_yy)`` px^2 of the sampled image, positive semi-definite
    (0 where the warp is undefined).
    """
    gx, gy = warp_jacobian(q_grid, step)
    a, b, c, e = gx[..., 0], gy[..., 0], gx[..., 1], gy[..., 1]
    # M = J J^T - I, symmetric: [[m00, m01], [m01, m11]], eigenvalues l1 >= l2
    m00 = a * a
    m00 += b * b
    m00 -= 1.0
    m11 = c * c
    m11 += e * e
    m11 -= 1.0
    m01 = a * c
    m01 += b * e
    half = m00 + m11
    half *= 0.5
    rad = m00 - m11
    rad *= 0.5
    rad *= rad
    rad += m01 * m01
    np.sqrt(rad, out=rad)
    # M_+ = f (M - min(l2, 0) I) with f = clip(l1 / (l1 - l2), 0, 1): M itself where l2 >= 0,
    # 0 where l1 <= 0, else l1 u1 u1^T = l1 (M - l2 I) / (l1 - l2)
    sh = np.minimum(half - rad, 0.0)
    f = half + rad
    f /= np.maximum(2.0 * rad, np.float32(1e-12))
    np.clip(f, 0.0, 1.0, out=f)
    f *= 0.25  # the footprints' variance, (1/2 px)^2
    if out is None:
        out = np.empty(gx.shape[:2] + (3,), np.float32)
    np.multiply(f, m00 - sh, out=out[..., 0])
    np.multiply(f, m01, out=out[..., 1])
    np.multiply(f, m11 - sh, out=out[..., 2])
    np.nan_to_num(out, copy=False, nan=0.0)
    return out


def backward_warp(raster_new, raster_old, V_old, triangles, cam, to_work):
    """Source points of the new render's pixels in the target photo.

    Parameters
    ----------
    raster_new, raster_old : Rasters of the new and the old mesh on the work grid.
    V_old : (N, 3) camera-frame vertices of the old mesh (mm).
    triangles : (T', 3) the rendered triangles.
    cam : the target's full-resolution Camera; ``to_work`` : callable, full-res px -> work-grid px.

    Returns
    -------
    dict with ``rows``, ``cols`` (M,) work-grid pixels covered by the new mesh, ``tri`` (M,),
    ``bary`` (M, 3), ``X_old`` (M, 3) mm, ``q`` (M, 2) full-resolution photo px, ``q_work``
    (M, 2) work-grid px, ``seen`` (M,) bool (the old view shows the point there), ``inside``.
    """
    rows, cols, tri, bary = raster_new.pixels()
    b = bary.astype(np.float64)
    # X = sum_k b_k V[F_k], summed in k's order (as einsum does), one (M, 3) gather per corner;
    # np.take: the same gather as fancy indexing, without its multi-dimensional index overhead
    F_px = np.take(triangles, tri, axis=0)
    X_old = np.take(V_old, F_px[:, 0], axis=0) * b[:, 0:1]  # (float64, whatever V_old's type)
    for k in (1, 2):
        X_old += np.take(V_old, F_px[:, k], axis=0) * b[:, k:k + 1]
    z_ok = X_old[:, 2] >= 1e-6  # (max(z, 1e-6) is z there: no clamped copy when all are)
    q = cam.project_camera(X_old if z_ok.all() else np.column_stack([X_old[:, :2], np.maximum(X_old[:, 2], 1e-6)]))
    qw = to_work(q)
    seen, inside = seen_in(raster_old, X_old, tri, qw)
    return dict(rows=rows, cols=cols, tri=tri, bary=b, X_old=X_old, q=q, q_work=qw, seen=seen, inside=inside)


def inner_lip(landmarks):
    """The inner-lip contour (8, 2) of 68 landmarks (points 60-67)."""
    return np.asarray(landmarks, np.float64)[INNER_LIP]


def resolve_slivers(warp, kind_px, shape):
    """Mouth and eye regions thinner than a pixel, shown as the surface around them.

    The raster samples pixel centres: a lip gap or a lid slit narrower than a pixel comes out as a
    dotted line of mouth (eye) pixels, each showing the model's teeth or eyeball -- dark or white
    dots between lips that close. A region the 3x3 median of its mask does not keep is not resolved
    at this resolution: each of its pixels shows the surface point of the nearest resolved pixel
    instead (the lips, the lids, meeting there).

    Parameters
    ----------
    warp : dict of :func:`backward_warp`: per-pixel arrays ``tri``, ``bary``, ``X_old``, ``q``,
        ``q_work``, ``seen``, ``inside`` beside ``rows`` and ``cols``.
    kind_px : (M,) int8 kind of each pixel's triangle; shape : (h, w) of the grid.

    Returns
    -------
    warp : dict, the same pixels (``rows, cols``) with the slivers' surface points replaced;
    kind : (M,) int8. Both are the arguments, updated in place (copy them first to keep them).
    """
    rows, cols = warp["rows"], warp["cols"]
    flat = rows.astype(np.int64) * shape[1] + cols  # flat indices (np.take / put as [rows, cols])
    bad = np.zeros(len(rows), bool)
    img = np.zeros(shape, np.uint8)
    for k in (MOUTH, EYE):
        sel = kind_px == k
        if not sel.any():
            continue
        img[:] = 0
        img.reshape(-1)[flat[sel]] = 1
        bad |= sel & ~(np.take(cv2.medianBlur(img, 3), flat) > 0)
    if not bad.any() or bad.all():
        return warp, kind_px
    # nearest resolved pixel (its label: the order of the zero pixels in a row-major scan)
    free = np.ones(shape, np.uint8)
    free.reshape(-1)[flat[~bad]] = 0
    _, lab = cv2.distanceTransformWithLabels(free, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    order = np.full(shape, -1, np.int64)
    order.reshape(-1)[flat] = np.arange(len(rows))
    src = np.arange(len(rows))
    src[bad] = np.take(order, np.flatnonzero(free == 0))[np.take(lab, flat[bad]) - 1]
    # only the slivers' entries change, in place (their sources are resolved pixels, never
    # slivers: no entry is read after it is overwritten)
    ib = np.flatnonzero(bad)
    sb = src[ib]
    for k, v in warp.items():
        if k not in ("rows", "cols"):
            v[ib] = v[sb]
    kind_px[ib] = kind_px[sb]
    return warp, kind_px


#: Largest distance (px of the photo) between the source points of two 4-neighbours of the output
#: that their samples still represent together: the support of the bilinear (tent) reconstruction
#: of one output pixel, 2 px (diagonal neighbours: 2 sqrt(2) px, the tent's support along the
#: diagonal). Farther apart, photo content between them is in neither sample -- the warp is
#: discontinuous there (an occlusion boundary, a fold, the edge of the change).
CONTINUITY_PX = 2.0


def discontinuities(q_grid, step=1.0, *, reach_px=CONTINUITY_PX):
    """Pixels beside a discontinuity of the warp: a 4-neighbour's source point lies farther than
    ``reach_px`` (:data:`CONTINUITY_PX`) from their own, or a diagonal neighbour's farther than
    ``sqrt(2) reach_px``.

    Parameters
    ----------
    q_grid : (h, w, 2) finite source points (px of the photo; a pixel that keeps the photo has
        its own position).
    step : px of the photo per grid step (1 at full resolution; ``1 / scale`` on a working grid).

    Returns
    -------
    (h, w) bool, both pixels of every discontinuous pair (units: ``reach_px`` scales with ``step``
    on a coarser grid).
    """
    qx, qy = (np.ascontiguousarray(q_grid[..., c], np.float32) for c in (0, 1))
    lim2 = np.float32((reach_px * max(1.0, step)) ** 2)
    out = np.zeros(qx.shape, bool)
    # (a, b): the two pixels of each neighbour pair (vertical, horizontal, two diagonals)
    pairs = (((slice(1, None), slice(None)), (slice(None, -1), slice(None)), 1.0),
             ((slice(None), slice(1, None)), (slice(None), slice(None, -1)), 1.0),
             ((slice(1, None), slice(1, None)), (slice(None, -1), slice(None, -1)), 2.0),
             ((slice(1, None), slice(None, -1)), (slice(None, -1), slice(1, None)), 2.0))
    for a, b, d2 in pairs:
        dx = qx[a] - qx[b]
        dy = qy[a] - qy[b]
        dx *= dx
        dy *= dy
        dx += dy
        j = dx > lim2 * np.float32(d2)
        out[a] |= j
        out[b] |= j
    return out


def antialias_discontinuities(image, where, radius=1.0):
    """The output's pixels beside a discontinuity of the warp, each the coverage-weighted mean of
    the surfaces that meet in its footprint.

    Where neighbouring pixels come from far-apart places of the photo, the boundary between the
    two surfaces runs somewhere through the pixels on either side; a pixel-centre sample gives each
    pixel entirely to one surface, so a one-pixel slice of a thin photo edge (a spectacle rim, a lid
    line) can survive alone as a dot. A camera integrates over the pixel: with the tent footprint
    of one pixel radius (weights 1/4, 1/2, 1/4 per axis, the bilinear reconstruction) each
    neighbour's sample stands for the surface on its side with the share of the footprint it
    covers. Pixels away from discontinuities keep their point samples (their sharpness).

    Where the warp was formed on a coarser grid (``radius`` output px per cell), the samples
    across a discontinuity are those of a cell, so the footprint is a cell's tent (half-width
    ``2 radius`` px), and ``where`` -- the cells' mask brought to the output by bilinear
    interpolation -- weighs it in: a mask upsampled by nearest neighbour would leave the cells'
    stair steps along every lip and lid edge of a large photo.

    Parameters
    ----------
    image : (H, W, C) float32, the output (modified in place).
    where : (H, W) bool, or float32 weight in [0, 1] (the footprint's share of each pixel).
    radius : output px per cell of the grid the discontinuities were found on (>= 1).

    Returns
    -------
    image : the same array.
    """
    if not where.any():
        return image
    r, c = np.nonzero(where)
    n = max(1, int(math.ceil(2 * radius)) - 1)
    r0, r1 = max(0, r.min() - n), min(where.shape[0], r.max() + n + 1)
    c0, c1 = max(0, c.min() - n), min(where.shape[1], c.max() + n + 1)
    sub = image[r0:r1, c0:c1]
    k = np.maximum(0.0, 1.0 - np.abs(np.arange(-n, n + 1)) / (2.0 * max(1.0, radius))).astype(np.float32)
    k /= k.sum()
    filt = cv2.sepFilter2D(sub, -1, k, k, borderType=cv2.BORDER_REPLICATE)
    wr = where[r0:r1, c0:c1]
    if wr.dtype == bool:
        np.copyto(sub, filt, where=wr[..., None])
    else:
        filt -= sub
        filt *= wr[..., None]
        sub += filt
    return image
    r, c = np.nonzero(where)
    r0, r1 = max(0, r.min() - 1), min(where.shape[0], r.max() + 2)
    c0, c1 = max(0, c.min() - 1), min(where.shape[1], c.max() + 2)
    sub = image[r0:r1, c0:c1]
    k = np.array([0.25, 0.5, 0.25], np.float32)
    filt = cv2.sepFilter2D(sub, -1, k, k, borderType=cv2.BORDER_REPLICATE)
    np.copyto(sub, filt, where=where[r0:r1, c0:c1, None])
    return image
