"""Run a notebook headless (nbclient) and collect what it showed, for the notebook tests.

Course notebooks (01-07) have exercise cells (tag ``exercise``, first line ``# EXERCISE <name>``).
The runner fills each with fxlab's worked solution (``from fxlab.course.solutions import <name> as
my_<name>``), appends one cell that feeds each exercise's first typical mistake to its check, and
asserts that every check passed, every mistake was caught, and every claim the text makes
(``<!-- claim: name op value -->``) holds for the value the notebook recorded
(``fxlab.course.record``). The executed notebook (solutions in, the extra cell out) is written to
``build/notebooks/`` (or ``$FXLAB_EXECUTED_NOTEBOOKS``), where the documentation's gallery picks
it up.
"""
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
PHOTOS = ROOT.parent / "shared" / "photos"
EXECUTED = Path(os.environ.get("FXLAB_EXECUTED_NOTEBOOKS", ROOT / "build" / "notebooks"))
EXERCISE_LINE = re.compile(r"^#\s*EXERCISE\s+(\w+)", re.M)
MISTAKE_CELL_TAG = "fxlab-test-mistakes"


@dataclass
class Ran:
    """What an executed notebook showed."""

    images: int     # PNG outputs
    widgets: int    # ipywidgets views
    text: str       # everything printed (stream outputs)
    markdown: str   # the markdown cells' source
    wall_s: float = 0.0
    checks: dict = field(default_factory=dict)     # exercise -> "PASSED" / "FAILED"
    mistakes: dict = field(default_factory=dict)   # exercise -> caught (bool)
    records: dict = field(default_factory=dict)    # fxlab.course.record values
    scenes: int = 0                                 # turnable 3D scenes (fxlab.course.scene_html)


def exercise_cells(nb):
    """``[(cell index, exercise name)]`` of the notebook's exercise stub cells."""
    out = []
    for i, c in enumerate(nb.cells):
        if c.cell_type == "code" and "exercise" in c.get("metadata", {}).get("tags", []):
            m = EXERCISE_LINE.search(c.source)
            assert m, f"cell {i} is tagged 'exercise' but has no '# EXERCISE <name>' line"
            out.append((i, m.group(1)))
    return out


def fill_solutions(nb):
    """Replace every exercise stub by fxlab's worked solution; returns the exercise names."""
    names = []
    for i, name in exercise_cells(nb):
        nb.cells[i].source = (f"# EXERCISE {name} (worked solution, filled in by the notebook test)\n"
                              f"from fxlab.course.solutions import {name} as my_{name}")
        names.append(name)
    return names


def _mistake_cell(nbformat, names):
    src = ("from fxlab.course import EXERCISES, check\n"
           f"for _name in {names!r}:\n"
           "    _r = check(_name, EXERCISES[_name].mistakes[0].fn, quiet=True)\n"
           "    print(f'[mistake] {_name}: ' + ('caught' if not _r.ok else 'MISSED') + ' -- ' + _r.message)\n")
    cell = nbformat.v4.new_code_cell(src)
    cell.metadata["tags"] = [MISTAKE_CELL_TAG]
    return cell


def run_notebook(name, *, timeout=600, needs_photos=False, solutions=True, course=True):
    """Execute ``notebooks/<name>`` top to bottom in kernel ``python3`` (cwd: ``notebooks/``).

    Fails on the first cell that raises; skips when the face model (or, with ``needs_photos``,
    ``../shared/photos``) is absent. With ``course`` (default) also asserts the exercises, the
    mistakes and the claims (see the module docstring).
    """
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    from fxlab.course import check_claims, exercises_of, parse_records
    from fxlab.model import loaders

    if not loaders.DEFAULT_MODEL.is_file():
        pytest.skip("the ICT-FaceKit model file is not available")
    if needs_photos and not PHOTOS.is_dir():
        pytest.skip(f"the notebook needs the development photos in {PHOTOS}")
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    names = fill_solutions(nb) if solutions else [n for _, n in exercise_cells(nb)]
    if names:
        nb.cells.append(_mistake_cell(nbformat, names))
    t0 = time.perf_counter()
    nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    wall = time.perf_counter() - t0
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.output_type == "error"]
    assert not errors, errors[0].get("evalue")
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    nb.cells = [c for c in nb.cells if MISTAKE_CELL_TAG not in c.get("metadata", {}).get("tags", [])]
    EXECUTED.mkdir(parents=True, exist_ok=True)
    tmp = EXECUTED / (name + ".part")
    nbformat.write(nb, tmp)
    os.replace(tmp, EXECUTED / name)
    ran = Ran(images=sum("image/png" in o.get("data", {}) for o in outputs),
              widgets=sum("application/vnd.jupyter.widget-view+json" in o.get("data", {}) for o in outputs),
              text=text, markdown="".join(c.source for c in nb.cells if c.cell_type == "markdown"), wall_s=wall,
              checks=dict(re.findall(r"^\[check\] (\w+): (PASSED|FAILED)", text, re.M)),
              mistakes={k: v == "caught" for k, v in re.findall(r"^\[mistake\] (\w+): (caught|MISSED)", text, re.M)},
              records=parse_records(text),
              scenes=sum("fxlab-scene" in str(o.get("data", {}).get("text/html", "")) for o in outputs))
    print(f"{name}: {wall:.1f} s wall")
    if course:
        expected = exercises_of(name)
        if name[:2] in {"01", "02", "03", "04", "05", "06", "07"}:
            assert len(expected) >= 2, f"{name}: fewer than two exercises in fxlab.course"
        assert sorted(set(names)) == sorted(expected), (names, expected)
        if solutions:
            failed = {k: v for k, v in ran.checks.items() if v != "PASSED"}
            assert not failed and set(ran.checks) == set(expected), (ran.checks, _lines(text, "[check]"))
            assert set(ran.mistakes) == set(expected) and all(ran.mistakes.values()), _lines(text, "[mistake]")
        bad = check_claims(ran.markdown, ran.records)
        assert not bad, "the text disagrees with the numbers: " + "; ".join(bad)
    return ran


def _lines(text, prefix):
    return "\n".join(line for line in text.splitlines() if line.startswith(prefix))
