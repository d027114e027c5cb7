"""Model fitting: the sparse (landmark) fit, and the dense (colour, lighting, photometric) fit.

The public names are loaded on first use, so that ``from fxlab.fitting import fit_landmarks`` does not
load the rasteriser, which only the colour, photometric and dense stages need.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "LMResult": ".solver", "box_qp": ".solver", "levenberg_marquardt": ".solver",
    "blas_threads": ".blas",
    "pnp_camera": ".camera_init", "reprojection_rmse": ".camera_init", "seed_camera": ".camera_init",
    "LandmarkCorrespondence": "fxlab.model.morphable",
    "SparseFit": ".result",
    "SparseSettings": ".sparse", "check_landmarks": ".sparse", "fit_camera": ".sparse", "fit_joint": ".sparse",
    "fit_landmarks": ".sparse", "fit_shape": ".sparse", "initial_fit": ".sparse", "map_shape_given_camera": ".sparse",
    "choose_contour": ".contour", "silhouette_landmarks": ".contour",
    "SyntheticFace": "fxlab.data.synthetic", "expression_prior_moments": "fxlab.data.synthetic",
    "random_expression": "fxlab.data.synthetic", "synthetic_face": "fxlab.data.synthetic",
    "SyntheticPhoto": "fxlab.data.synthetic", "synthetic_photo": "fxlab.data.synthetic",
    "ColourFit": ".colour", "ColourSettings": ".colour", "fit_vertex_colours": ".colour",
    "skin_vertex_ids": ".colour", "solve_colour": ".colour",
    "PhotometricSettings": ".photometric", "refine": ".photometric",
    "DenseFit": ".dense", "fit_dense": ".dense",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
