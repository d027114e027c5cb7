"""Ambient occlusion of a mesh from z-buffers: how much of a uniform sky each vertex sees.

Computed once per model (for its mean shape) and cached; the photometric refinement uses it to
down-weight self-shadowed skin (:func:`fxlab.fitting.photometric.refine`).
"""
from __future__ import annotations

import numpy as np

from ..model.morphable import render_triangles, vertex_normals
from .raster import rasterize, vertex_visibility


def _fibonacci_directions(n):
    """(n, 3) unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0 ** 0.5) * k
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def ambient_occlusion(model, vertices=None, *, n_directions=96, size=320):
    """Cosine-weighted ambient visibility (N,) of every vertex, in [0, 1] (1: nothing occludes it).

    ``ao_i = sum_d vis_i(d) max(n_i . d, 0) / sum_d max(n_i . d, 0)`` over ``n_directions``
    directions ``d`` spread over the sphere, where ``vis_i(d)`` is the z-buffer visibility
    (:func:`fxlab.render.vertex_visibility`) of vertex ``i`` seen from far away along ``d``
    (all drawn triangles, eyeballs and teeth included). It is the fraction of a uniform sky's
    irradiance that reaches the vertex: eye sockets, nostrils, the crease under the nose, mouth
    corners and the jaw's underside score low. Those are where a path-traced (or real) face is
    self-shadowed and lit by interreflection, which the fit's unshadowed SH shading cannot
    express; :func:`fxlab.fitting.photometric.refine` down-weights them. Cached on the model for its
    mean shape.

    Parameters
    ----------
    model : MorphableModel.
    vertices : (N, 3) mm or None, the mesh (default: the model's mean shape, computed once per
        model and cached).
    n_directions : int (default 96), size : int (default 320) px of each z-buffer (about 1 mm per
        pixel for a head).

    Returns
    -------
    (N,) float64 in [0, 1]; vertices no direction reaches (e.g. degenerate normals) get 1.

    Examples
    --------
    >>> ao = ambient_occlusion(model)          # doctest: +SKIP
    >>> ao[skin_vertex_ids(model)].min() < 0.5  # doctest: +SKIP
    """
    cache = model.meta.setdefault("_fxlab_cache", {})
    key = ("ambient_occlusion", int(n_directions), int(size))
    if vertices is None and key in cache:
        return cache[key]
    V = np.asarray(model.mean if vertices is None else vertices, np.float64)
    tri = model.triangles[render_triangles(model)]
    nrm = vertex_normals(V, model.triangles)
    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    radius = float(np.linalg.norm(V - centre, axis=1).max())
    dist = 20.0 * radius                              # nearly orthographic views
    focal = 0.5 * size * dist / (1.05 * radius)
    num = np.zeros(len(V))
    den = np.zeros(len(V))
    for d in _fibonacci_directions(int(n_directions)):
        cos = nrm @ d
        front = cos > 0
        if not front.any():
            continue
        zc = -d                                       # the camera looks back along d
        up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        xc = np.cross(up, zc)
        xc /= np.linalg.norm(xc)
        yc = np.cross(zc, xc)
        R = np.stack([xc, yc, zc])                    # right-handed, so culling keeps its sense
        Vc = (V - centre) @ R.T + np.array([0.0, 0.0, dist])
        c = (size - 1) / 2.0
        r = rasterize(Vc, tri, focal_px=focal, cx=c, cy=c, width=size, height=size)
        vis = vertex_visibility(Vc, tri, r, normals=nrm @ R.T)
        w = np.where(front, cos, 0.0)
        num += w * vis
        den += w
    ao = np.where(den > 0, num / np.maximum(den, 1e-12), 1.0)
    if vertices is None:
        cache[key] = ao
    return ao
