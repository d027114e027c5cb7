"""OpenGL rasteriser backend: moderngl on a headless EGL context (Mesa llvmpipe on a CPU machine).

Same interface and result as the numba z-buffer (:func:`fxlab.render.raster.rasterize` with
``backend="opengl"``); this is the path a machine with a GPU would take. One draw call renders
all triangles into two render targets:

* an ``R32I`` target with ``gl_PrimitiveIDIn + 1`` (0 = empty; shifted to -1 on read-back),
* an ``RGBA32F`` target with the perspective-correct barycentrics and camera ``z`` in the alpha
  channel (``inf`` where empty). The fragment shader computes them by intersecting the pixel
  centre's ray with the triangle in double precision (the geometry shader hands it the triangle's
  three camera-frame corners as flat varyings) rather than by interpolating varyings, whose
  float32 plane equations are off by up to ~4e-3 on pixel-sized triangles in llvmpipe,

with a depth buffer for the z-test. The geometry shader also does the back-face test in camera
coordinates, ``dot(cross(V1 - V0, V2 - V0), V0) < 0`` (the same rule as the CPU backend), and
OpenGL's own clipping cuts triangles at ``z = near`` with barycentrics still relative to the
original triangle, as the CPU backend does.

Projection. With pixel centres at integer coordinates (fxlab) and at ``+0.5`` in OpenGL window
coordinates, window ``x_w = u + 0.5`` and ``y_w = v + 0.5``, i.e. normalised device coordinates

    x_ndc = (2 f / W) X/Z + 2 (cx + 0.5) / W - 1,     y_ndc = (2 f / H) Y/Z + 2 (cy + 0.5) / H - 1.

Window row ``r`` then holds image row ``r`` (the image is stored "upside down" in OpenGL's
bottom-up convention, which is exactly the top-down order NumPy reads it back in, so no flip is
needed). The near/far planes of the depth buffer are chosen per call from the mesh's depth
range so that its precision is spent where the geometry is.

The context, shaders, buffers and framebuffers are created once and reused (not thread-safe:
use one process per renderer, as with any OpenGL context).
"""
from __future__ import annotations

import numpy as np

from ..core.errors import FxlabError

DEBIAN_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"


class RenderBackendError(FxlabError, RuntimeError):
    """A rendering backend is not available here (e.g. no EGL/OpenGL driver, no moderngl)."""


_VERTEX = """
#version 400 core
in vec3 in_pos;
uniform mat4 proj;
out vec3 v_cam;
void main() {
    v_cam = in_pos;
    gl_Position = proj * vec4(in_pos, 1.0);
}
"""

# The geometry shader culls back faces and hands the fragment shader the whole (unclipped)
# triangle in camera coordinates, so it can intersect each pixel's ray with it exactly.
_GEOMETRY = """
#version 400 core
layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;
in vec3 v_cam[];
uniform bool cull;
flat out vec3 g_p0;
flat out vec3 g_p1;
flat out vec3 g_p2;
flat out int g_id;
void main() {
    vec3 p0 = v_cam[0];
    if (cull && !(dot(cross(v_cam[1] - p0, v_cam[2] - p0), p0) < 0.0)) return;
    for (int k = 0; k < 3; ++k) {
        gl_Position = gl_in[k].gl_Position;
        g_p0 = v_cam[0];
        g_p1 = v_cam[1];
        g_p2 = v_cam[2];
        g_id = gl_PrimitiveIDIn + 1;
        EmitVertex();
    }
    EndPrimitive();
}
"""

