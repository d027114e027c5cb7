"""The documentation builds without a single warning, and every code example in it runs.

* ``sphinx -W -b html``: warnings are errors (broken references, bad docstrings, missing pages);
* ``sphinx -W -b doctest``: the ``>>>`` examples of every docstring the API pages pull in;
* the `````python`` blocks of the Markdown pages, executed page by page;
* the notebook gallery: by default built from the committed notebooks (myst-nb never executes
  them at build time, so this stays fast); the slow test runs all eight notebooks first (worked
  solutions filled in, as the notebook tests do) and checks that their figures, check results and
  turnable 3D scenes reach the HTML.
"""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGES = sorted(p for p in DOCS.glob("*.md"))
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


def _copy_docs(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(DOCS, src, ignore=shutil.ignore_patterns("_build", "generated", "__pycache__"))
    return src


NOTEBOOKS = DOCS.parent / "notebooks"
GALLERY = sorted(p.stem for p in NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))


def _sphinx(builder, src, out, gallery=NOTEBOOKS):
    env = dict(os.environ, MPLBACKEND="Agg", FXLAB_GALLERY_DIR=str(gallery))
    return subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", builder,
                           str(src), str(out)], capture_output=True, text=True, env=env, timeout=900)


def test_html_build_has_no_warnings(tmp_path):
    src = _copy_docs(tmp_path)
    r = _sphinx("html", src, tmp_path / "html")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "WARNING" not in r.stderr and "ERROR" not in r.stderr, r.stderr
    html = tmp_path / "html"
    for page in ("index", "quickstart", "notebooks", "course", "method", "conventions", "formats", "models",
                 "benchmark", "troubleshooting", "api"):
        assert (html / f"{page}.html").is_file(), page
    # the gallery: every notebook is a page, with its maths and its exercises
    assert len(GALLERY) == 8, GALLERY
    for nb in GALLERY:
        assert (html / "gallery" / f"{nb}.html").is_file(), nb
    dense = (html / "gallery" / "05_dense_fit.html").read_text()
    assert "E_\\text{photo}" in dense and "EXERCISE sh_lighting" in dense
    assert 'href="gallery/04_sparse_fit.html"' in (html / "notebooks.html").read_text()
    gen = {p.stem for p in (html / "generated").glob("*.html")}
    for mod in ("fxlab.core.io", "fxlab.model.morphable", "fxlab.camera.pinhole", "fxlab.landmarks.result",
                "fxlab.render.sh", "fxlab.bench.parallel", "fxlab.bench.report", "fxlab.course.exercises",
                "fxlab.course.scene"):
        assert mod in gen, f"no API page for {mod}"
    # autodoc really documented the members (not just the module docstring)
    assert 'id="fxlab.camera.pinhole.Camera.project"' in (html / "generated" / "fxlab.camera.pinhole.html").read_text()
    # the troubleshooting page lists the messages read from the source
    trouble = re.sub(r"<[^>]+>", "", (html / "troubleshooting.html").read_text())
    assert "unknown scheduler" in trouble and "InvalidInputError" in trouble and "ModelFileError" in trouble
    method = (html / "method.html").read_text()
    assert "E_\\text{photo}" in method  # the maths reached MathJax
    # the weight tables are read from the settings dataclasses
    from fxlab.fitting.photometric import PhotometricSettings
    text = re.sub(r"<[^>]+>", "", method)
    assert f"w_photo{PhotometricSettings().w_photo!r}" in re.sub(r"\s+", "", text)


def test_docstring_examples_pass(tmp_path):
    src = _copy_docs(tmp_path)
    r = _sphinx("doctest", src, tmp_path / "doctest")
    report = (tmp_path / "doctest" / "output.txt").read_text() if (tmp_path / "doctest" / "output.txt").is_file() else ""
    assert r.returncode == 0, r.stdout + r.stderr + report
    m = re.search(r"^\s*(\d+) tests\s*$", report, re.M)
    assert m and int(m.group(1)) >= 20, report  # the API pages really pulled docstring examples in
    assert re.search(r"^\s*0 failures in tests", report, re.M), report


def _blocks(page):
    return FENCE.findall(page.read_text())


def test_pages_have_examples():
    counted = {p.name: len(_blocks(p)) for p in PAGES}
    assert sum(counted.values()) >= 4, counted
    assert counted.get("models.md", 0) >= 2 and counted.get("quickstart.md", 0) >= 1, counted


@pytest.mark.parametrize("page", [p for p in PAGES if _blocks(p)], ids=lambda p: p.name)
def test_page_examples_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    ns = {"__name__": f"docs_{page.stem}"}
    for i, code in enumerate(_blocks(page)):
        try:
            exec(compile(code, f"{page.name}[block {i}]", "exec"), ns)
        except Exception as e:  # noqa: BLE001 -- report which example broke
            pytest.fail(f"{page.name}, python block {i} failed: {type(e).__name__}: {e}\n{code}")


def test_plain_text_norms_in_docstrings_are_not_substitutions():
    import io
    from docutils.core import publish_doctree
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        from fxlab_docstrings import escape_bars
    finally:
        sys.path.pop(0)
    for line, want in [("weight of |gamma|^2, and ``|kept|``", "weight of ``|gamma|^2``, and ``|kept|``"),
                       ("threshold / |r| (the |L - L_0|).", "threshold / ``|r|`` (the ``|L - L_0|``)."),
                       ("| a | b |", "| a | b |"), ("int | None", "int | None")]:
        assert escape_bars(line) == want
        err = io.StringIO()
        publish_doctree(escape_bars(line), settings_overrides={"warning_stream": err, "report_level": 2})
        assert err.getvalue() == "", (line, err.getvalue())
    err = io.StringIO()
    publish_doctree("weight of |gamma|^2", settings_overrides={"warning_stream": err, "report_level": 2})
    assert "substitution" in err.getvalue()  # what the hook prevents


@pytest.mark.slow
def test_gallery_shows_the_executed_notebooks(tmp_path):
    """Run the eight notebooks (solutions filled in), then build: figures, checks and 3D scenes are in the pages."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import nbrun
    executed = tmp_path / "executed"
    nbrun.EXECUTED = executed
    try:
        for nb in GALLERY:
            nbrun.run_notebook(f"{nb}.ipynb", needs_photos=True)
    finally:
        nbrun.EXECUTED = Path(os.environ.get("FXLAB_EXECUTED_NOTEBOOKS", nbrun.ROOT / "build" / "notebooks"))
    src = _copy_docs(tmp_path)
    r = _sphinx("html", src, tmp_path / "html", gallery=executed)
    assert r.returncode == 0, r.stdout + r.stderr
    for nb in GALLERY:
        page = (tmp_path / "html" / "gallery" / f"{nb}.html").read_text()
        assert page.count("<img") >= 5, nb                       # the figures are there
        if nb[:2] != "00":
            assert "PASSED" in page and "FAILED" not in page, nb  # the checks ran on the solutions
    scene = (tmp_path / "html" / "gallery" / "06_transfer.html").read_text()
    assert "fxlab-scene" in scene and "<canvas" in scene           # a 3D view that turns without a kernel
