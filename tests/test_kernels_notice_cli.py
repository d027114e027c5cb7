"""The one-line notice that kernels are about to be compiled (empty cache, no AOT library)."""
import os

from fxlab.core import numba_cache as nc


def _kernel(x):
    return x + 1.0


def test_notice_only_when_nothing_is_compiled(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FXLAB_CACHE", str(tmp_path / "cache"))
    # numba's own cache setting is left alone (a changed one would follow the rest of the session)
    monkeypatch.setattr(nc, "configure_numba_cache", lambda: str(tmp_path / "numba"))
    monkeypatch.delenv(nc.NOTICE_ENV, raising=False)
    nc.aot_library.cache_clear()
    try:
        k = nc.compile_kernels("tests.notice_kernels", {"k": (_kernel, "f8(f8)", {})})
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "python3 -m fxlab.core.numba_cache build" in err
        assert os.environ[nc.NOTICE_ENV] == "1"
        nc.compile_kernels("tests.notice_kernels", {"k": (_kernel, "f8(f8)", {})})
        assert capsys.readouterr().err == ""  # once a process (and its workers)
        # an index older than the kernels' source (numba recompiles it): announced
        (tmp_path / "numba" / "x").mkdir(parents=True)
        index = tmp_path / "numba" / "x" / "notice_kernels._kernel-8.py312.nbi"
        index.write_bytes(b"")
        os.utime(index, (os.stat(__file__).st_mtime - 10,) * 2)
        for stale, expect in ((True, 1), (False, 0)):
            if not stale:  # a JIT cache that holds the module's current kernels: they load, nothing to announce
                os.utime(index, None)
            monkeypatch.delenv(nc.NOTICE_ENV)
            nc._jit_index_files.cache_clear()  # the folder is listed once per process
            nc.compile_kernels("tests.notice_kernels", {"k": (_kernel, "f8(f8)", {})})
            assert capsys.readouterr().err.count("numba_cache build") == expect, stale
            monkeypatch.setenv(nc.NOTICE_ENV, "1")
        assert k.k is not None
    finally:
        nc.aot_library.cache_clear()
        nc._jit_index_files.cache_clear()
