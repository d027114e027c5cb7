"""Limit the BLAS thread count around small dense solves (``threadpoolctl``).

The fits solve many small systems (tens to a few hundred unknowns). Multi-threaded OpenBLAS gains
nothing there and, on a busy machine with few cores, its spinning threads made the sparse fit
30-50 times slower (683 ms against 14 ms per face measured on the 2-core development machine,
``tests/test_bench_sparse.py``). :func:`blas_threads` sets the count for the block and restores it
afterwards (a process-wide setting). It limits the BLAS libraries loaded at the time: NumPy's, and
SciPy's once SciPy is imported (the sparse fit itself does without SciPy).
"""
from __future__ import annotations

import contextlib
import functools
import sys

import numpy  # noqa: F401  (NumPy's BLAS must be loaded before the controller looks)
from threadpoolctl import ThreadpoolController


def _controller():
    """The loaded BLAS libraries, found once per set of them: ``threadpool_limits`` searches them on
    every call (2.4 ms a call measured here, half a sparse fit), a kept controller's ``limit`` takes
    0.01 ms. SciPy brings its own BLAS: a new search once it is imported."""
    return _controller_for("scipy.linalg" in sys.modules)


#: the count set by the innermost active :func:`blas_threads` block (a fit's stages nest in it)
_active = {}


@functools.cache
def _controller_for(scipy_loaded):
    return ThreadpoolController()


@contextlib.contextmanager
def blas_threads(n=1):
    """Context manager: at most ``n`` BLAS threads inside the block, the old count restored after it.

    Parameters
    ----------
    n : int or None (default 1); None leaves the setting alone.

    Examples
    --------
    >>> import numpy as np
    >>> with blas_threads(1):
    ...     x = np.linalg.solve(np.eye(3), np.ones(3))
    """
    if n is None or _active.get("n") == int(n):  # nested in a block with the same count: nothing to do
        yield
        return
    outer = _active.get("n")
    with _controller().limit(limits=int(n), user_api="blas"):
        _active["n"] = int(n)
        try:
            yield
        finally:
            _active["n"] = outer


def with_blas_threads(func):
    """Decorator: run ``func`` under :func:`blas_threads` with the count from its ``blas_threads`` setting.

    The wrapped function's settings are resolved by itself; the decorator only reads a
    ``blas_threads`` keyword, or the ``blas_threads`` field of a ``settings`` keyword (default 1).
    """
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        n = kwargs.get("blas_threads", 1)
        settings = kwargs.get("settings")
        if "blas_threads" not in kwargs and settings is not None and hasattr(settings, "blas_threads"):
            n = settings.blas_threads
        with blas_threads(n):
            return func(*args, **kwargs)
    return wrapper
