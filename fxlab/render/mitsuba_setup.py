"""Choosing and initialising a Mitsuba 3 variant.

Mitsuba's JIT variant ``llvm_ad_rgb`` needs an LLVM shared library at run time. Debian ships it as
``/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1`` (package ``libllvm19``), which Dr.Jit does not find on
its own: :func:`init_mitsuba` points ``DRJIT_LIBLLVM_PATH`` at it (only when the variable is unset
and the file exists) **before** Mitsuba is imported, then tries ``llvm_ad_rgb`` and falls back to
``scalar_rgb`` (always available, slower, one ray at a time).

Examples
--------
>>> from fxlab.render.mitsuba_setup import init_mitsuba
>>> init_mitsuba()                  # doctest: +SKIP
'llvm_ad_rgb'
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from ..core.errors import FxlabError

#: Where Debian's libllvm19 puts the LLVM shared library Dr.Jit needs for the ``llvm_*`` variants.
DEBIAN_LIBLLVM = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
#: Variants tried, in order, when none is requested.
PREFERRED_VARIANTS = ("llvm_ad_rgb", "scalar_rgb")
#: Environment variable that forces a variant (e.g. ``FXLAB_MITSUBA_VARIANT=scalar_rgb``).
ENV_VARIANT = "FXLAB_MITSUBA_VARIANT"

_FAILED = {}


class MitsubaError(FxlabError):
    """Mitsuba 3 is missing, or the requested variant cannot be used on this machine."""


def _set_llvm_path():
    if "DRJIT_LIBLLVM_PATH" not in os.environ and os.path.exists(DEBIAN_LIBLLVM):
        os.environ["DRJIT_LIBLLVM_PATH"] = DEBIAN_LIBLLVM


def _import():
    _set_llvm_path()
    try:
        import mitsuba as mi
    except ImportError as e:  # pragma: no cover - mitsuba is a dependency
        raise MitsubaError(f"Mitsuba 3 is not installed ({e}); run: pip install mitsuba") from None
    return mi


def _try(mi, variant):
    if variant in _FAILED:
        return _FAILED[variant]
    try:
        mi.set_variant(variant)
        if variant.startswith(("llvm", "cuda")):
            # The JIT back-end initialises lazily: force it now so a missing LLVM is seen here.
            import drjit as dr
            x = mi.Float([1.0, 2.0]) * 2.0
            dr.eval(x)
            if not np.allclose(np.asarray(x), [2.0, 4.0]):
                raise RuntimeError("JIT self-test gave a wrong result")
        return None
    except Exception as e:  # noqa: BLE001 - Mitsuba raises ImportError/RuntimeError/AttributeError
        _FAILED[variant] = f"{type(e).__name__}: {e}"
        return _FAILED[variant]


def available_variants():
    """Names of the variants compiled into the installed Mitsuba (list of str)."""
    return list(_import().variants())


def init_mitsuba(variant=None):
    """Select a Mitsuba variant and return its name.

    Parameters
    ----------
    variant : str or None
        ``None`` (default): ``$FXLAB_MITSUBA_VARIANT`` if set, else the first of
        :data:`PREFERRED_VARIANTS` that works (``llvm_ad_rgb``, then ``scalar_rgb``). A name forces
        that variant (an RGB variant is needed for fxlab's scenes).

    Returns
    -------
    str
        The active variant (``mi.variant()``).

    Raises
    ------
    MitsubaError
        Mitsuba is missing, or a requested variant is unknown or does not work here (the message
        says why and what to try instead).
    """
    mi = _import()
    if variant is None:
        variant = os.environ.get(ENV_VARIANT) or None
    if variant is not None:
        if variant not in mi.variants():
            raise MitsubaError(f"Mitsuba variant {variant!r} is not available; this build has "
                               f"{', '.join(mi.variants())}")
        if mi.variant() == variant:
            return variant
        err = _try(mi, variant)
        if err:
            hint = (" (the llvm variants need libLLVM: install Debian's libllvm19 or set "
                    "DRJIT_LIBLLVM_PATH)" if variant.startswith("llvm") else "")
            raise MitsubaError(f"Mitsuba variant {variant!r} does not work here: {err}{hint}")
        return variant
    current = mi.variant()
    if current in PREFERRED_VARIANTS:
        return current
    errors = []
    for v in PREFERRED_VARIANTS:
        if v not in mi.variants():
            continue
        err = _try(mi, v)
        if err is None:
            if errors:
                warnings.warn("Mitsuba: using %s (%s)" % (v, "; ".join(errors)), RuntimeWarning, stacklevel=2)
            return v
        errors.append(f"{v}: {err}")
    raise MitsubaError("no usable Mitsuba RGB variant: " + "; ".join(errors))


def is_vectorized(variant=None):
    """True for JIT (array) variants such as ``llvm_ad_rgb``, False for ``scalar_*``."""
    v = variant or _import().variant()
    return not str(v).startswith("scalar")
