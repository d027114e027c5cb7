"""CPU rasterisation: a z-buffer that records, per pixel, which triangle is seen, where, and how far.

The renderer works on **camera-frame** vertices (x right, y down, z forward, millimetres; see
``docs/conventions.md``) and a pinhole camera ``u = f X/Z + cx``, ``v = f Y/Z + cy``. Pixel
(row ``i``, col ``j``) is sampled at its centre ``(x=j, y=i)``: a pixel is covered by a triangle
when its centre lies inside the triangle's projection (edges included).

For every covered pixel the result (:class:`Raster`) holds

* ``triangle_id`` -- the index of the nearest triangle (-1 where nothing is drawn),
* ``bary`` -- **perspective-correct** barycentric coordinates ``(b0, b1, b2)`` of the 3D point
  ``P = b0 V0 + b1 V1 + b2 V2`` of that triangle that the pixel centre's ray hits,
* ``depth`` -- that point's camera ``z`` in mm (``inf`` where nothing is drawn).

How it works (the teaching version is :func:`rasterize_reference`; the compiled one,
``_raster_kernel``, does the same with less overhead):

1. Project the vertices. ``1/z`` is linear in screen space, so screen-space barycentrics
   ``l_k`` (the normalised *edge functions*) give ``1/z = sum_k l_k / z_k`` and the perspective-correct
   barycentrics ``b_k = (l_k / z_k) * z``.
2. Loop over the triangles; visit only the pixels of the triangle's bounding box (clipped to the
   image); keep a pixel when all three edge functions are >= 0 and it is nearer than what the
   z-buffer holds (ties: the lower triangle index wins).
3. Back faces are skipped when ``cull_backfaces``: a triangle is front-facing when
   ``dot(cross(V1 - V0, V2 - V0), V0) < 0`` (counter-clockwise seen from outside, camera at the
   origin). The test is done in 3D, so it is also valid for triangles that cross the near plane.
4. The near plane ``z = near`` **clips** triangles: parts with ``z < near`` (including vertices
   behind the camera) are cut away, exactly as OpenGL does, and barycentrics stay relative to the
   original triangle.

Backends: ``"numba"`` (default, compiled, cached on disk; see :func:`warmup`), ``"opengl"``
(moderngl on a headless EGL context, :mod:`fxlab.render.raster_gl`) and ``"python"`` (the plain
reference, for tiny meshes and tests).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InvalidInputError
from ..core.numba_cache import compile_kernels
from . import raster_gl

BACKENDS = ("numba", "opengl", "python")
_BACKEND_ALIASES = {"numba": "numba", "opengl": "opengl", "gl": "opengl", "moderngl": "opengl",
                    "python": "python", "reference": "python"}


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------
@dataclass(eq=False)
class Raster:
    """Per-pixel visibility: which triangle covers each pixel centre, where, and at what depth.

    Attributes
    ----------
    triangle_id : ndarray, (H, W) int32
        Index into ``triangles`` of the nearest triangle at each pixel centre; -1 where empty.
    bary : ndarray, (H, W, 3) float32
        Perspective-correct barycentric coordinates of the visible point: the 3D point seen at
        pixel ``(i, j)`` is ``sum_k bary[i, j, k] * vertices_cam[triangles[triangle_id[i, j], k]]``.
        Zero where empty. (The OpenGL backend returns a strided view.)
    depth : ndarray, (H, W) float32
        Camera-frame ``z`` of the visible point, in mm; ``inf`` where empty.
    triangles : ndarray, (T, 3) int64
        The triangles the ids refer to (needed by :meth:`interpolate`).
    focal_px, cx, cy : float
        The pinhole camera used (pixels).
    near : float
        The near-plane distance used (mm).
    backend : str
        Which rasteriser produced it.

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[-50., -50, 500], [50, -50, 500], [-50, 50, 500]])  # facing the camera
    >>> F = np.array([[0, 2, 1]])
    >>> r = rasterize(V, F, focal_px=100, cx=15.5, cy=15.5, width=32, height=32)
    >>> int(r.mask.sum()), float(r.depth[r.mask].max())
    (210, 500.0)
    >>> np.allclose(r.interpolate(V)[r.mask][:, 2], 500)
    True
    """

    triangle_id: np.ndarray
    bary: np.ndarray
    depth: np.ndarray
    triangles: np.ndarray
    focal_px: float = float("nan")
    cx: float = float("nan")
    cy: float = float("nan")
    near: float = 1.0
    backend: str = "numba"
    _mask: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def height(self) -> int:
        """Image height H in pixels."""
        return int(self.triangle_id.shape[0])

    @property
    def width(self) -> int:
        """Image width W in pixels."""
        return int(self.triangle_id.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self.height, self.width

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: pixels covered by some triangle."""
        if self._mask is None:
            self._mask = self.triangle_id >= 0
        return self._mask

    def pixels(self):
        """The covered pixels as flat arrays (row-major order), for per-pixel energy terms.

        Returns
        -------
        rows, cols : ndarray, (M,) int64
            Pixel coordinates; the pixel centre is at image point ``(x=cols, y=rows)``.
        tri_ids : ndarray, (M,) int32
            Triangle seen at each pixel.
        bary : ndarray, (M, 3) float32
            Its perspective-correct barycentric coordinates.
        """
        count = int(np.count_nonzero(self.mask))
        rows = np.empty(count, dtype=np.int64)
        cols = np.empty(count, dtype=np.int64)
        tri_ids = np.empty(count, dtype=np.int32)
        bary = np.empty((count, 3), dtype=np.float32)
        _pixels_kernel(_c(self.triangle_id, np.int32), _c(self.bary, np.float32), rows, cols, tri_ids, bary)
        return rows, cols, tri_ids, bary

    def interpolate(self, vertex_attributes, background=0.0) -> np.ndarray:
        """Interpolate per-vertex attributes to every pixel with the barycentric coordinates.

        Parameters
        ----------
        vertex_attributes : array_like, (N,) or (N, C)
            One value (or C values) per vertex: colours, normals, camera-frame positions...
        background : float or array_like (C,)
            Value of the empty pixels.

        Returns
        -------
        ndarray, (H, W, C) (or (H, W) for a 1-D input)
            float32 for float32 input, float64 otherwise. Interpolating the camera-frame vertex
            positions gives the 3D point seen at each pixel (its z equals ``depth``).
        """
        attrs = np.asarray(vertex_attributes)
        squeeze = attrs.ndim == 1
        if squeeze:
            attrs = attrs[:, None]
        if attrs.ndim != 2:
            raise InvalidInputError(
                f"vertex_attributes must have shape (N,) or (N, C); got {attrs.shape}.")
        n_needed = int(self.triangles.max()) + 1 if self.triangles.size else 0
        if attrs.shape[0] < n_needed:
            raise InvalidInputError(
                f"vertex_attributes has {attrs.shape[0]} rows but the triangles index "
                f"{n_needed} vertices; pass one row per vertex of the rasterised mesh.")
        dtype = np.float32 if attrs.dtype == np.float32 else np.float64
        attrs = np.ascontiguousarray(attrs, dtype=dtype)
        C = attrs.shape[1]
        bg = np.broadcast_to(np.asarray(background, dtype=dtype), (C,)).copy() \
            if np.ndim(background) else np.full(C, background, dtype=dtype)
        if bg.shape != (C,):
            raise InvalidInputError(f"background must be a scalar or have {C} values.")
        out = np.empty(self.triangle_id.shape + (C,), dtype=dtype)
        kernel = _interpolate_kernel_f4 if dtype == np.float32 else _interpolate_kernel_f8
        kernel(_c(self.triangle_id, np.int32), _c(self.bary, np.float32), _c(self.triangles, np.int64), attrs, bg,
               out)
        return out[..., 0] if squeeze else out


