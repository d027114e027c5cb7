"""3D views of face meshes with PyVista: static images off screen, interactive views where a display
or a Jupyter widget backend (trame) is available.

* :func:`polydata` / :func:`model_polydata` build a :class:`pyvista.PolyData` from vertices and
  triangles (optionally with per-vertex colours or scalars);
* :func:`region_colors` paints the model's named regions; :func:`landmark_spheres` marks points;
* :func:`show_mesh` / :func:`plot_model` return an RGB image (``uint8`` array, always works off
  screen) or, with ``interactive=True``, show an interactive view;
* :func:`setup_pyvista` picks an off-screen window and a Jupyter backend that work headless.

Coordinates are fxlab's model frame (mm; x to the subject's left, y up, z towards the viewer):
the default camera looks at the face from the front (+z), y up.
"""
from __future__ import annotations

import os
import sys

import numpy as np

from ..core.errors import InvalidInputError
from ..core.images import linear_to_srgb

__all__ = ["setup_pyvista", "has_display", "polydata", "model_polydata", "region_colors", "REGION_PALETTE",
           "landmark_spheres", "make_plotter", "add_model", "view_camera", "screenshot", "show_mesh",
           "plot_model"]

#: Display colours (sRGB 0..255) of the regions, painted in this order (later wins).
REGION_PALETTE = {
    "head_and_neck": (176, 190, 205),
    "face": (236, 196, 160),
    "narrow_face": (244, 170, 130),
    "mouth_socket": (150, 60, 70),
    "gums_and_tongue": (210, 100, 110),
    "teeth": (250, 248, 235),
    "eye_socket_left": (110, 80, 120),
    "eye_socket_right": (110, 80, 120),
    "eyeball_left": (240, 240, 240),
    "eyeball_right": (240, 240, 240),
    "sclera_left": (245, 245, 245),
    "sclera_right": (245, 245, 245),
    "iris_left": (60, 110, 170),
    "iris_right": (60, 110, 170),
    "eyelashes_left": (40, 30, 25),
    "eyelashes_right": (40, 30, 25),
}
_OTHER = (200, 200, 200)


