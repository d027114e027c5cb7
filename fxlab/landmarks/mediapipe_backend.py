"""MediaPipe Face Landmarker on onnxruntime: BlazeFace detection, 478 landmarks, 52 blendshapes.

The three networks of Google's MediaPipe Face Landmarker (Apache 2.0) converted to ONNX (see the
README beside the files) run here with onnxruntime, NumPy and OpenCV only; the ``mediapipe``
package is not needed. The steps follow the upstream graphs (``mediapipe/tasks/cc/vision/
face_detector`` and ``face_landmarker``) so that the results match MediaPipe's own:

1. **Detection** (BlazeFace short range): the photo is letterboxed to 128 x 128 (aspect kept,
   zero border, RGB scaled to [-1, 1]); 896 SSD anchors (:func:`ssd_anchors`) decode 896 boxes
   with 6 keypoints each (:func:`decode_detections`); score ``sigmoid(clip(logit, -100, 100))``
   >= 0.5; weighted non-maximum suppression at IoU 0.3 (:func:`weighted_nms`).
2. **Region** (:func:`detection_region`): the detection box, square on its long side, scaled by
   1.5, rotated so that keypoint 0 -> keypoint 1 (the eyes) is horizontal.
3. **Landmarks**: the region is cut out as a rotated square and resized to 256 x 256 RGB in
   [0, 1] (:func:`crop_region`); the network gives 478 points ``(x, y, z)`` in crop pixels and a
   face presence logit; the points are mapped back to photo pixels (:func:`region_to_image`),
   z on the x scale (pixels, smaller = nearer the camera).
4. **Blendshapes**: 146 of the points (:data:`BLENDSHAPE_INDICES`), x and y in photo pixels,
   give 52 scores in [0, 1] (:data:`BLENDSHAPE_NAMES`).

Coordinates: MediaPipe's pixel coordinate ``u * W`` (``u`` its normalised coordinate) is the
OpenCV frame, pixel centres at integers, which is fxlab's convention (``docs/conventions.md``);
no half-pixel shift is applied.

**Which side "Left" means in the blendshapes.** The *subject's* left, as in ARKit: on an
unmirrored photo that is the *image's right* side (the side of mesh point 263, the subject's left
outer eye corner, at larger x than point 33). Measured with the blendshape network on
``reference/`` landmarks: flattening the eye on the image's right raises ``eyeBlinkLeft`` (+0.3 to
+0.5) and leaves ``eyeBlinkRight`` unchanged; raising the mouth corner on the image's right (point
291) raises ``mouthSmileLeft``; and on ``annotated/breakingbad`` the more closed eye of each face
gets the higher ``eyeSquint`` score on its subject's side. So ``...Left`` maps onto a model's
subject-left (ARKit) expression without a swap (``tests/test_mediapipe_landmarks.py`` checks it).

**z.** ``points[:, 2]`` is the network's depth in the same pixel units as x and y (crop depth
times the region's side / 256). MediaPipe's own normalised z, multiplied by the photo width, is
this times ``sqrt(cos^2 a + (W / H)^2 sin^2 a)`` (``a`` the region's rotation): a quirk of its
normalised coordinates on non-square photos, equal to 1 for square photos or level eyes.
"""
from __future__ import annotations

import functools
import math
import os
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError
from .dlib_backend import LandmarkModelError
from .onnx_backend import ort_session

#: environment variable naming the folder with the MediaPipe ONNX files
ENV_VAR = "FXLAB_MEDIAPIPE"
DETECTOR_FILE = "face_detector.onnx"
LANDMARKS_FILE = "face_landmarks_detector.onnx"
BLENDSHAPES_FILE = "face_blendshapes.onnx"
FILES = (DETECTOR_FILE, LANDMARKS_FILE, BLENDSHAPES_FILE)

N_POINTS = 478
#: detector input side (pixels) and landmark-model input side (pixels)
DETECTOR_SIZE = 128
LANDMARK_SIZE = 256
#: upstream defaults of FaceLandmarkerOptions / FaceDetectorOptions
MIN_DETECTION_SCORE = 0.5
MIN_SUPPRESSION_IOU = 0.3
MIN_PRESENCE = 0.5
#: the landmark region is the detection box (square, long side) times this
REGION_SCALE = 1.5
#: eye corners (subject's right = image left, subject's left) that level a region from landmarks
REGION_EYE_POINTS = (33, 263)

