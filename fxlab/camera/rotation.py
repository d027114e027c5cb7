"""Rotations: axis-angle (Rodrigues) vectors, their exact derivative, and head-pose angles.

All angles inside rotation vectors are in radians; the yaw/pitch/roll helpers take and return
degrees.
"""
from __future__ import annotations

import numpy as np


def _kernels():
    # the compiled camera maths; imported on first use so that ``import fxlab`` does not load numba
    from . import kernels

    return kernels


def skew(v):
    """Cross-product matrices: ``skew(v) @ w == np.cross(v, w)``.

    Parameters
    ----------
    v : (3,) or (N, 3) array.

    Returns
    -------
    (3, 3) or (N, 3, 3) array ``[v]_x``.
    """
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros(v.shape[:-1] + (3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def _rvec(rvec):
    return np.ascontiguousarray(np.asarray(rvec, dtype=np.float64).reshape(3))


def rodrigues(rvec):
    """Rotation matrix (3, 3) of an axis-angle vector ``rvec`` (3,), angle = ``|rvec|`` in radians.

    ``R = I + sin(th)/th [v]_x + (1 - cos th)/th^2 [v]_x^2`` (the second-order series below
    ``th = 1e-8``); computed by :func:`fxlab.camera.kernels.rodrigues_with_jacobian`.

    Examples
    --------
    >>> import numpy as np
    >>> R = rodrigues([0, np.pi / 2, 0])
    >>> np.round(R @ [0, 0, 1], 6)
    array([1., 0., 0.])
    """
    return _kernels().rodrigues_with_jacobian(_rvec(rvec))[0]


def rodrigues_jacobian(rvec):
    """Exact derivatives of :func:`rodrigues`: array (3, 3, 3) with ``[i] = dR / d rvec_i``.

    Uses Gallego & Yezzi (2015), "A compact formula for the derivative of a 3-D rotation in
    exponential coordinates": ``dR/dv_i = (v_i [v]_x + [v x (I - R) e_i]_x) R / |v|^2``, with the
    limit ``[e_i]_x`` at ``v = 0`` (:func:`fxlab.camera.kernels.rodrigues_with_jacobian`).
    """
    return _kernels().rodrigues_with_jacobian(_rvec(rvec))[1]


def rodrigues_with_jacobian(rvec):
    """``(rodrigues(rvec), rodrigues_jacobian(rvec))`` in one call: (3, 3) and (3, 3, 3)."""
    return _kernels().rodrigues_with_jacobian(_rvec(rvec))


def rotation_to_rvec(R):
    """Axis-angle vector (3,) of a rotation matrix (3, 3) (inverse of :func:`rodrigues`).

    The angle comes from ``atan2(|w| / 2, (tr R - 1) / 2)`` (accurate at every angle); beyond
    pi/2 the axis comes from the symmetric part ``(R + R^T) / 2 = cos th I + (1 - cos th) a a^T``,
    which stays well conditioned up to and at pi (where ``+a`` and ``-a`` are the same rotation).
    """
    R = np.asarray(R, dtype=np.float64)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = 0.5 * np.linalg.norm(w)          # sin th
    c = 0.5 * (np.trace(R) - 1.0)        # cos th
    th = np.arctan2(s, c)
    if th < 1e-6:
        return 0.5 * w                   # sin th ~ th: error O(th^3)
    if th < np.pi / 2:
        return w * (th / (2.0 * s))
    S = 0.5 * (R + R.T)
    A = (S - c * np.eye(3)) / (1.0 - c)  # a a^T
    k = int(np.argmax(np.diag(A)))
    axis = A[:, k] / np.sqrt(max(A[k, k], 1e-300))
    axis /= np.linalg.norm(axis)
    if w @ axis < 0:
        axis = -axis
    return axis * th


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_to_matrix(yaw=0.0, pitch=0.0, roll=0.0):
    """Head rotation ``Ry(yaw) @ Rx(pitch) @ Rz(roll)`` (3, 3) in the model frame; angles in degrees.

    Model frame: x to the subject's left, y up, z towards the viewer. Positive yaw turns the nose
    towards the subject's left (image right for a frontal camera), positive pitch tilts the nose
    down, positive roll turns the top of the head towards the subject's right (image left).
    """
    y, p, r = np.radians([yaw, pitch, roll])
    return _ry(y) @ _rx(p) @ _rz(r)


def euler_to_rvec(yaw=0.0, pitch=0.0, roll=0.0):
    """Axis-angle vector (3,) of :func:`euler_to_matrix` (angles in degrees)."""
    return rotation_to_rvec(euler_to_matrix(yaw, pitch, roll))


def matrix_to_euler(R):
    """(yaw, pitch, roll) in degrees of a head rotation ``R = Ry(yaw) Rx(pitch) Rz(roll)``."""
    R = np.asarray(R, dtype=np.float64)
    pitch = np.arcsin(np.clip(-R[1, 2], -1.0, 1.0))
    yaw = np.arctan2(R[0, 2], R[2, 2])
    roll = np.arctan2(R[1, 0], R[1, 1])
    return tuple(float(a) for a in np.degrees([yaw, pitch, roll]))


def rotation_angle_between(R1, R2):
    """Angle in degrees of the rotation ``R1^T R2`` (the geodesic distance between rotations)."""
    R = np.asarray(R1).T @ np.asarray(R2)
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
