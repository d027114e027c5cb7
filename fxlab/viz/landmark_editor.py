"""An ipywidgets tool to correct landmarks by hand and save the corrected file.

ipywidgets' ``Image`` reports no click positions, so a point is chosen from a dropdown (or as the
point nearest to a typed position) and moved by typing its ``x, y`` or nudging it with arrow
buttons; the zoomed view is redrawn after every change and **Save** writes the landmark JSON
atomically. All the logic lives in plain methods (:meth:`LandmarkEditor.select`,
:meth:`~LandmarkEditor.set_point`, :meth:`~LandmarkEditor.move`, :meth:`~LandmarkEditor.render`,
:meth:`~LandmarkEditor.save`), so it works (and is tested) without a browser.

Examples
--------
>>> ed = LandmarkEditor("photo.jpg", "photo.json", path="photo_fixed.json")   # doctest: +SKIP
>>> ed.widget()         # in a notebook: pick point 8 (chin), type its position, press Save  # doctest: +SKIP
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError, LandmarkFileError
from ..core.images import to_uint8
from ..landmarks import LandmarkResult, group_of, read_landmarks
from ..landmarks.detect import load_image
from ..landmarks.scheme import MEDIAPIPE_GROUPS
from .landmarks import draw_landmarks


class LandmarkEditor:
    """Edit the landmarks of one face: 68 iBUG points or MediaPipe's 478.

    Parameters
    ----------
    image : ndarray (H, W[, C]) or path
        The photo (uint8 or float [0, 1]).
    landmarks : LandmarkResult, (68, 2) or (478, 2) array, or path of a landmark JSON / .pts file
        (either scheme; saved in the scheme it came in)
        The points to correct (copied; the original is kept for :meth:`reset`).
    path : str or Path, optional
        Where :meth:`save` (and the Save button) writes the corrected JSON.
    margin : float
        The view shows the landmarks' bounding box enlarged by this fraction on each side.
    display_width : int
        Width of the rendered view in screen pixels.
    """

    def __init__(self, image, landmarks, *, path=None, margin=0.35, display_width=480):

        self.image, self.image_name = load_image(image)
        H, W = self.image.shape[:2]
        try:
            if isinstance(landmarks, (str, os.PathLike)):
                landmarks = read_landmarks(landmarks)
            if not isinstance(landmarks, LandmarkResult):
                landmarks = LandmarkResult(points=landmarks, backend="manual")
            landmarks.check_image_size((W, H), name=f"the image ({self.image_name})")
        except LandmarkFileError as e:
            raise InvalidInputError(str(e)) from None
        self.result = landmarks.copy()
        if self.result.image_size is None:
            self.result.image_size = (W, H)
        self.original = self.result.points.copy()
        self.path = Path(path) if path is not None else None
        self.margin = float(margin)
        self.display_width = int(display_width)
        self.index = 0
        self._ui = None
        self._syncing = False

    # -- logic ---------------------------------------------------------------------------------
    @property
    def points(self):
        """The current points, (n, 2) float64 pixels (n = 68 or 478; a view: edit through the methods)."""
        return self.result.points

    def select(self, index):
        """Make point ``index`` (0-67) the one being edited."""
        i = int(index)
        if not 0 <= i < len(self.result.points):
            raise InvalidInputError(f"a landmark index is 0-{len(self.result.points) - 1}, got {index}")
        self.index = i
        self._refresh()
        return i

    def nearest(self, x, y):
        """Index of the point nearest to image position (x, y) in pixels (the 'click' of this tool)."""
        return int(np.argmin(np.linalg.norm(self.points - np.array([float(x), float(y)]), axis=1)))

    def select_nearest(self, x, y):
        """Select the point nearest to (x, y); returns its index."""
        return self.select(self.nearest(x, y))

    def set_point(self, x, y, index=None):
        """Move point ``index`` (default: the selected one) to (x, y) pixels; returns its index."""
        i = self.index if index is None else int(index)
        if not 0 <= i < len(self.result.points):
            raise InvalidInputError(f"a landmark index is 0-{len(self.result.points) - 1}, got {index}")
        x, y = float(x), float(y)
        W, H = self.result.image_size
        if not (np.isfinite(x) and np.isfinite(y)):
            raise InvalidInputError(f"a landmark position must be finite, got ({x}, {y})")
        # keep points on the image (a typo should not send a point kilometres away)
        self.result.points[i] = (min(max(x, -0.5), W - 0.5), min(max(y, -0.5), H - 0.5))
        self._refresh()
        return i

    def move(self, dx, dy, index=None):
        """Shift a point (default: the selected one) by (dx, dy) pixels."""
        i = self.index if index is None else int(index)
        x, y = self.points[i]
        return self.set_point(x + float(dx), y + float(dy), index=i)

    def reset(self, index=None):
        """Undo the edits of one point (or of all, with ``index=None``)."""
        if index is None:
            self.result.points[:] = self.original
        else:
            self.result.points[int(index)] = self.original[int(index)]
        self._refresh()

    def changed(self):
        """Indices of the points that differ from the original."""
        return np.flatnonzero(np.any(self.points != self.original, axis=1))

    def view_window(self):
        """The zoomed region ``(c0, r0, c1, r1)`` (pixel columns/rows, end-exclusive) around the points."""
        W, H = self.result.image_size
        lo, hi = self.original.min(0), self.original.max(0)
        size = hi - lo
        m = self.margin * max(size.max(), 8.0)
        c0, r0 = int(np.floor(max(lo[0] - m, 0))), int(np.floor(max(lo[1] - m, 0)))
        c1, r1 = int(np.ceil(min(hi[0] + m + 1, W))), int(np.ceil(min(hi[1] + m + 1, H)))
        return c0, r0, max(c1, c0 + 2), max(r1, r0 + 2)

    def render(self):
        """The zoomed view with all points and the selected one highlighted.

        Returns
        -------
        ndarray (h, display_width, 3) uint8 RGB. View pixel ``(i, j)`` shows image point
        ``x = c0 - 0.5 + (j + 0.5) / k``, ``y = r0 - 0.5 + (i + 0.5) / k`` with ``k`` the zoom.
        """
        import cv2

        c0, r0, c1, r1 = self.view_window()
        k = self.display_width / float(c1 - c0)
        crop = to_uint8(self.image[r0:r1, c0:c1])
        big = cv2.resize(crop, (self.display_width, max(1, int(round((r1 - r0) * k)))),
                         interpolation=cv2.INTER_CUBIC if k > 1 else cv2.INTER_AREA)
        # image -> view coordinates, pixel centres kept exact
        pts = (self.points - [c0 - 0.5, r0 - 0.5]) * k - 0.5
        return draw_landmarks(big, pts, highlight=self.index, numbers=k >= 2.5,
                              radius=max(2.0, 0.6 * k ** 0.5 * 2), thickness=1)

    def png_bytes(self):
        """:meth:`render` encoded as PNG bytes (what the widget shows)."""
        import cv2
        ok, buf = cv2.imencode(".png", self.render()[..., ::-1])
        return buf.tobytes()

    def save(self, path=None):
        """Write the corrected landmarks as JSON (``.pts`` by suffix) atomically; returns the path."""
        p = Path(path) if path is not None else self.path
        if p is None:
            raise InvalidInputError("no file to save to: give path= to LandmarkEditor or to save()")
        self.result.backend = "manual" if len(self.changed()) else self.result.backend
        self.result.save(p)
        return p

    # -- widget --------------------------------------------------------------------------------
    def widget(self):
        """The ipywidgets user interface (built once): point selector, x/y, nudges, view, Save."""
        if self._ui is None:
            self._build()
        return self._ui["box"]

    def _build(self):
        import ipywidgets as w

        ui = {}
        if len(self.points) == 68:
            options = [(f"{i}: {group_of(i)}", i) for i in range(68)]
        else:
            where = {int(j): g for g, idx in MEDIAPIPE_GROUPS.items() for j in idx}
            options = [(f"{i}: {where.get(i, 'mesh')}", i) for i in range(len(self.points))]
        ui["point"] = w.Dropdown(options=options, value=self.index,
                                 description="point")
        ui["x"] = w.FloatText(value=float(self.points[self.index, 0]), description="x (px)", step=0.5)
        ui["y"] = w.FloatText(value=float(self.points[self.index, 1]), description="y (px)", step=0.5)
        ui["step"] = w.FloatText(value=1.0, description="nudge (px)", step=0.5)
        ui["nudge"] = {}
        for label, d in (("\u2190", (-1, 0)), ("\u2192", (1, 0)), ("\u2191", (0, -1)), ("\u2193", (0, 1))):
            b = w.Button(description=label, layout=w.Layout(width="40px"))
            b.on_click(lambda _b, d=d: self.move(d[0] * ui["step"].value, d[1] * ui["step"].value))
            ui["nudge"][d] = b
        ui["near_x"] = w.FloatText(description="near x")
        ui["near_y"] = w.FloatText(description="near y")
        ui["pick"] = w.Button(description="pick nearest")
        ui["pick"].on_click(lambda _b: self.select_nearest(ui["near_x"].value, ui["near_y"].value))
        ui["reset"] = w.Button(description="reset point")
        ui["reset"].on_click(lambda _b: self.reset(self.index))
        ui["save"] = w.Button(description="Save", button_style="success")
        ui["status"] = w.Label(value="")
        ui["image"] = w.Image(value=self.png_bytes(), format="png", width=self.display_width)

        def on_save(_b):
            try:
                p = self.save()
                ui["status"].value = f"saved {p} ({len(self.changed())} point(s) corrected)"
            except Exception as e:  # show any failure in the UI instead of losing it in a callback
                ui["status"].value = f"not saved: {e}"
        ui["save"].on_click(on_save)

        ui["point"].observe(lambda ch: None if self._syncing else self.select(ch["new"]), names="value")
        ui["x"].observe(lambda ch: None if self._syncing else self.set_point(ch["new"], self.points[self.index, 1]),
                        names="value")
        ui["y"].observe(lambda ch: None if self._syncing else self.set_point(self.points[self.index, 0], ch["new"]),
                        names="value")
        nudges = w.HBox(list(ui["nudge"].values()) + [ui["step"]])
        controls = w.VBox([ui["point"], ui["x"], ui["y"], nudges,
                           w.HBox([ui["near_x"], ui["near_y"], ui["pick"]]),
                           w.HBox([ui["reset"], ui["save"]]), ui["status"]])
        ui["box"] = w.VBox([ui["image"], controls])
        self._ui = ui

    def _refresh(self):
        """Bring the widgets in line with the state (no-op before :meth:`widget` is called)."""
        if self._ui is None:
            return
        self._syncing = True
        try:
            self._ui["point"].value = self.index
            self._ui["x"].value = float(self.points[self.index, 0])
            self._ui["y"].value = float(self.points[self.index, 1])
        finally:
            self._syncing = False
        self._ui["image"].value = self.png_bytes()