#: the 146 mesh points the blendshape network reads (x, y in photo pixels), in its input order
BLENDSHAPE_INDICES = np.array([
    0, 1, 4, 5, 6, 7, 8, 10, 13, 14, 17, 21, 33, 37, 39, 40, 46, 52, 53, 54, 55, 58, 61, 63, 65, 66,
    67, 70, 78, 80, 81, 82, 84, 87, 88, 91, 93, 95, 103, 105, 107, 109, 127, 132, 133, 136, 144, 145,
    146, 148, 149, 150, 152, 153, 154, 155, 157, 158, 159, 160, 161, 162, 163, 168, 172, 173, 176,
    178, 181, 185, 191, 195, 197, 234, 246, 249, 251, 263, 267, 269, 270, 276, 282, 283, 284, 285,
    288, 291, 293, 295, 296, 297, 300, 308, 310, 311, 312, 314, 317, 318, 321, 323, 324, 332, 334,
    336, 338, 356, 361, 362, 365, 373, 374, 375, 377, 378, 379, 380, 381, 382, 384, 385, 386, 387,
    388, 389, 390, 397, 398, 400, 402, 405, 409, 415, 454, 466, 468, 469, 470, 471, 472, 473, 474,
    475, 476, 477])

#: the 52 blendshape names in the network's output order (ARKit names plus ``_neutral``)
BLENDSHAPE_NAMES = (
    "_neutral", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight",
    "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft",
    "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight",
    "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen", "jawRight", "mouthClose",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight", "mouthFunnel",
    "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight",
    "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower",
    "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthUpperUpLeft", "mouthUpperUpRight", "noseSneerLeft", "noseSneerRight")

HOW_TO_GET = (
    "The MediaPipe backend needs MediaPipe's Face Landmarker as three ONNX files ("
    + ", ".join(FILES) + ") in one folder. Convert the .tflite members of MediaPipe's "
    "face_landmarker.task (Apache 2.0) with tf2onnx (python -m tf2onnx.convert --tflite X.tflite "
    "--output X.onnx --opset 17), then pass the folder (mediapipe_dir=..., --mediapipe-dir) or set "
    f"{ENV_VAR}=/path/to/folder. Or use the dlib backend (backend='dlib').")


class MediaPipeFilesError(LandmarkModelError):
    """The MediaPipe ONNX files are not where they were looked for (the message lists the paths)."""


def _has_files(folder):
    return all((folder / f).is_file() for f in FILES)


def candidate_dirs(path=None):
    """The folders searched for the MediaPipe files, in order (see :func:`resolve_mediapipe_dir`)."""
    from ..core.paths import REPO_ROOT  # the same anchor as the face model's default

    if path is not None:
        return [("argument", Path(path).expanduser())]
    out = []
    env = os.environ.get(ENV_VAR)
    if env:
        out.append((f"${ENV_VAR}", Path(env).expanduser()))
    out.append(("default", REPO_ROOT.parent / "shared" / "models" / "mediapipe"))
    cwd = Path.cwd().parent / "shared" / "models" / "mediapipe"
    if cwd.resolve() != out[-1][1].resolve():
        out.append(("default (from the working folder)", cwd))
    return out


def resolve_mediapipe_dir(path=None):
    """The folder holding the MediaPipe ONNX files.

    Parameters
    ----------
    path : str or Path, optional
        The folder. When omitted: ``$FXLAB_MEDIAPIPE``, else ``../shared/models/mediapipe``
        beside the repository, else the same relative to the working folder.

    Returns
    -------
    Path

    Raises
    ------
    MediaPipeFilesError
        None of the folders holds all three files; the message names every path tried and how to
        get the files.
    """
    tried = candidate_dirs(path)
    for _, folder in tried:
        if _has_files(folder):
            return folder
    lines = []
    for how, folder in tried:
        missing = [f for f in FILES if not (folder / f).is_file()]
        lines.append(f"  {folder} ({how}): " + ("folder not found" if not folder.is_dir() else "missing " + ", ".join(missing)))
    raise MediaPipeFilesError("MediaPipe face landmarker files not found; looked in\n" + "\n".join(lines) + "\n" + HOW_TO_GET)


