"""The MediaPipe backend (fxlab.landmarks.mediapipe_backend): agreement with MediaPipe's own results,
the pipeline's parts on constructed inputs, schemes and files.

Uses ``../shared/models/mediapipe`` (the ONNX files and ``reference/``) and ``../shared/photos``;
tests that need them are skipped when they are absent. The benchmark is ``slow``:
``python3 -m pytest -m slow -s tests/test_mediapipe_landmarks.py``.
"""
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from fxlab.core import InvalidInputError, LandmarkFileError, NoFaceError
from fxlab.core.images import read_image, to_uint8
from fxlab.landmarks import (IBUG68, MEDIAPIPE478, MEDIAPIPE_TO_IBUG68, LandmarkResult, detect_landmarks,
                             match_face, mediapipe_to_ibug68, nme, read_landmarks, read_pts)
from fxlab.landmarks import mediapipe_backend as mpb

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
MP_DIR = SHARED / "models" / "mediapipe"
REFERENCE = MP_DIR / "reference"
PHOTOS = SHARED / "photos"
ANNOTATED = PHOTOS / "annotated"

HAVE_FILES = mpb.available()
needs_files = pytest.mark.skipif(not HAVE_FILES, reason="MediaPipe's ONNX files not found")
needs_photos = pytest.mark.skipif(not ANNOTATED.is_dir(), reason=f"development photos not found at {ANNOTATED}")
REFERENCE_FILES = sorted(REFERENCE.glob("*.json")) if REFERENCE.is_dir() else []

#: the issue's bounds on the agreement with MediaPipe's own results
MAX_MEAN_PX = 1.5
MAX_MEAN_IOD = 0.01
MAX_BLENDSHAPE = 0.05


def _u8(path):
    return np.ascontiguousarray(to_uint8(read_image(path)))


@pytest.fixture(scope="module")
def landmarker():
    if not HAVE_FILES:
        pytest.skip("MediaPipe's ONNX files not found")
    return mpb.get_landmarker()


# -- agreement with MediaPipe's own results ------------------------------------------------------
@needs_files
@pytest.mark.skipif(not REFERENCE_FILES, reason=f"no reference results in {REFERENCE}")
@pytest.mark.parametrize("ref_file", REFERENCE_FILES, ids=[p.stem for p in REFERENCE_FILES])
def test_matches_mediapipe_reference(landmarker, ref_file):
    ref = json.loads(ref_file.read_text())
    img = _u8(SHARED / ref["image"])
    assert [img.shape[1], img.shape[0]] == ref["size"]
    faces = landmarker(img, max_faces=4)  # the reference was made with num_faces=4
    assert len(faces) == len(ref["faces"])
    for rf in ref["faces"]:
        R = np.asarray(rf["landmarks_px"], dtype=np.float64)
        f = min(faces, key=lambda fc: np.abs(fc["points"][:, :2] - R[:, :2]).mean())
        d = np.linalg.norm(f["points"][:, :2] - R[:, :2], axis=1)
        iod = np.linalg.norm(R[33, :2] - R[263, :2])
        bs = np.array([rf["blendshapes"][n] for n in mpb.BLENDSHAPE_NAMES])
        err_bs = np.abs(f["blendshapes"] - bs).max()
        # MediaPipe's z is in its normalised frame: x the photo width, rotated with the region
        a, (W, H) = f["region"][3], ref["size"]
        z = f["points"][:, 2] * math.sqrt(math.cos(a) ** 2 + (W / H) ** 2 * math.sin(a) ** 2)
        err_z = np.abs(z - R[:, 2]).mean()
        print(f"{ref_file.stem}: mean {d.mean():.3f} px ({100 * d.mean() / iod:.3f} % of the eye-corner distance), "
              f"max {d.max():.2f} px, z {err_z:.3f} px, blendshapes max {err_bs:.4f}, presence {f['presence']:.2f}")
        assert d.mean() < MAX_MEAN_PX and d.mean() < MAX_MEAN_IOD * iod
        assert err_bs < MAX_BLENDSHAPE
        assert err_z < MAX_MEAN_IOD * iod
        assert f["presence"] >= mpb.MIN_PRESENCE


