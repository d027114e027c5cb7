"""Sphinx configuration of the fxlab documentation.

Build (warnings are errors)::

    python3 -m sphinx -W -b html docs docs/_build/html
    python3 -m sphinx -W -b doctest docs docs/_build/doctest   # run the examples

The gallery (``docs/gallery/``) is the course notebooks, rendered by myst-nb without executing
them. They are copied in at configuration time from, in this order: ``$FXLAB_GALLERY_DIR``;
``build/notebooks/`` when it holds all of them (the executed copies the notebook tests write,
worked solutions filled in: ``python3 -m pytest tests/test_notebook_*.py``); else ``notebooks/``
(code and text, no outputs).
"""
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")
try:  # the package is normally installed (editable); a plain checkout works too
    import fxlab
except ImportError:  # pragma: no cover
    sys.path.insert(0, str(HERE.parent))
    import fxlab
ROOT = Path(fxlab.__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # data_synth

project = "fxlab"
author = "the fxlab developers"
copyright = "2026, the fxlab developers"
release = fxlab.__version__
version = release

extensions = [
    "myst_nb",  # Markdown pages (it includes myst_parser) and the notebook gallery
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.autosummary",
    "sphinx.ext.doctest",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "fxlab_errors",
    "fxlab_settings",
    "fxlab_docstrings",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "_ext", "_templates"]

# -- the notebook gallery ------------------------------------------------------------------------
GALLERY = HERE / "gallery"


def _gallery_source():
    names = sorted(p.name for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    env = os.environ.get("FXLAB_GALLERY_DIR")
    if env:
        return Path(env), names
    executed = ROOT / "build" / "notebooks"
    if names and all((executed / n).is_file() for n in names):
        return executed, names
    return ROOT / "notebooks", names


def _copy_gallery():
    import shutil
    src, names = _gallery_source()
    GALLERY.mkdir(exist_ok=True)
    for old in GALLERY.glob("*.ipynb"):
        if old.name not in names:
            old.unlink()
    for n in names:  # a notebook missing from the chosen folder comes from notebooks/ (no outputs)
        shutil.copyfile(src / n if (src / n).is_file() else ROOT / "notebooks" / n, GALLERY / n)
    return src


GALLERY_SOURCE = _copy_gallery()
nb_execution_mode = "off"          # executed by the notebook tests, not by the docs build
nb_merge_streams = True
nb_output_stderr = "remove"        # kernel warnings are not part of the course
# notebooks link to each other as "01_face_model.ipynb"; in the gallery they are siblings
templates_path = ["_templates"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
html_context = {"gallery_source": str(GALLERY_SOURCE)}
myst_heading_anchors = 3

autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False
# "Attributes" sections as :ivar: fields: a class's attributes are described once, and a
# property documented by autodoc is not described a second time.
napoleon_use_ivar = True
# Type fields in free text ("vertices : (N, 3) mm") make implicit, fuzzy cross-references by
# word; where several classes have an attribute of that name Sphinx warns that the link is
# ambiguous. Those links are decoration, not content: do not fail the build on them.
suppress_warnings = ["ref.python"]

# Doctests: the docstrings' Examples sections and the doctest blocks of the pages.
doctest_global_setup = """
import numpy as np
import fxlab
"""
doctest_default_flags = (__import__("doctest").ELLIPSIS | __import__("doctest").NORMALIZE_WHITESPACE)

html_theme = "alabaster"
html_static_path = []
html_title = f"fxlab {release}"
