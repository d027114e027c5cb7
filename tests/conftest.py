"""Fixtures shared by many test files (session-scoped: built once per test run)."""
import numpy as np
import pytest

import fxlab


@pytest.fixture(scope="session")
def model():
    """The default face model (ICT-FaceKit Light), loaded once."""
    return fxlab.load_model()


@pytest.fixture(scope="session")
def pair_files(tmp_path_factory, model):
    """A synthetic source/target pair (256 x 256 PNGs) with landmark files that store their image size.

    Returns the folder; it holds ``source.png``, ``target.png``, ``source.json``, ``target.json``.
    Tests must not modify it.
    """
    from fxlab.core.images import write_image
    from fxlab.landmarks import LandmarkResult, write_landmarks
    from fxlab.transfer.synthetic import synthetic_pair

    d = tmp_path_factory.mktemp("pair")
    p = synthetic_pair(model, 5, width=256, height=256)
    write_image(d / "source.png", p.source)
    write_image(d / "target.png", p.target)
    for name, par in (("source", p.source_params), ("target", p.target_params)):
        pts = par.camera.project(model.landmark_geometry(par.alpha, par.beta))
        write_landmarks(d / f"{name}.json", LandmarkResult(np.asarray(pts), image_size=(256, 256)))
    return d
