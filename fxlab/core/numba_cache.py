"""Where numba keeps its compiled kernels on disk (set before any kernel compiles).

Every module with ``@njit(cache=True)`` kernels calls :func:`configure_numba_cache` before it
imports numba, so that ``cache=True`` never tries to write next to an installed package.
"""
from __future__ import annotations

import os
import sys

from .cache import cache_dir


def configure_numba_cache() -> str:
    """Point numba's on-disk cache at a writable user folder unless the user chose one.

    Uses ``$NUMBA_CACHE_DIR`` when set; otherwise ``numba/`` in fxlab's cache folder
    (:func:`fxlab.core.cache.cache_dir`: ``$FXLAB_CACHE``, ``$XDG_CACHE_HOME/fxlab`` or
    ``~/.cache/fxlab``, else a per-user folder in the temporary directory, e.g. a read-only home in CI).

    Returns
    -------
    str
        The cache folder in use ("" when none is writable: numba then compiles in memory).
    """
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if not chosen:
        try:
            d = cache_dir("numba")
        except RuntimeError:  # no home directory
            d = None
        if d is not None:
            chosen = str(d)
            os.environ["NUMBA_CACHE_DIR"] = chosen
    if chosen and "numba" in sys.modules:  # numba already imported: its config read the env earlier
        sys.modules["numba"].config.CACHE_DIR = chosen
    return chosen or ""
