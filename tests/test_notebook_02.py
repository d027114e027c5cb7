"""Notebook 02 (synthetic faces) runs headless from top to bottom and shows its images."""
import re

from nbrun import run_notebook


def test_notebook_02_runs():
    ran = run_notebook("02_synthetic_faces.ipynb")
    # render, lighting, realistic vs exact, maps, landmark grid, 3D view, pair
    assert ran.images >= 7, ran.images
    assert "Mitsuba variant:" in ran.text
    m = re.search(r"median relative difference ([0-9.]+) %", ran.text)
    assert m and float(m.group(1)) < 5.0  # the baked envmap reproduces the SH shading
    m = re.search(r"stored fixed landmarks\| = ([0-9.e+-]+) px", ran.text)
    assert m and float(m.group(1)) < 1e-6
