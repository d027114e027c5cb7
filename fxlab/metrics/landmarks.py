"""Landmark and pose errors."""
from __future__ import annotations

import numpy as np

from ..camera.rotation import rotation_angle_between
from ..core.errors import InvalidInputError

#: outer eye corners (iBUG 0-based) that normalise the NME
OUTER_EYE_CORNERS = (36, 45)


def _pair(a, b):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise InvalidInputError(f"expected two (N, 2) point arrays of the same shape, got {a.shape} and {b.shape}")
    return a, b


def landmark_errors(pred, true):
    """Per-point distances (N,) in pixels between predicted and true landmarks (N, 2)."""
    a, b = _pair(pred, true)
    return np.linalg.norm(a - b, axis=1)


def landmark_rmse(pred, true, *, mask=None):
    """Root mean square point distance in pixels (over the points in ``mask``, default all).

    Examples
    --------
    >>> landmark_rmse([[0.0, 0.0], [3.0, 4.0]], [[0.0, 0.0], [0.0, 0.0]])
    3.5355339059327378
    """
    e = landmark_errors(pred, true)
    if mask is not None:
        e = e[np.asarray(mask)]
    return float(np.sqrt(np.mean(e * e)))


def _points(x):
    """Landmark coordinates of an array or of anything with ``.points`` (e.g. a LandmarkResult)."""
    return np.asarray(getattr(x, "points", x), dtype=np.float64)


def interocular_distance(points, *, corners=OUTER_EYE_CORNERS):
    """Distance between the outer eye corners ``||p[36] - p[45]||`` in pixels.

    Parameters
    ----------
    points : (N, 2) or (n, N, 2) array, or LandmarkResult
        Landmarks in pixels (iBUG 68 order for the default ``corners``).
    corners : pair of int
        The two point indices whose distance is taken.

    Returns
    -------
    float for one set, (n,) array for a batch, pixels.
    """
    p = _points(points)
    d = np.linalg.norm(p[..., corners[0], :] - p[..., corners[1], :], axis=-1)
    return float(d) if np.ndim(d) == 0 else d


def point_errors(pred, true, *, corners=OUTER_EYE_CORNERS):
    """Per-point distance divided by the outer-eye-corner distance of ``true``.

    Parameters
    ----------
    pred, true : (N, 2) or (n, N, 2) arrays (or LandmarkResult), pixels
        Same shape; ``N`` covers the ``corners`` indices (68 iBUG points by default).
    corners : pair of int
        The two landmark indices whose true distance normalises (default 36, 45).

    Returns
    -------
    (N,) or (n, N) array, dimensionless (fraction of the outer interocular distance).
    """
    a, b = _points(pred), _points(true)
    if a.shape != b.shape or a.ndim not in (2, 3) or a.shape[-1] != 2 or a.shape[-2] <= max(corners):
        raise InvalidInputError(f"expected two landmark sets of the same shape (N, 2) or (n, N, 2) with "
                                f"N > {max(corners)} (68 iBUG points), got {a.shape} and {b.shape}")
    d = np.asarray(interocular_distance(b, corners=corners))
    if np.any(~np.isfinite(d)) or np.any(d <= 0):
        raise InvalidInputError(f"the reference landmarks have coincident outer eye corners (points "
                                f"{corners[0]} and {corners[1]}); NME is undefined")
    return np.linalg.norm(a - b, axis=-1) / d[..., None]


def nme(pred, true, *, corners=OUTER_EYE_CORNERS):
    """Normalised mean error: mean point distance divided by the true outer-eye-corner distance.

    The 300-W "inter-ocular" normalisation: 0.05 means the points are off by 5 % of the distance
    between the outer eye corners on average.

    Parameters
    ----------
    pred, true : (68, 2) or (n, 68, 2) arrays (or LandmarkResult), pixels.
    corners : the two landmark indices whose true distance normalises (default 36, 45).

    Returns
    -------
    float, or (n,) array for a batch; dimensionless (multiply by 100 for percent).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.zeros((68, 2)); t[45, 0] = 100.0
    >>> round(float(nme(t + [3.0, 4.0], t)), 6)
    0.05
    """
    e = point_errors(pred, true, corners=corners).mean(axis=-1)
    return float(e) if np.ndim(e) == 0 else e


def pose_error_deg(R_pred, R_true):
    """Geodesic angle in degrees between two rotations (3, 3), e.g. ``fit.camera.R`` and the truth."""
    return rotation_angle_between(np.asarray(R_pred), np.asarray(R_true))


def camera_errors(cam_pred, cam_true):
    """Pose (deg), yaw/pitch/roll (deg), translation (mm), focal (relative) and fov (deg) errors.

    Returns
    -------
    dict with ``pose_deg``, ``yaw_deg``, ``pitch_deg``, ``roll_deg`` (signed, predicted minus true),
    ``t_mm`` (Euclidean), ``focal_rel`` (``f_pred / f_true - 1``), ``fov_deg`` (signed).
    """
    a, b = np.array(cam_pred.pose_angles()), np.array(cam_true.pose_angles())
    return {"pose_deg": pose_error_deg(cam_pred.R, cam_true.R), "yaw_deg": float(a[0] - b[0]),
            "pitch_deg": float(a[1] - b[1]), "roll_deg": float(a[2] - b[2]),
            "t_mm": float(np.linalg.norm(cam_pred.t - cam_true.t)),
            "focal_rel": float(cam_pred.focal_px / cam_true.focal_px - 1.0),
            "fov_deg": float(cam_pred.fov_deg - cam_true.fov_deg)}