def available(path=None):
    """True when :func:`resolve_mediapipe_dir` finds the files (no error raised)."""
    try:
        resolve_mediapipe_dir(path)
        return True
    except MediaPipeFilesError:
        return False


# -- detection ------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def ssd_anchors(input_size=DETECTOR_SIZE, strides=(8, 16, 16, 16), offset=0.5):
    """Anchor centres of BlazeFace short range (MediaPipe's ``SsdAnchorsCalculator``).

    Fixed anchor size and aspect ratio 1.0 with one interpolated scale give 2 anchors per layer
    per cell; layers with the same stride share the grid: 16 x 16 x 2 + 8 x 8 x 6 = 896.

    Returns
    -------
    anchors : ndarray, shape (896, 2), float64
        ``(x, y)`` centres, normalised to the detector input (0 = left/top edge, 1 = right/bottom),
        in the network's output order (per grid: row, column, anchor).
    """
    out = []
    i = 0
    while i < len(strides):
        j, per_cell = i, 0
        while j < len(strides) and strides[j] == strides[i]:
            per_cell += 2  # aspect ratio 1.0 + the interpolated scale
            j += 1
        n = int(math.ceil(input_size / strides[i]))
        ys, xs = np.meshgrid((np.arange(n) + offset) / n, (np.arange(n) + offset) / n, indexing="ij")
        grid = np.stack([xs.ravel(), ys.ravel()], axis=1)
        out.append(np.repeat(grid, per_cell, axis=0))
        i = j
    a = np.concatenate(out)
    a.setflags(write=False)
    return a


def decode_detections(regressors, logits, anchors=None, *, min_score=MIN_DETECTION_SCORE, input_size=DETECTOR_SIZE):
    """Decode BlazeFace's raw output into boxes, keypoints and scores.

    Parameters
    ----------
    regressors : (896, 16) array
        Per anchor: box centre x, y, width, height, then 6 keypoints (x, y), in detector-input
        pixels relative to the anchor centre.
    logits : (896,) array
        Per-anchor score logits.
    anchors : (896, 2) array, optional
        Anchor centres (default :func:`ssd_anchors`).
    min_score : float
        Keep detections with ``sigmoid(clip(logit, -100, 100)) >= min_score``.

    Returns
    -------
    boxes : (n, 4) float64
        ``(xmin, ymin, xmax, ymax)`` normalised to the detector input.
    keypoints : (n, 6, 2) float64
        Normalised to the detector input: the eye on the input's left, the other eye, nose tip,
        mouth, the two ear regions.
    scores : (n,) float64
    """
    r = np.asarray(regressors, dtype=np.float64).reshape(-1, 16)
    a = ssd_anchors() if anchors is None else np.asarray(anchors, dtype=np.float64)
    s = 1.0 / (1.0 + np.exp(-np.clip(np.asarray(logits, dtype=np.float64).reshape(-1), -100.0, 100.0)))
    keep = s >= min_score
    r, a, s = r[keep], a[keep], s[keep]
    c = r[:, 0:2] / input_size + a
    wh = r[:, 2:4] / input_size
    boxes = np.concatenate([c - wh / 2, c + wh / 2], axis=1)
    kp = r[:, 4:16].reshape(-1, 6, 2) / input_size + a[:, None, :]
    return boxes, kp, s


