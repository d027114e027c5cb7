"""Synthetic transfer pairs rendered with fxlab's own rasteriser, with ground truth.

A quick stand-in for the Mitsuba data of :mod:`data_synth` when testing and teaching the
transfer: the face is rendered as ``linear_to_srgb(albedo * (1 + texture(uv)) * s(n))`` with
per-pixel (UV-space) skin texture so that a warp has real detail to move, over a textured
background, with 2x2 supersampling. A pair is a *target* (its own identity, pose, lighting and a
mild expression), a *source* (another person with a strong expression) and the *ground truth*:
the target rendered with the source's expression.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera
from ..core.images import linear_to_srgb
from ..data.synthetic import background_image, strong_expression, uv_texture
from ..model.morphable import vertex_normals
from ..render.raster import rasterize
from ..render.sampling import sample_bilinear
from ..render.sh import random_lighting, shade
from .params import FaceParams
from .mesh import render_mesh


def render_face(model, params, *, background=None, texture=None, supersample=2, backend="numba"):
    """Render a face photo from known parameters with fxlab's rasteriser.

    Parameters
    ----------
    model : MorphableModel
    params : FaceParams (camera, alpha, beta, gamma, sh_coeffs; lighting defaults to ambient 1).
    background : (H, W, 3) sRGB image or None (mid grey).
    texture : (S, S) float relative albedo modulation in UV space (None: no texture).
    supersample : int, samples per pixel along each axis (anti-aliasing).

    Returns
    -------
    image : (H, W, 3) float32 sRGB in [0, 1]
    coverage : (H, W) float32 in [0, 1], fraction of each pixel covered by the face.
    """
    p = FaceParams.from_fit(params, model)
    cam = p.camera
    W, H = cam.width, cam.height
    s = int(supersample)
    cs = cam.scaled(s) if s > 1 else cam
    mesh = render_mesh(model)
    F = mesh.triangles
    V = cs.to_camera(model.geometry(p.alpha, p.beta))
    r = rasterize(V, F, camera=cs, backend=backend)
    alb = model.albedo(p.gamma) if model.albedo_mean is not None else np.full((model.n_vertices, 3), 0.5)
    L = p.sh_coeffs if p.sh_coeffs is not None else np.eye(9, 3)[:, :1].repeat(3, 1) / 0.282094791773878
    sh = np.maximum(shade(vertex_normals(V, F), L), 0)
    col = r.interpolate((alb * sh).astype(np.float32))
    if texture is not None and model.uv is not None and model.triangle_uv is not None:
        # per-pixel uv from the triangle's own uv corners (seams stay sharp)
        rows, cols, tid, bary = r.pixels()
        uvc = model.uv[model.triangle_uv[mesh.triangle_ids[tid]]]  # (M, 3, 2)
        uv = (bary[:, :, None] * uvc).sum(1)
        S = texture.shape[0]
        pts = np.stack([np.mod(uv[:, 0], 1.0) * (S - 1), np.mod(1 - uv[:, 1], 1.0) * (S - 1)], 1)
        tx = sample_bilinear(texture.astype(np.float32), pts)[0]
        col[rows, cols] *= (1.0 + tx)[:, None]
    face = linear_to_srgb(col).astype(np.float32)
    m = r.mask.astype(np.float32)
    bg = np.full((cs.height, cs.width, 3), 0.5, np.float32) if background is None else \
        cv2.resize(np.asarray(background, np.float32), (cs.width, cs.height), interpolation=cv2.INTER_LINEAR)
    img = face * m[..., None] + bg * (1 - m[..., None])
    if s > 1:
        img = cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA)
        m = cv2.resize(m, (W, H), interpolation=cv2.INTER_AREA)
        if background is not None:  # keep the background exact where no face is
            img = np.where(m[..., None] > 0, img, np.asarray(background, np.float32))
    return np.clip(img, 0, 1).astype(np.float32), m


@dataclass
class SyntheticPair:
    """A synthetic transfer problem with its answer.

    Attributes
    ----------
    target, source, truth : (H, W, 3) float32 sRGB images (``truth``: the target wearing the
        source's expression, same background).
    target_params, source_params, truth_params : FaceParams (ground-truth parameters).
    background : (H, W, 3) the target's background.
    seed : int
    """

    target: np.ndarray
    source: np.ndarray
    truth: np.ndarray
    target_params: FaceParams
    source_params: FaceParams
    truth_params: FaceParams
    background: np.ndarray
    seed: int


def synthetic_pair(model, seed=0, *, width=512, height=512, target_yaw=None, distance=None,
                   source_beta=None, target_beta=None, texture_strength=0.25):
    """A target, a source and the ground truth, rendered from random known parameters.

    Parameters
    ----------
    model : MorphableModel (with albedo; ICT blendshapes for the default expressions).
    seed : int, everything is drawn from ``numpy.random.default_rng(seed)``.
    width, height : image size (px).
    target_yaw : head yaw of the target (degrees); default uniform in [-20, 20].
    distance : camera distance (mm); default so that the face spans ~60 % of the image height.
    source_beta, target_beta : (M,) expressions; defaults :func:`strong_expression` and a faint
        random expression.

    Returns
    -------
    SyntheticPair
    """
    rng = np.random.default_rng(seed)
    K = model.n_identity
    yaw_t = rng.uniform(-20, 20) if target_yaw is None else float(target_yaw)
    d = 900.0 if distance is None else float(distance)
    cam_t = Camera.from_pose(yaw_t, rng.uniform(-8, 8), rng.uniform(-5, 5), distance=d, fov_deg=25.0,
                             width=width, height=height, offset=tuple(rng.uniform(-10, 10, 2)))
    cam_s = Camera.from_pose(rng.uniform(-15, 15), rng.uniform(-8, 8), rng.uniform(-5, 5), distance=d,
                             fov_deg=25.0, width=width, height=height)
    a_t = np.clip(rng.normal(size=K), -2.5, 2.5) * 0.8
    a_s = np.clip(rng.normal(size=K), -2.5, 2.5) * 0.8
    g_t = rng.normal(size=model.n_albedo) * 0.6 if model.n_albedo else None
    g_s = rng.normal(size=model.n_albedo) * 0.6 if model.n_albedo else None
    L_t, L_s = random_lighting(rng), random_lighting(rng)
    if target_beta is None:
        target_beta = np.zeros(model.n_expression)
        target_beta[rng.choice(model.n_expression, 3, replace=False)] = rng.uniform(0, 0.15, 3)
    if source_beta is None:
        source_beta = strong_expression(model, rng)
    tex_t = uv_texture(seed * 2 + 1, strength=texture_strength)
    tex_s = uv_texture(seed * 2 + 2, strength=texture_strength)
    bg_t = background_image(width, height, seed * 2 + 1)
    bg_s = background_image(width, height, seed * 2 + 2)
    pt = FaceParams(cam_t, a_t, np.asarray(target_beta, float), g_t, L_t)
    ps = FaceParams(cam_s, a_s, np.asarray(source_beta, float), g_s, L_s)
    pg = pt.with_beta(ps.beta)
    target, _ = render_face(model, pt, background=bg_t, texture=tex_t)
    source, _ = render_face(model, ps, background=bg_s, texture=tex_s)
    truth, _ = render_face(model, pg, background=bg_t, texture=tex_t)
    return SyntheticPair(target, source, truth, pt, ps, pg, bg_t, int(seed))
