"""The machinery of the course exercises: run a student's function on seeded random inputs, compare
it with fxlab's own answer, and say precisely what is wrong.

A check never raises in a notebook (unless asked to): it prints one line starting with
``[check] <name>: PASSED`` or ``[check] <name>: FAILED -- <what is wrong>`` and returns a
:class:`CheckResult`, which is truthy when the answer is right and renders as a coloured box in
Jupyter. Each exercise knows the typical wrong answers of its step (a flipped sign, a transposed
result, a forgotten term...); when a student's output matches one of them the message names it.
"""
from __future__ import annotations

import traceback
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..core.errors import FxlabError


class ExerciseFailed(FxlabError, AssertionError):
    """A student's function gave a wrong answer (raised by a check with ``raise_on_fail=True``)."""


@dataclass
class CheckResult:
    """The outcome of one check.

    Attributes
    ----------
    name : str, the exercise.
    ok : bool, every case agreed with fxlab's answer.
    message : str, what is wrong (or how many cases passed).
    cases : int, random cases tried.
    """

    name: str
    ok: bool
    message: str
    cases: int = 0

    def __bool__(self):
        return self.ok

    def line(self):
        """The one-line report the notebook prints (and the notebook tests read)."""
        return f"[check] {self.name}: {'PASSED' if self.ok else 'FAILED'} -- {self.message}"

    def _repr_html_(self):
        colour, word = ("#1b7d2a", "correct") if self.ok else ("#b3261e", "not yet")
        msg = self.message.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        return (f'<div style="border-left:4px solid {colour};padding:4px 8px;margin:4px 0">'
                f'<b style="color:{colour}">{self.name}: {word}</b><br>{msg}</div>')

    def __repr__(self):
        return self.line()


@dataclass
class Mistake:
    """A typical wrong answer: a function with the exercise's signature, and what to tell."""

    name: str
    fn: Callable
    message: str


@dataclass
class Exercise:
    """One exercise: fxlab's answer, seeded inputs, and the known mistakes."""

    name: str
    notebook: str
    signature: str
    reference: Callable            # fxlab's answer, same signature as the student's function
    cases: Callable                # rng -> list of argument tuples
    compare: Callable = None       # (got, want, args) -> None if equal else a message
    mistakes: list = field(default_factory=list)
    n_cases: int = 4


class _Wrong(Exception):
    pass


def _describe(x):
    if x is None:
        return "None"
    a = np.asarray(x)
    return f"an array of shape {a.shape}" if a.ndim else f"the number {a.item()!r}"


def _as_array(got, want, what="result"):
    """``got`` as a float array of ``want``'s shape, or raise :class:`_Wrong` saying why not."""
    if got is None:
        raise _Wrong(f"your function returned None: write its body (it must return {_describe(want)}, "
                     f"and `return` it)")
    try:
        g = np.asarray(got, dtype=np.float64)
    except (TypeError, ValueError):
        raise _Wrong(f"the {what} is not numeric: got {type(got).__name__}") from None
    w = np.asarray(want, dtype=np.float64)
    if g.shape != w.shape:
        hint = ""
        if g.ndim == w.ndim == 2 and g.shape == w.shape[::-1]:
            hint = " -- it looks transposed"
        elif g.size == w.size:
            hint = " -- the right number of values, arranged wrongly (check your reshape)"
        raise _Wrong(f"the {what} has shape {g.shape}, expected {w.shape}{hint}")
    if not np.all(np.isfinite(g)) and np.all(np.isfinite(w)):
        raise _Wrong(f"the {what} contains {int((~np.isfinite(g)).sum())} NaN/inf value(s)")
    return g, w


def _close(g, w, rtol, atol):
    return np.allclose(g, w, rtol=rtol, atol=atol)


