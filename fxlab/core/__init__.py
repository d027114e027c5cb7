"""Shared plumbing: errors, atomic file output, image reading."""
from .errors import (FxlabError, ModelFileError, ImageReadError, NoFaceError,
                     LandmarkFileError, InvalidInputError)
from .io import atomic_write, write_json, read_json

__all__ = ["FxlabError", "ModelFileError", "ImageReadError", "NoFaceError",
           "LandmarkFileError", "InvalidInputError", "atomic_write", "write_json", "read_json"]