@needs_files
@needs_photos
def test_several_faces_sorted_by_size_and_counted():
    path = ANNOTATED / "breakingbad.jpg"
    r0 = detect_landmarks(path, backend="mediapipe", scheme=MEDIAPIPE478)
    r1 = detect_landmarks(path, backend="mediapipe", scheme=MEDIAPIPE478, face_index=1)
    assert r0.n_faces == r1.n_faces == 2 and r0.face_index == 0 and r1.face_index == 1
    area = (r0.faces[:, 2] - r0.faces[:, 0]) * (r0.faces[:, 3] - r0.faces[:, 1])
    assert area[0] >= area[1] and np.array_equal(r0.box, r0.faces[0]) and np.array_equal(r1.box, r0.faces[1])
    assert np.linalg.norm(r0.points.mean(0) - r1.points.mean(0)) > 100  # two different faces
    with pytest.raises(NoFaceError, match="face 2 was asked for but 2 faces"):
        detect_landmarks(path, backend="mediapipe", face_index=2)


@needs_files
@needs_photos
def test_result_fields_and_default_scheme():
    res = detect_landmarks(ANNOTATED / "lenna.png", backend="mediapipe")
    assert res.scheme == IBUG68 and res.points.shape == (68, 2) and res.weights.shape == (68,)
    assert res.backend == "mediapipe" and res.image_size == (512, 512) and 0.5 <= res.presence <= 1
    assert list(res.blendshapes) == list(mpb.BLENDSHAPE_NAMES)
    dense = detect_landmarks(ANNOTATED / "lenna.png", backend="mediapipe", scheme=MEDIAPIPE478)
    assert dense.points.shape == (478, 2) and dense.points_z.shape == (478,) and dense.scheme == MEDIAPIPE478
    assert np.array_equal(dense.to_ibug68().points, res.points)
    assert dense.blendshapes == res.blendshapes
    # the given-box path (no detector): region from the box, then re-centred on the landmarks
    box = detect_landmarks(ANNOTATED / "lenna.png", backend="dlib").box
    rb = detect_landmarks(ANNOTATED / "lenna.png", backend="mediapipe", scheme=MEDIAPIPE478, box=box)
    iod = np.linalg.norm(dense.points[33] - dense.points[263])
    assert np.linalg.norm(rb.points - dense.points, axis=1).mean() < 0.03 * iod


def test_sessions_load_once():
    if not HAVE_FILES:
        pytest.skip("MediaPipe's ONNX files not found")
    assert mpb.get_landmarker() is mpb.get_landmarker()


# -- the pipeline's parts on constructed inputs --------------------------------------------------
def test_anchors():
    a = mpb.ssd_anchors()
    assert a.shape == (896, 2)
    # stride 8: 16 x 16 cells x 2 anchors, then stride 16: 8 x 8 cells x 6 anchors
    assert np.allclose(a[0], [0.5 / 16, 0.5 / 16]) and np.allclose(a[1], a[0])
    assert np.allclose(a[2], [1.5 / 16, 0.5 / 16]) and np.allclose(a[32], [0.5 / 16, 1.5 / 16])
    assert np.allclose(a[511], [15.5 / 16, 15.5 / 16])
    assert np.allclose(a[512:518], [0.5 / 8, 0.5 / 8]) and np.allclose(a[518], [1.5 / 8, 0.5 / 8])
    assert np.allclose(a[-1], [7.5 / 8, 7.5 / 8])
    assert len(np.unique(a[:512], axis=0)) == 256 and len(np.unique(a[512:], axis=0)) == 64


