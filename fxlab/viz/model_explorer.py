"""An ipywidgets explorer of the morphable model: sliders for the leading identity modes and for
named expressions, updating a PyVista 3D view (interactive with the trame backend, a static image
otherwise).

The update logic lives in :class:`ModelExplorer` and needs no browser: set slider values (or call
:meth:`ModelExplorer.set`) and :meth:`ModelExplorer.update` recomputes
``geometry = mean + E_id alpha + E_exp beta``, moves the mesh points and landmark spheres in place,
re-renders and refreshes the static image.

Examples
--------
>>> import fxlab
>>> from fxlab.viz.model_explorer import ModelExplorer
>>> ex = ModelExplorer(fxlab.load_model())          # doctest: +SKIP
>>> ex.set(jawOpen=0.6, identity={0: 2.0})           # doctest: +SKIP
>>> ex                                                # doctest: +SKIP
"""
from __future__ import annotations

import io

import numpy as np

from ..core.errors import InvalidInputError
from . import mesh3d

__all__ = ["ModelExplorer", "DEFAULT_EXPRESSIONS"]

#: Expressions that get a slider by default (those present in the model).
DEFAULT_EXPRESSIONS = ("jawOpen", "mouthSmile_L", "mouthSmile_R", "eyeBlink_L", "eyeBlink_R", "browInnerUp_L",
                       "browInnerUp_R", "mouthPucker", "browDown_L", "cheekPuff_L")


def _png(img):
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