# --------------------------------------------------------------------------------------------
# Input checking shared by the backends
# --------------------------------------------------------------------------------------------
def _as_mesh(vertices_cam, triangles):
    V = np.asarray(vertices_cam)
    F = np.asarray(triangles)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InvalidInputError(
            f"vertices_cam must have shape (N, 3) (camera-frame points in mm); got {V.shape}.")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InvalidInputError(
            f"triangles must have shape (T, 3) (vertex indices); got {F.shape}.")
    if not np.issubdtype(V.dtype, np.number):
        raise InvalidInputError("vertices_cam must be numeric.")
    V = np.ascontiguousarray(V, dtype=np.float64)
    if F.size and not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.mod(F, 1) == 0):
            raise InvalidInputError("triangles must hold integer vertex indices.")
    F = np.ascontiguousarray(F, dtype=np.int64)
    if not np.isfinite(V).all():
        bad = int((~np.isfinite(V)).any(axis=1).sum())
        raise InvalidInputError(
            f"vertices_cam holds {bad} vertices with NaN or infinite coordinates; "
            "fix the geometry (or drop those vertices) before rendering.")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise InvalidInputError(
            f"triangles index vertices in [{F.min()}, {F.max()}] but there are only "
            f"{V.shape[0]} vertices.")
    return V, F


def _intrinsics(camera, focal_px, cx, cy, width, height):
    """The pinhole intrinsics: each keyword given, else the camera's; clear error when neither."""
    vals = {"focal_px": focal_px, "cx": cx, "cy": cy, "width": width, "height": height}
    for name, val in vals.items():
        if val is None:
            if camera is None:
                raise InvalidInputError(f"rasterize needs {name}: pass camera=Camera(...) or "
                                        "focal_px, cx, cy, width and height.")
            vals[name] = getattr(camera, name)
    return tuple(vals.values())


