"""Stage 1: face detection and landmarks: 68 iBUG 300-W points, or MediaPipe's 478.

Backends behind :func:`detect_landmarks`:

* ``auto`` (default): ``mediapipe`` where its ONNX files are found, else ``dlib``.
* ``mediapipe``: MediaPipe's Face Landmarker (Apache 2.0) on onnxruntime
  (:mod:`fxlab.landmarks.mediapipe_backend`): 478 points with depth, a presence score and 52 ARKit
  blendshape scores; the files are looked for in ``mediapipe_dir=``, ``$FXLAB_MEDIAPIPE``, then
  ``../shared/models/mediapipe``.
* ``dlib``: HOG face detector + 68-point shape predictor, weights from the
  ``face-recognition-models`` package (nothing is downloaded). The 68-point model was trained on
  iBUG 300-W, whose terms **exclude commercial use**.
* ``onnx``: your own 68-point model run with onnxruntime (:mod:`fxlab.landmarks.onnx_backend`
  documents the input/output contract).
* ``file``: fxlab's landmark JSON or an iBUG ``.pts`` file.

All return a :class:`LandmarkResult` in a named scheme (``"ibug68"`` by default, whatever the
backend: the 68 points the fits take, from the 478 by :meth:`LandmarkResult.to_ibug68`; ask for
``scheme="mediapipe478"`` to get the 478): points (n, 2) in image pixels with the origin at the centre
of the top-left pixel (x right, y down), the face box, a confidence, how many faces were found,
and per-point fit weights (the jaw contour 0-16 counts less, see
:func:`default_point_weights`).
"""
from .scheme import (GROUPS, CLOSED_GROUPS, CONTOUR, INNER, MIRROR, N_POINTS,
                     default_point_weights, group_of, SCHEMES, IBUG68, MEDIAPIPE478, MEDIAPIPE_TO_IBUG68,
                     mediapipe_to_ibug68, default_weights_for)
from .result import LandmarkResult, read_landmarks, write_landmarks, read_pts, write_pts
from .dlib_backend import LandmarkModelError, detect_faces, map_to_full
from .onnx_backend import OnnxLandmarkModel
from .mediapipe_backend import MediaPipeFilesError, resolve_mediapipe_dir
from .detect import detect_landmarks, find_face, BACKENDS, auto_backend
from .quality import OUTER_EYE_CORNERS, nme, point_errors, interocular_distance, match_face

__all__ = ["GROUPS", "CLOSED_GROUPS", "CONTOUR", "INNER", "MIRROR", "N_POINTS", "OUTER_EYE_CORNERS",
           "default_point_weights", "group_of", "LandmarkResult", "read_landmarks", "write_landmarks",
           "read_pts", "write_pts", "LandmarkModelError", "detect_faces", "map_to_full",
           "OnnxLandmarkModel", "detect_landmarks", "find_face", "BACKENDS", "auto_backend", "SCHEMES", "IBUG68",
           "MEDIAPIPE478", "MEDIAPIPE_TO_IBUG68", "mediapipe_to_ibug68", "default_weights_for",
           "MediaPipeFilesError", "resolve_mediapipe_dir", "nme", "point_errors",
           "interocular_distance", "match_face"]