def test_decode_detections():
    reg = np.zeros((896, 16))
    logit = np.full(896, -5.0)
    k = 600
    logit[k] = 2.0
    reg[k, :4] = [12.8, -6.4, 32.0, 25.6]  # centre offset (0.1, -0.05), size (0.25, 0.2) of the input
    reg[k, 4:6] = [-12.8, 0.0]
    boxes, kp, s = mpb.decode_detections(reg, logit)
    a = mpb.ssd_anchors()[k]
    assert boxes.shape == (1, 4) and kp.shape == (1, 6, 2)
    cx, cy = a + [0.1, -0.05]
    assert np.allclose(boxes[0], [cx - 0.125, cy - 0.1, cx + 0.125, cy + 0.1])
    assert np.allclose(kp[0, 0], a + [-0.1, 0.0]) and np.allclose(kp[0, 1], a)
    assert s[0] == pytest.approx(1 / (1 + math.exp(-2.0)))
    # the logit is clipped to [-100, 100] (no overflow) and the threshold is inclusive
    logit[k] = 1e6
    assert mpb.decode_detections(reg, logit)[2][0] == pytest.approx(1.0)
    assert len(mpb.decode_detections(reg, np.zeros(896), min_score=0.5)[2]) == 896


def test_weighted_nms():
    boxes = np.array([[0.0, 0.0, 1.0, 1.0], [0.1, 0.0, 1.1, 1.0], [5.0, 5.0, 6.0, 6.0], [0.6, 0.0, 1.6, 1.0]])
    kp = np.stack([np.full((6, 2), v) for v in (1.0, 2.0, 9.0, 4.0)])
    scores = np.array([0.9, 0.6, 0.8, 0.7])
    b, k, s = mpb.weighted_nms(boxes, kp, scores, iou_threshold=0.3)
    # IoU(0, 1) = 0.9 / 1.1 > 0.3: merged, weighted 0.9 : 0.6; box 3 overlaps box 0 by 0.4 / 1.6 = 0.25: kept
    assert len(s) == 3 and np.allclose(s, [0.9, 0.8, 0.7])
    assert np.allclose(b[0], (0.9 * boxes[0] + 0.6 * boxes[1]) / 1.5)
    assert np.allclose(k[0], (0.9 * 1.0 + 0.6 * 2.0) / 1.5)
    assert np.allclose(b[1], boxes[2]) and np.allclose(b[2], boxes[3]) and np.allclose(k[2], 4.0)
    # a lower threshold merges box 3 into the first group too
    b2, _, s2 = mpb.weighted_nms(boxes, kp, scores, iou_threshold=0.2)
    assert len(s2) == 2 and np.allclose(b2[0], (0.9 * boxes[0] + 0.6 * boxes[1] + 0.7 * boxes[3]) / 2.2)
    assert len(mpb.weighted_nms(boxes, kp, scores, max_detections=1)[2]) == 1
    b0, k0, s0 = mpb.weighted_nms(np.zeros((0, 4)), np.zeros((0, 6, 2)), np.zeros(0))
    assert b0.shape == (0, 4) and k0.shape == (0, 6, 2) and s0.shape == (0,)


def test_region_geometry():
    # eyes level: no rotation; the square is 1.5 x the long side of the box
    r = mpb.detection_region([10, 20, 110, 140], (30, 50), (90, 50))
    assert np.allclose(r, [60, 80, 180, 0])
    # the second eye lower on the screen (y down): a positive (clockwise) rotation
    r = mpb.detection_region([0, 0, 100, 100], (0, 0), (10, 10))
    assert r[3] == pytest.approx(math.pi / 4)
    # the crop's corners are the region's corners: crop (0, 0) -> top-left corner, (256, 256) -> bottom-right
    M = mpb.region_matrix([100, 50, 256, math.pi / 2])
    assert np.allclose(M @ [0, 0, 1], [100 + 128, 50 - 128]) and np.allclose(M @ [128, 128, 1], [100, 50])
    pts = np.array([[128.0, 128.0, 10.0], [256.0, 128.0, 0.0]])
    out = mpb.region_to_image(pts, [100, 50, 512, math.pi / 2])
    assert np.allclose(out, [[100, 50, 20], [100, 50 + 256, 0]])
    # a region from landmarks: levelled by points 33 and 263 and centred on their box
    p = np.zeros((478, 2))
    rng = np.random.default_rng(0)
    p[:] = rng.uniform(-40, 40, size=(478, 2))
    p[33], p[263] = (-50, 0), (50, 0)
    t = math.radians(20)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    q = p @ R.T + [300, 200]
    cx, cy, side, angle = mpb.landmark_region(q)
    assert angle == pytest.approx(t) and side == pytest.approx(1.5 * 100)
    lo, hi = p.min(0), p.max(0)
    assert np.allclose(R @ ((lo + hi) / 2) + [300, 200], [cx, cy])


