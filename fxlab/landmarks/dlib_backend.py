"""dlib: HOG + linear SVM frontal face detector and the 68-point shape predictor.

The predictor weights ship in the ``face-recognition-models`` package (nothing is downloaded).
They were trained on the iBUG 300-W data, whose licence **excludes commercial use**.

dlib wants ``uint8`` RGB (or gray) arrays that are C-contiguous; everything here passes exactly
that (:func:`to_dlib_image`).
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from ..core.errors import FxlabError, InvalidInputError
from ..core.images import as_rgb_float, to_uint8
from .result import largest_first

#: faces whose boxes overlap more than this (intersection over union) are one face
MERGE_IOU = 0.4
#: ... or when this fraction of the smaller box lies inside the larger one
MERGE_CONTAINED = 0.8
#: the extra upsampling after a miss is skipped when the upsampled image would exceed this
RETRY_MAX_PIXELS = 64_000_000


class LandmarkModelError(FxlabError):
    """A landmark or face-detection model file is missing, unreadable or of the wrong kind."""


#: the predictor file inside the ``face-recognition-models`` package
PREDICTOR_FILE = ("models", "shape_predictor_68_face_landmarks.dat")


def default_predictor_path():
    """Path of ``shape_predictor_68_face_landmarks.dat`` from ``face-recognition-models``.

    Found with :func:`importlib.util.find_spec`, which locates the package without importing it:
    its ``__init__`` imports ``pkg_resources`` (about 1.3 s of a cold command line).
    """
    import importlib.util

    try:
        spec = importlib.util.find_spec("face_recognition_models")
    except (ImportError, ValueError):
        spec = None
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    for folder in locations:
        p = Path(folder).joinpath(*PREDICTOR_FILE)
        if p.is_file():
            return p
    if spec is None:
        raise LandmarkModelError("the dlib 68-point model ships in the package 'face-recognition-models': "
                                 "pip install face-recognition-models (or pass model_path=...)")
    raise LandmarkModelError(f"face-recognition-models is installed ({', '.join(locations) or spec.origin}) but "
                             f"{'/'.join(PREDICTOR_FILE)} is not in it; reinstall it: "
                             "pip install --force-reinstall face-recognition-models (or pass model_path=...)")


def _import_dlib():
    try:
        import dlib
    except ImportError:
        raise LandmarkModelError("the dlib backend needs dlib: pip install dlib-bin") from None
    return dlib


@functools.lru_cache(maxsize=1)
def face_detector():
    """dlib's HOG frontal face detector (loaded once, cached)."""
    return _import_dlib().get_frontal_face_detector()


@functools.lru_cache(maxsize=4)
def _predictor(path, mtime):
    dlib = _import_dlib()
    try:
        sp = dlib.shape_predictor(path)
    except RuntimeError as e:
        raise LandmarkModelError(f"cannot load {path} as a dlib shape predictor ({str(e).strip().splitlines()[0]}); "
                                 "pass a dlib .dat shape-predictor file") from None
    n = sp(np.zeros((32, 32, 3), np.uint8), dlib.rectangle(0, 0, 31, 31)).num_parts
    if n != 68:
        raise LandmarkModelError(f"{path} predicts {n} points; fxlab needs a 68-point (iBUG) model")
    return sp


def shape_predictor(path=None):
    """The dlib shape predictor in ``path`` (default: the 68-point model), loaded once and cached."""
    path = Path(path) if path is not None else default_predictor_path()
    if not path.is_file():
        raise LandmarkModelError(f"shape-predictor file not found: {path}")
    return _predictor(str(path), path.stat().st_mtime_ns)


def to_dlib_image(image):
    """(H, W, 3) or (H, W) image, float [0, 1] or uint8 -> C-contiguous uint8 RGB (H, W, 3)."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        a = to_uint8(as_rgb_float(a))
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    elif a.ndim == 3 and a.shape[2] != 3:
        a = to_uint8(as_rgb_float(a))
    return np.ascontiguousarray(a, dtype=np.uint8)


def _rect_to_box(r):
    """dlib rectangle (inclusive pixel indices) -> box edges (x0, y0, x1, y1)."""
    return np.array([r.left() - 0.5, r.top() - 0.5, r.right() + 0.5, r.bottom() + 0.5])


def box_to_rect(box):
    """Box edges (x0, y0, x1, y1) -> dlib rectangle of the pixels it covers (rounded)."""
    dlib = _import_dlib()
    x0, y0, x1, y1 = (float(v) for v in box)
    left, top = int(round(x0 + 0.5)), int(round(y0 + 0.5))
    right, bottom = int(round(x1 - 0.5)), int(round(y1 - 0.5))
    return dlib.rectangle(left, top, max(right, left + 1), max(bottom, top + 1))


def _overlap(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area_a = (a[2] - a[0]) * (a[3] - a[1])
    area_b = (b[2] - b[0]) * (b[3] - b[1])
    return inter / (area_a + area_b - inter), inter / min(area_a, area_b)


def merge_boxes(boxes, scores):
    """Non-maximum suppression: keep the best-scoring box of each group of overlapping boxes.

    Parameters
    ----------
    boxes : (n, 4) array of box edges; scores : (n,) array.

    Returns
    -------
    boxes : (m, 4), scores : (m,), sorted by decreasing box area (face 0 is the largest).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    keep = []
    for i in np.argsort(-scores, kind="stable"):
        if all(max(_overlap(boxes[i], boxes[k])[0] / MERGE_IOU, _overlap(boxes[i], boxes[k])[1] / MERGE_CONTAINED) <= 1.0
               for k in keep):
            keep.append(i)
    keep = np.array(keep, dtype=int)
    if keep.size == 0:
        return np.zeros((0, 4)), np.zeros(0)
    order = keep[largest_first(boxes[keep], scores[keep])]
    return boxes[order], scores[order]


