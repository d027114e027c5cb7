"""Lazy package exports: a package's public names are imported from its sub-modules on first use.

Used by packages whose sub-modules pull in heavy libraries (numba, moderngl, dlib, Mitsuba), so
that importing the package itself stays cheap.
"""
from __future__ import annotations

import importlib


def lazy_exports(package, exports):
    """``(__getattr__, __dir__, __all__)`` for a package's ``__init__``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : dict
        Public name -> sub-module (relative to the package) that defines it.

    Examples
    --------
    >>> getattr_, dir_, all_ = lazy_exports("fxlab.camera", {"Camera": "pinhole"})
    >>> getattr_("Camera").__name__, all_
    ('Camera', ['Camera'])
    """
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value  # later look-ups skip __getattr__
        return value

    def __dir__():
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__, sorted(exports)
