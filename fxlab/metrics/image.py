"""Image errors over a mask: PSNR and SSIM (for the dense fit and the transfer)."""
from __future__ import annotations

import numpy as np
from skimage.metrics import structural_similarity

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
    a, b, m = _images(a, b, mask)
    kw = dict(data_range=data_range, win_size=win_size, full=True)
    if a.ndim == 3:
        kw["channel_axis"] = 2
    _, smap = structural_similarity(a, b, **kw)
    if smap.ndim == 3:
        smap = smap.mean(axis=2)
    return float(np.mean(smap[m]))
