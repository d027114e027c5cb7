"""The camera maths in compiled form: Rodrigues with its derivative, and the pinhole projection
with its Jacobians, one point at a time.

These are the only implementations of the two formulas. The NumPy-facing API calls them
(:func:`fxlab.camera.rodrigues`, :func:`fxlab.camera.rodrigues_jacobian`,
:meth:`fxlab.camera.Camera.jacobians`), and compiled fitting kernels call :func:`camera_rotation`
and :func:`project_point` inside their own loops (``fxlab.fitting.sparse``). They are compiled by
:func:`fxlab.core.numba_cache.compile_kernels`: ahead of time into fxlab's kernel library when
it is built (no numba import at run time), by numba's JIT otherwise. ``fxlab.camera`` imports
this module on first use. Small matrix products are written out: numba's ``@`` calls SciPy's BLAS,
which the ahead-of-time library would have to import (0.3 s).

Formulas (``docs/conventions.md``): ``R = FLIP @ rodrigues(rvec)``, ``X_cam = R X + t``,
``u = f X_cam / Z_cam + cx``, ``v = f Y_cam / Z_cam + cy``; Rodrigues' derivative after Gallego &
Yezzi (2015), ``dR/dv_i = (v_i [v]_x + [v x (I - R) e_i]_x) R / |v|^2``, with the limit
``[e_i]_x`` at ``v = 0``.
"""
from __future__ import annotations

import numpy as np

from ..core.numba_cache import compile_kernels