def has_display():
    """True when an X/Wayland display is available (always True on macOS and Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _in_ci():
    return any(os.environ.get(k) for k in ("CI", "FXLAB_HEADLESS", "NBCLIENT", "PYTEST_CURRENT_TEST"))


def setup_pyvista(notebook=None):
    """Configure PyVista for this machine and return the Jupyter backend chosen.

    Without a display: off-screen rendering through VTK's OSMesa window (no X server needed) and
    ``pyvista.OFF_SCREEN = True``. In a notebook: the ``"static"`` backend when headless or in
    CI / tests, else ``"trame"`` (interactive) when trame is installed, else ``"static"``. Under
    JupyterHub (``$JUPYTERHUB_SERVICE_PREFIX`` set) without a display, ``"trame"`` through
    ``jupyter-server-proxy``. ``$FXLAB_PYVISTA_BACKEND`` overrides the choice.

    Parameters
    ----------
    notebook : bool, optional
        Whether we run in Jupyter (default: detected).

    Returns
    -------
    str, the Jupyter backend (``"static"`` or ``"trame"``), or ``"none"`` outside notebooks.
    """
    if not has_display():
        # must be set before VTK creates its first render window
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkOSOpenGLRenderWindow")
    import pyvista as pv

    if not has_display():
        pv.OFF_SCREEN = True
    if notebook is None:
        notebook = "ipykernel" in sys.modules
    if not notebook:
        return "none"
    backend = "static"
    # a JupyterHub / remote lab has no display but can reach trame's server through jupyter-server-proxy
    hub = os.environ.get("JUPYTERHUB_SERVICE_PREFIX")
    if (has_display() or hub) and not _in_ci():
        try:
            import trame  # noqa: F401
            import trame_vtk  # noqa: F401
            backend = "trame"
        except ImportError:
            backend = "static"
    if backend == "trame" and hub and not has_display():
        pv.global_theme.trame.server_proxy_enabled = True
        pv.global_theme.trame.server_proxy_prefix = hub.rstrip("/") + "/proxy/"
    backend = os.environ.get("FXLAB_PYVISTA_BACKEND", backend)  # explicit choice wins (static, trame, ...)
    try:
        pv.set_jupyter_backend(backend)
    except Exception:  # an unusable trame set-up: fall back to images
        backend = "static"
        pv.set_jupyter_backend(backend)
    return backend


def _pv():
    setup_pyvista(notebook=False)
    import pyvista as pv
    return pv


def polydata(vertices, triangles, *, colors=None, scalars=None, scalar_name="scalars"):
    """A :class:`pyvista.PolyData` triangle mesh.

    Parameters
    ----------
    vertices : (N, 3) float, mm.
    triangles : (T, 3) int, 0-based.
    colors : (N, 3) float in [0, 1] (display / sRGB) or uint8, optional
        Stored as point array ``"RGB"`` (uint8), shown as true colours.
    scalars : (N,) float, optional, stored as point array ``scalar_name`` (shown with a colour map).

    Returns
    -------
    pyvista.PolyData
    """
    pv = _pv()
    v = np.asarray(vertices, dtype=np.float32)
    t = np.asarray(triangles, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InvalidInputError(f"vertices must have shape (N, 3), got {v.shape}")
    if t.ndim != 2 or t.shape[1] != 3 or (len(t) and (t.min() < 0 or t.max() >= len(v))):
        raise InvalidInputError(f"triangles must be (T, 3) ids into {len(v)} vertices")
    faces = np.hstack([np.full((len(t), 1), 3, np.int64), t]).ravel()
    mesh = pv.PolyData(v, faces)
    if colors is not None:
        c = np.asarray(colors)
        if c.shape[0] != len(v):
            raise InvalidInputError(f"colors must have {len(v)} rows, got {c.shape}")
        mesh.point_data["RGB"] = c[:, :3] if c.dtype == np.uint8 else (np.clip(c[:, :3], 0, 1) * 255 + 0.5).astype(np.uint8)
    if scalars is not None:
        s = np.asarray(scalars, dtype=np.float64).reshape(-1)
        if s.shape[0] != len(v):
            raise InvalidInputError(f"scalars must have {len(v)} values, got {s.shape}")
        mesh.point_data[scalar_name] = s
    return mesh


def region_colors(model, regions=None):
    """Per-vertex display colours (N, 3) uint8 that paint the model's named regions.

    Parameters
    ----------
    model : MorphableModel
    regions : list of region names, optional (default: those of :data:`REGION_PALETTE` present,
        in its order; later names paint over earlier ones, e.g. the iris over the eyeball).

    Returns
    -------
    colors : (N, 3) uint8; legend : list of ``(name, (r, g, b))`` of the regions painted.
    """
    names = [r for r in (regions or REGION_PALETTE) if r in model.vertex_regions]
    c = np.tile(np.asarray(_OTHER, np.uint8), (model.n_vertices, 1))
    legend = {}
    palette = list(REGION_PALETTE.values())
    for k, r in enumerate(names):
        col = REGION_PALETTE.get(r, palette[k % len(palette)])
        c[model.vertex_regions[r]] = col
        label = r.removesuffix("_left").removesuffix("_right")   # one legend entry per pair
        legend.setdefault(label, col)
    return c, list(legend.items())


def _kept_triangles(model, exclude_overlays=True, regions=None):
    keep = np.ones(model.n_triangles, bool)
    if regions is not None:
        keep[:] = False
        keep[model.region_triangles(*regions)] = True
    overlays = [r for r in model.meta.get("overlay_regions", []) if r in model.triangle_regions]
    if exclude_overlays and overlays:
        keep[model.region_triangles(*overlays)] = False
    return model.triangles[keep]


def model_polydata(model, vertices=None, *, color_by="albedo", gamma=None, exclude_overlays=True, regions=None):
    """A PolyData of a model instance with colours.

    Parameters
    ----------
    model : MorphableModel
    vertices : (N, 3) mm, optional (default the mean).
    color_by : ``"albedo"`` (the model's albedo, sRGB-encoded), ``"regions"`` (see
        :func:`region_colors`) or None.
    gamma : albedo coefficients for ``color_by="albedo"``.
    exclude_overlays : bool, leave out ICT's transparent overlay surfaces.
    regions : list of region names to show only those triangles, optional.

    Returns
    -------
    pyvista.PolyData (all N vertices, so ``mesh.points`` can be replaced by a new geometry).
    """
    v = model.mean if vertices is None else vertices
    colors = None
    if color_by == "albedo" and model.albedo_mean is not None:
        colors = linear_to_srgb(model.albedo(gamma))
    elif color_by == "regions":
        colors, _ = region_colors(model)
    elif color_by not in (None, "albedo"):
        raise InvalidInputError(f"color_by must be 'albedo', 'regions' or None, got {color_by!r}")
    return polydata(v, _kept_triangles(model, exclude_overlays, regions), colors=colors)


def landmark_spheres(points, radius=1.6):
    """Spheres (one PolyData) of ``radius`` mm at ``points`` (K, 3) mm, e.g. the 68 landmarks.

    The point array ``"landmark"`` holds each sphere's landmark index (for colouring).
    """
    pv = _pv()
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cloud = pv.PolyData(p)
    cloud.point_data["landmark"] = np.arange(len(p))
    return cloud.glyph(geom=pv.Sphere(radius=radius, theta_resolution=10, phi_resolution=10),
                       scale=False, orient=False)


def make_plotter(window_size=(512, 512), off_screen=None, background="white"):
    """A :class:`pyvista.Plotter`, off screen when there is no display (or when asked)."""
    pv = _pv()
    if off_screen is None:
        off_screen = not has_display() or pv.OFF_SCREEN
    pl = pv.Plotter(off_screen=off_screen, window_size=list(window_size))
    pl.set_background(background)
    return pl


def view_camera(plotter, vertices, view="front", zoom=1.0):
    """Point the camera at ``vertices`` (N, 3) mm from ``"front"`` (+z), ``"left"`` (subject's
    left, +x), ``"right"``, ``"top"`` or ``"three_quarter"``; y is up."""
    v = np.asarray(vertices, dtype=np.float64)
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    r = 0.5 * np.linalg.norm(v.max(axis=0) - v.min(axis=0))
    d = {"front": (0, 0, 1), "left": (1, 0, 0), "right": (-1, 0, 0), "top": (0, 1, 0.01),
         "three_quarter": (0.6, 0.15, 0.8)}.get(view)
    if d is None:
        raise InvalidInputError(f"unknown view {view!r}")
    d = np.asarray(d, float) / np.linalg.norm(d)
    dist = 3.2 * r / zoom
    plotter.camera_position = [tuple(c + dist * d), tuple(c), (0.0, 1.0, 0.0)]
    plotter.camera.view_angle = 30.0
    plotter.reset_camera_clipping_range()


def add_model(plotter, mesh, *, landmarks=None, landmark_color="crimson", legend=None, smooth=True):
    """Add a mesh (from :func:`polydata` / :func:`model_polydata`) and optional landmark points
    (K, 3) mm to ``plotter``. Returns ``(mesh_actor, landmark_polydata or None)``."""
    rgb = "RGB" in mesh.point_data
    actor = plotter.add_mesh(mesh, scalars="RGB" if rgb else None, rgb=rgb, color=None if rgb else "tan",
                             smooth_shading=smooth, specular=0.15, show_scalar_bar=False)
    lm = None
    if landmarks is not None:
        lm = landmark_spheres(landmarks)
        plotter.add_mesh(lm, color=landmark_color, smooth_shading=True)
    if legend:
        plotter.add_legend([[name.replace("_", " "), np.asarray(col) / 255.0] for name, col in legend],
                           bcolor=(0.55, 0.55, 0.55), size=(0.24, 0.04 * len(legend)), face="rectangle",
                           loc="upper left")
    return actor, lm


def screenshot(plotter):
    """The plotter's current image as (H, W, 3) uint8."""
    plotter.render()
    return np.asarray(plotter.screenshot(return_img=True))[..., :3].copy()


