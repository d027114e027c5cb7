"""Atomic file output: a file is either written completely or not at all."""
from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from pathlib import Path

from .errors import FxlabError


@contextlib.contextmanager
def atomic_write(path, mode="wb"):
    """Open a temporary file beside ``path``; move it onto ``path`` only if the block succeeds.

    Parameters
    ----------
    path : str or Path
        Final file name. Its folder is created if needed.
    mode : str
        ``"wb"`` (default) or ``"w"``.

    Yields
    ------
    file object, open on the temporary file. Its ``.name`` is the temporary path, which keeps the
    final file's suffix (so libraries that choose a format from the suffix work).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "a.txt")
    >>> with atomic_write(p, "w") as f:
    ...     _ = f.write("hello")
    >>> open(p).read()
    'hello'
    >>> oct(os.stat(p).st_mode & 0o777) == oct(0o666 & ~current_umask())
    True
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.stem + ".", suffix=path.suffix)
    try:
        os.close(fd)
        with open(tmp, mode) as f:  # opened by name so that f.name is the temporary path
            yield f
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def current_umask():
    """The process's file-mode creation mask, read without changing it.

    Returns
    -------
    int, e.g. ``0o022``: the permission bits new files and folders do not get.
    """
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _to_jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_jsonable(v) for v in obj]
    # NumPy is not imported here (``import fxlab`` must not load it: the command line sets its
    # thread count first, fxlab.cli); without it loaded there are no NumPy values to convert
    np = sys.modules.get("numpy")
    if np is None:
        return str(obj) if isinstance(obj, Path) else obj
    if isinstance(obj, np.ndarray):
        return _to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path, data, *, indent=1):
    """Write ``data`` (dicts, lists, NumPy arrays and scalars) as JSON, atomically."""
    text = json.dumps(_to_jsonable(data), indent=indent)
    with atomic_write(path, "w") as f:
        f.write(text + "\n")


def read_json(path, *, what="JSON file"):
    """Read a JSON file, raising :class:`FxlabError` with the file name if it is missing or invalid."""
    path = Path(path)
    try:
        with open(path, "r") as f:
            return json.load(f)
    except FileNotFoundError:
        raise FxlabError(f"{what} not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FxlabError(f"{what} {path} is not valid JSON ({e}).") from None
    except OSError as e:
        raise FxlabError(f"cannot read {what} {path}: {e}") from None