# Barycentrics and depth by intersecting the pixel centre's ray (x - cx) / f, (y - cy) / f, 1)
# with the triangle's plane in double precision (Moeller-Trumbore): the perspective-correct
# barycentrics by construction, exact to ~1e-12 whatever the triangle's size or clipping,
# unlike interpolated varyings (float32 plane equations, ~1e-3 on pixel-sized triangles).
_FRAGMENT = """
#version 400 core
flat in vec3 g_p0;
flat in vec3 g_p1;
flat in vec3 g_p2;
flat in int g_id;
uniform dvec3 cam;   // (f, cx, cy)
layout(location = 0) out int out_id;
layout(location = 1) out vec4 out_bz;
void main() {
    dvec3 p0 = dvec3(g_p0);
    dvec3 e1 = dvec3(g_p1) - p0;
    dvec3 e2 = dvec3(g_p2) - p0;
    dvec3 r = dvec3((double(gl_FragCoord.x) - 0.5 - cam.y) / cam.x,
                    (double(gl_FragCoord.y) - 0.5 - cam.z) / cam.x, 1.0);
    dvec3 pv = cross(r, e2);
    double inv_det = 1.0 / dot(e1, pv);
    dvec3 tv = -p0;
    double b1 = dot(tv, pv) * inv_det;
    dvec3 qv = cross(tv, e1);
    double b2 = dot(r, qv) * inv_det;
    double z = dot(e2, qv) * inv_det;
    out_id = g_id;
    out_bz = vec4(float(1.0 - b1 - b2), float(b1), float(b2), float(z));
}
"""

_STATE: dict = {}
_MAX_FBOS = 2


def _context():
    """The shared moderngl context and program, created on first use."""
    if "ctx" in _STATE:
        return _STATE
    try:
        import moderngl
    except ImportError as exc:
        raise RenderBackendError(
            "the OpenGL backend needs the Python package moderngl: "
            "pip install 'fxlab[gl]' (or pip install moderngl), or use backend='numba'."
        ) from exc
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=400)
    except Exception as exc:  # moderngl raises plain Exception when EGL/GL is missing
        raise RenderBackendError(
            f"could not create a headless OpenGL 4.0 context through EGL ({exc}). Install the "
            f"Debian packages {DEBIAN_PACKAGES} (sudo apt-get install {DEBIAN_PACKAGES}), or "
            "use backend='numba'."
        ) from exc
    prog = ctx.program(vertex_shader=_VERTEX, geometry_shader=_GEOMETRY,
                       fragment_shader=_FRAGMENT)
    _STATE.update(ctx=ctx, prog=prog, moderngl=moderngl, fbos={}, vbo=None, ibo=None, vao=None,
                  vbo_cap=0, ibo_cap=0)
    return _STATE


def gl_available() -> bool:
    """True when a headless OpenGL context can be created here (moderngl + EGL)."""
    try:
        _context()
    except RenderBackendError:
        return False
    return True


def gl_info() -> dict:
    """Renderer, vendor and version strings of the OpenGL context (creates it if needed)."""
    ctx = _context()["ctx"]
    return {k: ctx.info.get(k) for k in ("GL_RENDERER", "GL_VENDOR", "GL_VERSION")}


def _framebuffer(st, width, height):
    key = (width, height)
    fbos = st["fbos"]
    if key not in fbos:
        ctx = st["ctx"]
        if len(fbos) >= _MAX_FBOS:
            for old in fbos.pop(next(iter(fbos))):
                old.release()
        tex_id = ctx.texture((width, height), 1, dtype="i4")
        tex_bz = ctx.texture((width, height), 4, dtype="f4")
        depth = ctx.depth_renderbuffer((width, height))
        fbo = ctx.framebuffer(color_attachments=[tex_id, tex_bz], depth_attachment=depth)
        fbos[key] = (fbo, tex_id, tex_bz, depth)
    return fbos[key]


def _upload(st, V32, F32):
    ctx = st["ctx"]
    rebuilt = False
    for name, data in (("vbo", V32), ("ibo", F32)):
        if data.nbytes > st[name + "_cap"] or st[name] is None:
            if st[name] is not None:
                st[name].release()
            cap = max(int(data.nbytes * 1.25), 1024)
            st[name] = ctx.buffer(reserve=cap)
            st[name + "_cap"] = cap
            rebuilt = True
        st[name].write(data.tobytes())
    if rebuilt or st["vao"] is None:
        if st["vao"] is not None:
            st["vao"].release()
        st["vao"] = ctx.vertex_array(st["prog"], [(st["vbo"], "3f", "in_pos")], st["ibo"])


