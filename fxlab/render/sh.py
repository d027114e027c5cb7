"""Spherical-harmonic lighting (bands 0-2, 9 coefficients per colour channel), as in Face2Face.

Lighting lives in the **camera frame** (x right, y down, z forward). A surface point with unit
normal ``n`` and linear albedo ``a`` has linear colour ``a * s(n)`` with the shading

    s(n) = sh_basis(n) @ L,        L : (9, 3)

The same lighting as a distant environment (for a path tracer such as Mitsuba) has radiance
``R(w) = sh_basis(w) @ (pi * L / A_l)`` with the clamped-cosine band factors
``A = (pi, 2 pi / 3, pi / 4)`` (Ramamoorthi & Hanrahan 2001): a Lambertian BRDF ``a / pi`` lit by
``R`` then reflects exactly ``a * s(n)`` where nothing occludes the sky.
"""
from __future__ import annotations

import numpy as np

#: Band of each of the 9 coefficients.
SH_BAND = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2])
#: Clamped-cosine convolution factor per band.
BAND_FACTOR = np.array([np.pi, 2.0 * np.pi / 3.0, np.pi / 4.0])
_C0, _C1, _C2, _C3, _C4 = 0.282094791773878, 0.488602511902920, 1.092548430592079, 0.315391565252520, 0.546274215296040


def sh_basis(normals):
    """Real SH basis functions (N, 9) at unit directions ``normals`` (N, 3).

    Order: ``Y00, Y1-1 (y), Y10 (z), Y11 (x), Y2-2 (xy), Y2-1 (yz), Y20 (3z^2-1), Y21 (xz), Y22 (x^2-y^2)``.
    """
    n = np.asarray(normals, dtype=np.float64)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    return np.stack([np.full_like(x, _C0), _C1 * y, _C1 * z, _C1 * x, _C2 * x * y, _C2 * y * z,
                     _C3 * (3.0 * z * z - 1.0), _C2 * x * z, _C4 * (x * x - y * y)], axis=-1)


def sh_basis_jacobian(normals):
    """Derivatives (N, 9, 3) of :func:`sh_basis` with respect to the (unnormalised) components of ``n``."""
    n = np.asarray(normals, dtype=np.float64)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    J = np.zeros(n.shape[:-1] + (9, 3))
    J[..., 1, 1] = _C1
    J[..., 2, 2] = _C1
    J[..., 3, 0] = _C1
    J[..., 4, 0], J[..., 4, 1] = _C2 * y, _C2 * x
    J[..., 5, 1], J[..., 5, 2] = _C2 * z, _C2 * y
    J[..., 6, 2] = _C3 * 6.0 * z
    J[..., 7, 0], J[..., 7, 2] = _C2 * z, _C2 * x
    J[..., 8, 0], J[..., 8, 1] = 2.0 * _C4 * x, -2.0 * _C4 * y
    return J


def shade(normals, sh_coeffs):
    """Linear shading (N, 3) = ``sh_basis(normals) @ sh_coeffs`` for ``sh_coeffs`` of shape (9, 3)."""
    return sh_basis(normals) @ np.asarray(sh_coeffs, dtype=np.float64).reshape(9, 3)


def ambient(intensity=1.0):
    """SH coefficients (9, 3) of uniform white light giving shading ``intensity`` everywhere."""
    L = np.zeros((9, 3))
    L[0] = intensity / _C0
    return L


def radiance_coefficients(sh_coeffs):
    """Environment radiance SH coefficients (9, 3) equivalent to shading coefficients ``sh_coeffs``."""
    L = np.asarray(sh_coeffs, dtype=np.float64).reshape(9, 3)
    return np.pi * L / BAND_FACTOR[SH_BAND][:, None]


def radiance(sh_coeffs, directions):
    """Environment radiance (N, 3) in directions (N, 3) (camera frame) for shading coefficients."""
    return sh_basis(directions) @ radiance_coefficients(sh_coeffs)


def random_lighting(rng, *, ambient_level=(0.8, 1.2), directional=(0.2, 0.6), colour_jitter=0.08,
                    second_order=0.08):
    """Plausible random SH lighting (9, 3) with radiance >= 0 everywhere (checked on a dense sphere).

    Parameters
    ----------
    rng : numpy.random.Generator (explicit seed).
    ambient_level : range of the mean shading of a surface facing the light.
    directional : range of the first-order (directional) strength relative to the ambient term.
    colour_jitter : relative per-channel variation of the light colour.
    second_order : scale of the band-2 terms relative to the ambient term.
    """
    for _ in range(100):
        base = rng.uniform(*ambient_level)
        colour = 1.0 + rng.uniform(-colour_jitter, colour_jitter, 3)
        d = rng.normal(size=3)
        d[2] = -abs(d[2])  # light comes from the camera side (towards -z in the camera frame)
        d /= np.linalg.norm(d)
        L = np.zeros((9, 3))
        L[0] = base / _C0 * colour
        strength = rng.uniform(*directional) * base / _C1
        L[1], L[2], L[3] = strength * d[1] * colour, strength * d[2] * colour, strength * d[0] * colour
        L[4:] = rng.normal(scale=second_order * base / _C2, size=(5, 1)) * colour
        if np.all(radiance(L, _sphere()) >= 0.0):
            return L
    return ambient(base)


_SPHERE = None


def _sphere(n=2000):
    global _SPHERE
    if _SPHERE is None:
        i = np.arange(n) + 0.5
        phi = np.arccos(1 - 2 * i / n)
        th = np.pi * (1 + 5 ** 0.5) * i
        _SPHERE = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)
    return _SPHERE
