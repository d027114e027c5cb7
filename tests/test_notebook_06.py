"""Notebook 06 (expression transfer) runs headless from top to bottom without an error."""
from nbrun import run_notebook


def test_notebook_06_runs():
    ran = run_notebook("06_transfer.ipynb", needs_photos=True)
    # an image after every step (pair, fits, weights, render layers, comparison, 3D, real, mouth only)
    assert ran.images >= 8 and ran.widgets == 1
    assert ran.scenes == 1  # the transferred mesh, turnable in the saved notebook and the docs
    assert "untouched outside the mask: True" in ran.text and "outside the dilated mask untouched: True" in ran.text