def _check_camera(focal_px, cx, cy, width, height, near):
    for name, val in (("focal_px", focal_px), ("cx", cx), ("cy", cy), ("near", near)):
        if not np.isscalar(val) or not np.isfinite(val):
            raise InvalidInputError(f"{name} must be a finite number; got {val!r}.")
    if focal_px <= 0:
        raise InvalidInputError(f"focal_px must be > 0 pixels; got {focal_px}.")
    if near <= 0:
        raise InvalidInputError(f"near must be > 0 mm (the near clipping plane); got {near}.")
    for name, val in (("width", width), ("height", height)):
        if int(val) != val or val < 1 or val > 32768:
            raise InvalidInputError(f"{name} must be an integer in [1, 32768]; got {val!r}.")
    return float(focal_px), float(cx), float(cy), int(width), int(height), float(near)


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------
def rasterize(vertices_cam, triangles, *, camera=None, focal_px=None, cx=None, cy=None, width=None,
              height=None, backend="numba", near=1.0, cull_backfaces=True) -> Raster:
    """Rasterise a triangle mesh given in camera coordinates (z-buffer, one sample per pixel).

    Parameters
    ----------
    vertices_cam : array_like, (N, 3) float
        Vertices in the camera frame (x right, y down, z forward), mm. Must be finite; vertices
        behind the camera are allowed (their triangles are clipped at ``near``).
    triangles : array_like, (T, 3) int
        Vertex indices, counter-clockwise seen from outside.
    camera : :class:`fxlab.camera.Camera`, optional
        Gives ``focal_px``, ``cx``, ``cy``, ``width`` and ``height`` (its intrinsics only: the
        vertices are already in its frame, e.g. ``camera.to_camera(V)``). A keyword given as well
        replaces the camera's value.
    focal_px, cx, cy : float
        Pinhole camera: ``u = focal_px X/Z + cx``, ``v = focal_px Y/Z + cy`` (pixels; pixel
        centres at integer coordinates). Required without ``camera``.
    width, height : int
        Image size W, H in pixels. Required without ``camera``.
    backend : {"numba", "opengl", "python"}
        ``"numba"`` compiled CPU z-buffer (default); ``"opengl"`` moderngl on a headless EGL
        context (``"gl"`` is an alias); ``"python"`` plain reference (slow, tiny meshes only).
    near : float
        Near clipping plane in mm (> 0). Triangle parts with ``z < near`` are clipped away.
    cull_backfaces : bool
        Skip triangles with ``dot(cross(V1 - V0, V2 - V0), V0) >= 0`` (facing away, or edge-on).
        With ``False`` both sides are drawn (edge-on triangles still cover nothing).

    Returns
    -------
    Raster
        ``triangle_id`` (H, W) int32, ``bary`` (H, W, 3) float32, ``depth`` (H, W) float32 mm.

    Notes
    -----
    Pixels whose centre lies exactly on an edge shared by two triangles belong to both; the depth
    test (strictly nearer wins, ties go to the lower triangle index) picks one, so there are no
    cracks. Huge or partly off-screen triangles only cost the pixels of their bounding box clipped
    to the image; degenerate (zero-area) triangles cover nothing.

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[-1., -1, 10], [1, -1, 10], [1, 1, 10], [-1, 1, 10]])
    >>> F = np.array([[0, 3, 2], [0, 2, 1]])    # a square facing the camera
    >>> r = rasterize(V, F, focal_px=20, cx=4.5, cy=4.5, width=10, height=10)
    >>> int(r.mask.sum()), float(r.depth.min())
    (16, 10.0)
    """
    V, F = _as_mesh(vertices_cam, triangles)
    focal_px, cx, cy, width, height = _intrinsics(camera, focal_px, cx, cy, width, height)
    focal_px, cx, cy, width, height, near = _check_camera(focal_px, cx, cy, width, height, near)
    name = _BACKEND_ALIASES.get(str(backend).lower())
    if name is None:
        raise InvalidInputError(f"unknown backend {backend!r}; choose one of {BACKENDS}.")
    if name == "opengl":
        ids, bary, depth = raster_gl.rasterize_gl(V, F, focal_px=focal_px, cx=cx, cy=cy, width=width,
                                                  height=height, near=near, cull_backfaces=cull_backfaces)
        return Raster(ids, bary, depth, F, focal_px, cx, cy, near, "opengl")
    if name == "python":
        return rasterize_reference(V, F, focal_px=focal_px, cx=cx, cy=cy, width=width,
                                   height=height, near=near, cull_backfaces=cull_backfaces)
    tri_id = np.full((height, width), -1, dtype=np.int32)
    depth = np.full((height, width), np.inf, dtype=np.float32)
    bary = np.zeros((height, width, 3), dtype=np.float32)  # calloc: untouched pages cost nothing
    _raster_kernel(V, F, focal_px, cx, cy, near, bool(cull_backfaces), tri_id, bary, depth)
    return Raster(tri_id, bary, depth, F, focal_px, cx, cy, near, "numba")