def _matmul3(A, B):
    """``A @ B`` of two (3, 3) arrays."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


def _rodrigues_with_jacobian(v):
    """Head rotation ``R (3, 3) = rodrigues(v)`` and ``dR (3, 3, 3)``, ``dR[i] = dR / dv_i``.

    Parameters
    ----------
    v : (3,) float64 axis-angle vector, radians.
    """
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 0] = -v[2], v[1], v[2]
    K[1, 2], K[2, 0], K[2, 1] = -v[0], -v[1], v[0]
    K2 = matmul3(K, K)
    R = np.eye(3)
    dR = np.zeros((3, 3, 3))
    if th2 < 1e-16:  # |v| < 1e-8: the second-order series, and the derivative's limit [e_i]_x
        R += K + 0.5 * K2
        for i in range(3):
            a, b = (i + 1) % 3, (i + 2) % 3
            dR[i, b, a] = 1.0
            dR[i, a, b] = -1.0
        return R, dR
    th = np.sqrt(th2)
    R += (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / th2) * K2
    I_R = np.eye(3) - R
    for i in range(3):
        # c = v x (I - R) e_i
        c0 = v[1] * I_R[2, i] - v[2] * I_R[1, i]
        c1 = v[2] * I_R[0, i] - v[0] * I_R[2, i]
        c2 = v[0] * I_R[1, i] - v[1] * I_R[0, i]
        S = v[i] * K
        S[0, 1] -= c2
        S[0, 2] += c1
        S[1, 2] -= c0
        S[1, 0] += c2
        S[2, 0] -= c1
        S[2, 1] += c0
        dR[i] = matmul3(S, R) / th2
    return R, dR


def _camera_rotation(rvec):
    """Model-to-camera rotation ``R = FLIP @ rodrigues(rvec)`` (3, 3) and ``dR[i] = dR / d rvec_i``
    (3, 3, 3), ``FLIP = diag(1, -1, -1)``."""
    Rh, dRh = rodrigues_with_jacobian(rvec)
    R = Rh.copy()
    dR = dRh.copy()
    for a in (1, 2):
        R[a] = -Rh[a]
        dR[:, a] = -dRh[:, a]
    return R, dR


def _project_point(R, dR, t, f, cx, cy, x0, x1, x2, uv, d_t, d_rvec, d_points):
    """Project one model point and write its Jacobians into the given (small) arrays.

    Parameters
    ----------
    R, dR : from :func:`camera_rotation`; t : (3,) mm; f, cx, cy : px; x0, x1, x2 : the model
    point (mm). Outputs: ``uv`` (2,) px; ``d_t`` (2, 3) px/mm (= d uv / d X_cam);
    ``d_rvec`` (2, 3) px/rad; ``d_points`` (2, 3) px/mm with respect to the model point.

    Returns
    -------
    (X, Y, Z, xn, yn): the camera-frame point (mm) and the normalised coordinates ``X/Z``, ``Y/Z``
    (= d uv / d f).
    """
    X0 = R[0, 0] * x0 + R[0, 1] * x1 + R[0, 2] * x2 + t[0]
    X1 = R[1, 0] * x0 + R[1, 1] * x1 + R[1, 2] * x2 + t[1]
    X2 = R[2, 0] * x0 + R[2, 1] * x1 + R[2, 2] * x2 + t[2]
    iz = 1.0 / X2
    xn, yn = X0 * iz, X1 * iz
    uv[0] = f * xn + cx
    uv[1] = f * yn + cy
    fz = f * iz
    # d uv / d X_cam = [[fz, 0, -fz xn], [0, fz, -fz yn]]
    d_t[0, 0], d_t[0, 1], d_t[0, 2] = fz, 0.0, -fz * xn
    d_t[1, 0], d_t[1, 1], d_t[1, 2] = 0.0, fz, -fz * yn
    for k in range(3):
        d_points[0, k] = fz * R[0, k] - fz * xn * R[2, k]
        d_points[1, k] = fz * R[1, k] - fz * yn * R[2, k]
    for i in range(3):
        e0 = dR[i, 0, 0] * x0 + dR[i, 0, 1] * x1 + dR[i, 0, 2] * x2
        e1 = dR[i, 1, 0] * x0 + dR[i, 1, 1] * x1 + dR[i, 1, 2] * x2
        e2 = dR[i, 2, 0] * x0 + dR[i, 2, 1] * x1 + dR[i, 2, 2] * x2
        d_rvec[0, i] = fz * e0 - fz * xn * e2
        d_rvec[1, i] = fz * e1 - fz * yn * e2
    return X0, X1, X2, xn, yn


def _project_with_jacobians(rvec, t, f, cx, cy, X):
    """Projection of model points (N, 3) and all its Jacobians (the arrays of
    :meth:`fxlab.camera.Camera.jacobians`).

    Returns
    -------
    uv (N, 2) px, d_rvec (N, 2, 3) px/rad, d_t (N, 2, 3) px/mm, d_focal (N, 2) px/px,
    d_points (N, 2, 3) px/mm, points_cam (N, 3) mm.
    """
    N = X.shape[0]
    R, dR = camera_rotation(rvec)
    uv = np.empty((N, 2))
    d_rvec = np.empty((N, 2, 3))
    d_t = np.empty((N, 2, 3))
    d_focal = np.empty((N, 2))
    d_points = np.empty((N, 2, 3))
    Xc = np.empty((N, 3))
    for n in range(N):
        X0, X1, X2, xn, yn = project_point(R, dR, t, f, cx, cy, X[n, 0], X[n, 1], X[n, 2], uv[n], d_t[n],
                                           d_rvec[n], d_points[n])
        d_focal[n, 0], d_focal[n, 1] = xn, yn
        Xc[n, 0], Xc[n, 1], Xc[n, 2] = X0, X1, X2
    return uv, d_rvec, d_t, d_focal, d_points, Xc


_k = compile_kernels(__name__, {
    "matmul3": (_matmul3, None, {}),
    "rodrigues_with_jacobian": (_rodrigues_with_jacobian, "Tuple((f8[:, ::1], f8[:, :, ::1]))(f8[::1])", {}),
    "camera_rotation": (_camera_rotation, None, {}),
    "project_point": (_project_point, None, {"inline": "always"}),
    "project_with_jacobians": (
        _project_with_jacobians,
        "Tuple((f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, :, ::1], f8[:, ::1]))"
        "(f8[::1], f8[::1], f8, f8, f8, f8[:, ::1])", {}),
})
matmul3 = _k.matmul3
rodrigues_with_jacobian = _k.rodrigues_with_jacobian
camera_rotation = _k.camera_rotation
project_point = _k.project_point
project_with_jacobians = _k.project_with_jacobians