def show_mesh(vertices, triangles, *, colors=None, scalars=None, landmarks=None, view="front", zoom=1.0,
              window_size=(512, 512), interactive=False, cmap="viridis", clim=None, scalar_bar=None):
    """Render a triangle mesh; a static image by default, an interactive view on request.

    Parameters
    ----------
    vertices : (N, 3) mm; triangles : (T, 3) int.
    colors : (N, 3) display colours, optional; scalars : (N,) values shown with ``cmap``, optional.
    landmarks : (K, 3) mm points drawn as spheres, optional.
    view, zoom : see :func:`view_camera`.
    window_size : (width, height) in pixels.
    cmap, clim : colour map and (min, max) range for ``scalars`` (default: their range).
    scalar_bar : str, optional, title of a colour bar for ``scalars`` (None: no bar).
    interactive : bool
        ``False`` (default): return the image. ``True``: open an interactive window (with a
        display) or the Jupyter backend's view (``trame`` interactive, ``static`` image).

    Returns
    -------
    (H, W, 3) uint8 image, or whatever ``Plotter.show`` returns when interactive.

    Examples
    --------
    >>> img = show_mesh(model.mean, model.triangles, landmarks=model.mean[model.landmark_ids])  # doctest: +SKIP
    """
    mesh = polydata(vertices, triangles, colors=colors, scalars=scalars)
    pl = make_plotter(window_size, off_screen=None if interactive else True)
    if scalars is not None and colors is None:
        pl.add_mesh(mesh, scalars="scalars", cmap=cmap, clim=clim, smooth_shading=True,
                    show_scalar_bar=scalar_bar is not None,
                    scalar_bar_args={"title": scalar_bar or "", "vertical": False, "n_labels": 3,
                                     "fmt": "%.3g", "color": "black"})
        lm = None if landmarks is None else landmark_spheres(landmarks)
        if lm is not None:
            pl.add_mesh(lm, color="crimson")
    else:
        add_model(pl, mesh, landmarks=landmarks)
    view_camera(pl, mesh.points, view, zoom)
    if interactive:
        return pl.show()
    img = screenshot(pl)
    pl.close()
    return img


