"""Data with ground truth: synthetic faces made from the model (:mod:`fxlab.data.synthetic`) and
reading the Mitsuba datasets written by ``python -m data_synth generate`` (:mod:`fxlab.data.dataset`)."""
from .dataset import DatasetError, Pair, SyntheticDataset, SyntheticSample, load_dataset
from .synthetic import (SyntheticFace, SyntheticPhoto, background_image, expression_prior_moments, random_camera,
                        random_expression, strong_expression, synthetic_face, synthetic_photo, uv_texture)

__all__ = ["DatasetError", "Pair", "SyntheticDataset", "SyntheticSample", "load_dataset", "SyntheticFace",
           "SyntheticPhoto", "background_image", "expression_prior_moments", "random_camera", "random_expression",
           "strong_expression", "synthetic_face", "synthetic_photo", "uv_texture"]