@needs_files
@needs_photos
def test_rotated_photo_gives_rotated_landmarks(landmarker):
    import cv2
    img = _u8(ANNOTATED / "lenna.png")
    f0 = landmarker(img)[0]
    iod = np.linalg.norm(f0["points"][33, :2] - f0["points"][263, :2])
    H, W = img.shape[:2]
    for deg in (-25, 30, 90):
        M = cv2.getRotationMatrix2D((W / 2 - 0.5, H / 2 - 0.5), deg, 1.0)
        c, s = abs(math.cos(math.radians(deg))), abs(math.sin(math.radians(deg)))
        nW, nH = int(W * c + H * s) + 2, int(W * s + H * c) + 2
        M[0, 2] += (nW - W) / 2
        M[1, 2] += (nH - H) / 2
        rot = cv2.warpAffine(img, M, (nW, nH), flags=cv2.INTER_LINEAR)
        Mi = cv2.invertAffineTransform(M)
        back = lambda pts: pts[:, :2] @ Mi[:, :2].T + Mi[:, 2]  # noqa: E731
        # the geometry alone: the same region, rotated, gives the same points (bilinear resampling only)
        reg = f0["region"].copy()
        reg[:2] = M[:, :2] @ reg[:2] + M[:, 2]
        reg[3] -= math.radians(deg)
        p, _ = landmarker.landmarks(rot, reg[None])
        e = np.linalg.norm(back(p[0]) - f0["points"][:, :2], axis=1).mean()
        assert e < 0.005 * iod, (deg, e)
        # the whole pipeline: the detector's eye keypoints level the region (refine re-levels it on
        # the landmarks; BlazeFace's keypoints are less exact on turned faces)
        g = landmarker(rot, refine=True)[0]
        e = np.linalg.norm(back(g["points"]) - f0["points"][:, :2], axis=1).mean()
        print(f"rotated {deg} deg: mean {e:.2f} px ({100 * e / iod:.2f} % of the eye-corner distance)")
        assert e < 0.03 * iod, (deg, e)


@needs_files
@needs_photos
def test_blendshape_left_is_subject_left(landmarker):
    """``...Left`` follows the eye / mouth corner on the image's right (the subject's left)."""
    names = list(mpb.BLENDSHAPE_NAMES)
    for name in ("lenna.png",):
        f = landmarker(_u8(ANNOTATED / name))[0]
        P = f["points"]
        base = landmarker.blendshapes(P)
        iod = np.linalg.norm(P[33, :2] - P[263, :2])
        assert P[263, 0] > P[33, 0]  # 263 (subject's left eye corner) on the image's right
        for image_side, corner, inner, mouth in (("right", 263, 362, 291), ("left", 33, 133, 61)):
            Q = P.copy()  # flatten the eye on this side of the image
            c = (P[corner, :2] + P[inner, :2]) / 2
            near = np.linalg.norm(P[:, :2] - c, axis=1) < 0.6 * np.linalg.norm(P[corner, :2] - P[inner, :2])
            Q[near, 1] = c[1] + 0.1 * (Q[near, 1] - c[1])
            d = landmarker.blendshapes(Q) - base
            own, other = ("Left", "Right") if image_side == "right" else ("Right", "Left")
            assert d[names.index("eyeBlink" + own)] > 0.2 and abs(d[names.index("eyeBlink" + other)]) < 0.05
            Q = P.copy()  # raise and widen the mouth corner on this side of the image
            near = np.linalg.norm(P[:, :2] - P[mouth, :2], axis=1) < 0.15 * iod
            Q[near, 1] -= 0.08 * iod
            Q[near, 0] += (0.04 if image_side == "right" else -0.04) * iod
            d = landmarker.blendshapes(Q) - base
            assert d[names.index("mouthSmile" + own)] > 0.1
            assert d[names.index("mouthSmile" + own)] > 3 * d[names.index("mouthSmile" + other)]


