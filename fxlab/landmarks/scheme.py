"""The 68-point iBUG 300-W / Multi-PIE landmark scheme (0-based indices).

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

#: outer eye corners used to normalise errors (:func:`fxlab.landmarks.nme`)
OUTER_EYE_CORNERS = (36, 45)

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
        from ..core.errors import InvalidInputError
        raise InvalidInputError(f"jaw_weight must be a finite number >= 0, got {jaw_weight}")
    w = np.ones(N_POINTS)
    w[CONTOUR] = jaw_weight
    return w
