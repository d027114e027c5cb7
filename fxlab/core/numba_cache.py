"""Where numba keeps its compiled kernels on disk (set before any kernel compiles).

Every module with ``@njit(cache=True)`` kernels calls :func:`configure_numba_cache` before it
imports numba, so that ``cache=True`` never tries to write next to an installed package.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path


def configure_numba_cache() -> str:
    """Point numba's on-disk cache at a writable user folder unless the user chose one.

    Uses ``$NUMBA_CACHE_DIR`` when set; otherwise ``$XDG_CACHE_HOME/fxlab/numba`` (default
    ``~/.cache/fxlab/numba``), falling back to a per-user folder in the temporary directory when that
    is not writable (e.g. a read-only home in CI).

    Returns
    -------
    str
        The cache folder in use ("" when none is writable: numba then compiles in memory).
    """
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if not chosen:
        candidates = []
        try:
            base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
            candidates.append(base / "fxlab" / "numba")
        except RuntimeError:  # no home directory
            pass
        user = getattr(os, "getuid", lambda: os.environ.get("USERNAME", "user"))()
        candidates.append(Path(tempfile.gettempdir()) / f"fxlab-numba-{user}")
        for cand in candidates:
            try:
                cand.mkdir(parents=True, exist_ok=True)
                if os.access(cand, os.W_OK):
                    chosen = str(cand)
                    break
            except OSError:
                continue
        if chosen:
            os.environ["NUMBA_CACHE_DIR"] = chosen
    if chosen and "numba" in sys.modules:  # numba already imported: its config read the env earlier
        sys.modules["numba"].config.CACHE_DIR = chosen
    return chosen or ""