def _scale_down(image_u8, max_side):
    """Downscale so the larger side is <= max_side; return (small image, (sx, sy) full/small)."""
    h, w = image_u8.shape[:2]
    if max_side is None or max(w, h) <= max_side:
        return image_u8, (1.0, 1.0)
    import cv2
    s = max(w, h) / float(max_side)
    ws, hs = max(1, int(round(w / s))), max(1, int(round(h / s)))
    small = cv2.resize(image_u8, (ws, hs), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(small), (w / ws, h / hs)


def map_to_full(xy, scale):
    """Map coordinates from a resized copy back to the full image, pixel centres kept exact.

    ``x_full = (x_small + 0.5) * sx - 0.5`` (and likewise y): the *edges* of the image, not the
    pixel centres, scale by ``s``. Works on points (..., 2) and on boxes (..., 4).
    """
    a = np.asarray(xy, dtype=np.float64)
    sx, sy = scale
    s = np.array([sx, sy] * (a.shape[-1] // 2))
    return (a + 0.5) * s - 0.5


def detect_faces(image, *, upsample=1, max_side=1600, threshold=0.0, retry=True, merge_levels=False, name=None):
    """Find frontal faces with dlib's HOG detector.

    The detector runs on the image upsampled ``2^upsample`` times. With ``merge_levels=True`` it
    runs for every k in ``0..upsample`` and merges the detections: dlib's pyramid steps by 5/6, and
    the levels of successive k interleave, so together they sample face sizes about twice as
    densely (one k alone misses faces that fall between its scales) at about 25 % more time. Images with a side longer than ``max_side`` are searched on a downscaled
    copy and the boxes mapped back (:func:`map_to_full`). If nothing is found and ``retry`` is
    true, the level ``k = upsample + 1`` is tried once more.

    Parameters
    ----------
    image : ndarray (H, W, 3) or (H, W)
        uint8, or float in [0, 1].
    upsample : int
        Highest number of 2x upsamplings (0-3). 1 finds faces down to about 40 pixels.
    max_side : int or None
        Longest image side searched at full size (pixels); ``None``: never downscale.
    threshold : float
        Detector score threshold (dlib's ``adjust_threshold``; lower finds more, and more false
        faces).
    retry : bool
        Try one more upsampling when no face is found.
    merge_levels : bool
        Also search the lower upsampling levels and merge (finds more faces, slower).
    name : str, optional
        Image name for messages.

    Returns
    -------
    boxes : ndarray, shape (n, 4), float64
        Box edges ``(x0, y0, x1, y1)`` in full-image pixels, sorted by decreasing area.
    scores : ndarray, shape (n,), float64
        Detector scores (SVM margins).
    """
    try:
        upsample = int(upsample)
    except (TypeError, ValueError):
        raise InvalidInputError(f"upsample must be an integer 0-3, got {upsample!r}") from None
    if not 0 <= upsample <= 3:
        raise InvalidInputError(f"upsample must be between 0 and 3, got {upsample}")
    if max_side is not None and int(max_side) < 64:
        raise InvalidInputError(f"max_side must be at least 64 pixels (or None), got {max_side}")
    img = to_dlib_image(image)
    small, scale = _scale_down(img, None if max_side is None else int(max_side))
    det = face_detector()
    boxes, scores = [], []

    def run(k):
        try:
            rects, sc, _ = det.run(small, k, float(threshold))
        except RuntimeError as e:
            raise FxlabError(f"dlib's face detector failed on {name or 'the image'}: {e}") from None
        boxes.extend(_rect_to_box(r) for r in rects)
        scores.extend(sc)

    for k in (range(upsample + 1) if merge_levels else [upsample]):
        run(k)
    h, w = small.shape[:2]
    if not boxes and retry and w * h * 4 ** (upsample + 1) <= RETRY_MAX_PIXELS:
        run(upsample + 1)
    b, s = merge_boxes(boxes, scores)
    return map_to_full(b, scale), s


def predict_points(image, box, *, model_path=None):
    """Run the 68-point shape predictor inside a face box.

    Parameters
    ----------
    image : ndarray (H, W, 3) uint8 (C-contiguous RGB; see :func:`to_dlib_image`)
    box : (4,) box edges (x0, y0, x1, y1) in pixels
    model_path : optional path of another dlib 68-point ``.dat`` model

    Returns
    -------
    points : ndarray, shape (68, 2), float64, image pixels (dlib returns whole pixels)
    """
    sp = shape_predictor(model_path)
    img = to_dlib_image(image)
    if not all(math.isfinite(float(v)) for v in np.asarray(box).reshape(-1)):
        raise InvalidInputError(f"the face box must be 4 finite numbers, got {box}")
    try:
        shape = sp(img, box_to_rect(box))
    except RuntimeError as e:
        raise FxlabError(f"dlib's shape predictor failed: {e}") from None
    return np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float64)
