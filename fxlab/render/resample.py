"""Dense resampling on pixel grids with OpenCV: fields brought up from a coarse grid, and an image
read through a map with a per-pixel anti-aliasing prefilter.

Pixel convention (:mod:`fxlab.render.sampling`, ``cv2.resize``): pixel (row ``i``, col ``j``) is
the sample at ``(x=j, y=i)``; a grid ``s`` times as fine as the output (``s <= 1``) holds output
pixel ``x`` at its point ``(x + 0.5) s - 0.5``. OpenCV interpolates at 1/32 px
(``INTER_BITS = 5``), which is far below what 8-bit images show.
"""
from __future__ import annotations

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
    """Level index ``i`` and weight ``t`` of each sigma: the blur is interpolated linearly between
    ``levels[i]`` and ``levels[i + 1]`` (``levels`` ascending, ``levels[0] = 0``).

    Returns
    -------
    i : int array like ``sigma`` (0 .. len(levels) - 2); t : float32 array in [0, 1].
    """
    lv = np.asarray(levels, np.float64)
    sg = np.clip(np.asarray(sigma, np.float64), 0.0, lv[-1])
    i = np.clip(np.searchsorted(lv, sg, side="right") - 1, 0, len(lv) - 2)
    t = ((sg - lv[i]) / (lv[i + 1] - lv[i])).astype(np.float32)
    return i, t


def remap_prefiltered(image, mx, my, sigma, where, levels):
    """Bilinear samples of ``image`` at a map, each blurred by its own Gaussian ``sigma``.

    The blur is interpolated between copies of ``image`` blurred at ``levels``
    (:func:`prefilter_weights`): the anti-aliasing prefilter of a warp that compresses the image.
    The first level pair is formed densely (most pixels of a warp need a little blur); the
    stronger levels are blurred only over the window their few samples read.

    Parameters
    ----------
    image : (H, W, C) float32, the image read; mx, my : (h, w) float32 map (image px).
    sigma : (h, w) float, blur per output pixel (px of ``image``; clipped to ``levels[-1]``).
    where : (h, w) bool, the output pixels wanted (others hold the unblurred sample).
    levels : ascending sigmas (px), ``levels[0] = 0``.

    Returns
    -------
    (h, w, C) float32.
    """
    out = _remap(image, mx, my)
    pos = where & (sigma > 0)
    if not pos.any():
        return out
    lv = [float(v) for v in levels]
    first = pos & (sigma <= lv[1])
    if first.any():
        b = _remap(cv2.GaussianBlur(image, (0, 0), lv[1]), mx, my)
        t = np.minimum(sigma, np.float32(lv[1]))
        t *= np.float32(1.0 / lv[1])
        t[~first] = 0.0
        b -= out
        b *= t[..., None]
        out += b
    rest = pos & (sigma > lv[1])
    if rest.any():
        _sample_rest(image, mx, my, sigma, rest, lv, out)
    return out


#: Side (px of the read image) of the tiles :func:`remap_prefiltered` blurs its strongly
#: prefiltered samples in: a warp compresses the image strongly only along folds and silhouettes.
REST_TILE = 256


def _sample_rest(image, mx, my, sigma, rest, lv, out):
    """The samples ``rest`` of :func:`remap_prefiltered` whose blur lies above ``lv[1]``: each tile
    of the image their points fall in is blurred (with room for the kernel) at the levels its
    samples need."""
    yy, xx = np.nonzero(rest)
    px, py = mx[yy, xx], my[yy, xx]
    i, t = prefilter_weights(sigma[yy, xx], lv)
    t = t[:, None]
    H, W = image.shape[:2]
    pad = int(math.ceil(4 * lv[-1])) + 2  # beyond the widest kernel
    tx = np.clip(px, 0, W - 1).astype(np.int64) // REST_TILE
    ty = np.clip(py, 0, H - 1).astype(np.int64) // REST_TILE
    tile = ty * (W // REST_TILE + 1) + tx
    order = np.argsort(tile, kind="stable")
    bounds = np.flatnonzero(np.diff(tile[order])) + 1
    vals = np.empty((len(yy),) + image.shape[2:], np.float32)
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
            lo = sample(k, sel) if k > 0 else out[yy[idx], xx[idx]]
            hi = sample(k + 1, sel)
            vals[idx] = lo + t[idx] * (hi - lo)
    out[yy, xx] = vals
