"""Batch throughput benchmark (``fxlab.bench.batch``) and the worker thread limits it relies on."""
from pathlib import Path

import cv2
import numpy as np
import pytest
from threadpoolctl import threadpool_info

from fxlab.bench import batch
from fxlab.core.errors import InvalidInputError
from fxlab.core.images import read_image, write_image
from fxlab.core.threads import ENV_VAR, limit_threads, threads_per_worker

PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "photos"


def _blas_counts():
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_limit_threads_sets_and_restores_every_pool():
    before_cv, before_blas = cv2.getNumThreads(), _blas_counts()
    assert before_blas  # NumPy's BLAS at least
    with limit_threads(1):
        assert cv2.getNumThreads() == 1
        assert _blas_counts() == [1] * len(before_blas)
    assert cv2.getNumThreads() == before_cv and _blas_counts() == before_blas
    with limit_threads(None):
        assert cv2.getNumThreads() == before_cv


def test_limit_threads_never_raises_a_pool():
    """An upper bound: a pool already below it (the command line's one-thread OpenBLAS) stays."""
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        with limit_threads(64):
            assert _blas_counts() and set(_blas_counts()) == {1}


def test_threads_per_worker(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert threads_per_worker(2, cores=2) == 1
    assert threads_per_worker(1, cores=2) == 2
    assert threads_per_worker(3, cores=8) == 2
    assert threads_per_worker(4, cores=2) == 1  # never 0
    monkeypatch.setenv(ENV_VAR, "3")
    assert threads_per_worker(2, cores=2) == 3
    monkeypatch.setenv(ENV_VAR, "0")
    assert threads_per_worker(2, cores=2) is None  # no limit
    monkeypatch.setenv(ENV_VAR, "two")
    with pytest.raises(InvalidInputError, match=ENV_VAR):
        threads_per_worker(2)


def test_make_targets_are_distinct_squares(tmp_path):
    rng = np.random.default_rng(0)
    srcs = []
    for k, (h, w) in enumerate(((90, 60), (50, 80))):
        p = tmp_path / f"p{k}.png"
        write_image(p, rng.random((h, w, 3)).astype(np.float32))
        srcs.append(p)
    out = batch.make_targets(srcs, tmp_path / "t", size=32)
    assert len(out) == len(batch.VARIANTS) * len(srcs) == len({o.name for o in out})
    imgs = [read_image(o) for o in out]
    assert all(im.shape == (32, 32, 3) for im in imgs)
    # every variant differs from every other (mirror, zoom, photo)
    diffs = [np.abs(a - b).mean() for i, a in enumerate(imgs) for b in imgs[i + 1:]]
    assert min(diffs) > 0.01
    # the mirrored full crop is the full crop flipped (up to the resampling, the same on both)
    assert np.abs(imgs[len(srcs)] - imgs[0][:, ::-1]).max() < 1e-6
    assert len(batch.make_targets(srcs, tmp_path / "t2", size=32, count=3)) == 3


def test_summary_line_is_parsed():
    line = ("28 of 30 pairs written to /x, 2 failed (26.0 s, 1.16 pairs/s, 2 processes; 1.50 pairs/s warm, once "
            "every process had done its first pair (after 8.6 s), 421 ms CPU per pair)")
    m = batch._SUMMARY.search(line)
    assert m.group(1, 2, 4, 5, 6, 7, 8) == ("28", "30", "1.16", "2", "1.50", "8.6", "421")
    m = batch._SUMMARY.search(line.split(", 421")[0] + ")")  # without the CPU figure (older fxlab)
    assert m.group(6, 7, 8) == ("1.50", "8.6", None)
    m = batch._SUMMARY.search("3 of 3 pairs written to /x, 0 failed (2.0 s, 1.50 pairs/s, 1 process)")
    assert m.group(4, 5, 6) == ("1.50", "1", None)


@pytest.mark.slow
@pytest.mark.skipif(not PHOTOS.is_dir(), reason="the shared photos are not available")
def test_bench_one_source_onto_new_targets(tmp_path, capsys):
    """One source onto 40 distinct 512 x 512 targets, --jobs 2 (target: >= 5 pairs/s warm on 2 cores).

    Prints the stage profile of one single-threaded worker (wall and CPU ms per pair) and the
    command's warm and overall rates with its CPU per pair.
    """
    batch.main(["--targets", "40", "--profile-pairs", "16", "--jobs", "2"])
    out = capsys.readouterr().out
    with capsys.disabled():
        print("\n" + out)
    assert "40 pairs (0 failed)" in out


def test_keep_freed_memory_applies_on_glibc():
    import platform

    from fxlab.core.threads import keep_freed_memory

    ok = keep_freed_memory()
    assert isinstance(ok, bool)
    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert ok