def projection_matrix(focal_px, cx, cy, width, height, z_near, z_far) -> np.ndarray:
    """OpenGL clip matrix (4, 4) (row-major, acting on column vectors) for fxlab's pinhole camera.

    Maps camera-frame points (x right, y down, z forward, mm) so that the window coordinates are
    ``(u + 0.5, v + 0.5)`` with ``u = f X/Z + cx``, ``v = f Y/Z + cy`` (see the module docstring),
    and ``z = z_near`` / ``z = z_far`` to depth -1 / +1.
    """
    f, W, H, n, fa = float(focal_px), float(width), float(height), float(z_near), float(z_far)
    return np.array([
        [2 * f / W, 0.0, 2 * (cx + 0.5) / W - 1, 0.0],
        [0.0, 2 * f / H, 2 * (cy + 0.5) / H - 1, 0.0],
        [0.0, 0.0, (fa + n) / (fa - n), -2 * fa * n / (fa - n)],
        [0.0, 0.0, 1.0, 0.0],
    ])


def rasterize_gl(V, F, *, focal_px, cx, cy, width, height, near=1.0, cull_backfaces=True):
    """Rasterise with OpenGL (moderngl, headless EGL): the buffers behind
    ``fxlab.render.rasterize(..., backend="opengl")``, which checks the inputs and wraps them in a
    :class:`~fxlab.render.raster.Raster`.

    Parameters
    ----------
    V : (N, 3) float64 camera-frame vertices (mm); F : (T, 3) int64 triangles, both checked;
    focal_px, cx, cy : float px; width, height : int px; near : float mm; cull_backfaces : bool.

    Returns
    -------
    triangle_id (H, W) int32, bary (H, W, 3) float32, depth (H, W) float32 (``bary`` and ``depth``
    are views into one (H, W, 4) float32 array).

    Raises
    ------
    RenderBackendError
        When moderngl or an EGL OpenGL driver is missing (says which packages to install).
    """
    st = _context()
    ctx, mgl = st["ctx"], st["moderngl"]
    max_size = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
    if width > max_size or height > max_size:
        raise RenderBackendError(
            f"{width}x{height} exceeds this OpenGL driver's limit of {max_size} pixels a side; "
            "use backend='numba'.")
    ids = np.empty((height, width), dtype=np.int32)
    bz = np.empty((height, width, 4), dtype=np.float32)
    if F.shape[0] and V.shape[0]:
        # depth range of the geometry: precision of the depth buffer goes where the mesh is
        z = V[:, 2]
        zmax = float(z.max())
        zmin = float(z.min())
        z_near = near if zmin < near else max(near, 0.5 * zmin)
        z_far = max(2.0 * zmax, 2.0 * z_near)
        fbo, tex_id, tex_bz, _ = _framebuffer(st, width, height)
        _upload(st, V.astype(np.float32), F.astype(np.uint32))
        prog = st["prog"]
        prog["proj"].write(projection_matrix(focal_px, cx, cy, width, height, z_near, z_far)
                           .T.astype(np.float32).tobytes())  # GLSL wants column-major
        prog["cull"].value = bool(cull_backfaces)
        prog["cam"].value = (focal_px, cx, cy)
        fbo.use()
        ctx.viewport = (0, 0, width, height)
        ctx.enable_only(mgl.DEPTH_TEST)
        ctx.depth_func = "<"
        # R32I gets the bits of 0.0 (= 0, "empty"); RGBA32F gets (0, 0, 0, inf)
        fbo.clear(0.0, 0.0, 0.0, float("inf"), depth=1.0)
        st["vao"].render(mgl.TRIANGLES, vertices=3 * F.shape[0])
        tex_id.read_into(ids)
        tex_bz.read_into(bz)
        ids -= 1
    else:
        ids.fill(-1)
        bz[...] = (0.0, 0.0, 0.0, np.inf)
    return ids, bz[..., :3], bz[..., 3]


def release():
    """Free the OpenGL context and everything on it (a later call creates a new one)."""
    if "ctx" in _STATE:
        for fb in _STATE["fbos"].values():
            for obj in fb:
                obj.release()
        for name in ("vao", "vbo", "ibo", "prog"):
            if _STATE.get(name) is not None:
                _STATE[name].release()
        _STATE["ctx"].release()
    _STATE.clear()
