"""The executor abstraction: the same pure function over serial, process pool and Dask."""
import os

import pytest

from fxlab.bench.parallel import _example_square, call_safely, map_samples
from fxlab.core import InvalidInputError

ITEMS = [3, 1, 4, 1, 5, 9, 2, 6]
EXPECTED = [{"x": x, "y": x * x + 7} for x in ITEMS]


def _pid_of(x, settings):
    return {"x": x, "pid": os.getpid()}


def test_serial_in_order():
    assert map_samples(_example_square, ITEMS, {"offset": 7}, scheduler="serial", progress=False) == EXPECTED


def test_process_pool_in_order_and_in_other_processes():
    out = map_samples(_example_square, ITEMS, {"offset": 7}, scheduler="process", jobs=2, progress=False)
    assert out == EXPECTED
    pids = map_samples(_pid_of, [1, 2, 3], None, jobs=2, progress=False)
    assert [p["x"] for p in pids] == [1, 2, 3]
    assert all(p["pid"] != os.getpid() for p in pids)


def test_errors_become_records_not_crashes():
    out = map_samples(_example_square, [2, -1, 3], {}, jobs=2, progress=False)
    assert out[0] == {"x": 2, "y": 4} and out[2] == {"x": 3, "y": 9}
    assert out[1]["item"] == "-1" and out[1]["error"].startswith("ValueError: negative sample -1")
    with pytest.raises(ValueError):
        map_samples(_example_square, [-1], {}, scheduler="serial", progress=False, catch_errors=False)
    assert call_safely(_example_square, -2, {})["error"].startswith("ValueError")


def test_bad_arguments():
    with pytest.raises(InvalidInputError, match="unknown scheduler"):
        map_samples(_example_square, ITEMS, {}, scheduler="mpi")
    with pytest.raises(InvalidInputError, match="jobs"):
        map_samples(_example_square, ITEMS, {}, jobs=0)
    assert map_samples(_example_square, [], {}) == []


def test_dask_local_cluster_same_function():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        out = map_samples(_example_square, ITEMS, {"offset": 7}, client=client, progress=False)
        assert out == EXPECTED
        bad = map_samples(_example_square, [1, -3], {"offset": 0}, scheduler="dask", client=client, progress=False)
        assert bad[0] == {"x": 1, "y": 1} and "negative sample -3" in bad[1]["error"]


def test_dask_unreachable_address():
    pytest.importorskip("dask.distributed")
    with pytest.raises(InvalidInputError, match="Dask scheduler"):
        map_samples(_example_square, [1], {}, address="tcp://127.0.0.1:1", progress=False,
                    connect_timeout="1s")


def _thread_env(x, settings):
    return {"x": x, "omp": os.environ.get("OMP_NUM_THREADS"), "blas": os.environ.get("OPENBLAS_NUM_THREADS")}


def test_workers_run_single_threaded_blas_and_parent_env_is_restored(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "7")
    out = map_samples(_thread_env, [1, 2], None, jobs=2, progress=False)
    assert [(o["omp"], o["blas"]) for o in out] == [("1", "1"), ("1", "1")]
    assert "OMP_NUM_THREADS" not in os.environ and os.environ["OPENBLAS_NUM_THREADS"] == "7"
    out = map_samples(_thread_env, [1, 2], None, jobs=2, progress=False, threads_per_worker=None)
    assert [o["blas"] for o in out] == ["7", "7"]
