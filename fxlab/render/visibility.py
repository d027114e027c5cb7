"""What the camera sees of a fitted model: the occlusion tolerance rule, visible vertices, occlusion-safe
image samples, camera-frame normals, and per-vertex colours drawn with the mesh.

The one rule for "is this surface point hidden?" (:func:`occlusion_tolerance`): a point at depth ``z``
counts as unoccluded at a pixel whose z-buffer depth ``d`` satisfies ``z <= d + tol``, with

    tol = max(min_mm, reach_px * tan(max_incidence) * z / f)

the depth change over ``reach_px`` pixels of a surface seen at ``max_incidence`` degrees
(normal to line of sight) at distance ``z`` with focal length ``f`` px. Real occlusions (the nose
over a cheek) have depth gaps of centimetres, far above it.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.images import linear_to_srgb, srgb_to_linear
from ..model.morphable import render_triangles, skin_vertex_ids, vertex_normals
from .raster import occlusion_tolerance, rasterize, vertex_visibility
from .sampling import sample_bilinear

#: bilinear samples read four pixels up to sqrt(2) px away; ``tan = 2 sqrt 2`` (70.5 degrees) gives
#: ``4 z / f``, and at least 2 mm: the tolerance of :func:`sample_vertices`
SAMPLE_REACH_PX = math.sqrt(2.0)
SAMPLE_INCIDENCE_DEG = math.degrees(math.atan(2.0 * math.sqrt(2.0)))
SAMPLE_MIN_MM = 2.0

#: Samples brighter than this (sRGB, any channel) are treated as clipped and not used.
SATURATION = 0.995


def camera_normals(model, vertices, camera):
    """Unit vertex normals (N, 3) of ``vertices`` (model frame, mm) rotated into the camera frame."""
    return camera.normals_to_camera(vertex_normals(vertices, model.triangles))


def visibility(model, vertices, camera, *, min_cos=0.0, normals=None):
    """Visible vertices of a fitted mesh and the raster that decided it.

    Parameters
    ----------
    model : MorphableModel
    vertices : (N, 3) float, model frame, mm.
    camera : fxlab.camera.Camera
    min_cos : float
        Also require ``cos(angle between normal and line of sight) > min_cos`` (0: front-facing).
    normals : (N, 3) float or None
        The model-frame unit vertex normals of ``vertices`` on ``model.triangles``
        (:func:`~fxlab.model.morphable.vertex_normals`), when the caller has them already; None
        computes them.

    Returns
    -------
    visible : (N,) bool
    raster : fxlab.render.Raster of the drawn triangles (:func:`~fxlab.model.morphable.render_triangles`);
        its ``triangle_id`` indexes ``model.triangles[render_triangles(model)]``.
    vertices_cam : (N, 3) float64 camera-frame vertices, mm.
    normals_cam : (N, 3) float64 camera-frame unit normals.
    """
    V = np.asarray(vertices, np.float64)
    Vc = camera.to_camera(V)
    tri = model.triangles[render_triangles(model)]
    r = rasterize(Vc, tri, camera=camera)
    n_c = camera_normals(model, V, camera) if normals is None else camera.normals_to_camera(normals)
    vis = vertex_visibility(Vc, tri, r)
    view = Vc / np.linalg.norm(Vc, axis=1, keepdims=True)
    vis &= -np.sum(n_c * view, axis=1) > min_cos
    return vis, r, Vc, n_c


def sample_vertices(image_linear, camera, vertices, ids, raster=None, *, depth_tolerance_mm=None):
    """Bilinear samples (k, 3) of a linear image at projected vertices ``ids`` and their validity (k,).

    With a ``raster`` of the same mesh, a sample is also invalid when any of the four pixels it
    interpolates shows something other than the vertex's own surface: background, or a depth
    further than :func:`occlusion_tolerance` (``reach_px = sqrt(2)``, 70.5 degrees, at least 2 mm: ``max(2,
    4 z / f)``) from the vertex's depth. Such samples mix colours across silhouettes and
    occlusions. Samples at or above :data:`SATURATION` (clipped highlights) are invalid as well.

    Parameters
    ----------
    image_linear : (H, W, 3) linear RGB; camera : Camera; vertices : (N, 3) mm model frame;
    ids : (k,) vertex ids; raster : Raster of the mesh or None;
    depth_tolerance_mm : float or None, a fixed tolerance (mm) instead of the rule.

    Returns
    -------
    values (k, 3), ok (k,) bool.
    """
    P = np.asarray(vertices, np.float64)[ids]
    uv = camera.project(P)
    vals, ok = sample_bilinear(image_linear, uv)
    ok &= np.all(vals < srgb_to_linear(SATURATION), axis=1)
    if raster is not None:
        z = camera.to_camera(P)[:, 2]
        tol = (occlusion_tolerance(z, camera.focal_px, reach_px=SAMPLE_REACH_PX, max_incidence_deg=SAMPLE_INCIDENCE_DEG,
                               min_mm=SAMPLE_MIN_MM) if depth_tolerance_mm is None else depth_tolerance_mm)
        H, W = raster.depth.shape
        x0 = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, W - 1)
        y0 = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, H - 1)
        for dy in (0, 1):
            for dx in (0, 1):
                d = raster.depth[np.minimum(y0 + dy, H - 1), np.minimum(x0 + dx, W - 1)]
                ok &= np.abs(d - z) < tol
    return vals, ok


def render_colours(model, vertices, camera, colours_linear, *, background=None, srgb=True):
    """Render per-vertex linear colours with the fitted mesh (Gouraud, perspective-correct).

    Parameters
    ----------
    model, vertices (N, 3) mm, camera : the fitted mesh.
    colours_linear : (N, 3) linear RGB per vertex.
    background : None or (H, W, 3) image (sRGB if ``srgb`` else linear) to draw over.
    srgb : bool, return sRGB-encoded values (default) or linear.

    Returns
    -------
    image : (H, W, 3) float32; mask : (H, W) bool pixels covered by the mesh.
    """
    Vc = camera.to_camera(vertices)
    tri = model.triangles[render_triangles(model)]
    r = rasterize(Vc, tri, camera=camera)
    img = r.interpolate(np.asarray(colours_linear, np.float64))
    if srgb:
        img = linear_to_srgb(img)
    img = img.astype(np.float32)
    if background is not None:
        bg = np.asarray(background, np.float32)
        img = np.where(r.mask[..., None], img, bg)
    return img, r.mask


def skin_mask(model, raster):
    """(H, W) bool: pixels of a raster (of :func:`~fxlab.model.morphable.render_triangles`) that show
    skin triangles (all three corners in :func:`~fxlab.model.morphable.skin_vertex_ids`)."""
    skin = np.zeros(model.n_vertices, bool)
    skin[skin_vertex_ids(model)] = True
    tri_ok = np.all(skin[model.triangles[render_triangles(model)]], axis=1)
    m = raster.triangle_id >= 0
    out = np.zeros(raster.triangle_id.shape, bool)
    out[m] = tri_ok[raster.triangle_id[m]]
    return out
