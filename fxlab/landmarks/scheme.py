"""Landmark schemes: the 68-point iBUG 300-W / Multi-PIE scheme and MediaPipe's 478-point mesh.

A :class:`~fxlab.landmarks.LandmarkResult` names its scheme (:data:`SCHEMES`): ``"ibug68"``
(dlib, your ONNX model, annotations) or ``"mediapipe478"`` (468 face-mesh points + 10 iris
points, 468-472 the iris on the image's left, i.e. the subject's right eye, 473-477 the other).
:data:`MEDIAPIPE_TO_IBUG68` gives the 68 iBUG points from the 478.

The 68-point iBUG scheme (0-based indices):

The points fall into two kinds that matter for the fit:

* **Contour points** 0-16 (the jaw line). On a turned head they mark the *silhouette*, which
  slides over the skin as the head turns: no fixed model vertex lies under them. Annotators and
  detectors also place them less consistently than the inner points (the boundary of the cheek
  against the background or the hair is vague). The sparse fit therefore trusts them less
  (:func:`default_point_weights`).
* **Inner points** 17-67 (brows, nose, eyes, mouth) sit on well-defined, texture-bounded features
  that correspond to fixed places on the face.

"Left" and "right" below are as seen in the image: points 36-41 are the eye on the image's left
(the subject's right eye).
"""
from __future__ import annotations

import numpy as np

from ..core.errors import InvalidInputError

N_POINTS = 68

#: name -> 0-based indices, in drawing order
GROUPS = {
    "jaw": np.arange(0, 17),
    "brow_left": np.arange(17, 22),
    "brow_right": np.arange(22, 27),
    "nose_bridge": np.arange(27, 31),
    "nose_lower": np.arange(31, 36),
    "eye_left": np.arange(36, 42),
    "eye_right": np.arange(42, 48),
    "mouth_outer": np.arange(48, 60),
    "mouth_inner": np.arange(60, 68),
}

#: groups drawn as closed polygons
CLOSED_GROUPS = ("eye_left", "eye_right", "mouth_outer", "mouth_inner")

#: the contour (silhouette) points, 0-16
CONTOUR = GROUPS["jaw"]
#: the inner points, 17-67
INNER = np.arange(17, 68)

#: index permutation that maps the points of a horizontally mirrored face back to the scheme:
#: if ``p`` are the landmarks of ``image[:, ::-1]``, then ``p[MIRROR]`` (with x -> W - 1 - x) are
#: the landmarks of ``image``.
MIRROR = np.array(
    list(range(16, -1, -1)) + list(range(26, 16, -1)) + [27, 28, 29, 30] + [35, 34, 33, 32, 31]
    + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55] + [64, 63, 62, 61, 60, 67, 66, 65])


def group_of(index):
    """Name of the group (a key of :data:`GROUPS`) that point ``index`` (0-67) belongs to."""
    for name, idx in GROUPS.items():
        if idx[0] <= index <= idx[-1]:
            return name
    raise IndexError(f"landmark index {index} is outside 0..67")


def default_point_weights(jaw_weight=0.5):
    """Per-point weights for the landmark fit: 1 for inner points, ``jaw_weight`` for the contour.

    The sparse fit minimises ``sum_j w_j ||Pi(R v_j + t) - f_j||^2``; a weight ``w`` on a point is
    the same as assuming its error has a standard deviation ``1 / sqrt(w)`` times that of an inner
    point. The jaw points 0-16 are silhouette points (they move over the skin as the head turns,
    and are placed less consistently), so they get less weight by default.

    Parameters
    ----------
    jaw_weight : float
        Weight of points 0-16, >= 0 (0 ignores the contour).

    Returns
    -------
    weights : ndarray, shape (68,), float64

    Examples
    --------
    >>> w = default_point_weights()
    >>> float(w[0]), float(w[16]), float(w[17]), float(w.sum())
    (0.5, 0.5, 1.0, 59.5)
    """
    jaw_weight = float(jaw_weight)
    if not np.isfinite(jaw_weight) or jaw_weight < 0:
        raise InvalidInputError(f"jaw_weight must be a finite number >= 0, got {jaw_weight}")
    w = np.ones(N_POINTS)
    w[CONTOUR] = jaw_weight
    return w


# -- schemes -------------------------------------------------------------------------------------
IBUG68 = "ibug68"
MEDIAPIPE478 = "mediapipe478"
#: scheme name -> number of points
SCHEMES = {IBUG68: N_POINTS, MEDIAPIPE478: 478}

#: MediaPipe's face oval (silhouette) points, in order around the face from the forehead top
MEDIAPIPE_FACE_OVAL = np.array([10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378,
                                400, 377, 152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21,
                                54, 103, 67, 109])
#: MediaPipe's iris points: centre then 4 on the rim; 468-472 the iris on the image's left
MEDIAPIPE_IRIS = np.arange(468, 478)

