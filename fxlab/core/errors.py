"""fxlab's exception hierarchy.

Every error a user can cause (a wrong file, a photo without a face, bad landmarks) is raised as a
subclass of :class:`FxlabError` with a message that says what is wrong and what to do. The command
line prints that message and exits with status 2 instead of showing a traceback.
"""


class FxlabError(Exception):
    """Base class of all errors fxlab raises on bad input."""


class ModelFileError(FxlabError):
    """The face model file is missing, unreadable, truncated or of an unknown layout."""


class ImageReadError(FxlabError):
    """An image file is missing, unreadable or of an unsupported kind."""


class NoFaceError(FxlabError):
    """No face (or not the requested face) was found in an image."""


class LandmarkFileError(FxlabError):
    """A landmark file is unreadable or does not hold 68 finite points."""


class InvalidInputError(FxlabError, ValueError):
    """An argument is out of range or inconsistent with the others."""
