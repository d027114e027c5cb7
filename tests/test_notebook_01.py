"""Notebook 01 (the face model) runs headless from top to bottom and shows its images."""
from pathlib import Path

import nbformat
import pytest

NB = Path(__file__).resolve().parents[1] / "notebooks" / "01_face_model.ipynb"


def test_notebook_01_runs():
    from fxlab.model import loaders
    if not loaders.DEFAULT_MODEL.is_file():
        pytest.skip("ICT-FaceKit file not available")
    from nbclient import NotebookClient

    nb = nbformat.read(NB, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(NB.parent)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    # an image after every step: the 3D view, landmarks, identity, expressions, explorer, albedo x2, crop, export
    assert len(images) >= 9, len(images)
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "26719 vertices" in text and "most forward landmark: 30" in text
