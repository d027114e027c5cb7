"""Dense resampling on pixel grids with OpenCV: fields brought up from a coarse grid, and an image
read through a map with a per-pixel anti-aliasing prefilter.

Pixel convention (:mod:`fxlab.render.sampling`, ``cv2.resize``): pixel (row ``i``, col ``j``) is
the sample at ``(x=j, y=i)``; a grid ``s`` times as fine as the output (``s <= 1``) holds output
pixel ``x`` at its point ``(x + 0.5) s - 0.5``. OpenCV interpolates at 1/32 px
(``INTER_BITS = 5``), which is far below what 8-bit images show.
"""
from __future__ import annotations

import functools
import math

import cv2
import numpy as np

#: Largest side (px) handed to one ``cv2.remap`` call (OpenCV's maps take at most 32767).
REMAP_MAX_SIDE = 16384


def upsample_rect(field, scale, rows, cols, interpolation=cv2.INTER_LINEAR, out=None):
    """Output pixels ``rows[0]:rows[1]``, ``cols[0]:cols[1]`` of a coarse-grid field.

    Parameters
    ----------
    field : (h, w[, C]) float32 or uint8 on the coarse grid (any number of channels).
    scale : coarse px per output px (``s <= 1``; ``s >= 1`` slices ``field`` itself).
    rows, cols : (start, stop) output pixels (exclusive stop).
    interpolation : ``cv2.INTER_LINEAR`` or ``cv2.INTER_NEAREST``.
    out : array of the result's shape and dtype to write into (a view of a larger one works),
        linear interpolation only.

    Returns
    -------
    (rows[1] - rows[0], cols[1] - cols[0][, C]), ``field``'s dtype; edges replicated.
    """
    r0, r1 = rows
    c0, c1 = cols
    if scale >= 1:
        if out is not None:
            np.copyto(out, field[r0:r1, c0:c1])
            return out
        return field[r0:r1, c0:c1]
    s = float(scale)
    if interpolation == cv2.INTER_NEAREST:
        # the maps of the pixel centres themselves, as cv2.remap rounds them (masks: which cell a
        # pixel belongs to is decided as by cv2.resize's own maps, ties included)
        mx = np.broadcast_to(((np.arange(c0, c1, dtype=np.float32) + 0.5) * s - 0.5)[None, :], (r1 - r0, c1 - c0))
        my = np.broadcast_to(((np.arange(r0, r1, dtype=np.float32) + 0.5) * s - 0.5)[:, None], (r1 - r0, c1 - c0))
        out = cv2.remap(field, np.ascontiguousarray(mx), np.ascontiguousarray(my), cv2.INTER_NEAREST,
                        borderMode=cv2.BORDER_REPLICATE)
        return out.reshape((r1 - r0, c1 - c0) + field.shape[2:])
    M = np.array([[s, 0.0, (c0 + 0.5) * s - 0.5], [0.0, s, (r0 + 0.5) * s - 0.5]], np.float64)
    res = cv2.warpAffine(field, M, (c1 - c0, r1 - r0), dst=out, flags=interpolation | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_REPLICATE)
    return res.reshape((r1 - r0, c1 - c0) + field.shape[2:])


def _remap(image, mx, my):
    return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(
        mx.shape + image.shape[2:])


