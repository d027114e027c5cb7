"""Thread limits of the numerical libraries for one process: BLAS / OpenMP pools and OpenCV.

A batch with one worker process per core gains nothing from a second thread inside each worker:
the other core is busy with the other worker. The threads cost CPU all the same (OpenBLAS's
threads wait for work by spinning, OpenCV's pool splits small images into chunks), and on two
cores two workers each running two-thread BLAS calls took about 0.2 s more CPU per transfer pair
at 512 x 512 than single-threaded workers (``python -m fxlab.bench.batch``). :func:`limit_threads`
sets one count for every pool a process has loaded and restores the old counts afterwards.
"""
from __future__ import annotations

import contextlib
import os


#: Environment variable that overrides :func:`threads_per_worker` (``0``: leave the libraries' defaults).
ENV_VAR = "FXLAB_WORKER_THREADS"


def threads_per_worker(jobs, cores=None):
    """Threads each of ``jobs`` worker processes should use on ``cores`` cores (default: all).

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
    from threadpoolctl import threadpool_limits

    n = max(1, int(n))
    old_cv = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        with threadpool_limits(limits=n):
            yield
    finally:
        cv2.setNumThreads(old_cv)
