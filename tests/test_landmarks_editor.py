"""The landmark editor's logic and widgets, headless (no browser)."""
import json

import numpy as np
import pytest

pytest.importorskip("ipywidgets")

from fxlab.core import InvalidInputError  # noqa: E402
from fxlab.landmarks import LandmarkResult, read_landmarks, write_pts  # noqa: E402
from fxlab.viz.landmark_editor import LandmarkEditor  # noqa: E402


def _face(seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(60, 140, 68), rng.uniform(50, 130, 68)])


@pytest.fixture
def editor(tmp_path):
    img = np.random.default_rng(1).random((180, 200, 3)).astype(np.float32)
    return LandmarkEditor(img, LandmarkResult(points=_face(), image_size=(200, 180), backend="dlib"),
                          path=tmp_path / "fixed.json", display_width=300)


def test_logic_select_move_reset(editor):
    p0 = editor.points.copy()
    assert editor.select(8) == 8
    editor.set_point(100.25, 120.5)
    assert editor.points[8].tolist() == [100.25, 120.5]
    editor.move(-2, 1.5)
    assert editor.points[8].tolist() == [98.25, 122.0]
    assert editor.changed().tolist() == [8]
    assert np.array_equal(np.delete(editor.points, 8, 0), np.delete(p0, 8, 0))
    # "re-click": the point nearest to a position
    assert editor.nearest(*p0[30]) == 30
    assert editor.select_nearest(p0[45, 0] + 0.1, p0[45, 1]) == 45 and editor.index == 45
    # positions are kept on the image
    editor.set_point(1e6, -1e6, index=3)
    assert editor.points[3].tolist() == [199.5, -0.5]
    editor.reset(3)
    assert np.array_equal(editor.points[3], p0[3])
    editor.reset()
    assert np.array_equal(editor.points, p0) and editor.changed().size == 0
    with pytest.raises(InvalidInputError):
        editor.select(68)
    with pytest.raises(InvalidInputError):
        editor.set_point(np.nan, 3)


def test_render_shows_the_selected_point(editor):
    editor.select(30)
    a = editor.render()
    c0, r0, c1, r1 = editor.view_window()
    k = 300 / (c1 - c0)
    assert a.dtype == np.uint8 and a.shape[1] == 300 and a.shape[0] == int(round((r1 - r0) * k))
    x, y = (editor.points[30] - [c0 - 0.5, r0 - 0.5]) * k - 0.5
    assert tuple(a[int(round(y)), int(round(x))]) == (255, 0, 0)  # the highlight colour
    editor.select(31)
    b = editor.render()
    assert tuple(b[int(round(y)), int(round(x))]) != (255, 0, 0)
    assert editor.png_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_widgets_drive_the_logic_and_save(editor, tmp_path):
    ui = editor.widget()
    w = editor._ui
    assert ui is editor.widget()  # built once
    w["point"].value = 12
    assert editor.index == 12 and w["x"].value == pytest.approx(editor.points[12, 0])
    before = w["image"].value
    w["x"].value = 77.0
    w["y"].value = 66.0
    assert editor.points[12].tolist() == [77.0, 66.0] and w["image"].value != before
    w["step"].value = 2.0
    w["nudge"][(1, 0)].click()
    w["nudge"][(0, -1)].click()
    assert editor.points[12].tolist() == [79.0, 64.0]
    assert w["x"].value == 79.0 and w["y"].value == 64.0  # fields follow the nudges
    w["near_x"].value, w["near_y"].value = float(editor.points[40, 0]), float(editor.points[40, 1])
    w["pick"].click()
    assert editor.index == 40 and w["point"].value == 40
    w["save"].click()
    assert "saved" in w["status"].value and "1 point" in w["status"].value
    saved = read_landmarks(tmp_path / "fixed.json")
    assert saved.points[12].tolist() == [79.0, 64.0] and saved.backend == "manual"
    assert saved.image_size == (200, 180)
    assert [p.name for p in tmp_path.iterdir()] == ["fixed.json"]  # atomic: no temp files


def test_save_failure_is_shown_not_raised(tmp_path):
    img = np.zeros((100, 100, 3), np.uint8)
    ed = LandmarkEditor(img, _face() * 0.5)
    ed.widget()
    ed._ui["save"].click()
    assert ed._ui["status"].value.startswith("not saved")
    with pytest.raises(InvalidInputError, match="no file"):
        ed.save()


def test_reads_files_and_checks_the_image_size(tmp_path):
    img = np.zeros((180, 200, 3), np.uint8)
    write_pts(tmp_path / "a.pts", _face())
    ed = LandmarkEditor(img, tmp_path / "a.pts")
    assert np.allclose(ed.points, _face(), atol=1e-6) and ed.result.image_size == (200, 180)
    ed.set_point(10, 10, index=0)
    p = ed.save(tmp_path / "b.json")
    assert json.loads(p.read_text())["landmarks"][0] == [10.0, 10.0]
    with pytest.raises(InvalidInputError, match="200x180"):
        LandmarkEditor(np.zeros((50, 50, 3), np.uint8), read_landmarks(p))


def test_dense_478_points_edit_and_save(tmp_path):
    rng = np.random.default_rng(5)
    img = np.zeros((300, 320, 3), np.uint8)
    res = LandmarkResult(points=rng.uniform(60, 240, (478, 2)), points_z=rng.normal(0, 5, 478),
                         blendshapes={"jawOpen": 0.3}, image_size=(320, 300), backend="mediapipe")
    ed = LandmarkEditor(img, res)
    assert ed.points.shape == (478, 2) and ed.select(477) == 477
    ed.set_point(100.0, 120.0)
    assert ed.render().shape[2] == 3
    p = ed.save(tmp_path / "d.json")
    back = read_landmarks(p)
    assert back.scheme == "mediapipe478" and np.allclose(back.points[477], [100.0, 120.0])
    assert back.backend == "manual" and back.blendshapes == {"jawOpen": 0.3}
    with pytest.raises(InvalidInputError, match="0-477"):
        ed.select(478)
    ed.widget()
    assert len(ed._ui["point"].options) == 478