def remap_points(image, px, py):
    """Bilinear samples (M, C) of ``image`` at points (M,) ``px, py`` (edges replicated), in rows
    of 1024 points (a remap map has at most 32767 columns)."""
    n, k = len(px), 1024
    m = max(1, -(-n // k)) * k
    q = np.zeros((2, m), np.float32)
    q[0, :n], q[1, :n] = px, py
    v = cv2.remap(image, q[0].reshape(-1, k), q[1].reshape(-1, k), cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE)
    return v.reshape((m,) + image.shape[2:])[:n]


def prefilter_weights(sigma, levels):
    """Level index ``i`` and weight ``t`` of each sigma: the blur is the mixture ``(1 - t) G_i +
    t G_{i+1}`` of the image blurred at ``levels[i]`` and ``levels[i + 1]``, its weight chosen so
    that the mixture's variance is ``sigma^2``: ``t = (sigma^2 - levels[i]^2) / (levels[i + 1]^2 -
    levels[i]^2)``.

    Parameters
    ----------
    sigma : array of sigmas (px), clipped to ``[0, levels[-1]]``.
    levels : ascending sigmas (px), ``levels[0] = 0``.

    Returns
    -------
    i : int array like ``sigma`` (0 .. len(levels) - 2); t : float32 array in [0, 1].
    """
    lv = np.asarray(levels, np.float64)
    sg = np.clip(np.asarray(sigma, np.float64), 0.0, lv[-1])
    i = np.clip(np.searchsorted(lv, sg, side="right") - 1, 0, len(lv) - 2)
    v = lv * lv
    t = ((sg * sg - v[i]) / (v[i + 1] - v[i])).astype(np.float32)
    return i, t


#: Weight of the line filter's discrete Gaussian that its taps may leave out (the tails beyond
#: the last tap; the kept weights are renormalised): half an 8-bit level (1/512), below what an
#: 8-bit image shows.
TAP_TAIL = 1.0 / 512


def discrete_gaussian(t, n_max):
    """Lindeberg's discrete Gaussian ``T(n, t) = exp(-t) I_n(t)`` (``I_n``: modified Bessel
    function) at the offsets ``n = 0 .. n_max``: the kernel on a 1-px grid whose variance is
    exactly ``t`` (px^2) and whose frequency response is ``exp(-t (1 - cos 2 pi f))`` (f: cycles
    per px), the Gaussian's ``exp(-2 pi^2 t f^2)`` at low frequencies.

    Parameters
    ----------
    t : (M,) float, variances (px^2, 0 .. 16); n_max : int.

    Returns
    -------
    (n_max + 1, M) float64, the weights of the offsets ``0 .. n_max`` (each also at ``-n``).
    """
    t = np.asarray(t, np.float64)
    h = 0.5 * t
    h2 = h * h
    out = np.empty((n_max + 1,) + t.shape)
    # I_n's power series, summed until a term adds less than 1e-9 of the sum
    for n in range(n_max + 1):
        term = h ** n / math.factorial(n)
        acc = term.copy()
        for m in range(1, 100):
            term *= h2
            term /= m * (m + n)
            acc += term
            if not (term > 1e-9 * acc).any():
                break
        out[n] = acc
    out *= np.exp(-t)
    return out


def line_reach(t_max):
    """Taps (px each side) that hold all of the discrete Gaussian of variance ``t_max`` (px^2) but
    :data:`TAP_TAIL` (a smaller variance needs no more). The definition, from the weights;
    :func:`line_taps` gives the same from :data:`REACH_LIMITS` without computing them."""
    n_max = int(math.ceil(4 * math.sqrt(max(float(t_max), 0.0)))) + 2
    w = discrete_gaussian(np.array([float(t_max)]), n_max)[:, 0]
    kept = w[0] + 2 * np.cumsum(w[1:])  # the weight within +-k, k = 1 .. n_max
    return 1 + int(np.argmax(kept >= 1.0 - TAP_TAIL))


#: ``REACH_LIMITS[k - 1]``: the largest variance (px^2) whose discrete Gaussian holds all but
#: :data:`TAP_TAIL` within ``k`` taps each side (:func:`line_reach` <= k), ``k = 1 .. 12``: the
#: root in ``t`` of ``exp(-t) (I_0(t) + 2 sum_{n=1..k} I_n(t)) = 1 - TAP_TAIL``, rounded down at
#: 1e-5 (a variance between the stored and the true limit gets one more tap). Stored rather than
#: solved at the first call; the tests solve them again by bisection.
REACH_LIMITS = (0.09179, 0.40421, 0.95945, 1.74816, 2.76132, 3.9929, 5.4392, 7.09796, 8.9678, 11.04785,
                13.33756, 15.8366)


def line_taps(var):
    """:func:`line_reach` of each variance ``var`` (px^2, array), from :data:`REACH_LIMITS`
    (:func:`line_reach` itself beyond the last).

    Returns
    -------
    int64 array like ``var``, taps each side (>= 1).
    """
    var = np.asarray(var, np.float64)
    k = 1 + np.searchsorted(np.asarray(REACH_LIMITS), var, side="left")
    far = var > REACH_LIMITS[-1]
    if far.any():
        k[far] = [line_reach(v) for v in var[far]]
    return k


@functools.lru_cache(maxsize=8)
def prefilter_reach(levels):
    """Farthest (px, rounded up, with 2 px for the bilinear neighbour) that a sample of
    :func:`remap_prefiltered` reads from its map point: the line taps' reach (:func:`line_reach`)
    plus OpenCV's Gaussian kernel radius (4 standard deviations) of the isotropic part, the
    largest over the splits of the whole variance ``levels[-1]^2`` between the two (in steps of
    1/64 of it).

    Parameters
    ----------
    levels : tuple of ascending sigmas (px).

    Returns
    -------
    int, px.
    """
    v = float(levels[-1]) ** 2
    f = np.linspace(0, 1, 65)
    return int((line_taps(v * (1 - f)) + np.ceil(4 * np.sqrt(v * f)).astype(np.int64)).max()) + 2


def remap_prefiltered(image, mx, my, cov, where, levels):
    """Bilinear samples of ``image`` at a map, each filtered by its own Gaussian of covariance
    ``cov`` (an elliptical weighted average: the anti-aliasing prefilter of a warp that compresses
    the image along some direction, and only along it).

    A covariance whose trace is at most :data:`SMALL_VAR` (a compression below about 1.06x) is
    applied as a variance-matched 3x3 stencil read at the map point, second differences along the
    axes and the diagonals (:func:`_stencil_weights`): with ``m = min(|s_xy|, s_xx, s_yy)``,
    ``I + ((s_xx - m) D_xx + (s_yy - m) D_yy + m D_+-) / 2`` (``D_+-``: along the diagonal of
    ``s_xy``'s sign), plus ``(|s_xy| - m) D_xy`` (the mixed difference, whose diagonal weights are
    signed) where ``|s_xy| > m``. Where ``|s_xy| <= min(s_xx, s_yy)`` its weights are non-negative
    and each direction ``d`` gets ``[c, 1 - 2c, c]`` (variance ``2 c``), within :data:`TAP_TAIL`
    of that direction's discrete Gaussian at any frequency; a pattern constant along a covariance
    ``t u u^T`` with ``u`` on an axis or a diagonal passes unchanged.
    A larger one, ``lambda_2 I + (lambda_1 - lambda_2) u u^T`` (eigenvalues ``lambda_1 >=
    lambda_2``, major axis ``u``), is applied per pixel as its two parts: the isotropic ``sigma =
    sqrt(lambda_2)`` as the variance-weighted mixture of copies of ``image`` blurred at
    ``levels`` (:func:`prefilter_weights`), and along ``u`` the discrete Gaussian of variance
    ``lambda_1 - lambda_2`` (:func:`discrete_gaussian`) as taps 1 px apart, each tap an isotropic
    sample.
    Where the map keeps or magnifies the image (``cov = 0``) the sample is plain bilinear, at full
    sharpness.

    Parameters
    ----------
    image : (H, W, C) float32, the image read; mx, my : (h, w) float32 map (image px).
    cov : (h, w, 3) float32 ``(s_xx, s_xy, s_yy)``, positive semi-definite covariance per output
        pixel (px^2 of ``image``; its largest eigenvalue clipped to ``levels[-1]^2``).
    where : (h, w) bool, the output pixels wanted (others hold the unfiltered sample).
    levels : ascending sigmas (px), ``levels[0] = 0``.

    Returns
    -------
    (h, w, C) float32.
    """
    out = _remap(image, mx, my)
    lv = [float(v) for v in levels]
    sxx, sxy, syy = cov[..., 0], cov[..., 1], cov[..., 2]
    tr = sxx + syy
    small = where & (tr > 0) & (tr <= SMALL_VAR)
    if small.any():
        # flat indices and np.take: the same gathers as [yy, xx], without the 2-d fancy-index overhead
        at = np.flatnonzero(small)
        px, py = np.take(mx, at), np.take(my, at)
        cv = np.take(cov.reshape(-1, 3), at, axis=0)
        # the differences on the window these samples read (+1 px for the differences' own
        # neighbours; where the window meets the image's edge, the same reflection)
        H, W = image.shape[:2]
        x0 = min(W - 1, max(0, int(math.floor(float(px.min()))) - 1))
        x1 = max(x0 + 1, min(W, int(math.floor(float(px.max()))) + 3))
        y0 = min(H - 1, max(0, int(math.floor(float(py.min()))) - 1))
        y1 = max(y0 + 1, min(H, int(math.floor(float(py.max()))) + 3))
        px -= np.float32(x0)
        py -= np.float32(y0)
        flat_out = out.reshape(-1, out.shape[-1])
        acc = np.take(flat_out, at, axis=0)
        for d, c in zip(_second_differences(image[y0:y1, x0:x1]), _stencil_weights(cv[:, 0], cv[:, 1], cv[:, 2])):
            acc += remap_points(d, px, py) * c[:, None]
        flat_out[at] = acc
    large = where & (tr > SMALL_VAR)
    if large.any():
        at = np.flatnonzero(large)
        cv = np.take(cov.reshape(-1, 3), at, axis=0)
        out.reshape(-1, out.shape[-1])[at] = _sample_cov(image, np.take(mx, at), np.take(my, at), cv[:, 0], cv[:, 1],
                                                         cv[:, 2], lv)
    return out


#: Largest trace (px^2) of a covariance :func:`remap_prefiltered` applies as the 3x3 stencil: the
#: stencil's response ``1 - x`` differs from its discrete Gaussians' ``exp(-x)`` by ``exp(-x) -
#: (1 - x)``, largest at ``x = 2 trace`` (the Nyquist frequency), so the trace ``t`` with
#: ``exp(-2 t) - (1 - 2 t) = TAP_TAIL``, the error the taps may make (0.03158 px^2; rounded down).
SMALL_VAR = 0.0315

#: Smallest line variance (px^2) filtered per pixel: its response differs from 1 by less than
#: ``1 - exp(-2 var) < 2e-4`` at any frequency.
LINE_VAR_MIN = 1e-4


def _second_differences(image):
    """``D_xx, D_yy, D_+, D_-`` of ``image`` (each like it, float32): second differences at unit
    steps along x, y and the diagonals ``(1, 1)`` and ``(1, -1)`` (``f(p + d) - 2 f(p) + f(p -
    d)``); edges reflected."""
    d2 = np.array([1.0, -2.0, 1.0], np.float32)
    one = np.array([1.0], np.float32)
    kp = np.array([[1, 0, 0], [0, -2, 0], [0, 0, 1]], np.float32)  # rows y, columns x
    return (cv2.sepFilter2D(image, -1, d2, one), cv2.sepFilter2D(image, -1, one, d2),
            cv2.filter2D(image, -1, kp), cv2.filter2D(image, -1, kp[:, ::-1].copy()))


def _stencil_weights(a, b, c):
    """Coefficients (4 arrays like ``a``) of :func:`_second_differences`' ``D_xx, D_yy, D_+, D_-``
    in the 3x3 stencil of covariance ``[[a, b], [b, c]]`` (px^2; :func:`remap_prefiltered`): a
    coefficient ``w`` on a direction's difference is the kernel ``[w, 1 - 2 w, w]`` along it
    (variance ``2 w``); the diagonals carry ``m = min(|b|, a, c)`` of the covariance, the mixed
    difference ``D_xy = (D_+ - D_-) / 4`` the rest of ``b``."""
    m = np.minimum(np.abs(b), np.minimum(a, c))
    r = b - np.sign(b) * m  # the part of b no non-negative 3x3 kernel carries
    half = np.float32(0.5)
    return (half * (a - m), half * (c - m), half * np.where(b > 0, m, 0) + 0.25 * r,
            half * np.where(b < 0, m, 0) - 0.25 * r)


def _sample_cov(image, px, py, a, b, c, lv):
    """Samples (M, C) at points ``px, py`` (M,) each filtered by its covariance ``[[a, b], [b, c]]``
    (px^2) as in :func:`remap_prefiltered`: the isotropic part's levels at the centre and at the
    line's taps, all in one :func:`_sample_points` call, then the taps' weights."""
    half = 0.5 * (a + c)
    rad = np.sqrt(0.25 * (a - c) ** 2 + b * b)
    e1 = half + rad
    # the major axis from the unclipped eigenvalue: (b, e1 - a) or (e1 - c, b), the better
    # conditioned of the two (with e1 clipped first, the wrong one wins once e1 - c is small)
    u1y, u2x = e1 - a, e1 - c
    n1, n2 = b * b + u1y * u1y, u2x * u2x + b * b
    one = n1 >= n2
    ux, uy = np.where(one, b, u2x), np.where(one, u1y, b)
    nrm = np.sqrt(np.maximum(np.where(one, n1, n2), np.float32(1e-30)))
    ux /= nrm
    uy /= nrm
    l1 = np.minimum(e1, np.float32(lv[-1] ** 2))
    l2 = np.clip(half - rad, 0.0, l1)
    sigma = np.sqrt(l2)  # the isotropic part
    var = l1 - l2  # the line part's variance
    M = len(px)
    idx = np.flatnonzero(var > LINE_VAR_MIN)
    reach = line_taps(var[idx])
    qx, qy, sg, groups, n0 = [px], [py], [sigma], [], M
    # the points by reach, each group in increasing index (a stable sort: idx[reach == K])
    order = np.argsort(reach, kind="stable")
    counts = np.bincount(reach) if len(reach) else np.zeros(0, np.int64)
    ends = np.cumsum(counts)
    for K in np.flatnonzero(counts):
        sel = np.take(idx, order[ends[K] - counts[K]:ends[K]])
        K, m = int(K), len(sel)
        # the off-centre taps: offsets -K .. -1, 1 .. K
        k = np.concatenate([np.arange(-K, 0), np.arange(1, K + 1)]).astype(np.float32)[:, None]
        qx.append((px[sel][None, :] + k * ux[sel][None, :]).ravel())
        qy.append((py[sel][None, :] + k * uy[sel][None, :]).ravel())
        sg.append(np.broadcast_to(sigma[sel][None, :], (2 * K, m)).ravel())
        groups.append((K, sel, n0))
        n0 += 2 * K * m
    sg = np.concatenate(sg)
    blur1 = cv2.GaussianBlur(image, (0, 0), lv[1]) if ((sg > 0) & (sg <= lv[1])).any() else None
    v = _sample_points(image, blur1, np.concatenate(qx), np.concatenate(qy), sg, lv)
    vals = v[:M]
    for K, sel, n0 in groups:
        m = len(sel)
        w = _weights(var[sel], K, lv[-1] ** 2)  # (K + 1, m)
        w /= w[0] + 2 * w[1:].sum(0)
        wk = np.concatenate([w[K:0:-1], w[1:]])  # the weights of the offsets -K .. -1, 1 .. K
        acc = vals[sel] * w[0][:, None]
        acc += np.einsum("km,kmc->mc", wk, v[n0:n0 + 2 * K * m].reshape(2 * K, m, -1))
        vals[sel] = acc
    return vals


def _sample_points(image, blur1, px, py, sigma, lv, base=None):
    """Samples (M, C) of ``image`` at points (M,), each blurred isotropically by ``sigma`` (px)
    interpolated between ``lv`` (:func:`prefilter_weights`; ``blur1``: ``image`` blurred at
    ``lv[1]``, needed where some ``sigma`` lies in (0, lv[1]]); ``base``: the unblurred samples
    if known."""
    vals = remap_points(image, px, py) if base is None else base.copy()
    first = np.flatnonzero((sigma > 0) & (sigma <= lv[1]))
    if len(first):
        # (flat indices and np.take: the boolean mask's gathers, faster)
        t = prefilter_weights(np.take(sigma, first), lv[:2])[1][:, None]
        v0 = np.take(vals, first, axis=0)
        d = remap_points(blur1, np.take(px, first), np.take(py, first))
        d -= v0
        d *= t
        d += v0
        vals[first] = d
    rest = sigma > lv[1]
    if rest.any():
        vals[rest] = _sample_levels(image, px[rest], py[rest], sigma[rest], lv, vals[rest])
    return vals


#: Steps per px^2 of the variance grid on which :func:`_weights` tabulates the discrete Gaussian:
#: linear interpolation between steps of 1/256 px^2 errs by at most ``step^2 / 8 max |T''|`` (about
#: 3e-6, ``|T''| <= 3/2``), far below an 8-bit level.
WEIGHT_STEPS = 256


@functools.lru_cache(maxsize=4)
def _weight_table(v_max):
    """:func:`discrete_gaussian` at the variances ``0 .. v_max`` (px^2, steps 1/WEIGHT_STEPS)
    and the offsets ``0 .. line_taps(v_max)``, float32 (offsets, variances)."""
    n = int(math.ceil(v_max * WEIGHT_STEPS)) + 2
    k = int(line_taps(v_max))
    return discrete_gaussian(np.arange(n) / WEIGHT_STEPS, k).astype(np.float32)


def _weights(var, k_max, v_max):
    """:func:`discrete_gaussian` weights ``(k_max + 1,) + var.shape`` float32 of the variances
    ``var`` (px^2, 0 .. ``v_max``; ``k_max <= line_taps(v_max)``), interpolated linearly in the
    table of :func:`_weight_table` (its first rows: a row does not depend on how many follow)."""
    tab = _weight_table(float(v_max))[:k_max + 1]
    pos = np.asarray(var, np.float32) * np.float32(WEIGHT_STEPS)
    i0 = np.minimum(pos.astype(np.int32), tab.shape[1] - 2)
    fr = pos - i0
    lo, hi = tab[:, i0], tab[:, i0 + 1]
    hi -= lo
    hi *= fr
    lo += hi
    return lo


#: Side (px of the read image) of the tiles :func:`remap_prefiltered` blurs its strongly
#: prefiltered samples in: a warp compresses the image strongly only along folds and silhouettes.
REST_TILE = 256


def _sample_levels(image, px, py, sigma, lv, base):
    """Samples (M, C) at points ``px, py`` (M,) blurred by ``sigma`` (M,) > 0 between the levels
    ``lv``; ``base`` (M, C) holds the unblurred samples (level 0). Each tile of the image the
    points fall in is blurred (with room for the kernel) at the levels its samples need."""
    i, t = prefilter_weights(sigma, lv)
    t = t[:, None]
    H, W = image.shape[:2]
    pad = int(math.ceil(4 * lv[-1])) + 2  # beyond the widest kernel
    tx = np.clip(px, 0, W - 1).astype(np.int64) // REST_TILE
    ty = np.clip(py, 0, H - 1).astype(np.int64) // REST_TILE
    tile = ty * (W // REST_TILE + 1) + tx
    order = np.argsort(tile, kind="stable")
    bounds = np.flatnonzero(np.diff(tile[order])) + 1
    vals = np.empty((len(px),) + image.shape[2:], np.float32)
    for grp in np.split(order, bounds):
        # the window: the box of the group's points with room for the kernel and the bilinear
        # neighbour (the samples are those of the whole image blurred: the kernel never reaches
        # the window's cut edges)
        gpx, gpy = np.clip(px[grp], 0, W - 1), np.clip(py[grp], 0, H - 1)
        y0, x0 = max(0, int(gpy.min()) - pad), max(0, int(gpx.min()) - pad)
        y1, x1 = min(H, int(gpy.max()) + 2 + pad), min(W, int(gpx.max()) + 2 + pad)
        win = image[y0:y1, x0:x1]
        qx, qy = px[grp] - np.float32(x0), py[grp] - np.float32(y0)
        gi = i[grp]
        blurred = {}

        def sample(j, sel):
            if j not in blurred:
                blurred[j] = cv2.GaussianBlur(win, (0, 0), lv[j])
            return remap_points(blurred[j], qx[sel], qy[sel])

        for k in np.unique(gi):
            sel = gi == k
            idx = grp[sel]
            lo = sample(k, sel) if k > 0 else base[idx]
            hi = sample(k + 1, sel)
            vals[idx] = lo + t[idx] * (hi - lo)
    return vals