class ModelExplorer:
    """Sliders for identity modes and expressions, and a 3D view that follows them.

    Parameters
    ----------
    model : MorphableModel
    n_identity : int
        Number of leading identity modes with a slider (coefficient range +-3, the N(0, 1) prior).
    expressions : sequence of str
        Expression names with a slider (range [0, 1] for blendshapes, +-3 for PCA expressions);
        names the model lacks are skipped.
    mode : ``"auto"`` | ``"static"`` | ``"interactive"``
        ``"static"``: an :class:`ipywidgets.Image` re-rendered off screen on every change (works
        headless and in saved notebooks). ``"interactive"``: the PyVista trame widget, updated in
        place. ``"auto"``: interactive when :func:`fxlab.viz.mesh3d.setup_pyvista` picks trame.
    color_by : ``"albedo"`` | ``"regions"`` | None
    landmarks : bool, show the 68 landmarks as spheres that move with the mesh.
    window_size : (width, height) pixels.
    view : camera view (see :func:`fxlab.viz.mesh3d.view_camera`).

    Attributes
    ----------
    alpha : (K,) current identity coefficients; beta : (M,) current expression weights.
    sliders : dict name -> ipywidgets.FloatSlider (``"id0"``, ``"id1"``, ... and expression names).
    mesh : pyvista.PolyData shown; image : ipywidgets.Image (static mode) or None.
    n_updates : int, number of renders so far.
    """

    def __init__(self, model, *, n_identity=5, expressions=DEFAULT_EXPRESSIONS, mode="auto", color_by="albedo",
                 landmarks=True, window_size=(480, 480), view="front", continuous=False):
        import ipywidgets as widgets

        if mode not in ("auto", "static", "interactive"):
            raise InvalidInputError(f"mode must be 'auto', 'static' or 'interactive', got {mode!r}")
        backend = mesh3d.setup_pyvista()
        self.mode = ("interactive" if backend == "trame" else "static") if mode == "auto" else mode
        self.model = model
        self.n_identity = int(min(n_identity, model.n_identity))
        self.expressions = [e for e in expressions if e in model.expression_names]
        self._exp_index = {e: model.expression_names.index(e) for e in self.expressions}
        self.alpha = np.zeros(model.n_identity)
        self.beta = np.zeros(model.n_expression)
        self.show_landmarks = bool(landmarks and model.landmark_ids is not None)
        self.n_updates = 0
        self._hold = False

        self.mesh = mesh3d.model_polydata(model, color_by=color_by)
        self.plotter = mesh3d.make_plotter(window_size, off_screen=self.mode == "static")
        _, self.landmark_mesh = mesh3d.add_model(
            self.plotter, self.mesh, landmarks=model.mean[model.landmark_ids] if self.show_landmarks else None)
        mesh3d.view_camera(self.plotter, model.mean, view)

        lo_hi = (0.0, 1.0) if model.expression_kind == "blendshape" else (-3.0, 3.0)
        style = {"description_width": "110px"}
        layout = widgets.Layout(width="340px")
        self.sliders = {}
        for k in range(self.n_identity):
            self.sliders[f"id{k}"] = widgets.FloatSlider(value=0.0, min=-3.0, max=3.0, step=0.1,
                                                         description=f"identity {k}", style=style, layout=layout,
                                                         continuous_update=continuous)
        for e in self.expressions:
            self.sliders[e] = widgets.FloatSlider(value=0.0, min=lo_hi[0], max=lo_hi[1], step=0.05, description=e,
                                                  style=style, layout=layout, continuous_update=continuous)
        for s in self.sliders.values():
            s.observe(self._on_change, names="value")
        self.reset_button = widgets.Button(description="reset", layout=widgets.Layout(width="100px"))
        self.reset_button.on_click(lambda _: self.reset())
        self.image = widgets.Image(format="png", width=window_size[0], height=window_size[1]) \
            if self.mode == "static" else None
        self._view = None

    # -- state ------------------------------------------------------------------------------------
    def coefficients(self):
        """The current ``(alpha (K,), beta (M,))`` (copies)."""
        return self.alpha.copy(), self.beta.copy()

    def geometry(self):
        """Vertices (N, 3) mm for the current sliders."""
        return self.model.geometry(self.alpha, self.beta)

    def set(self, identity=None, **expressions):
        """Set several sliders at once and update once.

        Parameters
        ----------
        identity : dict ``{mode: value}`` or sequence of leading values, optional.
        **expressions : expression weights by name (e.g. ``jawOpen=0.7``).
        """
        self._hold = True
        try:
            if identity is not None:
                items = identity.items() if isinstance(identity, dict) else enumerate(identity)
                for k, val in items:
                    if f"id{k}" not in self.sliders:
                        raise InvalidInputError(f"identity mode {k} has no slider (n_identity={self.n_identity})")
                    self.sliders[f"id{k}"].value = float(val)
            for name, val in expressions.items():
                if name not in self.sliders:
                    raise InvalidInputError(f"no slider for expression {name!r}; sliders: {', '.join(self.expressions)}")
                self.sliders[name].value = float(val)
        finally:
            self._hold = False
        return self.update()

    def reset(self):
        """All sliders to zero (the mean face), then update."""
        return self.set(identity={k: 0.0 for k in range(self.n_identity)}, **{e: 0.0 for e in self.expressions})

    def _read_sliders(self):
        for k in range(self.n_identity):
            self.alpha[k] = self.sliders[f"id{k}"].value
        for e, j in self._exp_index.items():
            self.beta[j] = self.sliders[e].value

    def _on_change(self, _change):
        if not self._hold:
            self.update()

    # -- view -------------------------------------------------------------------------------------
    def update(self):
        """Recompute the geometry from the sliders, move the mesh and landmarks, re-render.

        Returns
        -------
        (H, W, 3) uint8 image of the new view (in static mode also shown in :attr:`image`).
        """
        self._read_sliders()
        v = self.geometry()
        self.mesh.points = v.astype(np.float32)
        if self.show_landmarks:
            self.landmark_mesh.copy_from(mesh3d.landmark_spheres(v[self.model.landmark_ids]))
        self.n_updates += 1
        img = mesh3d.screenshot(self.plotter)
        if self.image is not None:
            self.image.value = _png(img)
        return img

    def view_widget(self):
        """The 3D view: the static image, or PyVista's trame widget."""
        if self.image is not None:
            return self.image
        if self._view is None:
            self._view = self.plotter.show(jupyter_backend="trame", return_viewer=True)
        return self._view

    def widget(self):
        """Sliders beside the view, as one ipywidgets box."""
        import ipywidgets as widgets
        if self.n_updates == 0:
            self.update()
        ident = [widgets.HTML("<b>identity (N(0,1) prior)</b>")] + [self.sliders[f"id{k}"] for k in range(self.n_identity)]
        expr = [widgets.HTML("<b>expressions (blendshape weights)</b>")] + [self.sliders[e] for e in self.expressions]
        return widgets.HBox([widgets.VBox(ident + expr + [self.reset_button]), self.view_widget()])

    def _ipython_display_(self):
        from IPython.display import display
        display(self.widget())

    def close(self):
        """Release the render window."""
        self.plotter.close()
