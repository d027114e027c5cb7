"""Rendering: CPU rasteriser (numba), OpenGL backend, image sampling (and SH shading, Mitsuba set-up).

The public names below are loaded lazily, on first use, so ``import fxlab.render`` (or of one of its
sub-modules) stays cheap and does not pull in numba or moderngl.

- :func:`rasterize` -> :class:`Raster` (per-pixel triangle id, perspective-correct barycentrics,
  depth), backends ``"numba"`` (default), ``"opengl"``, ``"python"``
- :func:`vertex_visibility`: front-facing, in-image and unoccluded vertices; :func:`occlusion_tolerance`,
  the one depth-tolerance rule of every occlusion test
- :func:`visibility`, :func:`sample_vertices`, :func:`camera_normals`, :func:`render_colours`: what the
  camera sees of a fitted model (:mod:`fxlab.render.visibility`)
- :func:`ambient_occlusion`: sky visibility per vertex (:mod:`fxlab.render.occlusion`)
- :func:`render_attributes`: per-vertex values (colours...) to an image
- :func:`warmup`: compile the numba kernels ahead of timed work
- :func:`sample_bilinear`, :func:`image_gradients`: image sampling with the pixel-centre convention
- :class:`RenderBackendError`: a backend (OpenGL/EGL) is not available
"""
from __future__ import annotations

from ..core.lazy import lazy_exports

_EXPORTS = {
    "Raster": "raster",
    "rasterize": "raster",
    "rasterize_reference": "raster",
    "render_attributes": "raster",
    "vertex_visibility": "raster",
    "warmup": "raster",
    "MAX_INCIDENCE_DEG": "raster",
    "occlusion_tolerance": "raster",
    "visibility": "visibility",
    "sample_vertices": "visibility",
    "camera_normals": "visibility",
    "render_colours": "visibility",
    "ambient_occlusion": "occlusion",
    "RenderBackendError": "raster_gl",
    "gl_available": "raster_gl",
    "sample_bilinear": "sampling",
    "image_gradients": "sampling",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
