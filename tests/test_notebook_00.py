"""Notebook 00 (overview) runs headless from top to bottom and shows a figure after every step."""
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "00_overview.ipynb"
PHOTOS = ROOT.parent / "shared" / "photos"


@pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"the notebook needs the development photos in {PHOTOS}")
def test_notebook_00_runs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    images = sum("image/png" in o.get("data", {}) for c in code for o in c.outputs)
    assert images >= 10  # an image after every step (all code cells but the imports)
    text = "".join(o.get("text", "") for c in code for o in c.outputs if o.output_type == "stream")
    assert "pixels changed outside the blend mask: 0" in text  # compositing leaves the background alone
    assert "Shape + expression fit" in text and "transfer RMSE over the face" in text
    # it links to every per-stage notebook
    links = "".join(c.source for c in nb.cells if c.cell_type == "markdown")
    for name in ("01_face_model", "02_synthetic_faces", "03_landmarks", "04_sparse_fit", "05_dense_fit",
                 "06_transfer", "07_evaluation"):
        assert f"{name}.ipynb" in links, name
