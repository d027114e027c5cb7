"""Read fxlab's plain-text maths in docstrings as literals: ``|alpha|^2`` is a norm, not reST.

fxlab's docstrings write norms and absolute values the way one types them, ``|alpha|^2``,
``|r|``, ``|L - L_0|``. In reStructuredText ``|name|`` is a *substitution reference*, and an
undefined one is an error that fails the ``-W`` build. This hook wraps such ``|...|`` spans
(outside inline literals, not in table or line-block lines) in double backquotes before autodoc
parses the docstring, so they show verbatim.
"""
from __future__ import annotations

import re

_SPAN = re.compile(r"(?<![\w|`\\])\|([^\s|`](?:[^|`\n]*?[^\s|`])?)\|([^\s.,;:!?)\]}'\"|`]*)")
_LITERAL = re.compile(r"(``.*?``)")


def escape_bars(line):
    """``line`` with every ``|x|`` outside inline literals turned into ````|x|````.

    >>> escape_bars("weight of |gamma|^2, and ``|kept|``")
    'weight of ``|gamma|^2``, and ``|kept|``'
    """
    s = line.lstrip()
    if s.startswith(("|", "+")):  # grid tables and line blocks
        return line
    parts = _LITERAL.split(line)
    for i in range(0, len(parts), 2):
        parts[i] = _SPAN.sub(lambda m: "``|" + m.group(1) + "|" + m.group(2) + "``", parts[i])
    return "".join(parts)


def escape_docstring(lines):
    """:func:`escape_bars` on every line except those of literal blocks (after ``::``)."""
    out, literal_indent, prev = [], None, ""
    for ln in lines:
        indent = len(ln) - len(ln.lstrip())
        if literal_indent is not None and ln.strip() and indent <= literal_indent:
            literal_indent = None
        if literal_indent is None and prev.rstrip().endswith("::") and ln.strip() and indent > len(prev) - len(prev.lstrip()):
            literal_indent = len(prev) - len(prev.lstrip())
        out.append(ln if literal_indent is not None else escape_bars(ln))
        if ln.strip():
            prev = ln
    return out


def _process(app, what, name, obj, options, lines):
    lines[:] = escape_docstring(lines)


def setup(app):
    app.connect("autodoc-process-docstring", _process)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
