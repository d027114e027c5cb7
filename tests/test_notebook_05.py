"""Notebook 05 (the dense fit) runs headless from top to bottom and shows an image after every step."""
from pathlib import Path

import nbformat
import pytest

NB = Path(__file__).resolve().parents[1] / "notebooks" / "05_dense_fit.ipynb"


def test_notebook_05_runs():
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
    # photo, visibility, sampled colours, colour solve, ambiguity, energy, refinement, error maps, bars, real photo
    assert len(images) >= 10, len(images)
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "dense (photometric refinement)" in text and "per-channel scale" in text
