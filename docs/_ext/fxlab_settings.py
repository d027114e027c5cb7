"""Sphinx directive ``fxlab-settings``: a table of a settings dataclass's fields and defaults.

``.. fxlab-settings:: fxlab.fitting.sparse.SparseSettings`` renders every field with its default
value, read from the class when the docs are built, so the documented weights are always the
code's. The meaning of each field is on the class's API page.
"""
from __future__ import annotations

import dataclasses
import importlib

from docutils import nodes
from docutils.parsers.rst import Directive


def _table(rows, header):
    table = nodes.table()
    tgroup = nodes.tgroup(cols=len(header))
    table += tgroup
    for _ in header:
        tgroup += nodes.colspec(colwidth=1)
    thead = nodes.thead()
    tgroup += thead
    row = nodes.row()
    for h in header:
        row += nodes.entry("", nodes.paragraph(text=h))
    thead += row
    tbody = nodes.tbody()
    tgroup += tbody
    for r in rows:
        row = nodes.row()
        for i, c in enumerate(r):
            para = nodes.paragraph()
            para += nodes.literal(text=c) if i < 2 else nodes.Text(c)
            row += nodes.entry("", para)
        tbody += row
    return table


class FxlabSettings(Directive):
    required_arguments = 1
    has_content = False

    def run(self):
        modname, _, clsname = self.arguments[0].rpartition(".")
        cls = getattr(importlib.import_module(modname), clsname)
        rows = []
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                d = f.default
            elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                d = f.default_factory()  # type: ignore[misc]
            else:
                d = "(required)"
            rows.append((f.name, repr(d), ""))
        caption = nodes.paragraph()
        caption += nodes.Text("Defaults of ")
        caption += nodes.literal(text=self.arguments[0])
        caption += nodes.Text(" (read from the code when these pages are built):")
        return [caption, _table([r[:2] for r in rows], ["field", "default"])]


def setup(app):
    app.add_directive("fxlab-settings", FxlabSettings)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