# -- 478 -> 68 ------------------------------------------------------------------------------------
def test_mapping_table():
    assert len(MEDIAPIPE_TO_IBUG68) == 68
    flat = [i for ix in MEDIAPIPE_TO_IBUG68 for i in ix]
    assert all(0 <= i < 468 for i in flat)  # mesh points only: the iris moves with the gaze
    assert all(1 <= len(ix) <= 2 for ix in MEDIAPIPE_TO_IBUG68)
    p = np.random.default_rng(3).normal(size=(478, 3))
    q = mediapipe_to_ibug68(p)
    assert q.shape == (68, 3) and np.allclose(q[30], p[list(MEDIAPIPE_TO_IBUG68[30])].mean(0))
    # every point is exactly the mean of its group (the same floating-point numbers as np.mean)
    assert np.array_equal(q, np.stack([p[list(ix)].mean(0) for ix in MEDIAPIPE_TO_IBUG68]))
    with pytest.raises(InvalidInputError):
        mediapipe_to_ibug68(p[:68])


@needs_files
@needs_photos
def test_derived_68_points_against_human_annotations():
    """The 68 from the 478 against the human annotations (which played no part in the mapping)."""
    rows = {}
    for name in ("lenna.png", "breakingbad.jpg", "takeo.ppm"):
        path = ANNOTATED / name
        truth = read_pts(path.with_suffix(".pts"))
        r = detect_landmarks(path, backend="mediapipe")
        k = match_face(r.faces, truth)
        assert k is not None
        r = detect_landmarks(path, backend="mediapipe", face_index=k)
        d = detect_landmarks(path, backend="dlib")
        d = detect_landmarks(path, backend="dlib", face_index=match_face(d.faces, truth))
        inner = slice(17, 68)
        rows[name] = (nme(r.points, truth), nme(d.points, truth), nme(r.points, d.points))
        e_in = (np.linalg.norm(r.points - truth, axis=1)[inner].mean() / np.linalg.norm(truth[36] - truth[45]))
        print(f"{name}: NME of the derived 68 {100 * rows[name][0]:.2f} % (inner 17-67: {100 * e_in:.2f} %), "
              f"dlib {100 * rows[name][1]:.2f} %, derived vs dlib {100 * rows[name][2]:.2f} %")
        assert rows[name][0] < 0.10 and e_in < 0.07
    assert np.mean([v[0] for v in rows.values()]) < 0.07


# -- files and schemes ----------------------------------------------------------------------------
def _dense_result(seed=0):
    rng = np.random.default_rng(seed)
    return LandmarkResult(points=rng.uniform(10, 300, (478, 2)), points_z=rng.normal(0, 10, 478),
                          presence=0.97, blendshapes={n: float(v) for n, v in zip(mpb.BLENDSHAPE_NAMES, rng.uniform(0, 1, 52))},
                          backend="mediapipe", image_size=(320, 310), confidence=0.8)


def test_json_round_trip_of_both_schemes(tmp_path):
    r = _dense_result()
    assert r.scheme == MEDIAPIPE478 and r.weights.shape == (478,)
    f = tmp_path / "d.json"
    r.save(f)
    d = json.loads(f.read_text())
    assert d["scheme"] == MEDIAPIPE478 and len(d["landmarks"]) == 478 and len(d["landmarks_z"]) == 478
    q = read_landmarks(f)
    assert q.scheme == MEDIAPIPE478 and np.array_equal(q.points, r.points) and np.array_equal(q.points_z, r.points_z)
    assert q.blendshapes == r.blendshapes and q.presence == r.presence and q.image_size == (320, 310)
    assert np.array_equal(q.weights, r.weights)
    s = q.to_ibug68()
    assert s.scheme == IBUG68 and s.points.shape == (68, 2) and s.blendshapes == r.blendshapes
    assert np.allclose(s.points, mediapipe_to_ibug68(r.points)) and s.points_z.shape == (68,)
    assert read_landmarks(f, scheme=IBUG68).points.shape == (68, 2)
    f68 = tmp_path / "s.json"
    s.save(f68)
    t = read_landmarks(f68)
    assert t.scheme == IBUG68 and np.array_equal(t.points, s.points) and t.blendshapes == r.blendshapes
    # an old file (68 points, no scheme) reads as ibug68; a .pts of 478 points reads back
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"landmarks": s.points.tolist()}))
    assert read_landmarks(old).scheme == IBUG68
    pts = tmp_path / "d.pts"
    r.save(pts)
    assert np.allclose(read_landmarks(pts).points, r.points, atol=1e-5) and read_landmarks(pts).scheme == MEDIAPIPE478
    # a scheme that does not fit the count
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"scheme": "mediapipe478", "landmarks": s.points.tolist()}))
    with pytest.raises(LandmarkFileError, match="478"):
        read_landmarks(bad)
    bad.write_text(json.dumps({"scheme": "face99", "landmarks": s.points.tolist()}))
    with pytest.raises(LandmarkFileError, match="scheme"):
        read_landmarks(bad)


