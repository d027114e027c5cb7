"""Course support for the notebooks: exercises with checks, and numbers the text quotes.

Exercises
    Each notebook from 01 to 07 has stub cells where the student writes a function (e.g. the
    projection Jacobian) and a ``check_<name>(my_function)`` call that tests it against fxlab's own
    code on seeded random inputs and says what is wrong (a wrong shape, a sign flip, which
    derivative is off, a forgotten term). Worked solutions: :mod:`fxlab.course.solutions`.

Turnable 3D in saved pages
    :func:`scene_html` embeds a mesh as a canvas and a few lines of JavaScript, so a view can
    be turned in the saved notebook and in the documentation gallery without a kernel.

Recorded numbers
    Where a notebook's text quotes a result ("the warm transfer takes under 2 s"), the code cell
    below it calls :func:`record` and the markdown carries a machine-readable claim
    ``<!-- claim: transfer_warm_s < 2 -->`` beside the sentence; the notebook tests check every
    claim against the recorded value, so text and numbers cannot drift apart.

Examples
--------
>>> import numpy as np
>>> from fxlab.course import check_focal_from_fov, solutions
>>> check_focal_from_fov(solutions.focal_from_fov).ok
[check] focal_from_fov: PASSED -- 4 random cases agree with fxlab
True
>>> r = check_focal_from_fov(lambda fov, w: w / 2 / np.tan(fov / 2), quiet=True)
>>> r.ok, r.message.split(" (")[0]
(False, 'case 1: the field of view is in degrees: convert it with np.radians before the tangent')
"""
from __future__ import annotations

import math
import re

from .checks import CheckResult, ExerciseFailed, compare_arrays
from .scene import scene_html
from .exercises import (EXERCISES, check, check_alpha_blend, check_backward_warp, check_bilinear_sample,
                        check_focal_from_fov, check_gauss_newton_step, check_masked_psnr, check_mirror_landmarks,
                        check_model_geometry, check_named_expression, check_nme, check_projection_jacobian,
                        check_relative_expression_error, check_sh_basis, check_sh_lighting, check_shading_ratio,
                        exercises_of)
from ..core.errors import InvalidInputError

#: values recorded by :func:`record` in this process, name -> float
RECORDS: dict = {}

_CLAIM = re.compile(r"<!--\s*claim:\s*([A-Za-z_][\w.]*)\s*(<=|>=|<|>|==|~)\s*([-+0-9.eE]+|[A-Za-z_][\w.]*)"
                    r"(?:\s*(?:\+-|±)\s*([0-9.eE]+)(%?))?\s*-->")


def record(name, value, unit=""):
    """Record a number the notebook's text quotes, and print it as ``[record] name = value unit``.

    Parameters
    ----------
    name : str, an identifier (letters, digits, ``_`` and ``.``).
    value : float.
    unit : str, printed after the value (for the reader only).

    Returns
    -------
    float, the value (so ``x = record("x", compute())`` reads naturally).
    """
    if not re.fullmatch(r"[A-Za-z_][\w.]*", str(name)):
        raise InvalidInputError(f"record name must be an identifier, got {name!r}")
    v = float(value)
    RECORDS[name] = v
    print(f"[record] {name} = {v:.6g}{(' ' + unit) if unit else ''}")
    return v


def parse_records(text):
    """The ``[record] name = value`` lines of a notebook's printed output, as a dict name -> float."""
    return {m.group(1): float(m.group(2)) for m in
            re.finditer(r"^\[record\] ([A-Za-z_][\w.]*) = ([-+0-9.eEinfa]+)", text, re.M)}


def parse_claims(markdown):
    """The ``<!-- claim: name op value [+- tol[%]] -->`` comments of a notebook's markdown.

    Returns
    -------
    list of ``(name, op, value, tol, text)``; ``op`` one of ``< <= > >= == ~`` (``~``: within
    ``tol``, absolute or in % of ``value``); ``value`` is a number, or the name of another record
    (a str) to compare two recorded values (then ``tol`` is absolute).
    """
    out = []
    for m in _CLAIM.finditer(markdown):
        name, op, val, tol, pct = m.groups()
        try:
            val = float(val)
        except ValueError:  # another record's name: an absolute tolerance only
            if pct:
                raise InvalidInputError(f"{m.group(0)}: a tolerance in % needs a number, not a record's name")
            out.append((name, op, val, 0.0 if tol is None else float(tol), m.group(0)))
            continue
        t = 0.0 if tol is None else float(tol) * (abs(val) / 100.0 if pct else 1.0)
        out.append((name, op, val, t, m.group(0)))
    return out


def claim_holds(op, value, target, tol=0.0):
    """Whether ``value op target`` holds (``~`` and ``==``: within ``tol``)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return False
    return {"<": value < target, "<=": value <= target, ">": value > target, ">=": value >= target,
            "==": abs(value - target) <= tol, "~": abs(value - target) <= tol}[op]


def check_claims(markdown, records):
    """Messages for the claims in ``markdown`` that the ``records`` contradict or lack (empty: all hold)."""
    bad = []
    for name, op, val, tol, text in parse_claims(markdown):
        if isinstance(val, str):
            if val not in records:
                bad.append(f"{text}: nothing recorded under {val!r}")
                continue
            val = records[val]
        if name not in records:
            bad.append(f"{text}: nothing recorded under {name!r}")
        elif not claim_holds(op, records[name], val, tol):
            bad.append(f"{text}: recorded {records[name]:.6g}")
    return bad


__all__ = ["CheckResult", "ExerciseFailed", "EXERCISES", "RECORDS", "check", "check_claims", "claim_holds",
           "compare_arrays", "exercises_of", "parse_claims", "parse_records", "record", "scene_html",
           "check_alpha_blend", "check_backward_warp", "check_bilinear_sample", "check_focal_from_fov",
           "check_gauss_newton_step", "check_masked_psnr", "check_mirror_landmarks", "check_model_geometry",
           "check_named_expression", "check_nme", "check_projection_jacobian", "check_relative_expression_error",
           "check_sh_basis", "check_sh_lighting", "check_shading_ratio"]
