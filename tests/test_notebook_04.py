"""Notebook 04 (the sparse fit) runs headless from top to bottom and shows its images."""
from nbrun import run_notebook


def test_notebook_04_runs():
    ran = run_notebook("04_sparse_fit.ipynb")
    # input, init, stage 1, stage 2, stage 3, many faces, widgets, meshes, seed vs pnp, photo x2,
    # dlib beside MediaPipe
    assert ran.images >= 12, ran.images
    assert "reference (true cam)" in ran.text and "failures" in ran.text and "init=pnp" in ran.text
    # section 10: both detectors and both fits on one photo (the claim on noseSneer is checked by nbrun)
    assert "MediaPipe 478 points + 52 scores" in ran.text and "mp478+prior  strongest blendshapes" in ran.text
    # the text explains stage 2's detour, and the joint stage ends below it (claims checked by nbrun)
    assert ran.records["stage3_expression_rel"] < ran.records["stage2_expression_rel"]
    assert ran.scenes == 1  # a mesh that turns in the saved notebook and the docs (fxlab.course.scene_html)
