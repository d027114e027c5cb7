"""Worked solutions of the course exercises, written as a student would (NumPy, from the formulas).

Kept apart from the notebooks: the notebook tests fill each exercise cell with
``from fxlab.course.solutions import <name> as my_<name>`` and assert that every check passes.
The checks compare these with fxlab's own implementation, never with this file.
"""
from __future__ import annotations

import numpy as np

from ..landmarks.scheme import MIRROR

# the real SH constants: 1/(2 sqrt(pi)), sqrt(3/(4 pi)), sqrt(15/(4 pi)), sqrt(5/(16 pi)), sqrt(15/(16 pi))
_C = (0.5 / np.sqrt(np.pi), np.sqrt(3 / (4 * np.pi)), np.sqrt(15 / (4 * np.pi)), np.sqrt(5 / (16 * np.pi)),
      np.sqrt(15 / (16 * np.pi)))


def model_geometry(mean, E_id, E_exp, alpha, beta):
    """01: vertices = mean + E_id alpha + E_exp beta, the basis rows vertex-major (x0, y0, z0, x1, ...)."""
    return mean + (E_id @ alpha + E_exp @ beta).reshape(-1, 3)


def named_expression(names, weights):
    """01: a beta vector with the named blendshape weights, zeros elsewhere; unknown names raise."""
    beta = np.zeros(len(names))
    for name, w in weights.items():
        beta[names.index(name)] = w      # list.index raises ValueError for an unknown name
    return beta


def sh_basis(normals):
    """02: the 9 real SH basis functions at unit normals (x, y, z)."""
    x, y, z = normals[:, 0], normals[:, 1], normals[:, 2]
    c0, c1, c2, c3, c4 = _C
    return np.stack([np.full_like(x, c0), c1 * y, c1 * z, c1 * x, c2 * x * y, c2 * y * z,
                     c3 * (3 * z ** 2 - 1), c2 * x * z, c4 * (x ** 2 - y ** 2)], axis=1)


def focal_from_fov(fov_deg, width):
    """02: f = (W/2) / tan(fov/2), in pixels."""
    return 0.5 * width / np.tan(np.radians(fov_deg) / 2)


def nme(pred, true):
    """03: mean point distance / true outer-eye-corner distance (points 36 and 45)."""
    return np.linalg.norm(pred - true, axis=1).mean() / np.linalg.norm(true[36] - true[45])


def mirror_landmarks(points, width):
    """03: landmarks of ``image[:, ::-1]`` back in ``image``: x -> W - 1 - x, then renumber."""
    out = points.astype(float).copy()
    out[:, 0] = width - 1 - out[:, 0]
    return out[MIRROR]


def projection_jacobian(camera, points_cam):
    """04: d(u, v)/d(X, Y, Z) of u = f X/Z + cx, v = f Y/Z + cy, shape (N, 2, 3)."""
    X, Y, Z = points_cam.T
    f = camera.focal_px
    J = np.zeros((len(points_cam), 2, 3))
    J[:, 0, 0] = f / Z
    J[:, 0, 2] = -f * X / Z ** 2
    J[:, 1, 1] = f / Z
    J[:, 1, 2] = -f * Y / Z ** 2
    return J


def gauss_newton_step(camera, X0, B, landmarks, c, lam):
    """04: delta = -(J^T J + lam I)^-1 (J^T r + lam c) for E(c) = |Pi(X0 + B c) - f|^2 + lam |c|^2."""
    X = X0 + B @ c                                   # (N, 3) model points
    jac = camera.jacobians(X)
    r = (jac["uv"] - landmarks).ravel()              # (2N,) residuals, px
    J = (jac["d_points"] @ B).reshape(2 * len(X), -1)  # (2N, P): chain rule through X = X0 + B c
    H = J.T @ J + lam * np.eye(len(c))
    return -np.linalg.solve(H, J.T @ r + lam * c)


def sh_lighting(albedo, normals, colours, w_light):
    """05: per channel, (D^T D + w k I) L_c = D^T c_c with D = albedo_c * Y(n)."""
    Y = sh_basis(normals)
    k = len(Y)
    L = np.zeros((9, 3))
    for ch in range(3):
        D = Y * albedo[:, ch:ch + 1]
        L[:, ch] = np.linalg.solve(D.T @ D + w_light * k * np.eye(9), D.T @ colours[:, ch])
    return L


def bilinear_sample(image, points_xy):
    """05: bilinear interpolation, pixel (row i, col j) at (x=j, y=i)."""
    H, W = image.shape[:2]
    x, y = points_xy[:, 0], points_xy[:, 1]
    x0 = np.minimum(np.floor(x).astype(int), W - 2) if W > 1 else np.zeros(len(x), int)
    y0 = np.minimum(np.floor(y).astype(int), H - 2) if H > 1 else np.zeros(len(y), int)
    x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    top = image[y0, x0] * (1 - fx) + image[y0, x1] * fx
    bottom = image[y1, x0] * (1 - fx) + image[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def backward_warp(image, map_xy):
    """06: out[i, j] = image(map_xy[i, j]), sampled bilinearly."""
    h, w = map_xy.shape[:2]
    return bilinear_sample(image, map_xy.reshape(-1, 2)).reshape(h, w, -1)


def shading_ratio(colour_lin, normals_old, normals_new, sh_coeffs, lo, hi):
    """06: colour x clip(s(n_new) / s(n_old), lo, hi), s(n) = Y(n) L, in linear RGB."""
    s_old = sh_basis(normals_old) @ sh_coeffs
    s_new = sh_basis(normals_new) @ sh_coeffs
    return colour_lin * np.clip(s_new / s_old, lo, hi)


def alpha_blend(photo, face, weight):
    """06: w face + (1 - w) photo, per pixel."""
    w = weight[..., None]
    return w * face + (1 - w) * photo


def masked_psnr(a, b, mask):
    """07: 10 log10(1 / MSE) over the masked pixels (all channels)."""
    return 10 * np.log10(1.0 / np.mean((a - b)[mask] ** 2))


def relative_expression_error(E_exp, beta_pred, beta_true):
    """07: |E (b_pred - b_true)|_F / |E b_true|_F."""
    E = E_exp.astype(np.float64)
    return np.linalg.norm(E @ (beta_pred - beta_true)) / np.linalg.norm(E @ beta_true)
