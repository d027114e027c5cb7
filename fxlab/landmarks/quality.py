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


def match_face(boxes, reference, *, min_iou=0.2):
    """Which detected face box belongs to a set of reference landmarks (e.g. a human annotation).

    A box matches when it contains the centre of the reference points' bounding box and overlaps
    that bounding box (intersection over union) by more than ``min_iou``; of several, the best
    overlapping one is taken.

    Parameters
    ----------
    boxes : (n, 4) array
        Face boxes ``(x0, y0, x1, y1)`` (edges, pixels), e.g. ``LandmarkResult.faces``.
    reference : (68, 2) array or LandmarkResult
        The landmarks to match, pixels.
    min_iou : float
        Smallest accepted overlap (the 68-point hull and a detector box of the same face overlap
        by 0.4-0.7; boxes of other faces by ~0).

    Returns
    -------
    int or None
        Index into ``boxes``; ``None`` when no box matches.
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    t = np.asarray(getattr(reference, "points", reference), dtype=np.float64)
    lo, hi = t.min(0), t.max(0)
    cx, cy = (lo + hi) / 2
    area_t = (hi[0] - lo[0]) * (hi[1] - lo[1])
    best, best_iou = None, float(min_iou)
    for k, (x0, y0, x1, y1) in enumerate(b):
        if not (x0 <= cx <= x1 and y0 <= cy <= y1):
            continue
        inter = max(0.0, min(x1, hi[0]) - max(x0, lo[0])) * max(0.0, min(y1, hi[1]) - max(y0, lo[1]))
        iou = inter / ((x1 - x0) * (y1 - y0) + area_t - inter)
        if iou > best_iou:
            best, best_iou = k, iou
    return best