#: closed outlines of the MediaPipe mesh, for drawing (name -> indices in order around)
MEDIAPIPE_GROUPS = {
    "face_oval": MEDIAPIPE_FACE_OVAL,
    "eye_left": np.array([33, 7, 163, 144, 145, 153, 154, 155, 133, 173, 157, 158, 159, 160, 161, 246]),
    "eye_right": np.array([263, 249, 390, 373, 374, 380, 381, 382, 362, 398, 384, 385, 386, 387, 388, 466]),
    "mouth_outer": np.array([61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39,
                             40, 185]),
    "mouth_inner": np.array([78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81,
                             80, 191]),
    "iris_left": np.array([469, 470, 471, 472]),
    "iris_right": np.array([474, 475, 476, 477]),
}

#: iBUG point j = mean of the MediaPipe mesh points ``MEDIAPIPE_TO_IBUG68[j]`` (one or two).
#: How they were chosen (reproducible, not tuned on the annotated photos): on each of the 12
#: unannotated photos in ``../shared/photos/`` (one face each), dlib's 68 points (a detector trained
#: on iBUG 300-W's human annotations, so it places the points with iBUG's definitions) and the
#: 478 MediaPipe points were found; for each iBUG point the candidate, one of the 14 mesh points
#: (iris excluded) nearest to it on average or the midpoint of two of them, with the least mean
#: distance over the 12 faces (divided by the outer-eye-corner distance) was kept. Checked on the
#: human annotations of ``annotated/`` (which played no part in the choice): NME 0.051 (lenna),
#: 0.089 (breakingbad), 0.040 (takeo), against dlib's own 0.034, 0.034, 0.038; the widely copied
#: one-vertex-per-point list gave 0.068, 0.108, 0.054. Most of the difference is the jaw contour
#: (a silhouette, which no fixed mesh point follows); inner points 17-67 are within 0.01 of dlib on
#: lenna and takeo.
MEDIAPIPE_TO_IBUG68 = (
    # jaw 0-16 (image left to right via the chin)
    (127,), (234, 137), (177, 137), (215,), (138, 172), (136, 150), (149,), (148, 176), (152,),
    (377, 400), (378,), (365, 379), (397, 367), (435,), (401, 323), (323, 356), (356,),
    # brows 17-21, 22-26
    (70, 156), (105, 70), (222, 104), (221, 69), (55, 107), (285, 336), (296, 336), (442, 333),
    (334, 300), (300, 383),
    # nose bridge 27-30, lower nose 31-35
    (193, 417), (122, 419), (281, 174), (5, 125), (75, 98), (97, 99), (141, 164), (326, 250),
    (326, 294),
    # eyes 36-41, 42-47
    (33,), (159, 161), (158,), (157, 233), (173, 24), (144,), (398, 341), (385, 384), (386, 387),
    (388, 255), (373,), (381, 374),
    # outer lips 48-59
    (57, 183), (40, 73), (37, 72), (37, 268), (311, 164), (269, 272), (415, 287), (318, 406),
    (316, 313), (15, 18), (16, 182), (89, 182),
    # inner lips 60-67
    (184, 146), (12, 80), (13,), (311, 13), (415, 308), (317,), (14,), (179, 14),
)


def n_points_of(scheme):
    """Number of points of a scheme name (a key of :data:`SCHEMES`)."""
    try:
        return SCHEMES[scheme]
    except (KeyError, TypeError):
        raise InvalidInputError(f"unknown landmark scheme {scheme!r}; fxlab knows {', '.join(SCHEMES)}") from None


def scheme_for_count(n):
    """The scheme name of a point count (68 -> ``"ibug68"``, 478 -> ``"mediapipe478"``), or None."""
    for name, k in SCHEMES.items():
        if k == n:
            return name
    return None


def mediapipe_to_ibug68(points):
    """The 68 iBUG points from MediaPipe's 478 (:data:`MEDIAPIPE_TO_IBUG68`).

    Parameters
    ----------
    points : (478, D) array (any D, e.g. x, y or x, y, z), pixels

    Returns
    -------
    (68, D) array, same units
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] != 478:
        raise InvalidInputError(f"expected 478 MediaPipe points, got {p.shape[0]}")
    first, second = _IBUG68_PAIRS
    # the mean of one or two points, (a + b) / 2 with b = a for one: the same numbers as
    # np.mean of each group, in two gathers instead of 68 small means
    return (p[first] + p[second]) * 0.5


def _pairs(groups):
    """Index arrays ``(first, second)`` of groups of one or two points (``second = first`` for one)."""
    if any(len(g) not in (1, 2) for g in groups):
        raise ValueError("each iBUG point is one or the mean of two mesh points")
    return (np.array([g[0] for g in groups], np.intp), np.array([g[-1] for g in groups], np.intp))


_IBUG68_PAIRS = _pairs(MEDIAPIPE_TO_IBUG68)


def default_weights_for(scheme, jaw_weight=0.5):
    """Per-point fit weights of a scheme: ibug68 -> :func:`default_point_weights`; mediapipe478 ->
    1, with ``jaw_weight`` on the face oval (silhouette points, like the iBUG jaw contour).

    Returns
    -------
    weights : ndarray, shape (n_points,), float64
    """
    if scheme == IBUG68:
        return default_point_weights(jaw_weight)
    n = n_points_of(scheme)
    default_point_weights(jaw_weight)  # the same check of jaw_weight
    w = np.ones(n)
    w[MEDIAPIPE_FACE_OVAL] = float(jaw_weight)
    return w
