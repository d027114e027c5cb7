"""Notebook 07 (evaluation) runs headless: speed table, accuracy table, plots, Dask = process pool."""
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "07_evaluation.ipynb"
PHOTOS = ROOT.parent / "shared" / "photos"


@pytest.mark.skipif(not PHOTOS.is_dir(), reason=f"the notebook needs the development photos in {PHOTOS}")
def test_notebook_07_runs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    images = sum("image/png" in o.get("data", {}) for c in code for o in c.outputs)
    assert images >= 7  # the report's plots really reach the notebook (inline backend kept)
    text = "".join(o.get("text", "") for c in code for o in c.outputs if o.output_type == "stream")
    assert "median of 2 run(s)" in text and "Transfer error" in text
    assert "failed: 0" in text
    # the same pure function gives the same numbers on Dask and in the process pool
    for key in ("vertex_rmse_mm", "expression_mae", "rotation_err_deg"):
        m = re.search(rf"{key}\s+dask ([0-9.]+)\s+process pool ([0-9.]+)", text)
        # (1e-4: the two run with different BLAS thread counts, so sums may round differently)
        assert m and float(m.group(1)) == pytest.approx(float(m.group(2)), abs=1e-4), key