def plot_model(model, alpha=None, beta=None, *, gamma=None, color_by="albedo", landmarks=True, view="front",
               zoom=1.0, window_size=(512, 512), legend=False, interactive=False, exclude_overlays=True):
    """Render a model instance ``geometry(alpha, beta)`` with landmarks and colours.

    Parameters
    ----------
    model : MorphableModel
    alpha, beta, gamma : identity, expression and albedo coefficients (default zeros).
    color_by : ``"albedo"``, ``"regions"`` or None (see :func:`model_polydata`).
    landmarks : bool, draw the 68 landmark vertices as spheres.
    view, zoom, window_size, interactive : see :func:`show_mesh`.
    legend : bool, name the regions (with ``color_by="regions"``).

    Returns
    -------
    (H, W, 3) uint8 image (or the interactive view).
    """
    v = model.geometry(alpha, beta)
    mesh = model_polydata(model, v, color_by=color_by, gamma=gamma, exclude_overlays=exclude_overlays)
    pl = make_plotter(window_size, off_screen=None if interactive else True)
    lm = v[model.landmark_ids] if landmarks and model.landmark_ids is not None else None
    leg = region_colors(model)[1] if legend and color_by == "regions" else None
    add_model(pl, mesh, landmarks=lm, legend=leg)
    view_camera(pl, v, view, zoom)
    if interactive:
        return pl.show()
    img = screenshot(pl)
    pl.close()
    return img
