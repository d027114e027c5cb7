"""Every ``fxlab.<module>.<name>`` that the README, the docs pages and the notebooks name exists.

A renamed or moved function otherwise keeps its old name in the text (``fitting.lm.box_qp`` after
``lm.py`` became ``fitting.solver``). Names are read from the text and from ``from fxlab... import``
lines, then resolved by importing the longest importable module prefix and reading attributes.
"""
import importlib
import json
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "notebooks").glob("*.ipynb"))]

# a dotted name; not a format tag (``"fxlab.sparse_fit/1"``) nor a family (``fxlab.course.check_...``)
_NAME = re.compile(r"\bfxlab(?:\.[A-Za-z_][A-Za-z0-9_]*)+(?![A-Za-z0-9_]*(?:/|\.\.\.))")
_IMPORT = re.compile(r"from (fxlab(?:\.\w+)*) import (?:\(([\w ,\n]+)\)|([\w ,]+))")


def _text(path):
    text = path.read_text()
    if path.suffix == ".ipynb":
        text = "\n".join("".join(c["source"]) for c in json.loads(text)["cells"])
    return text


def names_in(text):
    """The set of fxlab dotted names a text mentions."""
    names = {m.group(0) for m in _NAME.finditer(text)}
    for m in _IMPORT.finditer(text):
        for n in (m.group(2) or m.group(3)).split(","):
            n = n.strip().split(" as ")[0].strip()
            if n:
                names.add(f"{m.group(1)}.{n}")
    return names


def missing_part(name):
    """None when ``name`` resolves, else the first part that does not."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
            break
        except ModuleNotFoundError:
            continue
    for p in parts[i:]:
        if not hasattr(obj, p):
            return p
        obj = getattr(obj, p)
    return None


def test_the_reader_finds_names_and_a_stale_one():
    text = ("see `fxlab.fitting.solver.box_qp`, format `\"fxlab.sparse_fit/1\"`, `fxlab.course.check_...`\n"
            "from fxlab.metrics import (psnr,\n    ssim)\n")
    # (the family's and the import line's packages count as names too)
    assert names_in(text) == {"fxlab.fitting.solver.box_qp", "fxlab.course", "fxlab.metrics", "fxlab.metrics.psnr",
                              "fxlab.metrics.ssim"}
    assert missing_part("fxlab.fitting.solver.box_qp") is None
    assert missing_part("fxlab.fitting.lm.box_qp") == "lm"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_named_fxlab_objects_exist(path):
    bad = {n: missing_part(n) for n in sorted(names_in(_text(path)))}
    bad = {n: p for n, p in bad.items() if p}
    assert not bad, f"{path.relative_to(ROOT)} names what does not exist: " + ", ".join(
        f"{n} (no {p})" for n, p in bad.items())
