"""The landmark result and its files (fxlab's landmark JSON, iBUG ``.pts``).

Coordinates follow ``docs/conventions.md``: image pixels, x right, y down, origin at the *centre*
of the top-left pixel. A box ``(x0, y0, x1, y1)`` is given by its *edges* in the same frame, so a
box covering pixel columns ``l..r`` inclusive has ``x0 = l - 0.5`` and ``x1 = r + 0.5`` (its width
``x1 - x0`` is its size in pixels).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import json

import numpy as np

from ..core.errors import FxlabError, LandmarkFileError
from ..core.io import atomic_write, read_json
from .scheme import (IBUG68, SCHEMES, default_point_weights, default_weights_for,
                     MEDIAPIPE_TO_IBUG68, mediapipe_to_ibug68, scheme_for_count)

#: version tag written into landmark JSON files
FORMAT = "fxlab-landmarks/1"


def _points(points, what="landmarks", n=None):
    """Validate -> (n, 2) float64 finite array (n = 68 or 478 when not given), or raise LandmarkFileError."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise LandmarkFileError(f"{what} must be 68 (or 478) pairs of numbers [x, y]") from None
    counts = (n,) if n is not None else tuple(SCHEMES.values())
    if p.ndim == 1 and p.size in [2 * k for k in counts]:
        p = p.reshape(-1, 2)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] not in counts:
        want = f"{n}" if n is not None else " or ".join(f"{k} ({name})" for name, k in SCHEMES.items())
        raise LandmarkFileError(f"{what} must hold {want} points [x, y], got an array of shape {p.shape}")
    if not np.all(np.isfinite(p)):
        bad = np.flatnonzero(~np.all(np.isfinite(p), axis=1))
        raise LandmarkFileError(f"{what}: points {bad.tolist()} are not finite numbers")
    return p


def image_size_arg(size, what="image_size"):
    """Validate an image size -> ``(W, H)`` of positive ints, or raise LandmarkFileError.

    Accepts a pair of whole numbers (``[640, 480]``, ``(640.0, 480.0)``); anything else (``"abc"``,
    ``[10]``, ``5``, ``[0, 3]``, ``[1.5, 2]``) is refused with a message naming the value.
    """
    if size is None:
        return None
    ok = isinstance(size, (list, tuple, np.ndarray)) and len(size) == 2
    if ok:
        try:
            v = [float(x) for x in size]
            ok = all(math.isfinite(x) and x >= 1 and x == int(x) and not isinstance(y, (str, bool)) for x, y in zip(v, size))
        except (TypeError, ValueError):
            ok = False
    if not ok:
        raise LandmarkFileError(f"{what} must be [W, H], two whole numbers of pixels >= 1, got {size!r}")
    return int(v[0]), int(v[1])


