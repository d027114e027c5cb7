"""The change of lighting on the moved surface: a shading ratio from the fitted SH light.

A Lambertian surface point of albedo ``rho`` under the low-order (9-term SH) light ``L`` has the
linear colour ``rho * s(n)``; the photo shows it with the old normal, the output must show it with
the new one. So the warped photo colour is multiplied by

    r = (Y(s(n_new)) + eps) / (Y(s(n_old)) + eps),   clamped to [lo, hi],

per vertex and interpolated per pixel, on skin only (eyeballs are rigid, the mouth interior has
its own shading in :mod:`fxlab.transfer.interior`). ``Y`` is the luminance, so a coloured light
does not tint the skin.
"""
from __future__ import annotations

import numpy as np

from ..render.sh import ambient, shade

#: Rec. 709 luminance weights of linear RGB.
LUMA = np.array([0.2126, 0.7152, 0.0722])
#: ``eps`` of the ratio as a fraction of the median old shading: near grazing normals both
#: shadings are small and their ratio is noise; 0.25 keeps a fold at most ~4x darker than it would
#: be with no floor, which the clamp bounds anyway.
RATIO_FLOOR = 0.25
#: Default clamp of the ratio: a fitted 9-term SH light is only a low-order guess of the real light,
#: so a change of more than 1.5x (or 1/1.5) is not trusted.
RATIO_RANGE = (1 / 1.5, 1.5)


def frontal_lighting(level=1.0, directional=0.35, above=0.0):
    """Generic white SH lighting (9, 3), camera frame: ambient plus lights from the camera and above.

    Used for the shading ratio when a fit has no lighting, and for the shaded-mesh figures.

    Parameters
    ----------
    level : float, the ambient shading (unitless, 1 = the albedo unchanged).
    directional : float, the shading the light from the camera adds on a normal facing the camera.
    above : float, the shading a light from above (image up, -y) adds on a normal facing up.

    Returns
    -------
    (9, 3) float64 SH coefficients.
    """
    L = ambient(level)
    # Y10 ~ z and Y1-1 ~ y: lights towards -z (from the camera) and towards -y (from above)
    L[2] = -directional / 0.488602511902920
    L[1] = -above / 0.488602511902920
    return L


def shading_ratio(normals_old, normals_new, lighting, *, apply=None, ratio_range=RATIO_RANGE,
                  floor=RATIO_FLOOR, shaded_new=None):
    """Per-vertex grey shading ratio ``r`` (see the module docstring).

    Parameters
    ----------
    normals_old, normals_new : (N, 3) unit camera-frame normals.
    lighting : (9, 3) SH coefficients (camera frame).
    apply : (N,) bool, vertices that get the ratio (others 1), default all.
    ratio_range : (lo, hi) with ``0 < lo <= 1 <= hi``.
    floor : ``eps`` as a fraction of the median old luminance shading.
    shaded_new : (N, 3) ``shade(normals_new, lighting)`` if the caller has it already (optional).

    Returns
    -------
    (N,) float64, unitless.
    """
    yo = np.maximum(shade(normals_old, lighting) @ LUMA, 0.0)
    yn = np.maximum((shade(normals_new, lighting) if shaded_new is None else shaded_new) @ LUMA, 0.0)
    sel = np.ones(len(yo), bool) if apply is None else np.asarray(apply, bool)
    eps = floor * max(float(np.median(yo[sel])) if sel.any() else 1.0, 1e-3)
    r = np.clip((yn + eps) / (yo + eps), ratio_range[0], ratio_range[1])
    r[~sel] = 1.0
    return r


#: Clamp of :func:`light_ratio`: beyond a factor 5 either way the fits' lights, not the scene,
#: are off (more than any exposure difference between the development photos).
LIGHT_RATIO_RANGE = (0.2, 5.0)


def light_ratio(normals_target, light_target, normals_source, light_source, *, floor=RATIO_FLOOR,
                shaded_target=None):
    """Per-vertex grey ratio (N,) of the target's to the source's SH shading of the same vertex.

    A surface point of albedo ``rho`` shows as ``rho s_S(n_S)`` in the source photo and must show
    as ``rho s_T(n_T)`` in the output: what the source shows of it (its mouth interior) is
    multiplied by ``(Y(s_T(n_T)) + eps) / (Y(s_S(n_S)) + eps)``. The fitted lights carry each
    photo's exposure, so the ratio takes the interior to the target's brightness without using
    either person's skin; luminance only (``Y``), because with the albedo pinned to the model's
    the lights' colours also hold the two people's skin tones, which must not tint the teeth.
    ``eps``: ``floor`` times the median source luminance shading (near-grazing normals); clamped
    to :data:`LIGHT_RATIO_RANGE`.

    Parameters
    ----------
    normals_target, normals_source : (N, 3) unit normals, each in its own camera frame.
    light_target, light_source : (9, 3) SH coefficients (each photo's camera frame).
    shaded_target : (N, 3) ``shade(normals_target, light_target)`` if the caller has it already
        (optional).

    Returns
    -------
    (N,) float64, unitless.
    """
    st = shade(normals_target, light_target) if shaded_target is None else shaded_target
    yt = np.maximum(st @ LUMA, 0.0)
    ys = np.maximum(shade(normals_source, light_source) @ LUMA, 0.0)
    eps = floor * max(float(np.median(ys)), 1e-3)
    return np.clip((yt + eps) / (ys + eps), *LIGHT_RATIO_RANGE)


#: Depth (mm) of the oral cavity behind the lips' opening that sets how fast light gets in: an
#: opening this wide lets in half the light of a wide open mouth. About the distance from the lips
#: to the back of the front teeth and tongue tip (~1 cm).
APERTURE_MM = 10.0


def aperture_light(gap_mm):
    """Fraction of the outside light that reaches the mouth interior through a lip gap.

    ``A(g) = g / (g + APERTURE_MM)``: 0 for closed lips, 1/2 at :data:`APERTURE_MM`, towards 1
    for a wide open mouth. The ratio of ``A`` for two openings is the change of the interior's
    shading when the mouth opens or closes (the local SH model ignores this occlusion).

    Parameters
    ----------
    gap_mm : float or array, the inner-lip gap (mm, >= 0).

    Returns
    -------
    float or array in [0, 1).
    """
    g = np.maximum(np.asarray(gap_mm, np.float64), 0.0)
    return g / (g + APERTURE_MM)
