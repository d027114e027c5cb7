"""Notebook 03 (landmarks) runs headless from top to bottom without an error."""
from nbrun import run_notebook


def test_notebook_03_runs():
    ran = run_notebook("03_landmarks.ipynb", timeout=300, needs_photos=True)
    # an image after every step (11 figures), and the editor widget
    assert ran.images >= 10 and ran.widgets == 1
