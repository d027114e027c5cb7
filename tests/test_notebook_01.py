"""Notebook 01 (the face model) runs headless from top to bottom and shows its images."""
from nbrun import run_notebook


def test_notebook_01_runs():
    ran = run_notebook("01_face_model.ipynb")
    # an image after every step: the 3D view, landmarks, identity, expressions, explorer, albedo x2, crop, export
    assert ran.images >= 9, ran.images
    assert "26719 vertices" in ran.text and "most forward landmark: 30" in ran.text
    assert ran.scenes == 1  # a mesh that turns in the saved notebook and the docs (fxlab.course.scene_html)