def render_attributes(raster: Raster, vertex_attributes, background=0.0) -> np.ndarray:
    """Render per-vertex attributes (e.g. colours) into an image with a :class:`Raster`.

    Parameters
    ----------
    raster : Raster
        From :func:`rasterize` of the same mesh.
    vertex_attributes : array_like, (N, C) or (N,)
        Per-vertex values, e.g. linear or sRGB colours in [0, 1] (C = 3).
    background : float or array_like (C,)
        Value of pixels not covered by the mesh (default black).

    Returns
    -------
    ndarray, (H, W, C) float32
        The attributes interpolated with perspective-correct barycentrics (Gouraud shading).

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[-1., -1, 10], [1, -1, 10], [1, 1, 10], [-1, 1, 10]])
    >>> F = np.array([[0, 3, 2], [0, 2, 1]])
    >>> r = rasterize(V, F, focal_px=20, cx=4.5, cy=4.5, width=10, height=10)
    >>> img = render_attributes(r, np.ones((4, 3)) * [1, 0, 0], background=(0, 0, 1))
    >>> img.shape, img[5, 5].tolist(), img[0, 0].tolist()
    ((10, 10, 3), [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    """
    attrs = np.asarray(vertex_attributes)
    return raster.interpolate(attrs.astype(np.float32, copy=False), background=background)


#: Largest angle (degrees) between the surface normal and the line of sight up to which the
#: default depth tolerance of :func:`vertex_visibility` covers the depth change from a vertex to
#: the nearest pixel centre.
MAX_INCIDENCE_DEG = 75.0


def occlusion_tolerance(z, focal_px, *, reach_px=math.sqrt(2.0) / 2.0, max_incidence_deg=MAX_INCIDENCE_DEG,
                    min_mm=0.0):
    """The occlusion test's depth tolerance (mm): ``max(min_mm, reach_px tan(theta) z / f)``.

    Parameters
    ----------
    z : float or array, depth of the tested points (mm, camera frame).
    focal_px : float, focal length (px).
    reach_px : float (default sqrt(2)/2: the nearest pixel centre), how far (px) from the point's
        projection the z-buffer sample lies.
    max_incidence_deg : float (default :data:`MAX_INCIDENCE_DEG`, 75), the
        steepest surface (angle between normal and line of sight) that must still pass.
    min_mm : float (default 0), a floor in mm.

    Returns
    -------
    float or array (mm), like ``z``. With the defaults ``2.64 z / f`` (1.6 mm at 600 mm, f = 1000 px),
    the rule of :func:`vertex_visibility`.
    """
    return np.maximum(min_mm, reach_px * math.tan(math.radians(max_incidence_deg)) * np.asarray(z) / focal_px)



