"""Landmark accuracy: normalised mean error (NME)."""
from __future__ import annotations

import numpy as np

from ..core.errors import InvalidInputError
from .scheme import OUTER_EYE_CORNERS


def _pair(pred, true):
    p = np.asarray(getattr(pred, "points", pred), dtype=np.float64)
    t = np.asarray(getattr(true, "points", true), dtype=np.float64)
    if p.shape != t.shape or p.ndim not in (2, 3) or p.shape[-2:] != (68, 2):
        raise InvalidInputError(f"expected two landmark sets of the same shape (68, 2) or (n, 68, 2), "
                                f"got {p.shape} and {t.shape}")
    return p, t


def interocular_distance(points):
    """Outer-eye-corner distance ``||p[36] - p[45]||`` (pixels); (68, 2) -> float, (n, 68, 2) -> (n,)."""
    p = np.asarray(getattr(points, "points", points), dtype=np.float64)
    i, j = OUTER_EYE_CORNERS
    return np.linalg.norm(p[..., i, :] - p[..., j, :], axis=-1)


def point_errors(pred, true):
    """Per-point distance divided by the outer-eye-corner distance of ``true``.

    Parameters
    ----------
    pred, true : (68, 2) or (n, 68, 2) arrays (or :class:`LandmarkResult`), pixels

    Returns
    -------
    errors : (68,) or (n, 68), unitless (fraction of the outer interocular distance)
    """
    p, t = _pair(pred, true)
    d = interocular_distance(t)
    if np.any(~np.isfinite(d)) or np.any(d <= 0):
        raise InvalidInputError("the reference landmarks have coincident outer eye corners (points 36 and 45)")
    return np.linalg.norm(p - t, axis=-1) / np.asarray(d)[..., None]


def nme(pred, true):
    """Normalised mean error: mean point distance / outer-eye-corner distance (points 36, 45) of ``true``.

    The 300-W "inter-ocular" normalisation. Unitless; 0.05 means the points are off by 5 % of the
    distance between the outer eye corners on average.

    Parameters
    ----------
    pred, true : (68, 2) or (n, 68, 2) arrays (or :class:`LandmarkResult`), pixels

    Returns
    -------
    float, or (n,) array for batches

    Examples
    --------
    >>> import numpy as np
    >>> t = np.zeros((68, 2)); t[45, 0] = 100.0
    >>> round(float(nme(t + [3.0, 4.0], t)), 6)
    0.05
    """
    e = point_errors(pred, true).mean(axis=-1)
    return float(e) if np.ndim(e) == 0 else e