@pytest.mark.parametrize("size", ['"abc"', "[10]", "5", "[0, 10]", "[10.5, 3]", '["10", "20"]', "[10, 20, 3]"])
def test_malformed_image_size_is_a_clear_error(tmp_path, size):
    f = tmp_path / "l.json"
    f.write_text('{"landmarks": ' + json.dumps(np.ones((68, 2)).tolist()) + ', "image_size": ' + size + "}")
    with pytest.raises(LandmarkFileError, match=r"l\.json.*image_size.*\[W, H\]"):
        read_landmarks(f)


def test_stored_image_size_checked_against_the_photo(tmp_path):
    f = tmp_path / "l.json"
    LandmarkResult(points=np.ones((68, 2)), image_size=(640, 480)).save(f)
    assert read_landmarks(f, image_size=(640, 480)).image_size == (640, 480)
    with pytest.raises(LandmarkFileError, match="640x480.*300x200"):
        read_landmarks(f, image_size=(300, 200), image_name="photo.png")
    with pytest.raises(LandmarkFileError, match="640x480"):
        detect_landmarks(np.zeros((200, 300, 3), np.uint8), backend="file", landmarks_file=f)
    # a file without a size takes the photo's
    g = tmp_path / "g.json"
    g.write_text(json.dumps({"landmarks": np.ones((478, 2)).tolist()}))
    r = detect_landmarks(np.zeros((200, 300, 3), np.uint8), backend="file", landmarks_file=g, scheme="native")
    assert r.image_size == (300, 200) and r.scheme == MEDIAPIPE478
    assert detect_landmarks(np.zeros((200, 300, 3), np.uint8), backend="file", landmarks_file=g).points.shape == (68, 2)


# -- finding the files ----------------------------------------------------------------------------
def test_missing_files_message_and_auto_fallback(tmp_path, monkeypatch):
    empty = tmp_path / "mp"
    empty.mkdir()
    (empty / mpb.DETECTOR_FILE).write_bytes(b"")
    with pytest.raises(mpb.MediaPipeFilesError) as e:
        mpb.resolve_mediapipe_dir(empty)
    msg = str(e.value)
    assert str(empty) in msg and "missing face_landmarks_detector.onnx, face_blendshapes.onnx" in msg
    assert "tf2onnx" in msg and mpb.ENV_VAR in msg and "dlib" in msg
    with pytest.raises(mpb.MediaPipeFilesError, match="folder not found"):
        mpb.resolve_mediapipe_dir(tmp_path / "nowhere")
    # the environment variable comes before the default folder, and a bad one is listed
    monkeypatch.setenv(mpb.ENV_VAR, str(empty))
    tried = [p for _, p in mpb.candidate_dirs()]
    assert tried[0] == empty and tried[1].name == "mediapipe"
    if HAVE_FILES:
        assert mpb.resolve_mediapipe_dir() != empty  # falls through to the default folder
    # without any files, auto is dlib, and mediapipe says where it looked
    monkeypatch.setattr(mpb, "candidate_dirs", lambda path=None: [("test", empty if path is None else Path(path))])
    from fxlab.landmarks import auto_backend
    assert auto_backend() == "dlib"
    with pytest.raises(mpb.MediaPipeFilesError, match="looked in"):
        detect_landmarks(np.zeros((64, 64, 3), np.uint8), backend="mediapipe")
    with pytest.raises(mpb.MediaPipeFilesError):
        detect_landmarks(np.zeros((64, 64, 3), np.uint8), scheme=MEDIAPIPE478)  # auto cannot give 478
    if ANNOTATED.is_dir():
        assert detect_landmarks(ANNOTATED / "lenna.png").backend == "dlib"