def vertex_visibility(vertices_cam, triangles, raster: Raster, *, focal_px=None, cx=None,
                      cy=None, depth_tolerance=None, normals=None) -> np.ndarray:
    """Which vertices the camera sees: front-facing, inside the image, and not occluded.

    A vertex ``p`` (camera frame) is visible when all of these hold:

    1. **facing**: it belongs to some front-facing triangle
       (``dot(cross(V1 - V0, V2 - V0), V0) < 0``); or, when ``normals`` are given, its own normal
       faces the camera, ``dot(n, p) < 0``;
    2. ``p.z >= raster.near`` and it projects inside the image, ``-0.5 <= u < W - 0.5`` and
       ``-0.5 <= v < H - 0.5``;
    3. **not occluded**, tested at the *nearest* pixel ``(round(v), round(u))``: the pixel is
       empty (the vertex lies on the silhouette), or shows one of the vertex's own triangles, or
       its depth ``d`` satisfies ``p.z <= d + tol``.

    Why the nearest pixel and this tolerance: the z-buffer holds point samples of the surface at
    pixel centres. Bilinear interpolation of depth mixes surfaces across occlusion boundaries and
    silhouettes (``inf``), giving depths that belong to no surface; the nearest sample is a real
    surface point at most half a pixel diagonal (``sqrt(2)/2`` px) away from the vertex's
    projection. On a plane seen at incidence ``theta`` (normal to line of sight) depth changes by
    ``(z / f) tan(theta)`` mm per pixel, so the surface the vertex lies on can be up to
    ``tol = (sqrt(2)/2) tan(theta) z / f`` nearer than the vertex at that pixel. The default uses
    ``theta = MAX_INCIDENCE_DEG = 75`` degrees, i.e. a **relative** tolerance
    ``tol = 2.64 z / f`` (1.6 mm at z = 600 mm, f = 1000 px) -- far below the depth gaps of real
    occlusions (nose over cheek: centimetres). Vertices on steeper (grazing) surfaces may be
    reported invisible unless the pixel shows their own triangle; their colours are unreliable
    anyway.

    Parameters
    ----------
    vertices_cam : array_like, (N, 3) float
        The rasterised vertices, camera frame, mm.
    triangles : array_like, (T, 3) int
        The rasterised triangles.
    raster : Raster
        From :func:`rasterize` of this mesh (any backend).
    focal_px, cx, cy : float, optional
        Pinhole camera (pixels); default: the camera stored in ``raster``.
    depth_tolerance : float, optional
        Absolute tolerance in mm instead of the relative default above.
    normals : array_like, (N, 3), optional
        Camera-frame vertex normals; when given they decide the facing test (1.).

    Returns
    -------
    ndarray, (N,) bool

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[-1., -1, 10], [1, -1, 10], [1, 1, 10], [-1, 1, 10]])
    >>> F = np.array([[0, 3, 2], [0, 2, 1]])
    >>> r = rasterize(V, F, focal_px=20, cx=4.5, cy=4.5, width=10, height=10)
    >>> vertex_visibility(V, F, r).tolist()
    [True, True, True, True]
    >>> vertex_visibility(V, F[:, ::-1], rasterize(V, F[:, ::-1], focal_px=20, cx=4.5, cy=4.5,
    ...                   width=10, height=10)).tolist()           # seen from behind
    [False, False, False, False]
    """
    V, F = _as_mesh(vertices_cam, triangles)
    focal_px = raster.focal_px if focal_px is None else focal_px
    cx = raster.cx if cx is None else cx
    cy = raster.cy if cy is None else cy
    focal_px, cx, cy, _, _, near = _check_camera(focal_px, cx, cy, raster.width, raster.height,
                                                 raster.near)
    if F.shape[0] != raster.triangles.shape[0]:
        raise InvalidInputError(
            f"the raster was made from {raster.triangles.shape[0]} triangles but {F.shape[0]} "
            "were given; pass the mesh that was rasterised.")
    if depth_tolerance is None:
        tol_abs = 0.0
        tol_rel = float(occlusion_tolerance(1.0, focal_px))  # mm per mm of depth
    else:
        if not np.isscalar(depth_tolerance) or not depth_tolerance >= 0:
            raise InvalidInputError(
                f"depth_tolerance must be a number >= 0 (mm); got {depth_tolerance!r}.")
        tol_abs, tol_rel = float(depth_tolerance), 0.0
    if normals is None:
        use_normals = False
        nrm = np.zeros((1, 3))
    else:
        nrm = np.ascontiguousarray(normals, dtype=np.float64)
        if nrm.shape != V.shape:
            raise InvalidInputError(f"normals must have shape {V.shape}; got {nrm.shape}.")
        use_normals = True
    out = np.zeros(V.shape[0], dtype=np.bool_)
    _visibility_kernel(V, F, _c(raster.triangle_id, np.int32), _c(raster.depth, np.float32), focal_px, cx, cy,
                       near, tol_abs, tol_rel, use_normals, nrm, out)
    return out


def warmup(backends=("numba",)) -> float:
    """Compile (or load from the disk cache) the kernels on a tiny mesh, ahead of timed work.

    Parameters
    ----------
    backends : sequence of str
        ``"numba"`` compiles every numba kernel of this module (also for the strided arrays the
        OpenGL backend returns); add ``"opengl"`` to create the OpenGL context and its shaders.

    Returns
    -------
    float
        Seconds it took: about 1 s with a warm numba cache, a few seconds the very first time.
    """
    t0 = time.perf_counter()
    V = np.array([[-1.0, -1, 5], [1, -1, 5], [1, 1, 5], [-1, 1, 0.5]])
    F = np.array([[0, 3, 2], [0, 2, 1]])
    names = [_BACKEND_ALIASES.get(str(b).lower(), b) for b in backends]
    for name in names:
        if name not in BACKENDS:
            raise InvalidInputError(f"unknown backend {name!r}; choose from {BACKENDS}.")
    r = rasterize(V, F, focal_px=4.0, cx=3.5, cy=3.5, width=8, height=8)
    bz = np.concatenate([r.bary, r.depth[..., None]], axis=-1)
    strided = Raster(r.triangle_id, bz[..., :3], bz[..., 3], r.triangles, r.focal_px, r.cx, r.cy)
    for rr in (r, strided):
        rr.interpolate(V)
        rr.interpolate(V.astype(np.float32))
        rr.pixels()
        vertex_visibility(V, F, rr)
    vertex_visibility(V, F, r, depth_tolerance=0.1, normals=np.tile([0.0, 0, -1], (4, 1)))
    if "opengl" in names:
        rasterize(V, F, focal_px=4.0, cx=3.5, cy=3.5, width=8, height=8, backend="opengl")
    return time.perf_counter() - t0


# --------------------------------------------------------------------------------------------
# Reference implementation (plain Python, the teaching version and the test oracle)
# --------------------------------------------------------------------------------------------
def _clip_near(P, near):
    """Clip a 3D triangle (3, 3) against ``z >= near`` (Sutherland-Hodgman).

    Returns a list of ``(point (3,), barycentrics-in-the-original (3,))``: 0, 3 or 4 corners.
    """
    B = np.eye(3)
    out = []
    for k in range(3):
        a, b = k, (k + 1) % 3
        za, zb = P[a, 2], P[b, 2]
        if za >= near:
            out.append((P[a], B[a]))
        if (za >= near) != (zb >= near):  # the edge crosses the plane
            s = (near - za) / (zb - za)
            out.append((P[a] + s * (P[b] - P[a]), B[a] + s * (B[b] - B[a])))
    return out


