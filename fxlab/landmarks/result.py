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

import numpy as np

from ..core.errors import FxlabError, LandmarkFileError
from ..core.io import atomic_write, read_json
from .scheme import N_POINTS, default_point_weights

#: version tag written into landmark JSON files
FORMAT = "fxlab-landmarks/1"


def _points(points, what="landmarks"):
    """Validate -> (68, 2) float64 finite array, or raise LandmarkFileError."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise LandmarkFileError(f"{what} must be 68 pairs of numbers [x, y]") from None
    if p.shape == (2 * N_POINTS,):
        p = p.reshape(N_POINTS, 2)
    if p.shape != (N_POINTS, 2):
        raise LandmarkFileError(f"{what} must hold 68 points [x, y], got an array of shape {p.shape}")
    if not np.all(np.isfinite(p)):
        bad = np.flatnonzero(~np.all(np.isfinite(p), axis=1))
        raise LandmarkFileError(f"{what}: points {bad.tolist()} are not finite numbers")
    return p


@dataclasses.dataclass
class LandmarkResult:
    """68 facial landmarks of one face in one image.

    Attributes
    ----------
    points : ndarray, shape (68, 2), float64
        ``(x, y)`` in image pixels (origin at the centre of the top-left pixel, x right, y down),
        iBUG 300-W order, 0-based (see :mod:`fxlab.landmarks.scheme`).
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
        ``"dlib"``, ``"onnx"`` or ``"file"``.
    image_size : tuple (W, H) of int or None
        Size of the image the points refer to, in pixels.
    weights : ndarray, shape (68,), float64
        Per-point weights for the fit (:func:`default_point_weights`: 1 for the inner points,
        0.5 for the jaw contour 0-16).
    visible : ndarray, shape (68,), bool or None
        Optional per-point visibility (``None``: all taken as visible).
    faces : ndarray, shape (n_faces, 4), float64
        All face boxes found (same order as ``face_index``); one row for a single given box.
    scores : ndarray, shape (n_faces,), float64
        The detector score of each box in ``faces``.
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

    def __post_init__(self):
        self.points = _points(self.points)
        if self.box is None:
            lo, hi = self.points.min(0), self.points.max(0)
            self.box = np.array([lo[0], lo[1], hi[0], hi[1]])
        self.box = np.asarray(self.box, dtype=np.float64).reshape(4)
        if self.weights is None:
            self.weights = default_point_weights()
        self.weights = np.asarray(self.weights, dtype=np.float64).reshape(-1)
        if self.weights.shape != (N_POINTS,) or not np.all(np.isfinite(self.weights)) or np.any(self.weights < 0):
            raise LandmarkFileError("weights must be 68 finite numbers >= 0")
        if self.visible is not None:
            self.visible = np.asarray(self.visible, dtype=bool).reshape(-1)
            if self.visible.shape != (N_POINTS,):
                raise LandmarkFileError(f"visible must hold 68 booleans, got {self.visible.shape[0]}")
        if self.image_size is not None:
            self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        self.confidence = float(self.confidence)
        self.n_faces, self.face_index = int(self.n_faces), int(self.face_index)
        if self.faces is None:
            self.faces = self.box[None].copy()
        self.faces = np.asarray(self.faces, dtype=np.float64).reshape(-1, 4)
        if self.scores is None:
            self.scores = np.full(len(self.faces), self.confidence)
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)

    # -- file I/O ---------------------------------------------------------------------------
    def to_dict(self):
        """The landmark JSON as a dict (``docs/conventions.md``; extra keys are informative)."""
        d = {"format": FORMAT, "landmarks": self.points, "weights": self.weights,
             "box": self.box, "confidence": self.confidence if math.isfinite(self.confidence) else None,
             "n_faces": self.n_faces, "face_index": self.face_index, "backend": self.backend}
        if self.image_size is not None:
            d["image_size"] = list(self.image_size)
        if self.visible is not None:
            d["visible"] = self.visible
        if len(self.faces) > 1:
            d["faces"] = self.faces
            d["scores"] = self.scores
        return d

    def save(self, path):
        """Write the result atomically: ``.pts`` suffix -> iBUG file, anything else -> JSON.

        A ``.pts`` file holds the points only (1-based, as iBUG writes them).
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
        return dataclasses.replace(self, **{f.name: (getattr(self, f.name).copy() if isinstance(getattr(self, f.name), np.ndarray) else getattr(self, f.name))
                                            for f in dataclasses.fields(self)})


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _dumps(d):
    """JSON text with one point (or box) per line: readable and diff-friendly."""
    import json
    parts = []
    for k, v in d.items():
        v = _plain(v)
        if isinstance(v, list) and v and isinstance(v[0], (list, tuple)):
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
    if len(pts) != N_POINTS:
        raise LandmarkFileError(f"{path} holds {len(pts)} points; fxlab needs the 68-point iBUG scheme")
    return _points(pts - 1.0, what=str(path))


def write_pts(path, points):
    """Write 68 points (0-based, fxlab's convention) as an iBUG ``.pts`` file (1-based), atomically."""
    p = _points(points) + 1.0
    lines = ["version: 1", f"n_points: {N_POINTS}", "{"] + [f"{x:.6f} {y:.6f}" for x, y in p] + ["}"]
    with atomic_write(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def read_landmarks(path, *, default_weights=None):
    """Read landmarks from fxlab's JSON (or a bare JSON list of 68 ``[x, y]``) or an iBUG ``.pts``.

    Parameters
    ----------
    path : str or Path
        ``.pts`` -> :func:`read_pts`; anything else is read as JSON with the keys of
        ``docs/conventions.md``: ``landmarks`` (68 ``[x, y]`` pixels, required), optional
        ``visible``, ``weights``, ``box``, ``image_size``, and fxlab's ``confidence``,
        ``n_faces``, ``face_index``, ``backend``.
    default_weights : (68,) array, optional
        Weights to use when the file stores none (default: :func:`default_point_weights`).

    Returns
    -------
    LandmarkResult
        ``backend`` is ``"file"`` unless the file says otherwise; ``weights`` default to
        :func:`default_point_weights`.

    Raises
    ------
    LandmarkFileError
        Missing, unreadable or invalid file.
    """
    path = Path(path)
    if path.suffix.lower() == ".pts":
        return LandmarkResult(points=read_pts(path), backend="file", weights=default_weights)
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
        raise LandmarkFileError(f"{path}: expected a JSON object with a 'landmarks' list of 68 [x, y] pairs")
    try:
        kw = dict(points=_points(data["landmarks"], what=f"{path}: 'landmarks'"),
                  box=data.get("box"),
                  weights=default_weights if data.get("weights") is None else data["weights"], visible=data.get("visible"),
                  image_size=data.get("image_size"),
                  confidence=1.0 if data.get("confidence") is None else data["confidence"],
                  n_faces=data.get("n_faces", 1), face_index=data.get("face_index", 0),
                  backend=str(data.get("backend", "file")),
                  faces=data.get("faces"), scores=data.get("scores"))
        return LandmarkResult(**kw)
    except LandmarkFileError as e:
        msg = str(e)
        raise LandmarkFileError(msg if str(path) in msg else f"{path}: {msg}") from None
    except (TypeError, ValueError, IndexError) as e:
        raise LandmarkFileError(f"{path}: invalid landmark file ({e})") from None


def write_landmarks(path, result):
    """Write a :class:`LandmarkResult` (or a (68, 2) array) atomically; ``.pts`` or JSON by suffix."""
    if not isinstance(result, LandmarkResult):
        result = LandmarkResult(points=result)
    return result.save(path)
