"""Where fxlab's files are: the anchor of the default data folders (``../shared`` beside the repository).

Kept apart from :mod:`fxlab.model` so that a command that only needs a path (``fxlab landmarks``
finding MediaPipe's files) does not import the face-model code.
"""
from __future__ import annotations

from pathlib import Path

#: The repository (or installation) folder that holds the ``fxlab`` package.
REPO_ROOT = Path(__file__).resolve().parents[2]
