"""Notebook 06 (expression transfer) runs headless from top to bottom without an error."""
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "06_transfer.ipynb"
PHOTOS = ROOT.parent / "shared" / "photos"


@pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"the notebook needs the development photos in {PHOTOS}")
def test_notebook_06_runs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    code = [c for c in nb.cells if c.cell_type == "code"]
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = sum("image/png" in o.get("data", {}) for c in code for o in c.outputs)
    widgets = sum("application/vnd.jupyter.widget-view+json" in o.get("data", {}) for c in code for o in c.outputs)
    # an image after every step (pair, fits, weights, render layers, comparison, 3D, real, mouth only)
    assert images >= 8 and widgets == 1
    text = "".join(o.get("text", "") for c in code for o in c.outputs if o.output_type == "stream")
    assert "untouched outside the mask: True" in text and "outside the dilated mask untouched: True" in text
