"""fxlab.landmarks without photos: scheme, weights, files, NME, drawing."""
import json

import numpy as np
import pytest

from fxlab.core import FxlabError, LandmarkFileError, InvalidInputError
from fxlab.landmarks import (GROUPS, MIRROR, LandmarkResult, default_point_weights, group_of, map_to_full,
                             nme, point_errors, read_landmarks, read_pts, write_pts, interocular_distance)
from fxlab.landmarks.dlib_backend import merge_boxes


def _points(seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(10, 200, size=(68, 2))


def test_scheme_groups_cover_68_points_once():
    allidx = np.concatenate(list(GROUPS.values()))
    assert np.array_equal(np.sort(allidx), np.arange(68))
    assert group_of(0) == "jaw" and group_of(16) == "jaw" and group_of(36) == "eye_left" and group_of(67) == "mouth_inner"
    with pytest.raises(IndexError):
        group_of(68)


def test_mirror_permutation_is_an_involution_that_swaps_sides():
    assert np.array_equal(np.sort(MIRROR), np.arange(68))
    assert np.array_equal(MIRROR[MIRROR], np.arange(68))
    assert MIRROR[36] == 45 and MIRROR[0] == 16 and MIRROR[48] == 54 and MIRROR[30] == 30 and MIRROR[62] == 62


def test_default_point_weights():
    w = default_point_weights()
    assert w.shape == (68,)
    assert np.all(w[:17] == 0.5) and np.all(w[17:] == 1.0)
    assert np.all(default_point_weights(0.0)[:17] == 0)
    with pytest.raises(InvalidInputError):
        default_point_weights(-1)


def test_pts_round_trip_is_one_based(tmp_path):
    p = _points()
    f = tmp_path / "a.pts"
    write_pts(f, p)
    lines = f.read_text().splitlines()
    assert lines[:3] == ["version: 1", "n_points: 68", "{"] and lines[-1] == "}"
    x, y = map(float, lines[3].split())
    assert x == pytest.approx(p[0, 0] + 1, abs=1e-6) and y == pytest.approx(p[0, 1] + 1, abs=1e-6)
    assert np.allclose(read_pts(f), p, atol=1e-6)


def test_pts_known_values(tmp_path):
    f = tmp_path / "k.pts"
    body = "\n".join(f"{i + 1} {2 * i + 1}" for i in range(68))
    f.write_text("version: 1\nn_points:  68\n{\n" + body + "\n}\n")
    p = read_pts(f)
    assert p[0].tolist() == [0.0, 0.0] and p[67].tolist() == [67.0, 134.0]


@pytest.mark.parametrize("text, msg", [
    ("version: 1\nn_points: 5\n{\n1 2\n3 4\n5 6\n7 8\n9 10\n}\n", "5 points"),
    ("version: 1\nn_points: 68\n{\n1 2\n}\n", "68 but it holds 1"),
    ("version: 1\nn_points: 68\n{\n" + "1 a\n" * 68 + "}\n", "not a number"),
    ("hello", "not an iBUG"),
])
def test_bad_pts_files(tmp_path, text, msg):
    f = tmp_path / "bad.pts"
    f.write_text(text)
    with pytest.raises(LandmarkFileError, match=msg):
        read_pts(f)


def test_missing_landmark_file(tmp_path):
    for name in ("none.pts", "none.json"):
        with pytest.raises(LandmarkFileError, match="not found"):
            read_landmarks(tmp_path / name)


def test_json_round_trip_keeps_everything(tmp_path):
    p = _points(1)
    vis = np.ones(68, bool)
    vis[3] = False
    r = LandmarkResult(points=p, box=[1.5, 2.5, 100.5, 120.5], confidence=0.7, n_faces=2, face_index=1,
                       backend="dlib", image_size=(640, 480), visible=vis,
                       faces=[[0, 0, 10, 10], [1.5, 2.5, 100.5, 120.5]], scores=[1.2, 0.7])
    f = tmp_path / "sub" / "r.json"
    r.save(f)
    d = json.loads(f.read_text())
    assert len(d["landmarks"]) == 68 and d["image_size"] == [640, 480] and len(d["weights"]) == 68
    q = read_landmarks(f)
    assert np.array_equal(q.points, p)  # JSON keeps full float precision
    assert np.array_equal(q.box, r.box) and q.confidence == 0.7 and q.n_faces == 2 and q.face_index == 1
    assert q.image_size == (640, 480) and np.array_equal(q.visible, vis)
    assert np.array_equal(q.weights, default_point_weights())
    assert np.array_equal(q.faces, r.faces) and np.array_equal(q.scores, r.scores)
    assert not [x for x in f.parent.iterdir() if x.name.startswith(".")]  # no temp file left


def test_json_minimal_and_bare_list(tmp_path):
    p = _points(2)
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"landmarks": p.tolist()}))
    r = read_landmarks(f)
    assert np.array_equal(r.points, p) and r.backend == "file" and r.confidence == 1.0
    assert np.allclose(r.box, [p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()])
    f.write_text(json.dumps(p.tolist()))
    assert np.array_equal(read_landmarks(f).points, p)


@pytest.mark.parametrize("content, msg", [
    ('{"points": []}', "'landmarks'"),
    ('{"landmarks": [[1, 2]]}', "shape"),
    ('{"landmarks": ' + json.dumps([[1, 2]] * 67 + [["x", 2]]) + '}', "68 pairs|numbers"),
    ('{"landmarks": ' + json.dumps([[1, 2]] * 67)[:-1] + ', [NaN, 1]]}', "not finite"),
    ('{"landmarks": ' + json.dumps([[1, 2]] * 68) + ', "weights": [1, 2]}', "weights"),
    ("{nope", "not valid JSON"),
], ids=["no-key", "one-point", "text", "nan", "weights", "syntax"])
def test_bad_json_files(tmp_path, content, msg):
    f = tmp_path / "bad.json"
    f.write_text(content)
    with pytest.raises(LandmarkFileError, match=msg) as e:
        read_landmarks(f)
    assert isinstance(e.value, FxlabError) and "bad.json" in str(e.value)