def rasterize_reference(vertices_cam, triangles, *, focal_px, cx, cy, width, height, near=1.0,
                        cull_backfaces=True) -> Raster:
    """Plain-Python z-buffer: the readable definition of :func:`rasterize` (tiny meshes only).

    Same parameters and result as :func:`rasterize`. Every step is written out: near-plane
    clipping, projection, the bounding box, the edge functions, the perspective correction and the
    depth test.
    """
    V, F = _as_mesh(vertices_cam, triangles)
    f, cx, cy, W, H, near = _check_camera(focal_px, cx, cy, width, height, near)
    tri_id = np.full((H, W), -1, dtype=np.int32)
    depth = np.full((H, W), np.inf, dtype=np.float32)
    bary = np.zeros((H, W, 3), dtype=np.float32)
    for t, (a, b, c) in enumerate(F):
        P = V[[a, b, c]]
        if cull_backfaces and not np.dot(np.cross(P[1] - P[0], P[2] - P[0]), P[0]) < 0:
            continue
        corners = _clip_near(P, near)
        # fan-triangulate the clipped polygon (3 or 4 corners)
        for k in range(1, len(corners) - 1):
            sub = [corners[0], corners[k], corners[k + 1]]
            x = np.array([f * q[0] / q[2] + cx for q, _ in sub])
            y = np.array([f * q[1] / q[2] + cy for q, _ in sub])
            w = np.array([1.0 / q[2] for q, _ in sub])   # inverse depth: linear in the image
            M = np.array([m for _, m in sub])            # sub-corner -> original barycentrics
            area = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0])
            if area == 0:
                continue
            j0 = max(math.ceil(x.min()), 0)
            j1 = min(math.floor(x.max()), W - 1)
            i0 = max(math.ceil(y.min()), 0)
            i1 = min(math.floor(y.max()), H - 1)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    # edge functions = signed areas of the sub-triangles opposite each corner
                    l0 = ((x[2] - x[1]) * (i - y[1]) - (y[2] - y[1]) * (j - x[1])) / area
                    l1 = ((x[0] - x[2]) * (i - y[2]) - (y[0] - y[2]) * (j - x[2])) / area
                    l2 = ((x[1] - x[0]) * (i - y[0]) - (y[1] - y[0]) * (j - x[0])) / area
                    if l0 < 0 or l1 < 0 or l2 < 0:
                        continue
                    winv = l0 * w[0] + l1 * w[1] + l2 * w[2]
                    z = 1.0 / winv
                    if not z < depth[i, j]:
                        continue
                    m = np.array([l0 * w[0], l1 * w[1], l2 * w[2]]) * z  # perspective-correct
                    depth[i, j] = z
                    tri_id[i, j] = t
                    bary[i, j] = m @ M
    return Raster(tri_id, bary, depth, F, f, cx, cy, near, "python")


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------
# Compiled by fxlab.core.numba_cache.compile_kernels (ahead of time into fxlab's kernel library when
# it is built, numba's JIT otherwise); the bodies call each other by the compiled names bound below.
def _c(a, dtype):
    """``a`` as a C-contiguous array of ``dtype`` (no copy when it is one already): the compiled
    kernels' argument types (an OpenGL raster's buffers may be strided views)."""
    return np.ascontiguousarray(a, dtype=dtype)


def _facing_py(V, a, b, c):
    """``dot(cross(v_b - v_a, v_c - v_a), v_a)`` in camera coordinates: negative = front-facing."""
    e1x = V[b, 0] - V[a, 0]
    e1y = V[b, 1] - V[a, 1]
    e1z = V[b, 2] - V[a, 2]
    e2x = V[c, 0] - V[a, 0]
    e2y = V[c, 1] - V[a, 1]
    e2z = V[c, 2] - V[a, 2]
    return ((e1y * e2z - e1z * e2y) * V[a, 0] + (e1z * e2x - e1x * e2z) * V[a, 1]
            + (e1x * e2y - e1y * e2x) * V[a, 2])