def compare_arrays(got, want, *, labels=None, axis=-1, rtol=1e-6, atol=1e-8, what="result"):
    """None when ``got`` equals ``want`` (to the tolerance), else a message that says how it differs.

    Looks for a wrong shape, NaNs, a global sign flip, a constant factor, and which slices along
    ``axis`` (named by ``labels``) are wrong or sign-flipped.
    """
    try:
        g, w = _as_array(got, want, what)
    except _Wrong as e:
        return str(e)
    if _close(g, w, rtol, atol):
        return None
    scale = max(float(np.abs(w).max()), 1e-12)
    if _close(g, -w, rtol, atol):
        return f"the {what} has the opposite sign everywhere (a sign flip)"
    den = float(np.vdot(w, w))
    if den > 0:
        c = float(np.vdot(g, w) / den)
        if abs(c) > 1e-9 and _close(g, c * w, rtol, atol):
            return f"the {what} is off by a constant factor: yours = {c:.6g} x the right one"
    if g.ndim and g.shape[axis] > 1 and g.ndim >= 1:
        gm, wm = np.moveaxis(g, axis, 0), np.moveaxis(w, axis, 0)
        names = labels if labels is not None else [str(i) for i in range(gm.shape[0])]
        bad = [i for i in range(gm.shape[0]) if not _close(gm[i], wm[i], rtol, atol)]
        flipped = [i for i in bad if _close(gm[i], -wm[i], rtol, atol) and np.abs(wm[i]).max() > atol]
        if len(bad) < gm.shape[0]:
            parts = []
            if flipped:
                parts.append("sign-flipped in " + ", ".join(names[i] for i in flipped))
            other = [i for i in bad if i not in flipped]
            if other:
                parts.append("wrong in " + ", ".join(names[i] for i in other))
            return f"the {what} is right except: " + "; ".join(parts)
    k = np.unravel_index(int(np.argmax(np.abs(g - w))), g.shape)
    return (f"the {what} differs from fxlab's by up to {float(np.abs(g - w).max()):.3g} "
            f"(values up to {scale:.3g}); first at index {tuple(int(i) for i in k)}: yours {g[k]:.6g}, "
            f"expected {w[k]:.6g}")


def _call(fn, args):
    try:
        return fn(*[a.copy() if isinstance(a, np.ndarray) else a for a in args])
    except _Wrong:
        raise
    except NotImplementedError:
        raise _Wrong("not written yet (the function raises NotImplementedError)") from None
    except Exception as e:  # noqa: BLE001 -- a student's bug is reported, not re-raised
        tb = traceback.extract_tb(e.__traceback__)
        where = f" (line {tb[-1].lineno}: {tb[-1].line})" if tb and tb[-1].line else ""
        raise _Wrong(f"your function raised {type(e).__name__}: {e}{where}") from None


def _matches(ex, fn_out, args):
    """Name of the known mistake whose output equals the student's, or None."""
    for m in ex.mistakes:
        try:
            want = m.fn(*[a.copy() if isinstance(a, np.ndarray) else a for a in args])
            if (ex.compare or _default_compare)(fn_out, want, args) is None:
                return m
        except Exception:  # noqa: BLE001 -- a mistake that does not apply to this case
            continue
    return None


def _default_compare(got, want, args):
    return compare_arrays(got, want)


def run_check(ex: Exercise, fn, *, seed=0, quiet=False, raise_on_fail=False):
    """Check ``fn`` against exercise ``ex`` on seeded random inputs (see :class:`CheckResult`)."""
    rng = np.random.default_rng(seed)
    compare = ex.compare or _default_compare
    n = 0
    try:
        if not callable(fn):
            raise _Wrong(f"pass your function itself (got {type(fn).__name__}); e.g. check(my_function)")
        for args in ex.cases(rng)[: max(ex.n_cases, 1)]:
            n += 1
            want = ex.reference(*[a.copy() if isinstance(a, np.ndarray) else a for a in args])
            got = _call(fn, args)
            try:
                msg = compare(got, want, args)
            except _Wrong as e:
                msg = str(e)
            if msg is not None:
                m = _matches(ex, got, args)
                if m is not None:
                    msg = f"{m.message} ({msg})"
                raise _Wrong(f"case {n}: {msg}")
        res = CheckResult(ex.name, True, f"{n} random cases agree with fxlab", n)
    except _Wrong as e:
        res = CheckResult(ex.name, False, str(e), n)
    if not quiet:
        print(res.line())
    if raise_on_fail and not res.ok:
        raise ExerciseFailed(res.line())
    return res
