"""fxlab's on-disk cache: results that are slow to compute and never change for the same input.

The folder is ``$FXLAB_CACHE`` when set, else ``$XDG_CACHE_HOME/fxlab``, else ``~/.cache/fxlab``;
when none of these can be created or written, a per-user folder in the temporary directory. It
holds, for example, decoded face models (``models/``, keyed by the SHA-256 of the model file), the
generic albedo basis (``albedo_modes/``), the contour-landmark topology of a model and its
correspondence (``contour/``), numba's JIT-compiled kernels (``numba/``), the ahead-of-time
compiled kernel library (``aot/``, one extension module named by a hash of the kernel sources; see
:mod:`fxlab.core.numba_cache`) and onnxruntime's optimised graphs of the ONNX landmark models
(``onnx/``, keyed by the model file's SHA-256, the onnxruntime version and the CPU; see
:func:`fxlab.landmarks.onnx_backend.ort_session`). Deleting the folder is always safe: everything is rebuilt on
first use (the ``aot/`` library by ``python -m fxlab.core.numba_cache build``; until then the
kernels use numba's JIT).

Entries are folders of ``.npy`` arrays plus a ``manifest.json`` written last; a writer fills a
temporary folder and renames it into place, so readers never see half an entry, two processes
that build the same entry at once both succeed (the second rename loses and is discarded), and an
entry that fails to load (truncated, edited, another NumPy) is rebuilt.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

#: Environment variable naming the cache folder.
ENV_VAR = "FXLAB_CACHE"
#: Bumped when the layout of an entry changes, so that old entries are ignored.
FORMAT = 1

_DIGESTS = {}


def _writable(d):
    try:
        d.mkdir(parents=True, exist_ok=True)
        return os.access(d, os.W_OK | os.X_OK)
    except OSError:
        return False


def cache_dir(sub=None):
    """The cache folder (created), or ``sub`` inside it; None when nothing is writable.

    Parameters
    ----------
    sub : str, optional
        A sub-folder such as ``"models"`` or ``"numba"``.

    Returns
    -------
    Path or None
    """
    env = os.environ.get(ENV_VAR)
    if env:
        candidates = [Path(env).expanduser()]
    else:
        base = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache")
        candidates = [Path(base).expanduser() / "fxlab"]
    candidates.append(Path(tempfile.gettempdir()) / f"fxlab-cache-{_uid()}")
    for d in candidates:
        d = d / sub if sub else d
        if _writable(d):
            return d
    return None


def _uid():
    try:
        return str(os.getuid())
    except AttributeError:  # Windows
        return os.environ.get("USERNAME", "user")


def file_digest(path):
    """SHA-256 (hex) of a file's bytes.

    Remembered for an unchanged file (same path, size, modification time and inode), in this
    process and in the cache folder's ``digests/``, so that a later process need not read a large
    model file again just to find its cache entry (hashing 30 MB takes 30-100 ms).
    """
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns, st.st_ino)
    if key in _DIGESTS:
        return _DIGESTS[key]
    d = cache_dir("digests")
    memo = None if d is None else d / (hashlib.sha256(repr(key).encode()).hexdigest()[:32] + ".txt")
    digest = None
    if memo is not None:
        try:
            text = memo.read_text().strip()
            if len(text) == 64 and all(c in "0123456789abcdef" for c in text):
                digest = text
        except OSError:
            pass
    if digest is None:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        digest = h.hexdigest()
        if memo is not None:
            with contextlib.suppress(OSError):
                fd, tmp = tempfile.mkstemp(dir=d, prefix=".digest.")
                with os.fdopen(fd, "w") as f:
                    f.write(digest)
                os.replace(tmp, memo)
    _DIGESTS[key] = digest
    return digest


def load_entry(folder, *, mmap=True):
    """``(arrays dict, info dict)`` of a complete cache entry, or None if missing or damaged.

    Large arrays are memory-mapped copy-on-write (``mmap=True``): they read lazily, and writing to
    them changes only this process's copy.
    """
    folder = Path(folder)
    try:
        manifest = json.loads((folder / "manifest.json").read_text())
        if manifest.get("format") != FORMAT:
            return None
        arrays = {}
        for name, spec in manifest["arrays"].items():
            a = np.load(folder / spec["file"], mmap_mode="c" if (mmap and spec["nbytes"] > 1 << 20) else None,
                        allow_pickle=False)
            if list(a.shape) != spec["shape"] or str(a.dtype) != spec["dtype"]:
                return None
            arrays[name] = a
        return arrays, manifest["info"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def save_entry(folder, arrays, info):
    """Write a cache entry atomically (see the module docstring); returns True if this call made it.

    Parameters
    ----------
    folder : Path, the entry's final folder.
    arrays : dict name -> ndarray (names may contain ``/``).
    info : JSON-serialisable dict stored beside the arrays.
    """
    folder = Path(folder)
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix="." + folder.name + "."))
    except OSError:
        return False
    try:
        specs = {}
        for k, (name, a) in enumerate(arrays.items()):
            a = np.ascontiguousarray(a)
            fname = f"{k:03d}.npy"
            np.save(tmp / fname, a, allow_pickle=False)
            specs[name] = {"file": fname, "shape": list(a.shape), "dtype": str(a.dtype), "nbytes": int(a.nbytes)}
        with open(tmp / "manifest.json", "w") as f:  # written last: an entry without it is incomplete
            json.dump({"format": FORMAT, "arrays": specs, "info": info}, f)
        os.chmod(tmp, 0o755)
        if folder.exists() and load_entry(folder) is None:  # a damaged entry: replace it
            discard(folder)
        try:
            os.rename(tmp, folder)
            return True
        except OSError:  # another process made it first (the folder exists and is not empty)
            return False
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def discard(folder):
    """Remove a cache entry (moved aside first, so a reader never sees half of it)."""
    folder = Path(folder)
    with contextlib.suppress(OSError):
        trash = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".trash."))
        os.rename(folder, trash / "x")
        shutil.rmtree(trash, ignore_errors=True)


def cached_arrays(namespace, key, compute, *, mmap=True):
    """``compute()`` -> ``(arrays, info)``, stored under ``<cache>/<namespace>/<key>`` and read back next time.

    Parameters
    ----------
    namespace : str, e.g. ``"models"``.
    key : str, a digest of everything the result depends on.
    compute : callable returning ``(dict name -> ndarray, JSON-able dict)``.
    mmap : memory-map large arrays when read from the cache.

    Returns
    -------
    arrays : dict, info : dict, hit : bool (True when read from the cache).
    """
    d = cache_dir(namespace)
    if d is not None:
        got = load_entry(d / key, mmap=mmap)
        if got is not None:
            return got[0], got[1], True
    arrays, info = compute()
    if d is not None:
        save_entry(d / key, arrays, info)
    return arrays, info, False