def _fill_py(t, x0, y0, w0, x1, y1, w1, x2, y2, w2, mapped, M, tri_id, bary, depth):
    """Z-buffer one projected triangle (screen x, y and inverse depth w per corner).

    ``mapped``: the corners are sub-triangle corners of a near-clipped triangle and ``M`` (3, 3)
    maps their barycentrics to the original triangle's.
    """
    H, W = tri_id.shape
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if not (area != 0.0 and math.isfinite(area)):
        return
    xmin = max(math.ceil(min(x0, min(x1, x2))), 0.0)
    xmax = min(math.floor(max(x0, max(x1, x2))), W - 1.0)
    ymin = max(math.ceil(min(y0, min(y1, y2))), 0.0)
    ymax = min(math.floor(max(y0, max(y1, y2))), H - 1.0)
    if xmin > xmax or ymin > ymax:
        return
    inv = 1.0 / area
    # l_k(j, i) = A_k * j + B_k * i + C_k (edge function opposite corner k, divided by the area)
    A0 = -(y2 - y1) * inv
    B0 = (x2 - x1) * inv
    C0 = -(A0 * x1 + B0 * y1)
    A1 = -(y0 - y2) * inv
    B1 = (x0 - x2) * inv
    C1 = -(A1 * x2 + B1 * y2)
    A2 = -(y1 - y0) * inv
    B2 = (x1 - x0) * inv
    C2 = -(A2 * x0 + B2 * y0)
    for i in range(int(ymin), int(ymax) + 1):
        r0 = B0 * i + C0
        r1 = B1 * i + C1
        r2 = B2 * i + C2
        # the row's span where all l_k >= 0, widened by a pixel against rounding: the exact
        # per-pixel test below decides, the span only skips pixels that are surely outside
        lo = xmin
        hi = xmax
        if A0 > 0.0:
            lo = max(lo, -r0 / A0)
        elif A0 < 0.0:
            hi = min(hi, -r0 / A0)
        if A1 > 0.0:
            lo = max(lo, -r1 / A1)
        elif A1 < 0.0:
            hi = min(hi, -r1 / A1)
        if A2 > 0.0:
            lo = max(lo, -r2 / A2)
        elif A2 < 0.0:
            hi = min(hi, -r2 / A2)
        if not lo <= hi + 2.0:
            continue
        j0 = int(max(math.floor(lo) - 1.0, xmin))
        j1 = int(min(math.ceil(hi) + 1.0, xmax))
        for j in range(j0, j1 + 1):
            l0 = A0 * j + r0
            l1 = A1 * j + r1
            l2 = A2 * j + r2
            if l0 < 0.0 or l1 < 0.0 or l2 < 0.0:
                continue
            m0 = l0 * w0
            m1 = l1 * w1
            m2 = l2 * w2
            z = 1.0 / (m0 + m1 + m2)
            if z < depth[i, j]:
                depth[i, j] = z
                tri_id[i, j] = t
                m0 *= z
                m1 *= z
                m2 *= z
                if mapped:
                    bary[i, j, 0] = m0 * M[0, 0] + m1 * M[1, 0] + m2 * M[2, 0]
                    bary[i, j, 1] = m0 * M[0, 1] + m1 * M[1, 1] + m2 * M[2, 1]
                    bary[i, j, 2] = m0 * M[0, 2] + m1 * M[1, 2] + m2 * M[2, 2]
                else:
                    bary[i, j, 0] = m0
                    bary[i, j, 1] = m1
                    bary[i, j, 2] = m2


def _raster_py(V, F, f, cx, cy, near, cull, tri_id, bary, depth):
    N = V.shape[0]
    sx = np.empty(N)
    sy = np.empty(N)
    sw = np.empty(N)
    for n in range(N):
        z = V[n, 2]
        if z >= near:
            w = 1.0 / z
            sx[n] = f * V[n, 0] * w + cx
            sy[n] = f * V[n, 1] * w + cy
            sw[n] = w
        else:
            sw[n] = -1.0  # flags "in front of the near plane"
    eye = np.eye(3)
    P = np.empty((4, 3))    # clipped polygon corners (camera frame)
    Bc = np.empty((4, 3))   # their barycentrics in the original triangle
    M = np.empty((3, 3))
    for t in range(F.shape[0]):
        a = F[t, 0]
        b = F[t, 1]
        c = F[t, 2]
        if cull and not _facing(V, a, b, c) < 0.0:
            continue
        if sw[a] > 0.0 and sw[b] > 0.0 and sw[c] > 0.0:
            _fill(t, sx[a], sy[a], sw[a], sx[b], sy[b], sw[b], sx[c], sy[c], sw[c],
                  False, eye, tri_id, bary, depth)
            continue
        if sw[a] < 0.0 and sw[b] < 0.0 and sw[c] < 0.0:
            continue
        # near-plane clipping (Sutherland-Hodgman against z >= near)
        idx = (a, b, c)
        n_out = 0
        for k in range(3):
            ia = idx[k]
            ib = idx[(k + 1) % 3]
            za = V[ia, 2]
            zb = V[ib, 2]
            if za >= near:
                for q in range(3):
                    P[n_out, q] = V[ia, q]
                    Bc[n_out, q] = eye[k, q]
                n_out += 1
            if (za >= near) != (zb >= near):
                s = (near - za) / (zb - za)
                for q in range(3):
                    P[n_out, q] = V[ia, q] + s * (V[ib, q] - V[ia, q])
                    Bc[n_out, q] = eye[k, q] + s * (eye[(k + 1) % 3, q] - eye[k, q])
                P[n_out, 2] = near
                n_out += 1
        for k in range(1, n_out - 1):
            for q in range(3):
                M[0, q] = Bc[0, q]
                M[1, q] = Bc[k, q]
                M[2, q] = Bc[k + 1, q]
            w0 = 1.0 / P[0, 2]
            w1 = 1.0 / P[k, 2]
            w2 = 1.0 / P[k + 1, 2]
            _fill(t, f * P[0, 0] * w0 + cx, f * P[0, 1] * w0 + cy, w0,
                  f * P[k, 0] * w1 + cx, f * P[k, 1] * w1 + cy, w1,
                  f * P[k + 1, 0] * w2 + cx, f * P[k + 1, 1] * w2 + cy, w2,
                  True, M, tri_id, bary, depth)