def box_iou(box, boxes):
    """Intersection over union of one box (4,) with many (n, 4), boxes as (x0, y0, x1, y1)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    ix = np.clip(np.minimum(box[2], b[:, 2]) - np.maximum(box[0], b[:, 0]), 0, None)
    iy = np.clip(np.minimum(box[3], b[:, 3]) - np.maximum(box[1], b[:, 1]), 0, None)
    inter = ix * iy
    union = (box[2] - box[0]) * (box[3] - box[1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def weighted_nms(boxes, keypoints, scores, *, iou_threshold=MIN_SUPPRESSION_IOU, max_detections=None):
    """MediaPipe's weighted non-maximum suppression.

    Repeatedly take the best-scoring remaining detection and every remaining one that overlaps it
    by IoU > ``iou_threshold`` (itself included); replace the group by the score-weighted mean of
    their boxes and keypoints, keeping the best score.

    Parameters
    ----------
    boxes : (n, 4), keypoints : (n, k, 2), scores : (n,)
    iou_threshold : float
    max_detections : int, optional

    Returns
    -------
    boxes : (m, 4), keypoints : (m, k, 2), scores : (m,), by decreasing score.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    keypoints = np.asarray(keypoints, dtype=np.float64)
    k = keypoints.shape[1] if keypoints.ndim == 3 else 6
    keypoints = keypoints.reshape(len(boxes), k, 2)
    order = np.argsort(-scores, kind="stable")
    ob, ok, os_ = [], [], []
    while order.size and (max_detections is None or len(ob) < max_detections):
        top = order[0]
        group_mask = box_iou(boxes[top], boxes[order]) > iou_threshold
        group_mask[0] = True
        g = order[group_mask]
        w = scores[g] / scores[g].sum()
        ob.append(w @ boxes[g])
        ok.append(np.tensordot(w, keypoints[g], axes=1))
        os_.append(scores[top])
        order = order[~group_mask]
    return (np.array(ob).reshape(-1, 4), np.array(ok).reshape(-1, k, 2), np.array(os_))


def letterbox(image_u8, size=DETECTOR_SIZE):
    """Letterbox a photo into a ``size`` x ``size`` float32 RGB tensor in [-1, 1].

    The photo is scaled (bilinear, no pre-blur, as MediaPipe's ImageToTensor does) so that its long
    side fills the square and centred, with a zero border.

    Returns
    -------
    tensor : (size, size, 3) float32
    to_image : (2, 3) float64
        Affine map from detector-normalised ``(u, v, 1)`` to photo pixels ``(x, y)``.
    """
    import cv2

    H, W = image_u8.shape[:2]
    L = float(max(W, H))
    x0, y0 = W / 2.0 - L / 2.0, H / 2.0 - L / 2.0
    k = L / size
    M = np.array([[k, 0.0, x0], [0.0, k, y0]])  # output pixel -> photo pixel (corner to corner)
    t = cv2.warpAffine(image_u8, M, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    t = t.astype(np.float32) * np.float32(2.0 / 255.0) - np.float32(1.0)
    return t, np.array([[L, 0.0, x0], [0.0, L, y0]])


def detection_region(box_px, kp0, kp1, *, scale=REGION_SCALE):
    """The landmark region of a detection (MediaPipe's DetectionsToRects + RectTransformation).

    Parameters
    ----------
    box_px : (4,) ``(x0, y0, x1, y1)`` in photo pixels
    kp0, kp1 : (2,) the two eye keypoints in photo pixels (kp0 on the image's left)
    scale : float

    Returns
    -------
    region : (4,) ``(cx, cy, side, angle)``: centre (pixels), side of the square (pixels), and
        the rotation (radians; positive turns the square clockwise on the screen, y down) that
        makes ``kp0 -> kp1`` horizontal in the crop.
    """
    x0, y0, x1, y1 = (float(v) for v in box_px)
    angle = math.atan2(float(kp1[1]) - float(kp0[1]), float(kp1[0]) - float(kp0[0]))
    side = max(x1 - x0, y1 - y0) * scale
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2, side, angle])


def landmark_region(points, *, scale=REGION_SCALE, eye_points=REGION_EYE_POINTS):
    """The region that follows a set of 478 landmarks (upstream's region for the next frame).

    The points are rotated so that ``eye_points`` are level, their bounding box taken in that
    frame, squared on its long side and scaled by ``scale``.

    Returns
    -------
    region : (4,) ``(cx, cy, side, angle)`` as :func:`detection_region`.
    """
    p = np.asarray(points, dtype=np.float64)[:, :2]
    a, b = p[eye_points[0]], p[eye_points[1]]
    angle = math.atan2(b[1] - a[1], b[0] - a[0])
    c, s = math.cos(angle), math.sin(angle)
    # coordinates in the rotated frame (undo the rotation)
    q = p @ np.array([[c, -s], [s, c]])
    lo, hi = q.min(0), q.max(0)
    mid = (lo + hi) / 2
    centre = np.array([[c, -s], [s, c]]) @ mid
    side = float(max(hi - lo)) * scale
    return np.array([centre[0], centre[1], side, angle])


