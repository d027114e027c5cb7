"""Limit the BLAS thread count around small dense solves.

The fits solve many small systems (tens to a few hundred unknowns). Multi-threaded OpenBLAS gains
nothing there and, on a busy machine with few cores, its spinning threads made the sparse fit
30-50 times slower (683 ms against 14 ms per face measured on the 2-core development machine,
``tests/test_bench_sparse.py``). :func:`blas_threads` sets the count for the calling thread and
restores it afterwards (a process-wide setting, as with ``threadpoolctl``). It uses
``threadpoolctl`` when that is installed, otherwise OpenBLAS's own ``openblas_set_num_threads`` in
the OpenBLAS libraries NumPy and SciPy have loaded (Linux); where neither works it does nothing.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools

_LIBS = None


_NAMES = (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
          ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
          ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
          ("openblas_set_num_threads", "openblas_get_num_threads"))


def _openblas_libs():
    """``[(set, get)]`` ctypes functions of the loaded OpenBLAS libraries (cached)."""
    global _LIBS
    if _LIBS is not None:
        return _LIBS
    libs = []
    try:
        with open("/proc/self/maps") as f:
            fields = [ln.split() for ln in f]
        paths = sorted({fl[-1] for fl in fields if len(fl) >= 6 and "openblas" in fl[-1].lower() and ".so" in fl[-1]})
    except OSError:
        paths = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for set_name, get_name in _NAMES:
            try:
                fset, fget = getattr(lib, set_name), getattr(lib, get_name)
            except AttributeError:
                continue
            fset.argtypes, fset.restype = [ctypes.c_int], None
            fget.argtypes, fget.restype = [], ctypes.c_int
            libs.append((fset, fget))
            break
    _LIBS = libs
    return libs


_TPL = []


def _threadpool_limits():
    """``threadpoolctl.threadpool_limits`` or None, looked up once (a failing import on every
    call cost about 0.1 ms, a tenth of a sparse fit's budget)."""
    if not _TPL:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            threadpool_limits = None
        _TPL.append(threadpool_limits)
    return _TPL[0]


@contextlib.contextmanager
def blas_threads(n=1):
    """Context manager: at most ``n`` BLAS threads inside the block, the old count restored after it.

    ``n=None`` leaves the setting alone.

    Examples
    --------
    >>> import numpy as np
    >>> with blas_threads(1):
    ...     x = np.linalg.solve(np.eye(3), np.ones(3))
    """
    if n is None:
        yield
        return
    threadpool_limits = _threadpool_limits()
    if threadpool_limits is not None:
        with threadpool_limits(limits=int(n), user_api="blas"):
            yield
        return
    import numpy  # noqa: F401  (make sure NumPy's and SciPy's BLAS are loaded before looking)
    import scipy.linalg  # noqa: F401
    old = []
    for fset, fget in _openblas_libs():
        v = fget()
        if v != int(n):
            fset(int(n))
            old.append((fset, v))
    try:
        yield
    finally:
        for fset, v in old:
            fset(v)


def with_blas_threads(func):
    """Decorator: run ``func`` under :func:`blas_threads` with the count from its ``blas_threads`` setting.

    The wrapped function's settings are resolved by itself; the decorator only reads a
    ``blas_threads`` keyword if given (default 1).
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
