"""Stage 1: face detection and 68 landmarks (iBUG 300-W / Multi-PIE order).

Backends behind :func:`detect_landmarks`:

* ``dlib`` (default): HOG face detector + 68-point shape predictor, weights from the
  ``face-recognition-models`` package (nothing is downloaded). The 68-point model was trained on
  iBUG 300-W, whose terms **exclude commercial use**.
* ``onnx``: your own 68-point model run with onnxruntime (:mod:`fxlab.landmarks.onnx_backend`
  documents the input/output contract).
* ``file``: fxlab's landmark JSON or an iBUG ``.pts`` file.

All return a :class:`LandmarkResult`: points (68, 2) in image pixels with the origin at the centre
of the top-left pixel (x right, y down), the face box, a confidence, how many faces were found,
and per-point fit weights (the jaw contour 0-16 counts less, see
:func:`default_point_weights`).
"""
from .scheme import (GROUPS, CLOSED_GROUPS, CONTOUR, INNER, MIRROR, N_POINTS, OUTER_EYE_CORNERS,
                     default_point_weights, group_of)
from .result import LandmarkResult, read_landmarks, write_landmarks, read_pts, write_pts
from .dlib_backend import LandmarkModelError, detect_faces, map_to_full
from .onnx_backend import OnnxLandmarkModel
from .detect import detect_landmarks, BACKENDS
from .quality import nme, point_errors, interocular_distance, match_face

__all__ = ["GROUPS", "CLOSED_GROUPS", "CONTOUR", "INNER", "MIRROR", "N_POINTS", "OUTER_EYE_CORNERS",
           "default_point_weights", "group_of", "LandmarkResult", "read_landmarks", "write_landmarks",
           "read_pts", "write_pts", "LandmarkModelError", "detect_faces", "map_to_full",
           "OnnxLandmarkModel", "detect_landmarks", "BACKENDS", "nme", "point_errors",
           "interocular_distance", "match_face"]
