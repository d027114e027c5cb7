"""Initial cameras for the sparse fit: the seed's fixed guess and a closed-form PnP estimate.

Both return a :class:`fxlab.camera.Camera` whose principal point is the image centre.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..camera import FLIP, Camera, focal_from_fov
from ..camera.rotation import rotation_to_rvec

#: Fields of view (degrees, horizontal) tried by :func:`pnp_camera`.
DEFAULT_FOV_CANDIDATES = (8.0, 12.0, 18.0, 25.0, 35.0, 50.0, 70.0)


def seed_camera(image_size, *, distance_mm=400.0, fov_deg=60.0):
    """The seed's initial camera: frontal head (``rvec = 0``), 40 cm away on the optical axis, 60 deg fov.

    Parameters
    ----------
    image_size : (W, H) pixels.
    distance_mm : float, distance of the model origin from the camera (mm).
    fov_deg : float, horizontal field of view (degrees).

    Returns
    -------
    Camera
    """
    w, h = int(image_size[0]), int(image_size[1])
    return Camera.from_fov(fov_deg, w, h, t=(0.0, 0.0, distance_mm))


def reprojection_rmse(camera, points3d, points2d):
    """RMS distance in pixels between ``camera.project(points3d)`` (N, 3) mm and ``points2d`` (N, 2)."""
    d = camera.project(points3d) - np.asarray(points2d, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def _camera(rv, tv, f, cx, cy, w, h):
    R_cv, _ = cv2.Rodrigues(rv)
    tv = np.asarray(tv, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(tv)) and tv[2] > 0):
        return None
    return Camera(rvec=rotation_to_rvec(FLIP @ R_cv), t=tv, focal_px=f, cx=cx, cy=cy, width=w, height=h)


def _reprojection_rmse_cv(rv, tv, f, cx, cy, P, Q):
    """RMS reprojection error (px) of an OpenCV pose ``(rv, tv)``, or None when the pose puts the
    model origin or any point behind the camera (the same test and value as building the
    :class:`Camera` and calling :func:`reprojection_rmse`, without building it)."""
    tv = np.asarray(tv, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(tv)) and tv[2] > 0):
        return None
    Xc = P @ cv2.Rodrigues(rv)[0].T + tv
    if np.any(Xc[:, 2] <= 0):
        return None
    du = f * Xc[:, 0] / Xc[:, 2] + cx - Q[:, 0]
    dv = f * Xc[:, 1] / Xc[:, 2] + cy - Q[:, 1]
    return float(np.sqrt(np.mean(du * du + dv * dv)))


def _reprojection_rmse_batch(sols, cx, cy, P, Q):
    """:func:`_reprojection_rmse_cv` of every ``(fov, f, K, rv, tv)`` in ``sols`` in one pass."""
    if not sols:
        return []
    Rs = np.stack([cv2.Rodrigues(s[3])[0] for s in sols])
    T = np.stack([np.asarray(s[4], dtype=np.float64).reshape(3) for s in sols])
    f = np.array([s[1] for s in sols])
    Xc = P @ Rs.transpose(0, 2, 1) + T[:, None, :]  # (S, N, 3); einsum took 0.26 ms on 478 points
    z = Xc[:, :, 2]
    good = np.all(np.isfinite(T), axis=1) & (T[:, 2] > 0) & np.all(z > 0, axis=1)
    zs = np.where(z > 0, z, 1.0)
    du = f[:, None] * Xc[:, :, 0] / zs + cx - Q[:, 0]
    dv = f[:, None] * Xc[:, :, 1] / zs + cy - Q[:, 1]
    e = np.sqrt(np.mean(du * du + dv * dv, axis=1))
    return [float(ei) if gi else None for ei, gi in zip(e, good)]


def _solve_pnp(obj, img, K):
    """``(ok, rvec, tvec)`` of SQPnP, or of EPnP where SQPnP refuses the points.

    SQPnP asserts that the image points, in normalised coordinates (pixels / focal length),
    vary by more than a fixed threshold (about 1e-5): a small face seen through a long focal
    length (a 200 px face in a 4000 px photo at an 8 deg field of view) falls below it. The
    pose is still defined there (nearly affine projection), and EPnP, which has no such
    bound, finds it; a pose neither can give is skipped (``ok`` False).
    """
    for flags in (cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_EPNP):
        try:
            return cv2.solvePnP(obj, img, K, None, flags=flags)
        except cv2.error:
            continue
    return False, None, None


def pnp_camera(points3d, points2d, image_size, *, fov_candidates=DEFAULT_FOV_CANDIDATES,
               return_all=False):
    """Closed-form camera from 3D-2D correspondences with a search over the field of view.

    For every candidate field of view, ``cv2.solvePnP`` (SQPnP, a globally optimal closed form;
    EPnP where SQPnP refuses points that subtend too small an angle) gives rotation and
    translation; the candidate with the
    smallest reprojection error wins and is polished by OpenCV's Levenberg-Marquardt.

    Parameters
    ----------
    points3d : (N, 3) model points in mm (e.g. the mean face's landmark vertices), N >= 6.
    points2d : (N, 2) image points in pixels.
    image_size : (W, H) pixels.
    fov_candidates : sequence of horizontal fields of view in degrees.
    return_all : bool, also return a list of ``(fov_deg, rmse_px, Camera)`` for every candidate.

    Returns
    -------
    Camera (and the list when ``return_all``).
    """
    w, h = int(image_size[0]), int(image_size[1])
    obj = np.ascontiguousarray(points3d, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(points2d, dtype=np.float64).reshape(-1, 1, 2)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    P = np.asarray(points3d, dtype=np.float64).reshape(-1, 3)
    Q = np.asarray(points2d, dtype=np.float64).reshape(-1, 2)
    sols = []
    for fov in fov_candidates:
        f = focal_from_fov(fov, w)
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        ok, rv, tv = _solve_pnp(obj, img, K)
        if ok:
            sols.append((fov, f, K, rv, tv))
    errs = _reprojection_rmse_batch(sols, cx, cy, P, Q)
    trials = []
    best = None
    for (fov, f, K, rv, tv), e in zip(sols, errs):
        if e is None:
            continue
        if return_all:
            trials.append((float(fov), e, _camera(rv, tv, f, cx, cy, w, h)))
        if best is None or e < best[1]:
            best = (fov, e, None, K, rv, tv)
    if best is not None:  # polish the winner with OpenCV's Levenberg-Marquardt (pose only)
        fov, e, _, K, rv, tv = best
        best = (fov, e, _camera(rv, tv, K[0, 0], cx, cy, w, h))
        try:
            rv2, tv2 = cv2.solvePnPRefineLM(obj, img, K, None, rv.copy(), tv.copy())
            e2 = _reprojection_rmse_cv(rv2, tv2, K[0, 0], cx, cy, P, Q)
        except cv2.error:
            e2 = None
        if e2 is not None and e2 < e:
            cam2 = _camera(rv2, tv2, K[0, 0], cx, cy, w, h)
            if cam2 is not None:
                best = (fov, e2, cam2)
    if best is None:  # degenerate input: fall back to the seed guess
        best = (60.0, np.inf, seed_camera(image_size))
    return (best[2], trials) if return_all else best[2]
