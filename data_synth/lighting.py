"""Spherical-harmonic lighting as a Mitsuba environment map (camera frame = world frame).

fxlab's lighting ``L`` (9, 3) gives the Lambertian shading ``s(n) = sh_basis(n) @ L`` of a surface
with unit normal ``n`` in the camera frame (:mod:`fxlab.render.sh`). A distant environment with
radiance ``R(w) = sh_basis(w) @ radiance_coefficients(L)`` gives exactly that shading to a
diffuse BRDF ``albedo / pi`` wherever the whole hemisphere is unoccluded. We bake ``R`` into the
latitude-longitude bitmap of Mitsuba's ``envmap`` emitter.

Mitsuba's envmap maps a local direction ``d`` to texture coordinates
``u = atan2(d_x, -d_z) / (2 pi)``, ``v = acos(d_y) / pi`` (``y`` is the map's pole); it appends a
periodic column and samples column ``j`` of a ``W``-wide map at ``u = (j + 1/2) / W`` and row ``i``
of an ``H``-high map at ``v = i / (H - 1)`` (poles included), with bilinear interpolation. We leave
``to_world`` at the identity, so local = world = fxlab's camera frame, and evaluate ``R`` at
exactly those texel directions. The residual is the bilinear interpolation error of a smooth
quadratic, well under 0.1 % at the default 128 x 65 texels (``tests/test_synth_render.py``
checks a white sphere against :func:`fxlab.render.sh.shade`).
"""
from __future__ import annotations

import numpy as np

from fxlab.render.sh import radiance, shade
from fxlab.camera import Camera
from fxlab.render.mitsuba_setup import init_mitsuba

#: Default envmap size (width; the height is width / 2 + 1).
ENVMAP_WIDTH = 128


