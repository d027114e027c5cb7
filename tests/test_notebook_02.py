"""Notebook 02 (synthetic faces) runs headless from top to bottom and shows its images."""
import re
from pathlib import Path

import nbformat
import pytest

NB = Path(__file__).resolve().parents[1] / "notebooks" / "02_synthetic_faces.ipynb"


def test_notebook_02_runs():
    from fxlab.model import loaders
    if not loaders.DEFAULT_MODEL.is_file():
        pytest.skip("ICT-FaceKit file not available")
    from nbclient import NotebookClient

    nb = nbformat.read(NB, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(NB.parent)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.output_type == "error"]
    assert not errors, errors[0].get("evalue") if errors else ""
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    # render, lighting, realistic vs exact, maps, landmark grid, 3D view, pair
    assert len(images) >= 7, len(images)
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "Mitsuba variant:" in text
    m = re.search(r"median relative difference ([0-9.]+) %", text)
    assert m and float(m.group(1)) < 5.0  # the baked envmap reproduces the SH shading
    m = re.search(r"stored fixed landmarks\| = ([0-9.e+-]+) px", text)
    assert m and float(m.group(1)) < 1e-6
