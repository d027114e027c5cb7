"""Map a pure per-sample evaluation function over a data set, on one machine or a cluster.

The evaluation code never knows where it runs. It is a plain, picklable, module-level function

    ``fn(item, settings) -> dict``

(``item`` is typically the path of one synthetic sample, ``settings`` a dict of plain values), and
:func:`map_samples` runs it over all items with one of three schedulers:

``"serial"``
    in this process, one after the other (debugging, notebooks, ``--jobs 1``);
``"process"`` (default)
    :class:`concurrent.futures.ProcessPoolExecutor` over the machine's cores (``jobs`` workers);
``"dask"``
    a :class:`dask.distributed.Client` -- the one you pass, or one connected to ``address``
    (``tcp://scheduler:8786``), or a fresh :class:`~dask.distributed.LocalCluster` -- using
    ``client.map(fn, items, settings=settings)`` on the very same function.

Running on a cluster
--------------------
Start a Dask scheduler and workers on machines that have fxlab installed and see the same data
folder (shared file system), then point the benchmark at the scheduler::

    dask scheduler                           # on the head node, prints tcp://HOST:8786
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 \\
        dask worker tcp://HOST:8786 --nworkers 8 --nthreads 1  # on every compute node
    fxlab bench --synthetic /shared/synth --scheduler dask --dask-address tcp://HOST:8786

or from Python::

    from dask.distributed import Client
    from fxlab.bench import map_samples, evaluate_sample
    client = Client("tcp://HOST:8786")
    metrics = map_samples(evaluate_sample, paths, settings, scheduler="dask", client=client)

Results come back in the order of ``items`` whichever scheduler ran them. A sample whose
evaluation raises does not stop the run when ``catch_errors`` is true: its result is
``{"item": str(item), "error": "<Type>: <message>"}``.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed

from ..core.errors import InvalidInputError

#: Names accepted by :func:`map_samples`'s ``scheduler``.
SCHEDULERS = ("serial", "process", "dask")
#: Environment variables that fix the thread count of the numerical libraries in worker processes.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


@contextlib.contextmanager
def worker_threads(n):
    """Set :data:`THREAD_VARS` to ``n`` for processes started inside the block (``None``: unchanged).

    One worker per core, each with one BLAS/OpenMP thread: the fits solve many small systems, where
    several workers each spinning several BLAS threads on the same cores only slow each other down.
    Worker processes are started with the ``spawn`` method, so they read these variables when their
    NumPy loads (a forked child would inherit the parent's thread pools instead).
    """
    if n is None:
        yield
        return
    old = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: str(int(n)) for k in THREAD_VARS})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def default_jobs():
    """Number of worker processes to use by default: ``os.cpu_count()`` (at least 1)."""
    return max(1, os.cpu_count() or 1)


def call_safely(fn, item, settings):
    """Run ``fn(item, settings)``; on an exception return ``{"item": str(item), "error": ...}``.

    Module-level (hence picklable) so that every scheduler can ship it to its workers.

    Parameters
    ----------
    fn : callable ``(item, settings) -> dict``
    item : any picklable value (a sample path)
    settings : dict or None

    Returns
    -------
    dict : what ``fn`` returned, or the error record.
    """
    try:
        return fn(item, settings)
    except Exception as e:  # noqa: BLE001 -- one bad sample must not sink a 10 000-sample run
        last = traceback.extract_tb(e.__traceback__)[-1] if e.__traceback__ else None
        where = f" ({os.path.basename(last.filename)}:{last.lineno})" if last else ""
        return {"item": str(item), "error": f"{type(e).__name__}: {e}{where}"}


def _progress(total, desc, enabled):
    if not enabled:
        return None
    from tqdm.auto import tqdm
    return tqdm(total=total, desc=desc, unit="face")


def map_samples(fn, items, settings=None, *, scheduler="process", jobs=None, client=None,
                address=None, progress=True, desc="evaluating", catch_errors=True,
                connect_timeout="10s", threads_per_worker=1):
    """Evaluate ``fn(item, settings)`` for every item, in parallel, results in input order.

    Parameters
    ----------
    fn : callable ``(item, settings) -> dict``
        A pure, picklable (module-level) function. It must not rely on global state set up in the
        calling process: each worker imports fxlab afresh.
    items : sequence
        What to evaluate (sample paths). Each must be picklable.
    settings : dict, optional
        Passed unchanged as the second argument to every call.
    scheduler : ``"serial"`` | ``"process"`` | ``"dask"``
        See the module docstring. ``"process"`` with ``jobs=1`` runs serially.
    jobs : int, optional
        Worker processes for ``"process"`` (default :func:`default_jobs`) and for a LocalCluster
        started by ``"dask"`` when neither ``client`` nor ``address`` is given.
    client : dask.distributed.Client, optional
        An existing client (a LocalCluster's or a real cluster's). Implies ``scheduler="dask"``.
    address : str, optional
        Address of a running Dask scheduler, ``"tcp://host:8786"``. Implies ``scheduler="dask"``.
    progress : bool
        Show a tqdm progress bar.
    desc : str
        Label of the progress bar.
    catch_errors : bool
        Turn an exception in one sample into an error record (see :func:`call_safely`) instead of
        stopping the run.
    connect_timeout : str
        How long to wait for the Dask scheduler at ``address`` (Dask time string).
    threads_per_worker : int or None
        BLAS / OpenMP threads of each worker process that this call starts (process pool, local
        Dask cluster), see :func:`worker_threads`; ``None`` leaves the environment alone. Workers of
        an existing cluster keep their own setting (start them with ``OMP_NUM_THREADS=1``).

    Returns
    -------
    list of dict, ``len(items)`` long, in the order of ``items``.

    Raises
    ------
    InvalidInputError
        Unknown scheduler, ``jobs < 1``, or Dask asked for but not installed.

    Examples
    --------
    >>> from fxlab.bench.parallel import map_samples
    >>> from fxlab.bench.parallel import _example_square
    >>> map_samples(_example_square, [1, 2, 3], {"offset": 10}, scheduler="serial", progress=False)
    [{'x': 1, 'y': 11}, {'x': 2, 'y': 14}, {'x': 3, 'y': 19}]
    """
    items = list(items)
    if client is not None or address is not None:
        scheduler = "dask"
    if scheduler not in SCHEDULERS:
        raise InvalidInputError(f"unknown scheduler {scheduler!r}; use one of {', '.join(SCHEDULERS)}")
    if jobs is not None and int(jobs) < 1:
        raise InvalidInputError(f"jobs must be at least 1, got {jobs}")
    call = call_safely if catch_errors else _call
    if not items:
        return []
    if scheduler == "process" and (jobs == 1 or len(items) == 1):
        scheduler = "serial"
    if scheduler == "serial":
        return _run_serial(call, fn, items, settings, progress, desc)
    with worker_threads(threads_per_worker):
        if scheduler == "process":
            return _run_processes(call, fn, items, settings, jobs or default_jobs(), progress, desc)
        return _run_dask(call, fn, items, settings, client, address, jobs, progress, desc, connect_timeout)


def _call(fn, item, settings):
    return fn(item, settings)


def _run_serial(call, fn, items, settings, progress, desc):
    bar = _progress(len(items), desc, progress)
    out = []
    for it in items:
        out.append(call(fn, it, settings))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return out


def _run_processes(call, fn, items, settings, jobs, progress, desc):
    out = [None] * len(items)
    bar = _progress(len(items), desc, progress)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=ctx) as ex:
        futs = {ex.submit(call, fn, it, settings): i for i, it in enumerate(items)}
        try:
            for f in as_completed(futs):
                out[futs[f]] = f.result()
                if bar is not None:
                    bar.update(1)
        except BaseException:
            for f in futs:
                f.cancel()
            raise
        finally:
            if bar is not None:
                bar.close()
    return out


def _run_dask(call, fn, items, settings, client, address, jobs, progress, desc, connect_timeout):
    try:
        from dask.distributed import Client, LocalCluster, as_completed as dask_as_completed
    except ImportError:  # pragma: no cover - dask is a dev dependency
        raise InvalidInputError("scheduler 'dask' needs dask.distributed: pip install 'dask[distributed]'") from None
    own_client = own_cluster = None
    if client is None:
        if address is not None:
            try:
                client = own_client = Client(address, timeout=connect_timeout)
            except (OSError, TimeoutError) as e:
                raise InvalidInputError(f"cannot reach the Dask scheduler at {address} ({e}); start it "
                                        "with `dask scheduler` and check the address") from None
        else:
            own_cluster = LocalCluster(n_workers=jobs or default_jobs(), threads_per_worker=1,
                                       processes=True, dashboard_address=None)
            client = own_client = Client(own_cluster)
    try:
        # The same function, shipped as is; settings travel as a keyword argument of every task.
        futures = client.map(call, [fn] * len(items), items, settings=settings, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(items)
        bar = _progress(len(items), desc, progress)
        try:
            for f in dask_as_completed(futures):
                out[index[f.key]] = f.result()
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return out
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()


def _example_square(x, settings):
    """A trivial pure evaluation function used in the examples and tests: ``x**2 + offset``."""
    if x is None or x < 0:
        raise ValueError(f"negative sample {x}")
    return {"x": x, "y": x * x + settings.get("offset", 0)}
