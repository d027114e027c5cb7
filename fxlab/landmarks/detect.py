"""One entry point for all landmark backends: :func:`detect_landmarks`."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.errors import ImageReadError, InvalidInputError, LandmarkFileError, NoFaceError
from ..core.images import as_rgb_float, read_image, to_uint8
from . import dlib_backend
from .result import LandmarkResult, read_landmarks
from .scheme import default_point_weights

BACKENDS = ("dlib", "onnx", "file")


def load_image(image_or_path):
    """-> (image (H, W, 3) float32 RGB [0, 1], name for messages). Paths go through read_image."""
    if isinstance(image_or_path, (str, os.PathLike)):
        return read_image(image_or_path), str(image_or_path)
    if isinstance(image_or_path, np.ndarray):
        return as_rgb_float(image_or_path), "the image"
    raise InvalidInputError(f"expected an image array or a path to an image file, got {type(image_or_path).__name__}")


def image_size_of(path):
    """(W, H) of an image file as :func:`fxlab.core.images.read_image` returns it (EXIF applied)."""
    from PIL import Image, UnidentifiedImageError
    try:
        with Image.open(path) as im:
            w, h = im.size
            orientation = im.getexif().get(0x0112, 1)
    except FileNotFoundError:
        raise ImageReadError(f"image file not found: {path}") from None
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise ImageReadError(f"cannot read {path} as an image ({e})") from None
    return (h, w) if orientation in (5, 6, 7, 8) else (w, h)


def find_landmark_file(image_path):
    """The landmark file beside an image: ``<stem>.json``, ``<stem>.landmarks.json`` or ``<stem>.pts``."""
    p = Path(image_path)
    for cand in (p.with_suffix(".json"), p.with_name(p.stem + ".landmarks.json"), p.with_suffix(".pts")):
        if cand.is_file():
            return cand
    raise LandmarkFileError(f"no landmark file for {p}: looked for {p.stem}.json, {p.stem}.landmarks.json "
                            f"and {p.stem}.pts beside it; give the file with landmarks_file= (--landmarks-file)")


def _box_arg(box):
    try:
        b = np.asarray(box, dtype=np.float64).reshape(-1) if box is not None else None
    except (TypeError, ValueError):
        b = None
    if b is None or b.shape != (4,) or not np.all(np.isfinite(b)) or b[2] <= b[0] or b[3] <= b[1]:
        raise InvalidInputError(f"box must be (x0, y0, x1, y1) in pixels with x1 > x0 and y1 > y0, got {box}")
    return b


def detect_landmarks(image_or_path, *, backend="dlib", face_index=None, model_path=None, upsample=1,
                     max_side=1600, box=None, landmarks_file=None, onnx_options=None, jaw_weight=0.5,
                     merge_levels=False):
    """Find a face and its 68 landmarks.

    Parameters
    ----------
    image_or_path : str, Path or ndarray
        A photo file (anything :func:`fxlab.core.images.read_image` reads: gray, RGBA, 16-bit,
        palette, EXIF-rotated) or an image array (H, W[, C]), uint8 or float in [0, 1].
    backend : ``"dlib"``, ``"onnx"`` or ``"file"``
        ``dlib``: HOG face detector + the 68-point shape predictor of ``face-recognition-models``
        (iBUG 300-W licence: no commercial use). ``onnx``: your own landmark model, run inside the
        detected (or given) face box; the contract is in :mod:`fxlab.landmarks.onnx_backend`.
        ``file``: read a landmark JSON or iBUG ``.pts`` file.
    face_index : int, optional
        Which face to use when there are several; faces are numbered by decreasing box area, and
        the default (``None``) takes face 0, the largest.
    model_path : str or Path, optional
        ``dlib``: another 68-point dlib ``.dat`` shape predictor. ``onnx``: the ``.onnx`` model
        (required).
    upsample : int
        Detector upsampling (see :func:`fxlab.landmarks.detect_faces`); one more is tried before
        giving up.
    max_side : int or None
        Images whose longer side exceeds this (pixels) are searched for faces on a downscaled
        copy; the landmarks are then found on the full image.
    box : (x0, y0, x1, y1), optional
        Use this face box (edges in pixels) instead of running the detector.
    landmarks_file : str or Path, optional
        ``file`` backend: the file to read (default: ``<image stem>.json`` / ``.pts`` beside the
        image).
    onnx_options : dict, optional
        Keyword arguments of :class:`fxlab.landmarks.OnnxLandmarkModel` (``input_size``,
        ``crop_scale``, ``mean``, ``std``, ``channel_order``, ``output_range``).
    jaw_weight : float
        Weight of the contour points 0-16 in ``result.weights`` (:func:`default_point_weights`).
    merge_levels : bool
        ``dlib``: also search the lower upsampling levels and merge the boxes (finds faces that
        fall between pyramid scales, about 25 % slower; see :func:`fxlab.landmarks.detect_faces`).

    Returns
    -------
    LandmarkResult
        ``points`` (68, 2) in image pixels (origin at the centre of the top-left pixel), the face
        box, confidence, ``n_faces``, ``face_index``, ``image_size`` (W, H), ``weights`` (68,).

    Raises
    ------
    NoFaceError
        No face found (the message names the image), or ``face_index`` out of range.
    ImageReadError, LandmarkFileError, LandmarkModelError, InvalidInputError
        Unreadable image, landmark file or model; bad arguments.

    Examples
    --------
    >>> res = detect_landmarks("photo.jpg")                       # doctest: +SKIP
    >>> res.points.shape, res.n_faces                             # doctest: +SKIP
    ((68, 2), 1)
    """
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown landmark backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if face_index is not None:
        try:
            face_index = int(face_index)
        except (TypeError, ValueError):
            raise InvalidInputError(f"face_index must be an integer >= 0, got {face_index!r}") from None
        if face_index < 0:
            raise InvalidInputError(f"face_index must be >= 0, got {face_index}")
    weights = default_point_weights(jaw_weight)

    if backend == "file":
        return _from_file(image_or_path, landmarks_file, weights)

    if backend == "onnx":
        if model_path is None:
            raise InvalidInputError("the onnx backend needs model_path= (--onnx-model): your 68-point .onnx model")
        from .onnx_backend import OnnxLandmarkModel
        model = OnnxLandmarkModel(model_path, **(onnx_options or {}))
    elif model_path is not None:
        dlib_backend.shape_predictor(model_path)  # fail on a bad model before the (slow) detection

    a = image_or_path
    if isinstance(a, np.ndarray) and a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3:
        img_u8, image, name = np.ascontiguousarray(a), None, "the image"  # no float round trip
    else:
        image, name = load_image(a)
        img_u8 = dlib_backend.to_dlib_image(to_uint8(image))
    H, W = img_u8.shape[:2]
    if H < 2 or W < 2:
        raise InvalidInputError(f"{name} is empty or too small ({W}x{H} pixels) to hold a face")
    if box is not None:
        faces, scores = _box_arg(box)[None], np.array([1.0])
    else:
        faces, scores = dlib_backend.detect_faces(img_u8, upsample=upsample, max_side=max_side,
                                                    merge_levels=merge_levels, name=name)
        if len(faces) == 0:
            raise NoFaceError(f"no face found in {name} (dlib's HOG detector, image searched at up to "
                              f"{2 ** (int(upsample) + 1)}x its size); use a photo with a frontal face larger than about 40 pixels, or give "
                              "the face box (box=..., --box) or a landmark file (--backend file)")
    k = 0 if face_index is None else face_index
    if k >= len(faces):
        raise NoFaceError(f"face {k} was asked for but {len(faces)} face{'s were' if len(faces) != 1 else ' was'} "
                          f"found in {name}; use a face index from 0 to {len(faces) - 1}")
    if backend == "dlib":
        pts = dlib_backend.predict_points(img_u8, faces[k], model_path=model_path)
    else:
        pts = model.predict(image if image is not None else img_u8.astype(np.float32) / 255.0, faces[k])
    return LandmarkResult(points=pts, box=faces[k], confidence=float(scores[k]), n_faces=len(faces),
                          face_index=k, backend=backend, image_size=(W, H), weights=weights,
                          faces=faces, scores=scores)


def _from_file(image_or_path, landmarks_file, weights):
    if landmarks_file is None:
        if not isinstance(image_or_path, (str, os.PathLike)):
            raise InvalidInputError("the file backend needs landmarks_file= when the image is an array")
        landmarks_file = find_landmark_file(image_or_path)
    res = read_landmarks(landmarks_file, default_weights=weights)
    if isinstance(image_or_path, (str, os.PathLike)):
        size = image_size_of(image_or_path)
    elif image_or_path is None:
        size = res.image_size
    else:
        a = np.asarray(image_or_path)
        size = (a.shape[1], a.shape[0])
    if res.image_size is not None and size is not None and tuple(res.image_size) != tuple(size):
        raise LandmarkFileError(f"{landmarks_file} was made for an image of {res.image_size[0]}x{res.image_size[1]} "
                                f"pixels, but the image is {size[0]}x{size[1]}; use the landmark file of this image")
    res.image_size = size
    res.backend = "file"
    return res
