"""Landmark accuracy: which detected face a reference belongs to; the NME lives in :mod:`fxlab.metrics`."""
from __future__ import annotations

import numpy as np

from ..metrics.landmarks import OUTER_EYE_CORNERS, interocular_distance, nme, point_errors

__all__ = ["OUTER_EYE_CORNERS", "interocular_distance", "match_face", "nme", "point_errors"]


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
