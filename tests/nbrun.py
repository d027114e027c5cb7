"""Run a notebook headless (nbclient) and collect what it showed, for the notebook tests."""
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
PHOTOS = ROOT.parent / "shared" / "photos"


@dataclass
class Ran:
    """What an executed notebook showed."""

    images: int     # PNG outputs
    widgets: int    # ipywidgets views
    text: str       # everything printed (stream outputs)
    markdown: str   # the markdown cells' source


def run_notebook(name, *, timeout=600, needs_photos=False):
    """Execute ``notebooks/<name>`` top to bottom in kernel ``python3`` (cwd: ``notebooks/``).

    Fails on the first cell that raises; skips when the face model (or, with ``needs_photos``,
    ``../shared/photos``) is absent.
    """
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    from fxlab.model import loaders

    if not loaders.DEFAULT_MODEL.is_file():
        pytest.skip("the ICT-FaceKit model file is not available")
    if needs_photos and not PHOTOS.is_dir():
        pytest.skip(f"the notebook needs the development photos in {PHOTOS}")
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.output_type == "error"]
    assert not errors, errors[0].get("evalue")
    return Ran(images=sum("image/png" in o.get("data", {}) for o in outputs),
               widgets=sum("application/vnd.jupyter.widget-view+json" in o.get("data", {}) for o in outputs),
               text="".join(o.get("text", "") for o in outputs if o.output_type == "stream"),
               markdown="".join(c.source for c in nb.cells if c.cell_type == "markdown"))
