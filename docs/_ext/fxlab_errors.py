"""Sphinx directive ``fxlab-errors``: every error message fxlab can raise, read from the source.

The troubleshooting page lists, per exception class, the message of every
``raise SomeError(...)`` statement in ``fxlab/`` and ``data_synth/`` (found with :mod:`ast`), with
its module and line, so the list never goes stale. f-string fields are shown as ``{expression}``.
"""
from __future__ import annotations

import ast
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive, directives

import fxlab  # noqa: E402

ROOT = Path(fxlab.__file__).resolve().parents[1]
PACKAGES = ("fxlab", "data_synth")


def _text(node):
    """Message template of a string expression, or None when it is not built from literals."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        out = []
        for v in node.values:
            if isinstance(v, ast.Constant):
                out.append(str(v.value))
            else:
                out.append("{" + ast.unparse(v.value) + "}")
        return "".join(out)
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Mod)):
        a, b = _text(node.left), _text(node.right)
        if isinstance(node.op, ast.Mod):
            return a
        return (a if a is not None else "{" + ast.unparse(node.left) + "}") + \
               (b if b is not None else "{" + ast.unparse(node.right) + "}")
    if isinstance(node, ast.Name):
        return "{" + node.id + "}"
    return None


def _trees(root, packages):
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            try:
                yield path, ast.parse(path.read_text(), filename=str(path))
            except (SyntaxError, UnicodeDecodeError):
                continue


def fxlab_error_classes(root=ROOT, packages=PACKAGES):
    """Names of :class:`fxlab.FxlabError` and every class derived from it in the packages."""
    bases = {}
    for _, tree in _trees(root, packages):
        for n in ast.walk(tree):
            if isinstance(n, ast.ClassDef):
                bases[n.name] = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in n.bases}
    known = {"FxlabError"}
    while True:
        more = {c for c, b in bases.items() if c not in known and b & known}
        if not more:
            return known
        known |= more


def collect(root=ROOT, packages=PACKAGES):
    """List of ``(error class, module, line, message template)`` for every raise in the packages."""
    classes = fxlab_error_classes(root, packages)
    found = []
    for path, tree in _trees(root, packages):
        mod = ".".join(path.relative_to(root).with_suffix("").parts)
        if mod.endswith(".__init__"):
            mod = mod[: -len(".__init__")]
        for n in ast.walk(tree):
            if not (isinstance(n, ast.Raise) and isinstance(n.exc, ast.Call)):
                continue
            f = n.exc.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if name not in classes:
                continue
            msg = _text(n.exc.args[0]) if n.exc.args else None
            found.append((name, mod, n.lineno, " ".join((msg or "(message built at run time)").split())))
    return found


class FxlabErrors(Directive):
    """``.. fxlab-errors:: [ClassName ...]`` -- bullet list per class (all classes if none given)."""

    optional_arguments = 20
    has_content = False
    option_spec = {"exclude": directives.unchanged}

    def run(self):
        wanted = set(self.arguments)
        excluded = set((self.options.get("exclude") or "").split())
        by_class = {}
        for cls, mod, line, msg in collect():
            if (wanted and cls not in wanted) or cls in excluded:
                continue
            by_class.setdefault(cls, []).append((mod, line, msg))
        out = []
        for cls in sorted(by_class):
            out.append(nodes.rubric(text=f"{cls} ({len(by_class[cls])} messages)"))
            lst = nodes.bullet_list()
            seen = set()
            for mod, line, msg in sorted(by_class[cls]):
                if (mod, msg) in seen:
                    continue
                seen.add((mod, msg))
                para = nodes.paragraph()
                para += nodes.literal(text=msg)
                para += nodes.Text("  ")
                para += nodes.emphasis(text=f"({mod}, line {line})")
                lst += nodes.list_item("", para)
            out.append(lst)
        return out


def setup(app):
    app.add_directive("fxlab-errors", FxlabErrors)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
