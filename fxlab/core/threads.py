"""Thread limits of the numerical libraries for one process: BLAS / OpenMP pools and OpenCV.

A batch with one worker process per core gains nothing from a second thread inside each worker:
the other core is busy with the other worker. The threads cost CPU all the same (OpenBLAS's
threads wait for work by spinning, OpenCV's pool splits small images into chunks);
``python -m fxlab.bench.batch`` measures the difference. :func:`limit_threads` lowers every pool a
process has loaded to one count (never raising one: the command line already runs OpenBLAS on one
thread, ``fxlab.cli``) and restores the old counts afterwards.
"""
from __future__ import annotations

import contextlib
import os


#: Environment variable that overrides :func:`threads_per_worker` (``0``: leave the libraries' defaults).
ENV_VAR = "FXLAB_WORKER_THREADS"


def threads_per_worker(jobs, cores=None):
    """Threads each of ``jobs`` worker processes should use on ``cores`` cores.

    Parameters
    ----------
    jobs : int, worker processes.
    cores : int, optional, cores shared by them (default ``os.cpu_count()``).

    Returns
    -------
    int >= 1, ``cores // jobs``; or ``$FXLAB_WORKER_THREADS`` when set (None when it is 0: no limit).
    """
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            n = -1
        if n < 0:
            from .errors import InvalidInputError
            raise InvalidInputError(f"${ENV_VAR} must be a whole number >= 0 (0: no limit), got {env!r}")
        return n or None
    if cores is None:
        cores = os.cpu_count() or 1
    return max(1, int(cores) // max(1, int(jobs)))


@contextlib.contextmanager
def limit_threads(n):
    """Context manager: at most ``n`` threads in the BLAS and OpenMP pools loaded now and in OpenCV.

    Parameters
    ----------
    n : int >= 1, or None (change nothing).

    Notes
    -----
    The limits are process-wide while the block runs (a worker process that keeps them for its
    whole life simply never leaves the block). Pools loaded later (a library imported inside the
    block) keep their own defaults.

    Examples
    --------
    >>> import numpy as np
    >>> with limit_threads(1):
    ...     x = np.ones((200, 200)) @ np.ones(200)
    """
    if n is None:
        yield
        return
    import cv2
    from threadpoolctl import threadpool_info, threadpool_limits

    n = max(1, int(n))
    old_cv = cv2.getNumThreads()
    cv2.setNumThreads(min(n, old_cv) if old_cv > 0 else n)
    # "at most": a pool already below n (OPENBLAS_NUM_THREADS=1 of the command line) stays there
    pools = {p["prefix"]: min(n, int(p["num_threads"])) for p in threadpool_info()}
    try:
        with threadpool_limits(limits=pools or n):
            yield
    finally:
        cv2.setNumThreads(old_cv)


#: glibc's malloc: arrays up to this size come from the heap, not from a fresh mmap each time
ALLOCATOR_MMAP_BYTES = 256 << 20
#: ... and freed heap memory is returned to the system only beyond this much at the top
ALLOCATOR_TRIM_BYTES = 512 << 20


def keep_freed_memory():
    """Let a long-running worker reuse the memory it frees instead of returning it to the system.

    By default glibc's malloc gives large arrays (a photo's float copies, the render's fields)
    fresh pages from the system and hands them back when they are freed, so every pair of a
    batch faults its working memory in again (about 2,600 page faults per 512 px pair). With
    :data:`ALLOCATOR_MMAP_BYTES` and :data:`ALLOCATOR_TRIM_BYTES` set (``mallopt``) the worker
    keeps and reuses them, at the same peak memory. Does nothing where the C library is not glibc.

    Returns
    -------
    bool : whether the settings were applied.
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's <malloc.h>
    ok = mallopt(m_mmap_threshold, ALLOCATOR_MMAP_BYTES) == 1
    return ok and mallopt(m_trim_threshold, ALLOCATOR_TRIM_BYTES) == 1
