"""Notebook 04 (the sparse fit) runs headless from top to bottom and shows its images."""
from pathlib import Path

import nbformat
import pytest

NB = Path(__file__).resolve().parents[1] / "notebooks" / "04_sparse_fit.ipynb"


def test_notebook_04_runs():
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
    # input, init, stage 1, stage 2, stage 3, many faces, widgets, meshes, seed vs pnp, photo x2
    assert len(images) >= 11, len(images)
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "reference (true cam)" in text and "failures" in text and "init=pnp" in text
