"""One entry point for all landmark backends: :func:`detect_landmarks`."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.errors import ImageReadError, InvalidInputError, LandmarkFileError, NoFaceError
from ..core.images import as_rgb_float, read_image, to_uint8
from . import dlib_backend, mediapipe_backend as mpb
from .result import LandmarkResult, largest_first, read_landmarks
from .scheme import IBUG68, MEDIAPIPE478, default_point_weights, default_weights_for

BACKENDS = ("auto", "mediapipe", "dlib", "onnx", "file")
#: what ``scheme=`` accepts: a scheme name, or "native" for the backend's own scheme
SCHEME_CHOICES = (IBUG68, MEDIAPIPE478, "native")


#: What to do when no face is found, in the Python API's words (a command gives its own options:
#: :meth:`fxlab.core.errors.NoFaceError.with_advice`).
NO_FACE_ADVICE = f"{NoFaceError.SIZE_ADVICE}, or give the face box (box=...) or the landmarks (backend='file')"
#: Longest side (px) of the copy :func:`find_face` searches when the detectors find no face at full size.
SEARCH_MAX_SIDE = 512


def falls_back_to_dlib(requested, scheme):
    """Whether a search with ``backend=requested`` that MediaPipe finds no face in goes on with dlib.

    Only ``auto`` falls back, and only when the points asked for can come from dlib (68 iBUG
    points: ``ibug68``, or ``native``, whose dlib result is ibug68); ``mediapipe478`` needs
    MediaPipe's own points.
    """
    return requested == "auto" and scheme in (IBUG68, "native")


def find_face(image, *, face_index=None, scheme=IBUG68, **options):
    """:func:`detect_landmarks` as every command uses it, also finding faces too large for the
    detectors.

    dlib's HOG detector misses faces much larger than it was trained on: when no face is found
    at full size, the face box is searched on a copy whose longer side is
    :data:`SEARCH_MAX_SIDE` pixels, and the points are placed at full resolution in that box.
    (A given ``box`` or the ``file`` backend is used as it is.)

    Parameters
    ----------
    image : str, Path or ndarray, a photo (anything :func:`detect_landmarks` takes).
    face_index : int or None, which face (None: the largest).
    scheme : ``"ibug68"`` (default), ``"mediapipe478"`` or ``"native"``.
    **options : the other keyword arguments of :func:`detect_landmarks` (default backend ``auto``:
        MediaPipe, then dlib where MediaPipe finds no face, :func:`falls_back_to_dlib`).

    Returns
    -------
    LandmarkResult in image pixels; ``n_faces`` and ``face_index`` are those of the search.

    Raises
    ------
    NoFaceError, and :func:`detect_landmarks`' other errors.
    """
    import cv2

    try:
        return detect_landmarks(image, face_index=face_index, scheme=scheme, **options)
    except NoFaceError as first:
        if options.get("box") is not None or options.get("backend") == "file":
            raise
        img, _ = load_image(image)
        H, W = img.shape[:2]
        s = min(1.0, SEARCH_MAX_SIDE / max(H, W))
        if s == 1.0:
            raise
        small = cv2.resize(img, (int(round(W * s)), int(round(H * s))), interpolation=cv2.INTER_AREA)
        try:
            found = detect_landmarks(small, face_index=face_index, scheme=scheme, **options)
        except NoFaceError:
            raise first from None  # the full-size search's message names the photo and its size
        rest = {k: v for k, v in options.items() if k != "box"}
        res = detect_landmarks(img, box=tuple(np.asarray(found.box) / s), scheme=scheme, **rest)
        res.n_faces, res.face_index = found.n_faces, found.face_index
        return res


def auto_backend(mediapipe_dir=None):
    """The backend ``"auto"`` stands for: ``"mediapipe"`` where its ONNX files are found
    (:func:`fxlab.landmarks.mediapipe_backend.resolve_mediapipe_dir`), else ``"dlib"``."""
    return "mediapipe" if mpb.available(mediapipe_dir) else "dlib"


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


def detect_landmarks(image_or_path, *, backend="auto", face_index=None, model_path=None, upsample=1,
                     max_side=1600, box=None, landmarks_file=None, onnx_options=None, jaw_weight=0.5,
                     merge_levels=False, scheme=IBUG68, mediapipe_dir=None, refine=False):
    """Find a face and its landmarks: the 68 iBUG points by default, or MediaPipe's 478.

    Parameters
    ----------
    image_or_path : str, Path or ndarray
        A photo file (anything :func:`fxlab.core.images.read_image` reads: gray, RGBA, 16-bit,
        palette, EXIF-rotated) or an image array (H, W[, C]), uint8 or float in [0, 1].
    backend : ``"auto"``, ``"mediapipe"``, ``"dlib"``, ``"onnx"`` or ``"file"``
        ``auto`` (default): ``mediapipe`` where its ONNX files are found (``mediapipe_dir``,
        ``$FXLAB_MEDIAPIPE`` or ``../shared/models/mediapipe``), else ``dlib``; also ``dlib`` when
        MediaPipe finds no face (it is made for faces that fill a good part of the photo) and 68
        points are asked for, or when ``model_path`` (a dlib model) is given. ``mediapipe``:
        MediaPipe's Face Landmarker on onnxruntime (:mod:`fxlab.landmarks.mediapipe_backend`;
        Apache 2.0): 478 points, presence, 52 blendshape scores. ``dlib``: HOG face detector +
        the 68-point shape predictor of ``face-recognition-models`` (iBUG 300-W licence: no
        commercial use). ``onnx``: your own 68-point model, run inside the detected (or given)
        face box (:mod:`fxlab.landmarks.onnx_backend`). ``file``: read a landmark JSON or ``.pts``.
    face_index : int, optional
        Which face to use when there are several; faces are numbered by decreasing box area, and
        the default (``None``) takes face 0, the largest.
    model_path : str or Path, optional
        ``dlib``: another 68-point dlib ``.dat`` shape predictor. ``onnx``: the ``.onnx`` model
        (required).
    upsample, max_side, merge_levels
        dlib's detector: upsampling (see :func:`fxlab.landmarks.detect_faces`), the longest side
        searched at full size (pixels), and merging of pyramid levels. Not used by MediaPipe.
    box : (x0, y0, x1, y1), optional
        Use this face box (edges in pixels) instead of running the detector. ``mediapipe``: the
        region is the box squared and scaled 1.5, then re-centred and levelled on the landmarks
        of a first pass.
    landmarks_file : str or Path, optional
        ``file`` backend: the file to read (default: ``<image stem>.json`` / ``.pts`` beside the
        image).
    onnx_options : dict, optional
        Keyword arguments of :class:`fxlab.landmarks.OnnxLandmarkModel`.
    jaw_weight : float
        Weight of the silhouette points (iBUG 0-16, MediaPipe's face oval) in ``result.weights``.
    scheme : ``"ibug68"`` (default), ``"mediapipe478"`` or ``"native"``
        The points returned. ``ibug68``: 68 iBUG points whatever the backend (from MediaPipe's
        478 by :meth:`LandmarkResult.to_ibug68`; blendshapes and presence kept), which is what
        the fits and the transfer take. ``mediapipe478``: the 478 mesh points (needs the
        ``mediapipe`` backend, or ``auto`` with its files, or a 478-point file). ``native``: the
        backend's own scheme.
    mediapipe_dir : str or Path, optional
        Folder with MediaPipe's ONNX files.
    refine : bool
        ``mediapipe``: a second landmark pass on the region re-centred on the first pass's points
        (MediaPipe's IMAGE mode does one; a second moves the points 0.4-1.7 px from its results on
        most shared photos, up to 8 px on a small turned face, and helps on strongly rotated faces).

    Returns
    -------
    LandmarkResult
        ``points`` (n, 2) in image pixels (origin at the centre of the top-left pixel),
        ``scheme``, the face box, confidence (dlib: SVM margin; MediaPipe: detector score in
        [0, 1]), ``n_faces``, ``face_index``, ``image_size`` (W, H), ``weights`` (n,); from
        MediaPipe also ``points_z`` (n,) pixels, ``presence`` and ``blendshapes`` (dict).

    Raises
    ------
    NoFaceError
        No face found (the message names the image), or ``face_index`` out of range.
    ImageReadError, LandmarkFileError, LandmarkModelError, InvalidInputError
        Unreadable image, landmark file or model (``MediaPipeFilesError`` lists the folders
        searched); bad arguments.

    Examples
    --------
    >>> res = detect_landmarks("photo.jpg")                       # doctest: +SKIP
    >>> res.points.shape, res.scheme, res.n_faces                 # doctest: +SKIP
    ((68, 2), 'ibug68', 1)
    >>> dense = detect_landmarks("photo.jpg", scheme="mediapipe478")   # doctest: +SKIP
    >>> dense.points.shape, dense.blendshapes["jawOpen"]          # doctest: +SKIP
    ((478, 2), 0.02)
    """
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown landmark backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if scheme not in SCHEME_CHOICES:
        raise InvalidInputError(f"unknown landmark scheme {scheme!r}; choose one of {', '.join(SCHEME_CHOICES)}")
    if face_index is not None:
        try:
            face_index = int(face_index)
        except (TypeError, ValueError):
            raise InvalidInputError(f"face_index must be an integer >= 0, got {face_index!r}") from None
        if face_index < 0:
            raise InvalidInputError(f"face_index must be >= 0, got {face_index}")
    weights = default_point_weights(jaw_weight)

    if backend == "file":
        res = _from_file(image_or_path, landmarks_file, jaw_weight)
        return _as_scheme(res, scheme, jaw_weight, "file")

    requested = backend
    if backend == "auto":
        if model_path is not None:
            backend = "dlib"  # a dlib model was given
        elif mediapipe_dir is not None or scheme == MEDIAPIPE478:
            backend = "mediapipe"  # its files are needed: a missing folder is an error, not a fallback
        else:
            backend = "mediapipe" if _mp_available() else "dlib"
    if backend in ("dlib", "onnx") and scheme == MEDIAPIPE478:
        raise InvalidInputError(f"the {backend} backend gives 68 points; scheme='mediapipe478' needs the "
                                "mediapipe backend (MediaPipe's ONNX files)")

    if backend == "onnx":
        if model_path is None:
            raise InvalidInputError("the onnx backend needs model_path= (--onnx-model): your 68-point .onnx model")
        from .onnx_backend import OnnxLandmarkModel
        model = OnnxLandmarkModel(model_path, **(onnx_options or {}))
    elif backend == "mediapipe":
        landmarker = mpb.get_landmarker(mediapipe_dir)  # fails on missing files before reading the photo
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
    given = _box_arg(box) if box is not None else None
    if given is not None:
        _check_box_in_image(given, W, H)

    if backend == "mediapipe":
        try:
            res = _mediapipe(landmarker, img_u8, given, face_index, name, jaw_weight, refine, (W, H))
            return _as_scheme(res, scheme, jaw_weight, "mediapipe")
        except NoFaceError:
            if not falls_back_to_dlib(requested, scheme):
                raise
            backend = "dlib"  # MediaPipe's short-range detector misses small faces: try dlib's

    if given is not None:
        faces, scores = given[None], np.array([1.0])
    else:
        faces, scores = dlib_backend.detect_faces(img_u8, upsample=upsample, max_side=max_side,
                                                    merge_levels=merge_levels, name=name)
        if len(faces) == 0:
            found_by = "MediaPipe's and dlib's detectors" if requested == "auto" else "dlib's HOG detector"
            raise NoFaceError(f"no face found in {name} ({found_by}, image searched at up to "
                              f"{2 ** (int(upsample) + 1)}x its size)", NO_FACE_ADVICE)
    k = _pick(face_index, len(faces), name)
    if backend == "dlib":
        pts = dlib_backend.predict_points(img_u8, faces[k], model_path=model_path)
    else:
        pts = model.predict(image if image is not None else img_u8.astype(np.float32) / 255.0, faces[k])
    return LandmarkResult(points=pts, box=faces[k], confidence=float(scores[k]), n_faces=len(faces),
                          face_index=k, backend=backend, image_size=(W, H), weights=weights,
                          faces=faces, scores=scores)


def _mp_available():
    return mpb.available(None)


def _pick(face_index, n, name):
    k = 0 if face_index is None else face_index
    if k >= n:
        raise NoFaceError(f"face {k} was asked for but {n} face{'s were' if n != 1 else ' was'} "
                          f"found in {name}; use a face index from 0 to {n - 1}")
    return k


def _check_box_in_image(b, W, H):
    """A box must overlap the image by at least half of its own area (else it is a typo)."""
    ix = max(0.0, min(b[2], W - 0.5) - max(b[0], -0.5))
    iy = max(0.0, min(b[3], H - 0.5) - max(b[1], -0.5))
    if ix * iy < 0.5 * (b[2] - b[0]) * (b[3] - b[1]):
        raise InvalidInputError(f"the face box ({', '.join(f'{v:g}' for v in b)}) lies mostly outside the "
                                f"{W}x{H} image; give the box in pixels of this image (x0 y0 x1 y1, edges)")


def _mediapipe(landmarker, img_u8, box, face_index, name, jaw_weight, refine, size):
    if box is not None:
        region = mpb.detection_region(box, (box[0], 0.0), (box[2], 0.0))  # level, 1.5 x the long side
        pts, pres = landmarker.landmarks(img_u8, region[None])
        pts, pres = landmarker.landmarks(img_u8, mpb.landmark_region(pts[0])[None])
        if pres[0] < mpb.MIN_PRESENCE:
            raise NoFaceError(f"no face found in the given box of {name} (MediaPipe's presence score "
                              f"{pres[0]:.2f} < {mpb.MIN_PRESENCE}); check that the box holds the face")
        faces = [dict(points=pts[0], presence=float(pres[0]), score=1.0, box=np.asarray(box, np.float64),
                      blendshapes=landmarker.blendshapes(pts[0]))]
    else:
        faces = landmarker(img_u8, refine=refine)
    if not faces:
        raise NoFaceError(f"no face found in {name} (MediaPipe's face detector finds faces that fill at least "
                          "about a tenth of the photo's long side)", NO_FACE_ADVICE)
    boxes = np.array([f["box"] for f in faces]).reshape(-1, 4)
    scores = np.array([f["score"] for f in faces])
    order = largest_first(boxes, scores)
    faces = [faces[i] for i in order]
    boxes, scores = boxes[order], scores[order]
    k = _pick(face_index, len(faces), name)
    f = faces[k]
    bs = None if f["blendshapes"] is None else dict(zip(mpb.BLENDSHAPE_NAMES, (float(v) for v in f["blendshapes"])))
    return LandmarkResult(points=f["points"][:, :2], points_z=f["points"][:, 2], scheme=MEDIAPIPE478,
                          box=f["box"], confidence=f["score"], n_faces=len(faces), face_index=k, backend="mediapipe",
                          image_size=size, weights=default_weights_for(MEDIAPIPE478, jaw_weight),
                          faces=boxes, scores=scores, presence=f["presence"], blendshapes=bs)


def _as_scheme(res, scheme, jaw_weight, backend):
    if scheme == "native" or scheme == res.scheme:
        return res
    if scheme == IBUG68:
        return res.to_ibug68(jaw_weight=jaw_weight)
    raise InvalidInputError(f"the {backend} landmarks are {res.scheme}; scheme={scheme!r} cannot be made from them")


def _from_file(image_or_path, landmarks_file, jaw_weight):
    if landmarks_file is None:
        if not isinstance(image_or_path, (str, os.PathLike)):
            raise InvalidInputError("the file backend needs landmarks_file= when the image is an array")
        landmarks_file = find_landmark_file(image_or_path)
    if isinstance(image_or_path, (str, os.PathLike)):
        size, name = image_size_of(image_or_path), str(image_or_path)
    elif image_or_path is None:
        size, name = None, None
    else:
        a = np.asarray(image_or_path)
        size, name = (a.shape[1], a.shape[0]), "the image"
    res = read_landmarks(landmarks_file, image_size=size, image_name=name,
                         default_weights=default_point_weights(jaw_weight))
    res.backend = "file"
    return res
