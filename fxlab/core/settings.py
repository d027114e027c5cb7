"""Building validated settings dataclasses from an object, a dict or keyword overrides."""
from __future__ import annotations

from dataclasses import fields, replace

from .errors import InvalidInputError


def make_settings(cls, settings=None, *, what="setting", **overrides):
    """A validated ``cls`` instance from ``settings`` (a ``cls``, a dict or None) and overrides.

    ``cls`` is a dataclass with a ``validate()`` method returning the instance. Unknown names raise
    :class:`~fxlab.core.errors.InvalidInputError` listing the known ones.

    Examples
    --------
    >>> from fxlab.fitting.sparse import SparseSettings
    >>> make_settings(SparseSettings, {"jaw": "fixed"}, landmark_sigma=1.0).landmark_sigma
    1.0
    """
    s = cls() if settings is None else settings
    known = {f.name for f in fields(cls)}
    if not isinstance(s, cls):
        unknown = set(dict(s)) - known
        if unknown:
            raise InvalidInputError(f"unknown {what}(s) {sorted(unknown)}; known: {sorted(known)}")
        s = cls(**dict(s))
    unknown = set(overrides) - known
    if unknown:
        raise InvalidInputError(f"unknown {what}(s) {sorted(unknown)}; known: {sorted(known)}")
    return replace(s, **overrides).validate()
