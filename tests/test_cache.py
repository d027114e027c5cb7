"""fxlab's on-disk cache (decoded models, albedo modes) and model validation on load."""
import multiprocessing as mp
import os
import time

import h5py
import numpy as np
import pytest

import fxlab
from fxlab.core import cache as C
from fxlab.core.errors import ModelFileError
from fxlab.model import loaders

RNG = np.random.default_rng(7)
VERTS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 1, 0], [2, 0, 0]], np.float32)
POLYS = np.array([[0, 1, 2, 3], [1, 5, 4, 2]], np.int32)


def _tiny_ict(path, *, vertices=VERTS, landmarks=None):
    with h5py.File(path, "w") as f:
        f.attrs["units"] = "cm"
        f.attrs["name"] = "tiny"
        f["mesh/vertices"] = vertices
        f["mesh/polygons"] = POLYS
        f["identity/deltas"] = RNG.normal(0, 0.1, (2, 6, 3)).astype(np.float32)
        f["expression/deltas"] = RNG.normal(0, 0.1, (3, 6, 3)).astype(np.float32)
        f["expression/names"] = np.array([b"jawOpen", b"smile", b"blink"])
        f["landmarks/ibug68"] = (np.arange(68) % 6 if landmarks is None else landmarks).astype(np.int32)
    return path


@pytest.fixture()
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv(C.ENV_VAR, str(d))
    return d


def test_cache_dir_honours_the_variable_and_falls_back(cache_dir, tmp_path, monkeypatch):
    assert C.cache_dir("models") == cache_dir / "models" and (cache_dir / "models").is_dir()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv(C.ENV_VAR, str(blocker / "sub"))  # cannot be created: a per-user temp folder
    d = C.cache_dir()
    assert d is not None and d.is_dir() and "fxlab-cache" in d.name


def test_model_round_trip_through_the_cache(cache_dir, tmp_path):
    p = _tiny_ict(tmp_path / "tiny.h5")
    fresh = fxlab.load_model(p, cache=False)
    first = fxlab.load_model(p)
    entries = list((cache_dir / "models").iterdir())
    assert len(entries) == 1 and (entries[0] / "manifest.json").is_file()
    loaders._CACHE.clear()
    again = fxlab.load_model(p)            # read back from disk
    assert again is not first
    for name in ("mean", "identity_basis", "expression_basis", "triangles", "landmark_ids",
                 "albedo_mean", "albedo_basis"):
        a, b = getattr(again, name), getattr(fresh, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert again.expression_names == fresh.expression_names == ["jawOpen", "smile", "blink"]
    assert list(again.vertex_regions) == list(fresh.vertex_regions)
    assert again.albedo_kind == "generic" and again.source == str(p)
    np.testing.assert_array_equal(again.meta["albedo_colour_mixing"], fresh.meta["albedo_colour_mixing"])
    # a changed file has another digest: a second entry, never the stale one
    _tiny_ict(p, vertices=VERTS * 2)
    loaders._CACHE.clear()
    np.testing.assert_allclose(fxlab.load_model(p).mean, VERTS * 20)  # cm -> mm
    assert len(list((cache_dir / "models").iterdir())) == 2


def test_damaged_entry_is_rebuilt(cache_dir, tmp_path):
    p = _tiny_ict(tmp_path / "tiny.h5")
    ref = fxlab.load_model(p, cache=False)
    fxlab.load_model(p)
    entry = next((cache_dir / "models").iterdir())
    for f in sorted(entry.glob("*.npy"))[:3]:
        f.write_bytes(f.read_bytes()[:40])  # truncated arrays
    assert C.load_entry(entry) is None
    loaders._CACHE.clear()
    m = fxlab.load_model(p)
    np.testing.assert_array_equal(m.identity_basis, ref.identity_basis)
    assert C.load_entry(entry) is not None  # replaced by a good one
    (entry / "manifest.json").write_text("{not json")
    loaders._CACHE.clear()
    np.testing.assert_array_equal(fxlab.load_model(p).mean, ref.mean)


def _race(args):
    d, key, delay = args
    os.environ[C.ENV_VAR] = d

    def compute():
        time.sleep(delay)
        return {"a": np.arange(1000, dtype=np.float64) * 3, "b": np.ones((2, 3), np.int32)}, {"pid": os.getpid()}

    arrays, info, hit = C.cached_arrays("race", key, compute)
    return float(arrays["a"].sum()), arrays["b"].tolist(), hit


def test_concurrent_first_use(cache_dir):
    """Four processes build the same entry at once: all get the right arrays, one entry remains."""
    with mp.get_context("spawn").Pool(4) as pool:
        res = pool.map(_race, [(str(cache_dir), "k", 0.3)] * 4)
    for s, b, _ in res:
        assert s == 3 * 999 * 1000 / 2 and b == [[1, 1, 1], [1, 1, 1]]
    names = [p.name for p in (cache_dir / "race").iterdir()]
    assert names == ["k"], names  # no temporary folders left behind
    assert _race((str(cache_dir), "k", 0.0))[2] is True


def test_invalid_models_are_refused_on_load(cache_dir, tmp_path):
    bad = VERTS.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ModelFileError, match=r"nan\.h5.*mean.*non-finite"):
        fxlab.load_model(_tiny_ict(tmp_path / "nan.h5", vertices=bad))
    ids = np.arange(68) % 6
    ids[30] = 6
    with pytest.raises(ModelFileError, match=r"lmk\.h5.*landmark vertex ids out of range \[0, 6\)"):
        fxlab.load_model(_tiny_ict(tmp_path / "lmk.h5", landmarks=ids))
    ids[30] = -1
    with pytest.raises(ModelFileError, match="landmark vertex ids out of range"):
        fxlab.load_model(_tiny_ict(tmp_path / "neg.h5", landmarks=ids))
    assert not (cache_dir / "models").exists() or not any((cache_dir / "models").iterdir())