def envmap_directions(width=ENVMAP_WIDTH, height=None):
    """Unit directions (H, W, 3) of the texels of a Mitsuba lat-long envmap, in its local frame.

    Parameters
    ----------
    width : int, texels around the equator (>= 4).
    height : int or None, texels from pole to pole (default ``width // 2 + 1``).
    """
    height = width // 2 + 1 if height is None else int(height)
    phi = 2.0 * np.pi * (np.arange(width) + 0.5) / width
    theta = np.pi * np.arange(height) / (height - 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    return np.stack([np.sin(ph) * np.sin(th), np.cos(th), -np.cos(ph) * np.sin(th)], axis=-1)


def sh_envmap(sh_coeffs, width=ENVMAP_WIDTH):
    """Radiance bitmap (H, W, 3) float32, linear RGB, of SH shading coefficients ``sh_coeffs`` (9, 3).

    Negative radiance (impossible light) is clipped to 0; :func:`fxlab.render.sh.random_lighting`
    never produces it.
    """
    d = envmap_directions(width)
    r = radiance(sh_coeffs, d.reshape(-1, 3)).reshape(d.shape)
    return np.ascontiguousarray(np.clip(r, 0.0, None), dtype=np.float32)


def key_lobe(key, sh_coeffs, width=ENVMAP_WIDTH):
    """Radiance bitmap (H, W, 3) of a sampled key light: a Gaussian lobe on the sphere.

    ``key`` has ``direction`` (3,) (towards the light, camera frame), ``radius_rad`` (the lobe's
    angular sigma), ``ratio`` and ``colour`` (3,). The lobe's peak is set so that a surface facing
    it receives ``ratio`` times the mean SH shading of a surface facing the camera,
    ``shade_key = 2 I sigma^2`` (the small-lobe integral of ``I exp((cos t - 1) / sigma^2) cos t``
    over the sphere, divided by pi), i.e. a key-to-fill ratio.
    """
    d = envmap_directions(width)
    k = np.asarray(key["direction"], np.float64)
    k = k / np.linalg.norm(k)
    s = float(key["radius_rad"])
    fill = float(np.mean(shade(np.array([[0.0, 0.0, -1.0]]), np.asarray(sh_coeffs).reshape(9, 3))))
    peak = key["ratio"] * fill / (2.0 * s * s)
    lobe = np.exp((d @ k - 1.0) / (s * s))
    return (lobe[..., None] * peak * np.asarray(key["colour"], np.float64)).astype(np.float32)


def ground_factor(ground, width=ENVMAP_WIDTH):
    """Per-texel factor (H, W) float32 of a ground below the horizon, for the envmap's texels.

    Light arriving from below (camera-frame directions with ``d_y > 0``: the camera stands upright)
    comes off a floor or the ground, which reflects only the fraction ``ground["reflectance"]`` of
    what the sky and the room send. The factor is 1 above the horizon and that fraction below,
    with a smooth step ``ground["horizon_deg"]`` wide (a soft, distant horizon).
    """
    d = envmap_directions(width)
    w = np.sin(np.radians(float(ground["horizon_deg"])) / 2)
    t = np.clip((d[..., 1] + w) / (2 * w), 0, 1)
    below = t * t * (3 - 2 * t)
    return (1.0 - (1.0 - float(ground["reflectance"])) * below).astype(np.float32)


def envmap_emitter(sh_coeffs, width=ENVMAP_WIDTH, *, key=None, ambient_scale=1.0, ground=None):
    """A Mitsuba scene-dict entry (``{'type': 'envmap', 'bitmap': ...}``) for SH lighting (9, 3).

    ``key`` (see :func:`key_lobe`) adds a bright, soft key light to the environment (an HDR look
    with soft shadows); ``ambient_scale`` scales the SH part; ``ground`` (see :func:`ground_factor`)
    darkens the SH part below the horizon. Needs an initialised Mitsuba variant
    (:func:`fxlab.render.mitsuba_setup.init_mitsuba`).
    """
    import mitsuba as mi
    bmp = sh_envmap(sh_coeffs, width)
    if ground is not None:
        bmp = bmp * ground_factor(ground, width)[..., None]
    if key is not None:
        bmp = np.ascontiguousarray(bmp * float(ambient_scale) + key_lobe(key, sh_coeffs, width), dtype=np.float32)
    return {"type": "envmap", "bitmap": mi.Bitmap(bmp), "scale": 1.0}


def render_sphere(sh_coeffs, size=96, spp=64, *, albedo=1.0, fov_deg=30.0, variant=None, seed=0):
    """A diffuse sphere lit by the baked envmap, rendered by Mitsuba, beside fxlab's analytic shading.

    The sphere (radius 70 mm, 300 mm in front of the camera) fills most of the view; the analytic
    image is ``albedo * sh.shade(n, L)`` at pixel centres with the sphere's camera-frame normals.

    Returns
    -------
    mitsuba_linear : (size, size, 3) float32 linear RGB (0 outside the sphere).
    analytic_linear : (size, size, 3) float32 linear RGB (0 outside).
    mask : (size, size) bool, pixel centres on the sphere.
    """
    init_mitsuba(variant)
    import mitsuba as mi
    cam = Camera.from_fov(fov_deg, size, size, t=(0, 0, 0))
    centre, radius = np.array([0.0, 0.0, 300.0]), 70.0
    sensor = {"type": "perspective", "fov": cam.fov_deg, "fov_axis": "x",
              "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, -1, 0]),
              "film": {"type": "hdrfilm", "width": size, "height": size, "pixel_format": "rgba",
                       "rfilter": {"type": "box"}},
              "sampler": {"type": "independent", "sample_count": int(spp)}}
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 2, "hide_emitters": True},
                          "sensor": sensor, "sky": envmap_emitter(sh_coeffs),
                          "ball": {"type": "sphere", "center": centre.tolist(), "radius": radius,
                                   "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [albedo] * 3}}}})
    img = np.array(mi.render(scene, seed=seed), dtype=np.float32)[..., :3]
    ys, xs = np.mgrid[0:size, 0:size]
    d = np.stack([(xs - cam.cx) / cam.focal_px, (ys - cam.cy) / cam.focal_px, np.ones(xs.shape)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ centre
    disc = b ** 2 - (centre @ centre - radius ** 2)
    mask = disc > 0
    t = b - np.sqrt(np.maximum(disc, 0))
    n = (d * t[..., None] - centre) / radius
    ref = np.zeros_like(img)
    ref[mask] = albedo * shade(n[mask], sh_coeffs)
    return img, ref, mask