def _interpolate_py(tri_id, bary, F, attrs, background, out):
    H, W = tri_id.shape
    C = attrs.shape[1]
    for i in range(H):
        for j in range(W):
            t = tri_id[i, j]
            if t < 0:
                for c in range(C):
                    out[i, j, c] = background[c]
                continue
            a = F[t, 0]
            b = F[t, 1]
            d = F[t, 2]
            b0 = bary[i, j, 0]
            b1 = bary[i, j, 1]
            b2 = bary[i, j, 2]
            for c in range(C):
                out[i, j, c] = b0 * attrs[a, c] + b1 * attrs[b, c] + b2 * attrs[d, c]


def _pixels_py(tri_id, bary, rows, cols, tri_ids, bary_out):
    H, W = tri_id.shape
    m = 0
    for i in range(H):
        for j in range(W):
            t = tri_id[i, j]
            if t >= 0:
                rows[m] = i
                cols[m] = j
                tri_ids[m] = t
                bary_out[m, 0] = bary[i, j, 0]
                bary_out[m, 1] = bary[i, j, 1]
                bary_out[m, 2] = bary[i, j, 2]
                m += 1


def _visibility_py(V, F, tri_id, depth, f, cx, cy, near, tol_abs, tol_rel, use_normals,
                       normals, out):
    N = V.shape[0]
    H, W = tri_id.shape
    facing = np.zeros(N, dtype=np.bool_)
    if use_normals:
        for n in range(N):
            facing[n] = (normals[n, 0] * V[n, 0] + normals[n, 1] * V[n, 1]
                         + normals[n, 2] * V[n, 2]) < 0.0
    else:
        for t in range(F.shape[0]):
            a = F[t, 0]
            b = F[t, 1]
            c = F[t, 2]
            if _facing(V, a, b, c) < 0.0:
                facing[a] = True
                facing[b] = True
                facing[c] = True
    for n in range(N):
        out[n] = False
        z = V[n, 2]
        if not facing[n] or not z >= near:
            continue
        u = f * V[n, 0] / z + cx
        v = f * V[n, 1] / z + cy
        if not (u >= -0.5 and u < W - 0.5 and v >= -0.5 and v < H - 0.5):
            continue
        j = min(int(math.floor(u + 0.5)), W - 1)
        i = min(int(math.floor(v + 0.5)), H - 1)
        t = tri_id[i, j]
        if t < 0 or F[t, 0] == n or F[t, 1] == n or F[t, 2] == n:
            out[n] = True
        elif z <= depth[i, j] + tol_abs + tol_rel * z:
            out[n] = True


_RASTER_T = "i4[:, ::1], f4[:, :, ::1]"  # triangle ids and barycentrics of a raster
_k = compile_kernels(__name__, {
    "_facing": (_facing_py, None, {"inline": "always"}),
    "_fill": (_fill_py, None, {"inline": "always"}),
    "_raster_kernel": (_raster_py, "void(f8[:, ::1], i8[:, ::1], f8, f8, f8, f8, b1, i4[:, ::1], f4[:, :, ::1], "
                                   "f4[:, ::1])", {}),
    "_interpolate_kernel_f4": (_interpolate_py, f"void({_RASTER_T}, i8[:, ::1], f4[:, ::1], f4[::1], f4[:, :, ::1])", {}),
    "_interpolate_kernel_f8": (_interpolate_py, f"void({_RASTER_T}, i8[:, ::1], f8[:, ::1], f8[::1], f8[:, :, ::1])", {}),
    "_pixels_kernel": (_pixels_py, f"void({_RASTER_T}, i8[::1], i8[::1], i4[::1], f4[:, ::1])", {}),
    "_visibility_kernel": (_visibility_py, "void(f8[:, ::1], i8[:, ::1], i4[:, ::1], f4[:, ::1], f8, f8, f8, f8, f8, f8, "
                                           "b1, f8[:, ::1], b1[::1])", {}),
})
_facing = _k._facing
_fill = _k._fill
_raster_kernel = _k._raster_kernel
_interpolate_kernel_f4 = _k._interpolate_kernel_f4
_interpolate_kernel_f8 = _k._interpolate_kernel_f8
_pixels_kernel = _k._pixels_kernel
_visibility_kernel = _k._visibility_kernel