def test_nme_known_values():
    t = _points(3)
    d = interocular_distance(t)
    assert d == pytest.approx(np.linalg.norm(t[36] - t[45]))
    shift = np.array([0.03, 0.04]) * d  # 5 % of the outer interocular distance
    assert nme(t + shift, t) == pytest.approx(0.05, rel=1e-12)
    assert nme(t, t) == 0.0
    e = point_errors(t + shift, t)
    assert e.shape == (68,) and np.allclose(e, 0.05)
    # batches
    both = nme(np.stack([t + shift, t]), np.stack([t, t]))
    assert both.shape == (2,) and both[0] == pytest.approx(0.05) and both[1] == 0.0
    # normalised by the reference, not the prediction
    assert nme(t * 2, t) == pytest.approx(np.linalg.norm(t, axis=1).mean() / d)


def test_nme_bad_input():
    with pytest.raises(InvalidInputError):
        nme(np.zeros((68, 2)), np.zeros((5, 2)))
    with pytest.raises(InvalidInputError, match="coincident"):
        nme(np.ones((68, 2)), np.zeros((68, 2)))


def test_map_to_full_pixel_centres():
    # pixel 0 of a 4x smaller copy covers full pixels 0..3, centre 1.5; its left edge is -0.5
    assert np.allclose(map_to_full([[0.0, 0.0]], (4.0, 4.0)), [[1.5, 1.5]])
    assert np.allclose(map_to_full([[-0.5, -0.5]], (4.0, 2.0)), [[-0.5, -0.5]])
    # the last pixel's right edge maps to the full image's right edge
    assert np.allclose(map_to_full([[99.5, 49.5]], (4.0, 2.0)), [[399.5, 99.5]])
    assert np.allclose(map_to_full([[-0.5, -0.5, 9.5, 9.5]], (3.0, 3.0)), [[-0.5, -0.5, 29.5, 29.5]])


def test_largest_first_orders_by_area_then_score():
    from fxlab.landmarks.result import largest_first
    boxes = np.array([[0, 0, 10, 10], [0, 0, 20, 20], [50, 50, 60, 60], [0, 0, 5, 5]], float)
    assert largest_first(boxes, [0.9, 0.1, 1.5, 3.0]).tolist() == [1, 2, 0, 3]  # equal areas: better score first
    assert largest_first(np.zeros((0, 4)), []).tolist() == []


def test_merge_boxes_keeps_best_of_overlapping_and_sorts_by_area():
    boxes = [[0, 0, 100, 100], [5, 5, 103, 103], [200, 200, 250, 250], [300, 0, 500, 200]]
    scores = [0.5, 0.9, 1.0, 0.1]
    b, s = merge_boxes(boxes, scores)
    assert b.tolist() == [[300, 0, 500, 200], [5, 5, 103, 103], [200, 200, 250, 250]]
    assert s.tolist() == [0.1, 0.9, 1.0]
    b, s = merge_boxes(np.zeros((0, 4)), [])
    assert b.shape == (0, 4) and s.shape == (0,)


def test_draw_landmarks_puts_points_at_pixel_centres():
    from fxlab.viz import draw_landmarks
    img = np.zeros((120, 160, 3), np.float32)
    pts = np.tile([[30.0, 40.0]], (68, 1))
    pts[45] = [100.0, 40.0]  # points 36 and 45 apart
    out = draw_landmarks(img, pts, color=(1.0, 0.0, 0.0), radius=2, lines=False, boxes=[[9.5, 9.5, 150.5, 110.5]])
    assert out.shape == (120, 160, 3) and out.dtype == np.uint8
    assert np.all(img == 0)  # input untouched
    assert tuple(out[40, 30]) == (255, 0, 0) and tuple(out[40, 100]) == (255, 0, 0)
    assert out[40, 34].sum() == 0 and out[44, 30].sum() == 0  # radius 2: nothing 4 px away
    assert out[10, 80].sum() > 0 and out[110, 80].sum() > 0  # box outline on its edge pixels
    assert out[60, 80].sum() == 0
    with pytest.raises(InvalidInputError):
        draw_landmarks(img, np.zeros((5, 2)))


def test_match_face_picks_the_overlapping_box():
    from fxlab.landmarks import match_face
    t = np.column_stack([np.linspace(100, 200, 68), np.linspace(50, 170, 68)])
    boxes = [[0, 0, 60, 60], [90, 40, 210, 160], [95, 45, 400, 400]]
    assert match_face(boxes, t) == 1
    assert match_face([[0, 0, 60, 60]], t) is None
    assert match_face(np.zeros((0, 4)), t) is None


def test_find_face_on_a_large_photo_without_a_face_names_the_photo(tmp_path):
    """Past the downscaled search, the error is the full-size one: it names the file."""
    import cv2
    from fxlab.core import NoFaceError
    from fxlab.landmarks import find_face
    from fxlab.landmarks.detect import SEARCH_MAX_SIDE
    rng = np.random.default_rng(0)
    side = SEARCH_MAX_SIDE + 200   # large enough for the downscaled search to run
    path = tmp_path / "no_face_here.png"
    cv2.imwrite(str(path), (rng.random((side, side, 3)) * 40 + 100).astype(np.uint8))
    with pytest.raises(NoFaceError, match="no_face_here.png"):
        find_face(path)
