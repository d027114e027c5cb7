"""fxlab: teach and measure photorealistic facial expression transfer with a 3D morphable model.

The pipeline, one package per stage: :mod:`fxlab.model` -> :mod:`fxlab.camera` ->
:mod:`fxlab.landmarks` -> :mod:`fxlab.fitting` (sparse, dense) -> :mod:`fxlab.transfer` ->
:mod:`fxlab.render`, with :mod:`fxlab.metrics` and :mod:`fxlab.viz` beside it.
"""
__version__ = "0.1.0"

from .core.errors import FxlabError  # noqa: E402
from .model import MorphableModel, load_model  # noqa: E402
from .camera import Camera  # noqa: E402

__all__ = ["__version__", "FxlabError", "MorphableModel", "load_model", "Camera"]