def largest_first(boxes, scores):
    """fxlab's numbering of the faces in a photo: by decreasing box area (face 0 is the largest),
    equal areas by decreasing detector score.

    Parameters
    ----------
    boxes : (n, 4) box edges ``(x0, y0, x1, y1)``, px.
    scores : (n,) detector scores.

    Returns
    -------
    (n,) int positions into ``boxes``: ``boxes[order]`` is face 0, 1, ...
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return np.lexsort((-np.asarray(scores, dtype=np.float64).reshape(-1), -area))


@dataclasses.dataclass
class LandmarkResult:
    """The facial landmarks of one face in one image, in a named scheme.

    Attributes
    ----------
    points : ndarray, shape (n, 2), float64
        ``(x, y)`` in image pixels (origin at the centre of the top-left pixel, x right, y down),
        in the order of ``scheme`` (see :mod:`fxlab.landmarks.scheme`): n = 68 for ``"ibug68"``
        (iBUG 300-W order, 0-based), 478 for ``"mediapipe478"``.
    box : ndarray, shape (4,), float64
        Face box ``(x0, y0, x1, y1)``: its edges in pixels (see the module docstring). For
        landmarks read from a file without a box, the bounding box of the points.
    confidence : float
        How sure the source is of this face. ``dlib``: the HOG detector's SVM score (a margin,
        unitless; > 0 is a detection, typically 0-3; higher is surer). ``onnx``: the detector
        score of the box used, or 1.0 for a box given by the user. ``file``: the value stored in
        the file, else 1.0.
    n_faces : int
        How many faces the detector found in the image (1 when the box was given or read).
    face_index : int
        Which of them these landmarks belong to (faces are numbered by decreasing box area, so 0
        is the largest).
    backend : str
        ``"dlib"``, ``"mediapipe"``, ``"onnx"`` or ``"file"``.
    image_size : tuple (W, H) of int or None
        Size of the image the points refer to, in pixels.
    weights : ndarray, shape (n,), float64
        Per-point weights for the fit (:func:`default_point_weights`: 1 for the inner points,
        0.5 for the jaw contour 0-16; for ``mediapipe478`` 0.5 on the face oval).
    visible : ndarray, shape (n,), bool or None
        Optional per-point visibility (``None``: all taken as visible).
    faces : ndarray, shape (n_faces, 4), float64
        All face boxes found (same order as ``face_index``); one row for a single given box.
    scores : ndarray, shape (n_faces,), float64
        The detector score of each box in ``faces``.
    scheme : str
        ``"ibug68"`` or ``"mediapipe478"`` (default: from the number of points).
    points_z : ndarray, shape (n,), float64 or None
        Depth of each point in pixels on the x scale, smaller = nearer the camera (MediaPipe),
        relative to the face; ``None`` when the source has none.
    presence : float or None
        MediaPipe's face presence score in [0, 1] (``None`` for other sources).
    blendshapes : dict or None
        MediaPipe's 52 ARKit blendshape scores ``name -> score in [0, 1]`` (``_neutral`` first);
        ``...Left`` is the subject's left (see :mod:`fxlab.landmarks.mediapipe_backend`).
    """

    points: np.ndarray
    box: np.ndarray = None
    confidence: float = 1.0
    n_faces: int = 1
    face_index: int = 0
    backend: str = "file"
    image_size: tuple = None
    weights: np.ndarray = None
    visible: np.ndarray = None
    faces: np.ndarray = None
    scores: np.ndarray = None
    scheme: str = None
    points_z: np.ndarray = None
    presence: float = None
    blendshapes: dict = None

    def __post_init__(self):
        if self.scheme is not None and self.scheme not in SCHEMES:
            raise LandmarkFileError(f"unknown landmark scheme {self.scheme!r}; fxlab knows {', '.join(SCHEMES)}")
        self.points = _points(self.points, n=None if self.scheme is None else SCHEMES[self.scheme])
        if self.scheme is None:
            self.scheme = scheme_for_count(len(self.points))
        n = len(self.points)
        if self.box is None:
            lo, hi = self.points.min(0), self.points.max(0)
            self.box = np.array([lo[0], lo[1], hi[0], hi[1]])
        self.box = np.asarray(self.box, dtype=np.float64).reshape(4)
        if self.weights is None:
            self.weights = default_weights_for(self.scheme)
        self.weights = np.asarray(self.weights, dtype=np.float64).reshape(-1)
        if self.weights.shape != (n,) or not np.all(np.isfinite(self.weights)) or np.any(self.weights < 0):
            raise LandmarkFileError(f"weights must be {n} finite numbers >= 0")
        if self.visible is not None:
            self.visible = np.asarray(self.visible, dtype=bool).reshape(-1)
            if self.visible.shape != (n,):
                raise LandmarkFileError(f"visible must hold {n} booleans, got {self.visible.shape[0]}")
        if self.points_z is not None:
            self.points_z = np.asarray(self.points_z, dtype=np.float64).reshape(-1)
            if self.points_z.shape != (n,) or not np.all(np.isfinite(self.points_z)):
                raise LandmarkFileError(f"landmarks_z must hold {n} finite numbers")
        if self.presence is not None:
            self.presence = float(self.presence)
        if self.blendshapes is not None:
            if not isinstance(self.blendshapes, dict):
                raise LandmarkFileError("blendshapes must be an object of name -> score")
            try:
                self.blendshapes = {str(k): float(v) for k, v in self.blendshapes.items()}
            except (TypeError, ValueError):
                raise LandmarkFileError("blendshapes must map names to numbers") from None
        self.image_size = image_size_arg(self.image_size)
        self.confidence = float(self.confidence)
        self.n_faces, self.face_index = int(self.n_faces), int(self.face_index)
        if self.faces is None:
            self.faces = self.box[None].copy()
        self.faces = np.asarray(self.faces, dtype=np.float64).reshape(-1, 4)
        if self.scores is None:
            self.scores = np.full(len(self.faces), self.confidence)
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)

    @property
    def n_points(self):
        """Number of points (68 or 478)."""
        return len(self.points)

    def to_ibug68(self, *, jaw_weight=0.5):
        """The 68 iBUG points of this face (``self`` when already ``ibug68``).

        From ``mediapipe478``: :func:`fxlab.landmarks.scheme.mediapipe_to_ibug68` (one or the mean
        of two mesh points per iBUG point); box, scores, presence and blendshapes are kept,
        ``weights`` are :func:`default_point_weights` ``(jaw_weight)``.

        Returns
        -------
        LandmarkResult with ``scheme == "ibug68"``, ``points`` (68, 2) pixels.
        """
        if self.scheme == IBUG68:
            return self
        vis = None
        if self.visible is not None:
            vis = np.array([bool(np.all(self.visible[list(ix)])) for ix in MEDIAPIPE_TO_IBUG68])
        return LandmarkResult(points=mediapipe_to_ibug68(self.points), scheme=IBUG68,
                              points_z=None if self.points_z is None else mediapipe_to_ibug68(self.points_z[:, None])[:, 0],
                              box=self.box.copy(), confidence=self.confidence, n_faces=self.n_faces,
                              face_index=self.face_index, backend=self.backend, image_size=self.image_size,
                              weights=default_point_weights(jaw_weight), visible=vis, faces=self.faces.copy(),
                              scores=self.scores.copy(), presence=self.presence,
                              blendshapes=None if self.blendshapes is None else dict(self.blendshapes))

    def check_image_size(self, size, name="the image", source=None):
        """Raise LandmarkFileError when a stored ``image_size`` differs from ``size`` (W, H)."""
        if self.image_size is not None and size is not None and tuple(self.image_size) != tuple(size):
            src = source or "the landmarks"
            raise LandmarkFileError(f"{src} were made for an image of {self.image_size[0]}x{self.image_size[1]} "
                                    f"pixels, but {name} is {size[0]}x{size[1]}; use the landmarks of this image")

    # -- file I/O ---------------------------------------------------------------------------
    def to_dict(self):
        """The landmark JSON as a dict (``docs/conventions.md``; extra keys are informative)."""
        d = {"format": FORMAT, "scheme": self.scheme, "landmarks": self.points, "weights": self.weights,
             "box": self.box, "confidence": self.confidence if math.isfinite(self.confidence) else None,
             "n_faces": self.n_faces, "face_index": self.face_index, "backend": self.backend}
        if self.image_size is not None:
            d["image_size"] = list(self.image_size)
        if self.visible is not None:
            d["visible"] = self.visible
        if len(self.faces) > 1:
            d["faces"] = self.faces
            d["scores"] = self.scores
        if self.points_z is not None:
            d["landmarks_z"] = self.points_z
        if self.presence is not None:
            d["presence"] = self.presence
        if self.blendshapes is not None:
            d["blendshapes"] = dict(self.blendshapes)
        return d

    def save(self, path):
        """Write the result atomically: ``.pts`` suffix -> iBUG file, anything else -> JSON.

        A ``.pts`` file holds the points only (1-based, as iBUG writes them; 68 or 478 points).
        """
        path = Path(path)
        if path.suffix.lower() == ".pts":
            write_pts(path, self.points)
        else:
            with atomic_write(path, "w") as f:
                f.write(_dumps(self.to_dict()))
        return path

    @classmethod
    def load(cls, path):
        """Read a landmark JSON or iBUG ``.pts`` file (see :func:`read_landmarks`)."""
        return read_landmarks(path)

    def copy(self):
        """A deep copy (arrays copied)."""
        return dataclasses.replace(self, **{f.name: (getattr(self, f.name).copy() if isinstance(getattr(self, f.name), (np.ndarray, dict))
                                                     else getattr(self, f.name))
                                            for f in dataclasses.fields(self)})


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _dumps(d):
    """JSON text with one point (or box) per line: readable and diff-friendly."""
    parts = []
    for k, v in d.items():
        v = _plain(v)
        if isinstance(v, dict):
            rows = ",\n".join(f"  {json.dumps(str(a))}: {json.dumps(_plain(b))}" for a, b in v.items())
            parts.append(f" {json.dumps(k)}: {{\n{rows}\n }}" if v else f" {json.dumps(k)}: {{}}")
        elif isinstance(v, list) and v and isinstance(v[0], (list, tuple)):
            rows = ",\n".join("  " + json.dumps([_plain(x) for x in row]) for row in v)
            parts.append(f" {json.dumps(k)}: [\n{rows}\n ]")
        else:
            parts.append(f" {json.dumps(k)}: {json.dumps(v)}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def read_pts(path):
    """Read an iBUG ``.pts`` file.

    Parameters
    ----------
    path : str or Path
        ``version: 1`` / ``n_points: 68`` / ``{`` / 68 lines ``x y`` / ``}``, with 1-based pixel
        coordinates (the centre of the top-left pixel is (1, 1)).

    Returns
    -------
    points : ndarray, shape (68, 2), float64
        0-based pixel coordinates (1 subtracted), fxlab's convention.

    Raises
    ------
    LandmarkFileError
        Missing or unreadable file, not 68 points, or non-numeric values.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise LandmarkFileError(f"landmark file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise LandmarkFileError(f"cannot read landmark file {path}: {e}") from None
    if "{" not in text or "}" not in text:
        raise LandmarkFileError(f"{path} is not an iBUG .pts file (no '{{ ... }}' block of points)")
    header, rest = text.split("{", 1)
    body = rest.split("}", 1)[0]
    n_declared = None
    for line in header.splitlines():
        if line.strip().lower().startswith("n_points"):
            try:
                n_declared = int(line.split(":", 1)[1])
            except (IndexError, ValueError):
                raise LandmarkFileError(f"{path}: cannot read the line '{line.strip()}'") from None
    try:
        vals = np.array(body.split(), dtype=np.float64)
    except ValueError:
        raise LandmarkFileError(f"{path}: the point block holds something that is not a number") from None
    if vals.size % 2:
        raise LandmarkFileError(f"{path}: odd number of coordinates ({vals.size})")
    pts = vals.reshape(-1, 2)
    if n_declared is not None and n_declared != len(pts):
        raise LandmarkFileError(f"{path}: header says n_points: {n_declared} but it holds {len(pts)} points")
    if len(pts) not in SCHEMES.values():
        raise LandmarkFileError(f"{path} holds {len(pts)} points; fxlab needs the 68-point iBUG scheme "
                                "(or MediaPipe's 478)")
    return _points(pts - 1.0, what=str(path))


def write_pts(path, points):
    """Write 68 (or 478) points (0-based, fxlab's convention) as a ``.pts`` file (1-based), atomically."""
    p = _points(points) + 1.0
    lines = ["version: 1", f"n_points: {len(p)}", "{"] + [f"{x:.6f} {y:.6f}" for x, y in p] + ["}"]
    with atomic_write(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def read_landmarks(path, *, default_weights=None, image_size=None, image_name=None, scheme=None):
    """Read landmarks from fxlab's JSON (or a bare JSON list of ``[x, y]``) or an iBUG ``.pts``.

    The one landmark-file reader of fxlab: every command and the API read files through it.

    Parameters
    ----------
    path : str or Path
        ``.pts`` -> :func:`read_pts`; anything else is read as JSON with the keys of
        ``docs/conventions.md``: ``landmarks`` (68 or 478 ``[x, y]`` pixels, required), optional
        ``scheme`` (``"ibug68"``, ``"mediapipe478"``; default from the count), ``visible``,
        ``weights``, ``box``, ``image_size`` ``[W, H]``, ``landmarks_z``, ``presence``,
        ``blendshapes``, and fxlab's ``confidence``, ``n_faces``, ``face_index``, ``backend``.
        Files written before schemes existed (68 points, no ``scheme``) read as ``ibug68``.
    default_weights : (n,) array, optional
        Weights to use when the file stores none (default: :func:`default_weights_for` its scheme).
        Ignored when their length differs from the file's point count.
    image_size : (W, H), optional
        The size of the photo the landmarks are meant for (pixels): a file that stores another
        ``image_size`` is refused. (A file without one is accepted, and gets this size.)
    image_name : str, optional
        The photo's name for that message.
    scheme : ``"ibug68"``, optional
        Ask for this scheme: a ``mediapipe478`` file is converted with
        :meth:`LandmarkResult.to_ibug68`. ``None`` (default): as stored.

    Returns
    -------
    LandmarkResult
        ``backend`` is ``"file"`` unless the file says otherwise.

    Raises
    ------
    LandmarkFileError
        Missing, unreadable or invalid file (a malformed ``image_size`` included), or a stored
        ``image_size`` that differs from ``image_size``.
    """
    path = Path(path)
    size = image_size_arg(image_size, "the photo's size") if image_size is not None else None
    if path.suffix.lower() == ".pts":
        pts = read_pts(path)
        w = default_weights if default_weights is not None and len(default_weights) == len(pts) else None
        res = LandmarkResult(points=pts, backend="file", weights=w)
    else:
        res = _read_json_landmarks(path, default_weights)
    if size is not None:
        res.check_image_size(size, name=image_name or "the photo", source=str(path))
        res.image_size = size
    if scheme is not None:
        if scheme != IBUG68:
            if scheme != res.scheme:
                raise LandmarkFileError(f"{path} holds {res.scheme} landmarks; {scheme} cannot be made from them")
        else:
            res = res.to_ibug68()
    return res


def _read_json_landmarks(path, default_weights):
    if not path.exists():
        raise LandmarkFileError(f"landmark file not found: {path}")
    try:
        data = read_json(path, what="landmark file")
    except LandmarkFileError:
        raise
    except FxlabError as e:  # read_json's generic error: re-raise as the landmark kind
        raise LandmarkFileError(str(e)) from None
    if isinstance(data, list):
        data = {"landmarks": data}
    if not isinstance(data, dict) or "landmarks" not in data:
        raise LandmarkFileError(f"{path}: expected a JSON object with a 'landmarks' list of 68 (or 478) [x, y] pairs")
    try:
        sch = data.get("scheme")
        if sch is not None and sch not in SCHEMES:
            raise LandmarkFileError(f"unknown 'scheme' {sch!r}; fxlab knows {', '.join(SCHEMES)}")
        pts = _points(data["landmarks"], what="'landmarks'", n=None if sch is None else SCHEMES[sch])
        w = data.get("weights")
        if w is None and default_weights is not None and len(default_weights) == len(pts):
            w = default_weights
        kw = dict(points=pts, scheme=sch, box=data.get("box"), weights=w, visible=data.get("visible"),
                  image_size=image_size_arg(data.get("image_size"), "'image_size'"),
                  confidence=1.0 if data.get("confidence") is None else data["confidence"],
                  n_faces=data.get("n_faces", 1), face_index=data.get("face_index", 0),
                  backend=str(data.get("backend", "file")),
                  faces=data.get("faces"), scores=data.get("scores"),
                  points_z=data.get("landmarks_z"), presence=data.get("presence"),
                  blendshapes=data.get("blendshapes"))
        return LandmarkResult(**kw)
    except LandmarkFileError as e:
        msg = str(e)
        raise LandmarkFileError(msg if str(path) in msg else f"{path}: {msg}") from None
    except (TypeError, ValueError, IndexError) as e:
        raise LandmarkFileError(f"{path}: invalid landmark file ({e})") from None


def write_landmarks(path, result):
    """Write a :class:`LandmarkResult` (or a (68, 2) / (478, 2) array) atomically; ``.pts`` or JSON by suffix."""
    if not isinstance(result, LandmarkResult):
        result = LandmarkResult(points=result)
    return result.save(path)
