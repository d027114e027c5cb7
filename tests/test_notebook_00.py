"""Notebook 00 (overview) runs headless from top to bottom and shows a figure after every step."""
from nbrun import run_notebook

STAGE_NOTEBOOKS = ("01_face_model", "02_synthetic_faces", "03_landmarks", "04_sparse_fit", "05_dense_fit",
                   "06_transfer", "07_evaluation")


def test_notebook_00_runs():
    ran = run_notebook("00_overview.ipynb", needs_photos=True)
    assert ran.images >= 10  # an image after every step (all code cells but the imports)
    assert "pixels changed outside the blend mask: 0" in ran.text  # compositing leaves the background alone
    assert "Shape + expression fit" in ran.text and "transfer RMSE over the face" in ran.text
    for name in STAGE_NOTEBOOKS:  # it links to every per-stage notebook
        assert f"{name}.ipynb" in ran.markdown, name
