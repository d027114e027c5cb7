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
    """No face (or not the requested face) was found in an image.

    Parameters
    ----------
    finding : str, what was searched and not found (the image, the detectors).
    advice : str, optional, what to do, in the words of the Python API (``box=...``). A command
        puts its own options in its place (:meth:`with_advice`), so that a message never
        advises an option the command does not have.
    """

    #: The first advice of every face search's message, the API's and each command's.
    SIZE_ADVICE = "use a photo with a frontal face larger than about 40 pixels"

    def __init__(self, finding, advice=None):
        self.finding, self.advice = str(finding), advice
        super().__init__(self.finding if not advice else f"{self.finding}; {advice}")

    def with_advice(self, advice):
        """The same finding with other advice (kept as it is when this error has none to replace)."""
        if self.advice is None or advice is None:
            return self
        return NoFaceError(self.finding, advice)

    def __reduce__(self):  # picklable across worker processes with both parts
        return (type(self), (self.finding, self.advice))


class LandmarkFileError(FxlabError):
    """A landmark file is unreadable or does not hold 68 finite points."""


class InvalidInputError(FxlabError, ValueError):
    """An argument is out of range or inconsistent with the others."""
