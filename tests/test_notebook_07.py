"""Notebook 07 (evaluation) runs headless: speed table, accuracy table, plots, Dask = process pool."""
import re

import pytest
from nbrun import run_notebook


def test_notebook_07_runs():
    ran = run_notebook("07_evaluation.ipynb", needs_photos=True)
    assert ran.images >= 7  # the report's plots really reach the notebook (inline backend kept)
    assert "median of 2 run(s)" in ran.text and "Transfer error" in ran.text
    assert "failed: 0" in ran.text
    # the same pure function gives the same numbers on Dask and in the process pool
    for key in ("vertex_rmse_mm", "expression_mae", "rotation_err_deg"):
        m = re.search(rf"{key}\s+dask ([0-9.]+)\s+process pool ([0-9.]+)", ran.text)
        # (1e-4: the two run with different BLAS thread counts, so sums may round differently)
        assert m and float(m.group(1)) == pytest.approx(float(m.group(2)), abs=1e-4), key
