"""Image sampling with fxlab's pixel convention (pixel (row i, col j) has its centre at (x=j, y=i)).

Used by the dense fit to read the photo's colour at every visible projected vertex (the seed's
equation 6) and at pixel level for the photometric term. NumPy only (cheap to import).
"""
from __future__ import annotations

import numpy as np

from fxlab.core.errors import InvalidInputError


def _check_image(image):
    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.shape[0] < 1 or img.shape[1] < 1:
        raise InvalidInputError(
            f"image must have shape (H, W) or (H, W, C) with H, W >= 1; got {img.shape}.")
    if not (np.issubdtype(img.dtype, np.floating) or np.issubdtype(img.dtype, np.integer)
            or img.dtype == np.bool_):
        raise InvalidInputError(f"image must be numeric; got dtype {img.dtype}.")
    return img


def sample_bilinear(image, points_xy):
    """Bilinearly interpolate an image at sub-pixel points.

    Pixel (row ``i``, col ``j``) is the sample at image point ``(x=j, y=i)``, so an integer point
    returns that pixel's value exactly and ``(x, y) = (j + 0.5, i)`` is the mean of two neighbours.

    Border handling: a point is **valid** when it is finite and lies within the pixel centres'
    hull, ``0 <= x <= W - 1`` and ``0 <= y <= H - 1`` (all four neighbours exist; no
    extrapolation). Points outside it but finite get the value at the nearest point of that hull
    (clamp to edge), so the values stay usable for display; non-finite points get 0. Use
    ``valid`` to keep only genuine samples.

    Parameters
    ----------
    image : array_like, (H, W, C) or (H, W)
        Float images are interpolated in their own precision (float32 stays float32); integer
        images are converted to float32 without rescaling.
    points_xy : array_like, (N, 2) float
        Image points ``(x, y)`` in pixels (x right, y down).

    Returns
    -------
    values : ndarray, (N, C) (or (N,) for an (H, W) image)
    valid : ndarray, (N,) bool

    Examples
    --------
    >>> import numpy as np
    >>> img = np.arange(12, dtype=np.float32).reshape(3, 4, 1)   # value = 4 * row + col
    >>> v, ok = sample_bilinear(img, [[1.0, 2.0], [1.25, 0.5], [3.5, 0.0]])
    >>> v[:, 0].tolist(), ok.tolist()
    ([9.0, 3.25, 3.0], [True, True, False])
    """
    img = _check_image(image)
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InvalidInputError(f"points_xy must have shape (N, 2) as (x, y); got {pts.shape}.")
    squeeze = img.ndim == 2
    if squeeze:
        img = img[:, :, None]
    H, W, C = img.shape
    dtype = img.dtype if np.issubdtype(img.dtype, np.floating) else np.float32
    x = pts[:, 0]
    y = pts[:, 1]
    finite = np.isfinite(x) & np.isfinite(y)
    valid = finite & (x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)
    xc = np.clip(np.where(finite, x, 0.0), 0.0, W - 1.0)
    yc = np.clip(np.where(finite, y, 0.0), 0.0, H - 1.0)
    # left/top neighbour; the last column/row uses the pair (W-2, W-1) with weight 1 on W-1
    x0 = np.minimum(np.floor(xc).astype(np.intp), max(W - 2, 0))
    y0 = np.minimum(np.floor(yc).astype(np.intp), max(H - 2, 0))
    x1 = np.minimum(x0 + 1, W - 1)
    y1 = np.minimum(y0 + 1, H - 1)
    fx = (xc - x0).astype(dtype)[:, None]
    fy = (yc - y0).astype(dtype)[:, None]
    flat = img.reshape(H * W, C)
    if flat.dtype != dtype:
        flat = flat.astype(dtype)
    top = flat[y0 * W + x0] * (1 - fx) + flat[y0 * W + x1] * fx
    bot = flat[y1 * W + x0] * (1 - fx) + flat[y1 * W + x1] * fx
    values = top * (1 - fy) + bot * fy
    values[~finite] = 0
    return (values[:, 0] if squeeze else values), valid


def image_gradients(image):
    """Image derivatives along x (columns) and y (rows), per pixel, by central differences.

    ``gx[i, j] = (I[i, j+1] - I[i, j-1]) / 2`` inside, one-sided differences on the border, in
    image units per pixel. Sample them with :func:`sample_bilinear` at the same points as the
    image to get the smooth gradient that Gauss-Newton photometric terms need (the derivative of
    the bilinear interpolant itself jumps at every pixel centre).

    Parameters
    ----------
    image : array_like, (H, W, C) or (H, W)

    Returns
    -------
    gx, gy : ndarray, same shape as ``image``, float32 (or float64 for float64 input)

    Examples
    --------
    >>> import numpy as np
    >>> img = np.add.outer(3.0 * np.arange(4), 2.0 * np.arange(5))   # 3 per row, 2 per column
    >>> gx, gy = image_gradients(img)
    >>> float(gx.min()), float(gx.max()), float(gy.min()), float(gy.max())
    (2.0, 2.0, 3.0, 3.0)
    """
    img = _check_image(image)
    dtype = np.float64 if img.dtype == np.float64 else np.float32
    img = img.astype(dtype, copy=False)
    grads = []
    for axis in (1, 0):
        if img.shape[axis] < 2:
            grads.append(np.zeros_like(img))
        else:
            grads.append(np.gradient(img, axis=axis).astype(dtype, copy=False))
    return grads[0], grads[1]