def region_matrix(region, size=LANDMARK_SIZE):
    """(2, 3) affine map from crop pixels ``(u, v, 1)`` (0 at the crop's corner) to photo pixels.

    MediaPipe maps the rotated square's corners onto the crop's corners at 0 and ``size``.
    """
    cx, cy, side, angle = (float(v) for v in region)
    c, s = math.cos(angle), math.sin(angle)
    k = side / size
    R = np.array([[c, -s], [s, c]]) * k
    t = np.array([cx, cy]) - R @ np.array([size / 2.0, size / 2.0])
    return np.column_stack([R, t])


def crop_region(image_u8, region, size=LANDMARK_SIZE):
    """Cut a rotated square region out of a photo: (size, size, 3) float32 RGB in [0, 1].

    Bilinear; outside the photo the edge pixels are repeated (MediaPipe's ImageToTensor default,
    BORDER_REPLICATE: with a zero border the points of faces near the edge move by up to 0.4 px).
    """
    import cv2

    M = region_matrix(region, size)
    t = cv2.warpAffine(image_u8, M, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                       borderMode=cv2.BORDER_REPLICATE)
    return t.astype(np.float32) * np.float32(1.0 / 255.0)


def region_to_image(points_crop, region, size=LANDMARK_SIZE):
    """Map (n, 3) crop points ``(x, y, z)`` (crop pixels) to photo pixels; z scales as x."""
    p = np.asarray(points_crop, dtype=np.float64)
    M = region_matrix(region, size)
    xy = p[:, :2] @ M[:, :2].T + M[:, 2]
    z = p[:, 2] * (float(region[2]) / size)
    return np.column_stack([xy, z])


