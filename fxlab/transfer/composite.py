"""Compositing the re-rendered face into the photo: only the face changes, without a seam.

Three methods, all working on the face region's bounding box only and pasted back:

``"pyramid"`` (default)
    Laplacian pyramid blend (Burt & Adelson 1983) with ``levels`` levels (5): low frequencies are
    mixed over wide transitions, fine detail over narrow ones, so colour differences fade out
    smoothly while no detail is blurred. About 10 ms for a 512^2 face.
``"poisson"``
    :func:`cv2.seamlessClone` (Perez et al. 2003, gradient-domain): the face's gradients with the
    photo's values on the mask border. Slower (60-100 ms), works on 8-bit images, and can bleed
    the border colour into the face.
``"alpha"``
    Feathered alpha: a Gaussian-blurred mask, ``out = a * face + (1 - a) * photo``.

Guarantees (tested): every pixel outside the **dilated face mask** returned by
:func:`face_blend_mask` is the photo's own value, bit for bit; the output has the photo's
resolution and dtype (float32); faces touching or crossing the image border work (the box is
clipped, the pyramid is padded by reflection).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.errors import InvalidInputError
from .options import COMPOSITE_METHODS as METHODS  # one list, checked without NumPy


def face_blend_mask(mask, *, margin_px=None, feather_px=None, inner_px=0.0):
    """The soft blend weight and the dilated hard mask of a face mask.

    By default the weight is 1 on the whole mask and falls smoothly to 0 outside it. That suits
    the transfer: its mask is the whole rendered head (new and old outline), on whose boundary the
    re-rendered face either equals the photo or is the face's own new silhouette, so the change is
    kept up to the outline and the pyramid only spreads its low frequencies a little beyond.
    ``inner_px > 0`` also fades the change in over that many pixels *inside* the mask (0 on the
    boundary), for layers that differ from the photo right at the mask's edge (a pasted patch).

    Parameters
    ----------
    mask : (H, W) bool, pixels the new face covers (or may change).
    margin_px : int, dilation of the hard mask (default: 3 % of the face box diagonal, >= 3 px).
    feather_px : float, reach of the outer ramp (default ``0.75 margin_px``; at most ``margin_px``).
    inner_px : float, width of the inner ramp (default 0: none).

    Returns
    -------
    weight : (H, W) float32 in [0, 1], 0 outside ``dilated``.
    dilated : (H, W) bool, the only pixels compositing may change.
    box : (y0, y1, x0, x1) int, a box holding ``dilated`` (exclusive ends), or None if empty.
    """
    weight, dilated, box = _blend_weight_box(mask, margin_px=margin_px, feather_px=feather_px, inner_px=inner_px)
    m = np.shape(mask)
    full_w, full_d = np.zeros(m, np.float32), np.zeros(m, bool)
    if box is not None:
        y0, y1, x0, x1 = box
        full_w[y0:y1, x0:x1], full_d[y0:y1, x0:x1] = weight, dilated
    return full_w, full_d, box


def _blend_weight_box(mask, *, margin_px=None, feather_px=None, inner_px=0.0):
    """:func:`face_blend_mask` on its box only: ``weight`` and ``dilated`` of shape (y1 - y0, x1 - x0)."""
    import cv2
    m = np.asarray(mask, bool)
    if m.ndim != 2:
        raise InvalidInputError(f"mask must be (H, W), got {m.shape}")
    if not m.any():
        return None, None, None
    H, W = m.shape
    rr, cc = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    ymin, ymax, xmin, xmax = rr[0], rr[-1], cc[0], cc[-1]
    diag = math.hypot(ymax - ymin + 1, xmax - xmin + 1)
    margin = int(max(3, round(0.03 * diag))) if margin_px is None else int(max(1, margin_px))
    reach = 0.75 * margin if feather_px is None else min(float(margin), max(0.5, float(feather_px)))
    y0, y1 = max(0, ymin - margin - 1), min(H, ymax + margin + 2)
    x0, x1 = max(0, xmin - margin - 1), min(W, xmax + margin + 2)
    sub = m[y0:y1, x0:x1]
    # distances (px) to the mask, outside and inside; the image border is no boundary
    pad = cv2.copyMakeBorder(sub.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_REPLICATE)
    d_out = cv2.distanceTransform(1 - pad, cv2.DIST_L2, 3)[1:-1, 1:-1]
    dil = d_out <= margin
    # smoothstep of the distance, 1 on the mask (in place: the box can hold tens of megapixels)
    x = np.minimum(d_out, np.float32(reach))
    x *= np.float32(1.0 / reach)
    w_sub = 2.0 * x - 3.0
    w_sub *= x
    w_sub *= x
    w_sub += 1.0
    if inner_px and inner_px > 0:
        d_in = cv2.distanceTransform(pad, cv2.DIST_L2, 3)[1:-1, 1:-1]
        xi = np.clip((d_in - 0.5) / float(inner_px), 0.0, 1.0)
        w_sub = np.where(sub, xi * xi * (3.0 - 2.0 * xi), 0.0).astype(np.float32)
    w_sub[~dil] = 0.0
    return w_sub, dil, (y0, y1, x0, x1)


def laplacian_blend(a, b, weight, levels=5):
    """Blend two images (H, W, C) with a weight (H, W) through Laplacian pyramids.

    ``out = collapse(G(weight) * L(a) + (1 - G(weight)) * L(b))``: ``weight = 1`` takes ``a``.
    Any size works (the images are padded by reflection to a multiple of ``2**(levels-1)``).

    Returns
    -------
    (H, W, C) float32
    """
    import cv2
    a = np.asarray(a, np.float32)
    b = np.asarray(b, np.float32)
    w = np.asarray(weight, np.float32)
    H, W = w.shape
    levels = int(max(1, levels))
    m = 2 ** (levels - 1)
    ph, pw = (-H) % m, (-W) % m
    # blend the difference only: out = b + collapse(G(w) * L(a - b)) (same result, half the work);
    # the difference is formed in its padded buffer (pad(a) - pad(b) = pad(a - b)), reflected there
    if ph < H and pw < W:
        d = np.empty((H + ph, W + pw) + a.shape[2:], np.float32)
        np.subtract(a, b, out=d[:H, :W])
        _reflect_pad(d, H, W)
    else:  # an image smaller than the pad: reflected more than once
        d = cv2.copyMakeBorder(a - b, 0, ph, 0, pw, cv2.BORDER_REFLECT)
    if ph or pw:
        w = cv2.copyMakeBorder(w, 0, ph, 0, pw, cv2.BORDER_REFLECT)
    gd, gw = [d], [w]
    for _ in range(levels - 1):
        gd.append(cv2.pyrDown(gd[-1]))
        gw.append(cv2.pyrDown(gw[-1]))
    out = gd[-1] * gw[-1][..., None]
    for lv in range(levels - 2, -1, -1):
        size = (gd[lv].shape[1], gd[lv].shape[0])
        lap = cv2.pyrUp(gd[lv + 1], dstsize=size)
        np.subtract(gd[lv], lap, out=lap)  # in place: fewer full-size temporaries
        lap *= gw[lv][..., None]
        lap += cv2.pyrUp(out, dstsize=size)
        out = lap
        gd[lv + 1] = None
    out = out[:H, :W]
    out += b
    return out


def _reflect_pad(d, H, W):
    """Fill rows ``H:`` and columns ``W:`` of ``d`` by reflection of ``d[:H, :W]`` in place
    (``cv2.BORDER_REFLECT``: ``... c b a | a b c ...``); the pad must be shorter than the image."""
    ph, pw = d.shape[0] - H, d.shape[1] - W
    if ph:
        d[H:, :W] = d[H - 1:H - 1 - ph:-1, :W]
    if pw:
        d[:, W:] = d[:, W - 1:W - 1 - pw:-1]


def composite(photo, face, mask, *, method="pyramid", levels=5, margin_px=None, feather_px=None,
              inner_px=0.0):
    """Blend the re-rendered face into the photo; only pixels inside the dilated mask change.

    Parameters
    ----------
    photo : (H, W, 3) float32 sRGB [0, 1], the target photo (full resolution).
    face : (H, W, 3) float32, the photo with the new face rendered in (equal to ``photo`` away
        from the face, e.g. :attr:`TransferRender.image`).
    mask : (H, W) bool, the pixels the face covers (``TransferRender.mask``).
    method : ``"pyramid"`` (default), ``"poisson"`` or ``"alpha"`` (see the module docstring).
    levels : pyramid levels (``"pyramid"``).
    margin_px, feather_px, inner_px : see :func:`face_blend_mask`.

    Returns
    -------
    out : (H, W, 3) float32 in [0, 1]
    dilated : (H, W) bool, the pixels that may differ from ``photo`` (all others are equal).

    Examples
    --------
    >>> import numpy as np
    >>> photo = np.zeros((128, 128, 3), np.float32); face = photo.copy(); face[32:96, 32:96] = 1
    >>> mask = face[..., 0] > 0
    >>> out, dil = composite(photo, face, mask, method="alpha")
    >>> bool(np.array_equal(out[~dil], photo[~dil])), float(out[64, 64, 0])
    (True, 1.0)
    >>> out, dil = composite(photo, face, mask)     # pyramid: coarse levels mix a little of the
    >>> round(float(out[64, 64, 0]), 2)             # surroundings into a small region
    0.98
    """
    import cv2
    photo = np.asarray(photo)
    face = np.asarray(face)
    if photo.shape != face.shape or photo.ndim != 3 or np.shape(mask) != photo.shape[:2]:
        raise InvalidInputError(f"photo {photo.shape}, face {face.shape} and mask {np.shape(mask)} "
                                "must be (H, W, 3), (H, W, 3) and (H, W)")
    if method not in METHODS:
        raise InvalidInputError(f"unknown compositing method {method!r}; choose one of {', '.join(METHODS)}")
    w, d, box = _blend_weight_box(mask, margin_px=margin_px, feather_px=feather_px, inner_px=inner_px)
    out = np.array(photo, dtype=np.float32, copy=True)
    dilated = np.zeros(photo.shape[:2], bool)
    if box is None:
        return out, dilated
    y0, y1, x0, x1 = box
    dilated[y0:y1, x0:x1] = d
    P = out[y0:y1, x0:x1]
    Fc = np.asarray(face[y0:y1, x0:x1], np.float32)
    if method == "pyramid":
        blend = laplacian_blend(Fc, P, w, levels=levels)
    elif method == "alpha":
        blend = P + w[..., None] * (Fc - P)
    else:
        # seamlessClone needs the mask strictly inside its source: pad by a few pixels
        pad = 4
        src = cv2.copyMakeBorder((np.clip(Fc, 0, 1) * 255 + 0.5).astype(np.uint8), pad, pad, pad, pad,
                                 cv2.BORDER_REFLECT)
        dst = cv2.copyMakeBorder((np.clip(P, 0, 1) * 255 + 0.5).astype(np.uint8), pad, pad, pad, pad,
                                 cv2.BORDER_REFLECT)
        mk = np.zeros(src.shape[:2], np.uint8)
        mk[pad:-pad, pad:-pad] = (w > 0.5).astype(np.uint8) * 255
        if mk.any():
            ys, xs = np.nonzero(mk)
            center = (int(xs.min() + (xs.max() - xs.min() + 1) // 2), int(ys.min() + (ys.max() - ys.min() + 1) // 2))
            # seamlessClone writes into its mask argument: give it a copy
            res = cv2.seamlessClone(src, dst, mk.copy(), center, cv2.NORMAL_CLONE)
            blend = res[pad:-pad, pad:-pad].astype(np.float32) / 255.0
            # keep full precision where the clone did not act; feather its edge
            blend = P + w[..., None] * (blend - P)
        else:
            blend = P
    np.copyto(P, np.clip(blend, 0.0, 1.0, out=blend if blend is not P else None), where=d[..., None])
    return out, dilated
