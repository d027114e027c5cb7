"""Image errors over a mask: PSNR and SSIM (for the dense fit and the transfer)."""
from __future__ import annotations

import numpy as np

from ..core.errors import InvalidInputError


def _images(a, b, mask):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim not in (2, 3):
        raise InvalidInputError(f"expected two images of the same shape (H, W[, C]), got {a.shape} and {b.shape}")
    if mask is None:
        m = np.ones(a.shape[:2], bool)
    else:
        m = np.asarray(mask, bool)
        if m.shape != a.shape[:2]:
            raise InvalidInputError(f"mask shape {m.shape} does not match the image's {a.shape[:2]}")
    if not np.any(m):
        raise InvalidInputError("the mask is empty; nothing to compare")
    return a, b, m


def mse(a, b, mask=None):
    """Mean squared error over the masked pixels (and all channels)."""
    a, b, m = _images(a, b, mask)
    d = (a - b)[m]
    return float(np.mean(d * d))


def psnr(a, b, mask=None, *, data_range=1.0):
    """Peak signal-to-noise ratio in dB over the masked pixels (images in [0, data_range]).

    Parameters
    ----------
    a, b : (H, W) or (H, W, C) images.
    mask : (H, W) bool or None (all pixels).
    data_range : float, the value range (1 for fxlab's float images).

    Returns
    -------
    float dB (inf for identical images).
    """
    e = mse(a, b, mask)
    return float("inf") if e == 0 else float(10.0 * np.log10(data_range ** 2 / e))


def ssim(a, b, mask=None, *, data_range=1.0, win_size=7):
    """Mean structural similarity over the masked pixels (``skimage.metrics.structural_similarity``).

    The SSIM map is computed on the whole image (Gaussian-free 7x7 windows, channels averaged) and
    averaged over the mask.

    Returns
    -------
    float in [-1, 1].
    """
    # scikit-image (with scipy.ndimage: ~0.1 s CPU to import) only here: the dense fit's PSNR and the
    # transfer's seam and speckle checks do not need it
    from skimage.metrics import structural_similarity

    a, b, m = _images(a, b, mask)
    kw = dict(data_range=data_range, win_size=win_size, full=True)
    if a.ndim == 3:
        kw["channel_axis"] = 2
    _, smap = structural_similarity(a, b, **kw)
    if smap.ndim == 3:
        smap = smap.mean(axis=2)
    return float(np.mean(smap[m]))


#: Speckle threshold (sRGB units, 0..1): a pixel is an outlier when a channel differs from the
#: median of its 3x3 neighbourhood by more than this. 0.1 (~26/255) is about 5x the noise of a
#: typical JPEG photo's skin (sigma 0.01-0.02), so skin texture stays below it, while a
#: single-pixel seam dot (a background or shadow pixel among skin) lies far above it.
SPECKLE_THRESHOLD = 0.1


def outlier_pixels(image, *, threshold=SPECKLE_THRESHOLD):
    """Pixels that differ from the median of their 3x3 neighbourhood by more than ``threshold``.

    Parameters
    ----------
    image : (H, W[, C]) float in [0, 1] (sRGB).
    threshold : float, in image units (any channel).

    Returns
    -------
    (H, W) bool.
    """
    import cv2
    a = np.asarray(image, np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3:
        raise InvalidInputError(f"expected an (H, W[, C]) image, got shape {a.shape}")
    out = np.zeros(a.shape[:2], bool)
    for c in range(a.shape[2]):
        ch = np.ascontiguousarray(a[..., c])
        out |= np.abs(ch - cv2.medianBlur(ch, 3)) > threshold
    return out


def speckle_count(output, reference, mask=None, *, threshold=SPECKLE_THRESHOLD, reach_px=1,
                  source_xy=None):
    """Isolated outlier pixels the output has and the reference does not (dots added by a render).

    A pixel counts when :func:`outlier_pixels` marks it in ``output`` and no pixel within
    ``reach_px`` in ``reference`` (so the photo's own fine detail -- hair, catch lights, a thin
    line moved by up to a pixel -- is not counted), at most one of its 8
    neighbours is marked in ``output`` too (a dot or a pair: speckle, not the thin line of an
    edge that moved, such as a spectacle frame's), and it lies within ``mask``. With
    ``source_xy`` (a warp's source point of each output pixel) a reference outlier within
    ``reach_px`` of the pixel's source point excuses it as well: the photo's own dot carried
    there by the warp (a freckle, a letter on a collar) is not one the render added.

    Parameters
    ----------
    output, reference : (H, W, 3) float sRGB [0, 1], same shape.
    mask : (H, W) bool or None (all pixels): where to count.
    threshold : see :data:`SPECKLE_THRESHOLD`.
    reach_px : int, how far (px, square neighbourhood) a reference outlier excuses one.
    source_xy : (H, W, 2) float px (x, y) in ``reference``, where each output pixel comes from
        (NaN: from nowhere, only the same place excuses), or None.

    Returns
    -------
    int, number of pixels.

    Examples
    --------
    >>> import numpy as np
    >>> ref = np.full((9, 9, 3), 0.5, np.float32); out = ref.copy(); out[4, 4] = 1.0
    >>> speckle_count(out, ref), speckle_count(ref, ref)
    (1, 0)
    """
    import cv2
    a, b, m = _images(output, reference, mask)
    oa = outlier_pixels(a, threshold=threshold)
    n = cv2.filter2D(oa.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT)
    isolated = oa & (n <= 2)  # itself plus at most one neighbour
    ob = outlier_pixels(b, threshold=threshold).astype(np.uint8)
    if reach_px > 0:
        ob = cv2.dilate(ob, np.ones((2 * int(reach_px) + 1,) * 2, np.uint8))
    excused = ob > 0
    if source_xy is not None:
        q = np.asarray(source_xy, np.float32)
        if q.shape != a.shape[:2] + (2,):
            raise InvalidInputError(f"source_xy must be (H, W, 2) = {a.shape[:2] + (2,)}, got {q.shape}")
        ok = np.isfinite(q).all(-1)
        qx = np.where(ok, q[..., 0], -1.0).astype(np.float32)
        qy = np.where(ok, q[..., 1], -1.0).astype(np.float32)
        at_q = cv2.remap(ob, qx, qy, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        excused |= ok & (at_q > 0)
    return int(np.count_nonzero(isolated & ~excused & m))


def _grad_mag(img):
    import cv2
    g = np.asarray(img, np.float32)
    if g.ndim == 3:
        g = g.mean(-1)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return np.hypot(gx, gy)


def seam_score(output, photo, mask, *, band_px=3):
    """Gradient energy along a mask's boundary, output relative to the photo (1 = no added seam).

    The band holds the pixels within ``band_px`` of the boundary of ``mask`` (both sides). A seam
    adds gradient there: the score is ``mean |grad output| / mean |grad photo|`` over the band
    (gray, Sobel). Near 1: no seam; a hard paste of a differently lit face gives clearly more.

    Parameters
    ----------
    output, photo : (H, W[, C]) float images of the same shape.
    mask : (H, W) bool, the region whose boundary is tested (non-empty).
    band_px : int, half-width of the band (px).

    Returns
    -------
    float, unitless.
    """
    import cv2
    a, b, m = _images(output, photo, mask)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band_px + 1, 2 * band_px + 1))
    mu = m.astype(np.uint8)
    band = (cv2.dilate(mu, k) > 0) & ~(cv2.erode(mu, k) > 0)
    go, gp = _grad_mag(a), _grad_mag(b)
    return float(go[band].mean() / max(float(gp[band].mean()), 1e-6))