# -- the landmarker (its sessions: fxlab.landmarks.onnx_backend.ort_session) ------------------
class MediaPipeFaceLandmarker:
    """MediaPipe's face landmarker (detector, 478-point mesh, blendshapes) on onnxruntime.

    Use :func:`get_landmarker` to share one instance (the sessions load once per process).

    Parameters
    ----------
    folder : str or Path, optional
        Folder with the three ONNX files (see :func:`resolve_mediapipe_dir`).
    threads : int
        onnxruntime intra-op threads per session (small networks: 1-2 is fastest).
    """

    def __init__(self, folder=None, *, threads=1):
        self.folder = resolve_mediapipe_dir(folder)
        self.threads = int(threads)
        self._det = ort_session(self.folder / DETECTOR_FILE, threads=threads, backend="mediapipe")
        self._lmk = ort_session(self.folder / LANDMARKS_FILE, threads=threads, backend="mediapipe")
        self._bs = ort_session(self.folder / BLENDSHAPES_FILE, threads=threads, backend="mediapipe")
        self._det_in = self._det.get_inputs()[0].name
        self._det_out = [o.name for o in self._det.get_outputs()]
        self._lmk_in = self._lmk.get_inputs()[0].name
        self._lmk_out = [o.name for o in self._lmk.get_outputs()][:2]
        self._bs_in = self._bs.get_inputs()[0].name
        self._bs_out = self._bs.get_outputs()[0].name

    # each step separately, for tests and for a caller with its own boxes
    def detect(self, image_u8, *, min_score=MIN_DETECTION_SCORE, iou_threshold=MIN_SUPPRESSION_IOU,
               max_faces=None):
        """Face detections in photo pixels.

        Parameters
        ----------
        image_u8 : (H, W, 3) uint8 RGB

        Returns
        -------
        boxes : (n, 4) float64, ``(x0, y0, x1, y1)`` photo pixels; keypoints : (n, 6, 2) photo
        pixels; scores : (n,) in [0, 1]; by decreasing score.
        """
        t, A = letterbox(image_u8)
        out = dict(zip(self._det_out, self._det.run(self._det_out, {self._det_in: t[None]})))
        reg = np.asarray(out.get("regressors", list(out.values())[0])).reshape(-1, 16)
        log = np.asarray(out.get("classificators", list(out.values())[1])).reshape(-1)
        b, k, s = decode_detections(reg, log, min_score=min_score)
        b, k, s = weighted_nms(b, k, s, iou_threshold=iou_threshold, max_detections=max_faces)
        L = A[0, 0]
        return b * L + np.tile(A[:, 2], 2), k * L + A[:, 2], s

    def landmarks(self, image_u8, regions):
        """478 landmarks and presence scores for each region.

        Parameters
        ----------
        image_u8 : (H, W, 3) uint8 RGB
        regions : (n, 4) ``(cx, cy, side, angle)`` (see :func:`detection_region`)

        Returns
        -------
        points : (n, 478, 3) float64, photo pixels (z on the x scale); presence : (n,) in [0, 1]
        """
        regions = np.asarray(regions, dtype=np.float64).reshape(-1, 4)
        if len(regions) == 0:
            return np.zeros((0, N_POINTS, 3)), np.zeros(0)
        crops = np.stack([crop_region(image_u8, r) for r in regions])
        raw, pres = self._lmk.run(self._lmk_out, {self._lmk_in: crops})
        raw = np.asarray(raw, dtype=np.float64).reshape(len(regions), N_POINTS, 3)
        pres = 1.0 / (1.0 + np.exp(-np.asarray(pres, dtype=np.float64).reshape(-1)))
        pts = np.stack([region_to_image(raw[i], regions[i]) for i in range(len(regions))])
        return pts, pres

    def blendshapes(self, points):
        """52 blendshape scores (52,) in [0, 1] from 478 points (photo pixels, x and y used)."""
        p = np.asarray(points, dtype=np.float64)[BLENDSHAPE_INDICES, :2].astype(np.float32)
        return np.asarray(self._bs.run([self._bs_out], {self._bs_in: p[None]})[0], dtype=np.float64).reshape(-1)

    def __call__(self, image_u8, *, max_faces=None, blendshapes=True, refine=False,
                 min_presence=MIN_PRESENCE):
        """Run the whole pipeline on a photo.

        Parameters
        ----------
        image_u8 : (H, W, 3) uint8 RGB, C-contiguous
        max_faces : int, optional
            Keep at most this many detections (by score), as MediaPipe's ``num_faces``.
        blendshapes : bool
            Also compute the 52 scores.
        refine : bool
            Run the landmark network a second time on the region re-centred on the first pass's
            landmarks (:func:`landmark_region`). MediaPipe's IMAGE mode does one pass.
        min_presence : float
            Drop faces whose presence score is below this.

        Returns
        -------
        list of dict, by decreasing detector score, with ``points`` (478, 3) photo pixels,
        ``presence``, ``score`` (detector), ``box`` (4,) detector box edges in pixels,
        ``keypoints`` (6, 2), ``region`` (4,), ``blendshapes`` (52,) or None.
        """
        img = np.ascontiguousarray(image_u8)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise InvalidInputError("the MediaPipe landmarker takes an (H, W, 3) uint8 RGB image")
        boxes, kps, scores = self.detect(img, max_faces=max_faces)
        regions = np.array([detection_region(b, k[0], k[1]) for b, k in zip(boxes, kps)]).reshape(-1, 4)
        pts, pres = self.landmarks(img, regions)
        if refine and len(regions):
            regions = np.array([landmark_region(p) for p in pts])
            pts, pres = self.landmarks(img, regions)
        faces = []
        for i in range(len(boxes)):
            if pres[i] < min_presence:
                continue
            faces.append(dict(points=pts[i], presence=float(pres[i]), score=float(scores[i]), box=boxes[i],
                              keypoints=kps[i], region=regions[i],
                              blendshapes=self.blendshapes(pts[i]) if blendshapes else None))
        return faces


@functools.lru_cache(maxsize=4)
def _landmarker(folder, threads):
    return MediaPipeFaceLandmarker(folder, threads=threads)


def get_landmarker(folder=None, *, threads=None):
    """The process-wide :class:`MediaPipeFaceLandmarker` for a folder (sessions loaded once).

    ``threads`` defaults to ``$FXLAB_ORT_THREADS`` or 1.
    """
    if threads is None:
        try:
            threads = max(1, int(os.environ.get("FXLAB_ORT_THREADS", "1")))
        except ValueError:
            threads = 1
    return _landmarker(str(resolve_mediapipe_dir(folder)), int(threads))