@needs_files
def test_auto_prefers_mediapipe_and_falls_back_to_dlib_without_a_face():
    from fxlab.landmarks import auto_backend
    assert auto_backend() == "mediapipe"
    if not ANNOTATED.is_dir():
        pytest.skip("needs the development photos")
    assert detect_landmarks(ANNOTATED / "lenna.png").backend == "mediapipe"
    # MediaPipe's short-range detector finds no face in this photo; dlib does
    assert detect_landmarks(ANNOTATED / "einstein.jpg").backend == "dlib"
    with pytest.raises(NoFaceError, match="MediaPipe"):
        detect_landmarks(ANNOTATED / "einstein.jpg", backend="mediapipe")
    with pytest.raises(InvalidInputError, match="mediapipe"):
        detect_landmarks(ANNOTATED / "lenna.png", backend="dlib", scheme=MEDIAPIPE478)


# -- speed ------------------------------------------------------------------------------------------
@pytest.mark.slow
@needs_files
@pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"development photos not found at {PHOTOS}")
def test_benchmark_ms_per_512_photo():
    import cv2
    from fxlab.landmarks.dlib_backend import detect_faces, predict_points
    files = sorted(p for p in PHOTOS.glob("*") if p.suffix.lower() in (".jpg", ".png"))
    lm = mpb.get_landmarker()
    imgs = []
    for f in files:
        a = _u8(f)
        s = 512 / max(a.shape[:2])  # the photo at 512 px on its long side, centred on a 512 x 512 canvas
        a = cv2.resize(a, (round(a.shape[1] * s), round(a.shape[0] * s)), interpolation=cv2.INTER_AREA)
        c = np.zeros((512, 512, 3), np.uint8)
        y, x = (512 - a.shape[0]) // 2, (512 - a.shape[1]) // 2
        c[y:y + a.shape[0], x:x + a.shape[1]] = a
        imgs.append(c)

    def med(fn, n=7):
        """Median wall and CPU (this process) milliseconds of ``fn`` after one warm-up call."""
        fn()
        wall, cpu = [], []
        for _ in range(n):
            t, c = time.perf_counter(), time.process_time()
            fn()
            wall.append(1e3 * (time.perf_counter() - t))
            cpu.append(1e3 * (time.process_time() - c))
        return float(np.median(wall)), float(np.median(cpu))

    def dlib_run(img):
        boxes, _ = detect_faces(img)
        return predict_points(img, boxes[0]) if len(boxes) else None

    rows = [(med(lambda: lm(img)), med(lambda: lm.detect(img)), med(lambda: dlib_run(img), n=3)) for img in imgs]
    mp_w, mp_c = np.array([r[0] for r in rows]).T
    det_w = np.array([r[1][0] for r in rows])
    dl_w, dl_c = np.array([r[2] for r in rows]).T
    print(f"\nMediaPipe (detection + 478 points + 52 blendshapes), {len(imgs)} photos at 512 x 512, onnxruntime "
          f"{lm.threads} thread(s): median {np.median(mp_w):.1f} ms wall (min {mp_w.min():.1f}, max {mp_w.max():.1f}), "
          f"{np.median(mp_c):.1f} ms CPU; detection alone {np.median(det_w):.1f} ms wall")
    print(f"dlib (HOG detection at upsample 1 + 68 points), same photos, same run: median {np.median(dl_w):.1f} ms wall "
          f"(min {dl_w.min():.1f}, max {dl_w.max():.1f}), {np.median(dl_c):.1f} ms CPU")
    print(f"target: MediaPipe <= 30 ms per photo; ratio dlib / MediaPipe {np.median(dl_w) / np.median(mp_w):.1f} (wall); "
          f"load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall times grow with it)")
