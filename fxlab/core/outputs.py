"""Checks on output paths, run before any work: a command that would fail to write its result fails
at once, with a message naming the option, instead of after seconds of fitting.

Every command line (and ``data_synth``) calls :func:`check_output_file` or
:func:`check_output_dir` for each output it will write.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import InvalidInputError

#: Suffixes of the image files fxlab writes (:func:`fxlab.core.images.write_image`).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".ppm")
#: Suffixes for JSON outputs.
JSON_SUFFIXES = (".json",)
KINDS = {"image": IMAGE_SUFFIXES, "json": JSON_SUFFIXES}


def _existing_parent(path):
    """The nearest existing path above ``path`` (a folder, or the file that blocks the way)."""
    p = path.parent
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def _check_folder_writable(folder, option, target):
    """``folder`` exists or can be created, and is writable."""
    if folder.exists():
        if not folder.is_dir():
            raise InvalidInputError(f"{option} {target}: {folder} is a file, not a folder")
        base = folder
    else:
        base = _existing_parent(folder)
        if not base.is_dir():
            raise InvalidInputError(f"{option} {target}: cannot create folder {folder}, {base} is a file")
    if not os.access(base, os.W_OK | os.X_OK):
        raise InvalidInputError(f"{option} {target}: folder {base} is not writable")
    # os.access ignores read-only mounts and some ACLs: try for real
    try:
        fd, tmp = tempfile.mkstemp(dir=base, prefix=".fxlab-write-test-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise InvalidInputError(f"{option} {target}: cannot write in {base} ({e.strerror})") from None


def check_output_file(path, kind=None, *, option="output", suffixes=None):
    """Check, before the work, that a file can be written at ``path``.

    Parameters
    ----------
    path : str or Path
        The output file.
    kind : ``"image"``, ``"json"`` or None
        What is written; the file name must then end in one of :data:`IMAGE_SUFFIXES` or
        :data:`JSON_SUFFIXES` (case-insensitive). None: any suffix.
    option : str
        How the user gave the path (``"-o"``, ``"--figure"``), for the message.
    suffixes : tuple of str, optional
        Accepted suffixes instead of those of ``kind``.

    Returns
    -------
    Path

    Raises
    ------
    InvalidInputError
        Wrong suffix, the path is a folder, a file stands where a folder is needed, or the folder
        is not writable.

    Examples
    --------
    >>> check_output_file("/tmp/out.png", "image", option="-o").name
    'out.png'
    >>> check_output_file("/tmp/out.png", "json", option="--out")
    Traceback (most recent call last):
    ...
    fxlab.core.errors.InvalidInputError: --out /tmp/out.png: the file name must end in .json
    """
    if path is None or str(path) == "":
        raise InvalidInputError(f"{option}: give a file name")
    p = Path(path).expanduser()
    ok = suffixes or (KINDS[kind] if kind else None)
    if p.is_dir():
        raise InvalidInputError(f"{option} {path} is a folder; give a file name such as "
                                f"{(p / ('out' + (ok[0] if ok else ''))).as_posix()}")
    if ok and p.suffix.lower() not in ok:
        what = " or ".join(ok) if len(ok) <= 2 else ", ".join(ok)
        raise InvalidInputError(f"{option} {path}: the file name must end in {what}")
    if p.exists() and not os.access(p, os.W_OK) and not os.access(p.parent, os.W_OK):
        raise InvalidInputError(f"{option} {path}: the file exists and cannot be replaced")
    _check_folder_writable(p.parent, option, path)
    return p


def check_output_dir(path, *, option="output folder", must_not_exist=False):
    """Check, before the work, that a folder can be created or written at ``path``.

    Parameters
    ----------
    path : str or Path
    option : str, for the message.
    must_not_exist : bool
        Refuse an existing non-empty folder (the caller offers ``--force``).

    Returns
    -------
    Path

    Raises
    ------
    InvalidInputError
    """
    if path is None or str(path) == "":
        raise InvalidInputError(f"{option}: give a folder name")
    p = Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise InvalidInputError(f"{option} {path} is a file, not a folder")
    if must_not_exist and p.is_dir() and any(p.iterdir()):
        raise InvalidInputError(f"{option} {path} exists and is not empty; give --force to replace it")
    _check_folder_writable(p.parent, option, path)
    if p.exists():
        _check_folder_writable(p, option, path)
    return p
