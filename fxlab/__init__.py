"""fxlab: teach and measure photorealistic facial expression transfer with a 3D morphable model.

The pipeline, one package per stage: :mod:`fxlab.model` -> :mod:`fxlab.camera` ->
:mod:`fxlab.landmarks` -> :mod:`fxlab.fitting` (sparse, dense) -> :mod:`fxlab.transfer` ->
:mod:`fxlab.render`, with :mod:`fxlab.metrics` and :mod:`fxlab.viz` beside it.
"""
__version__ = "0.1.0"

import importlib  # noqa: E402

from .core.errors import FxlabError  # noqa: E402
from .core.lazy import lazy_exports  # noqa: E402

# loaded on first use: a command that needs neither (``fxlab landmarks``) skips their imports
_EXPORTS = {"MorphableModel": "model", "load_model": "model", "Camera": "camera"}
_getattr, __dir__, _lazy = lazy_exports(__name__, _EXPORTS)


def __getattr__(name):
    if name in ("model", "camera"):  # ``import fxlab; fxlab.camera.focal_from_fov`` as before
        return importlib.import_module(f"{__name__}.{name}")
    return _getattr(name)


__all__ = ["__version__", "FxlabError"] + _lazy
