"""The morphable face model: class, loaders, generic albedo, mesh export."""
from .morphable import LandmarkCorrespondence, MorphableModel, vertex_normals
from .loaders import (DEFAULT_MODEL, ENV_VAR, load_bfm2009, load_model, resolve_model_path,
                      with_generic_albedo)

__all__ = ["LandmarkCorrespondence", "MorphableModel", "vertex_normals", "load_model", "load_bfm2009", "resolve_model_path",
           "with_generic_albedo", "DEFAULT_MODEL", "ENV_VAR"]
