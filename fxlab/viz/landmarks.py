"""Drawing landmarks (68 iBUG points or MediaPipe's 478) and face boxes onto images."""
from __future__ import annotations

import numpy as np

from ..core.errors import InvalidInputError
from ..core.images import as_rgb_float, to_uint8
from ..landmarks.scheme import CLOSED_GROUPS, GROUPS, MEDIAPIPE_GROUPS

#: RGB (0-255) per landmark group, used when ``color`` is None
GROUP_COLORS = {
    "jaw": (255, 140, 0),
    "brow_left": (255, 230, 0), "brow_right": (255, 230, 0),
    "nose_bridge": (0, 200, 255), "nose_lower": (0, 200, 255),
    "eye_left": (0, 255, 90), "eye_right": (0, 255, 90),
    "mouth_outer": (255, 60, 160), "mouth_inner": (255, 60, 160),
    # MediaPipe's outlines
    "face_oval": (255, 140, 0), "iris_left": (0, 200, 255), "iris_right": (0, 200, 255),
}
#: colour of the MediaPipe mesh points outside the outlines
MESH_COLOR = (235, 235, 235)

_SHIFT = 4  # OpenCV fixed-point bits: sub-pixel drawing


def _rgb255(c):
    """RGB colour: floats in [0, 1] (all <= 1) or 0-255 -> tuple of 0-255 ints."""
    c = tuple(float(v) for v in c)
    if len(c) != 3:
        raise InvalidInputError(f"a colour must be 3 numbers (RGB), got {c}")
    k = 255.0 if max(c) <= 1.0 else 1.0
    return tuple(int(round(min(max(v * k, 0), 255))) for v in c)


def _fx(p):
    return tuple(int(round(float(v) * (1 << _SHIFT))) for v in p)


def draw_landmarks(image, points, *, color=None, radius=None, thickness=None, lines=True,
                   boxes=None, box_labels=None, numbers=False, highlight=None, highlight_color=(255, 0, 0),
                   alpha=1.0):
    """Draw landmarks (68 iBUG points or MediaPipe's 478; optionally face boxes) on a copy of an image.

    Parameters
    ----------
    image : ndarray (H, W), (H, W, 3) or (H, W, 4)
        uint8, or float in [0, 1]; not modified.
    points : (68, 2) or (478, 2) array, or LandmarkResult, or None
        ``(x, y)`` pixels, origin at the centre of the top-left pixel (drawn with sub-pixel
        precision). ``None``: draw only the boxes.
    color : RGB tuple or None
        One colour for all points (0-255, or floats in [0, 1]); ``None`` colours each group
        (:data:`GROUP_COLORS`: the jaw contour orange, brows yellow, nose cyan, eyes green, mouth
        pink).
    radius, thickness : float, int, optional
        Point radius and line width in pixels (default: from the face size).
    lines : bool
        Join the points of each group (eyes and lips closed).
    boxes : (n, 4) array, optional
        Face boxes ``(x0, y0, x1, y1)`` (edges in pixels) to outline.
    box_labels : list of str, optional
        A label per box (default ``"0"``, ``"1"``, ...).
    numbers : bool
        Write each point's index (0-67) beside it.
    highlight : int, optional
        Index of a point drawn larger, in ``highlight_color``.
    alpha : float
        Opacity of the drawing (1: opaque).

    Returns
    -------
    ndarray, shape (H, W, 3), uint8 RGB
    """
    import cv2

    base = np.asarray(image)
    base = base if base.dtype == np.uint8 and base.ndim == 3 and base.shape[2] == 3 else to_uint8(as_rgb_float(base))
    canvas = np.ascontiguousarray(base.copy())
    H, W = canvas.shape[:2]
    pts = None
    if points is not None:
        pts = np.asarray(getattr(points, "points", points), dtype=np.float64)
        if pts.shape not in ((68, 2), (478, 2)):
            raise InvalidInputError(f"points must have shape (68, 2) or (478, 2), got {pts.shape}")
    scale = max(H, W) / 100.0
    if pts is not None and np.all(np.isfinite(pts)):
        size = float(np.ptp(pts, axis=0).max())
        scale = max(size / 40.0, 0.5)
    r = float(radius) if radius is not None else max(1.0, 0.9 * scale)
    t = int(thickness) if thickness is not None else max(1, int(round(0.4 * scale)))

    if boxes is not None:
        b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        for i, bb in enumerate(b):
            # edges -> the centres of the outermost pixels, so the outline lies on the box
            cv2.rectangle(canvas, _fx((bb[0] + 0.5, bb[1] + 0.5)), _fx((bb[2] - 0.5, bb[3] - 0.5)), (255, 255, 0),
                          max(1, t), cv2.LINE_AA, _SHIFT)
            label = box_labels[i] if box_labels is not None else str(i)
            fs = max(0.4, 0.01 * (bb[3] - bb[1]))
            cv2.putText(canvas, label, (int(bb[0] + 2), int(bb[1] + 2) + int(22 * fs)), cv2.FONT_HERSHEY_SIMPLEX,
                        fs, (255, 255, 0), max(1, t), cv2.LINE_AA)
    dense = pts is not None and len(pts) == 478
    if dense:  # the mesh points small, the outlines drawn as for the 68 points
        rm = int(round(max(0.5, 0.35 * r) * (1 << _SHIFT)))
        cm = _rgb255(color) if color is not None else MESH_COLOR
        for p in pts:
            cv2.circle(canvas, _fx(p), rm, cm, -1, cv2.LINE_AA, _SHIFT)
    if pts is not None:
        groups = MEDIAPIPE_GROUPS if dense else GROUPS
        closed = tuple(MEDIAPIPE_GROUPS) if dense else CLOSED_GROUPS
        for name, idx in groups.items():
            c = _rgb255(color) if color is not None else GROUP_COLORS[name]
            if lines:
                poly = np.array([_fx(p) for p in pts[idx]], np.int32).reshape(-1, 1, 2)
                cv2.polylines(canvas, [poly], name in closed, c, max(1, t // 2 or 1), cv2.LINE_AA, _SHIFT)
            if dense:
                continue
            for j in idx:
                cv2.circle(canvas, _fx(pts[j]), int(round(r * (1 << _SHIFT))), c, -1, cv2.LINE_AA, _SHIFT)
        if numbers:
            fs = max(0.25, 0.1 * scale)
            for j, p in enumerate(pts):
                cv2.putText(canvas, str(j), (int(p[0] + r + 1), int(p[1] - r - 1)), cv2.FONT_HERSHEY_SIMPLEX,
                            fs, (255, 255, 255), 1, cv2.LINE_AA)
        if highlight is not None:
            h = int(highlight)
            if not 0 <= h < len(pts):
                raise InvalidInputError(f"highlight must be a point index 0-{len(pts) - 1}, got {highlight}")
            hc = _rgb255(highlight_color)
            cv2.circle(canvas, _fx(pts[h]), int(round(2.5 * r * (1 << _SHIFT))), hc, max(1, t), cv2.LINE_AA, _SHIFT)
            cv2.circle(canvas, _fx(pts[h]), int(round(r * (1 << _SHIFT))), hc, -1, cv2.LINE_AA, _SHIFT)
    if alpha < 1.0:
        canvas = (alpha * canvas.astype(np.float32) + (1 - alpha) * base.astype(np.float32) + 0.5).astype(np.uint8)
    return canvas
