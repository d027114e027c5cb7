"""Notebook 05 (the dense fit) runs headless from top to bottom and shows an image after every step."""
from nbrun import run_notebook


def test_notebook_05_runs():
    ran = run_notebook("05_dense_fit.ipynb")
    # photo, visibility, sampled colours, colour solve, ambiguity, energy, refinement, error maps, bars, real photo
    assert ran.images >= 10, ran.images
    assert "dense (photometric refinement)" in ran.text and "per-channel scale" in ran.text
