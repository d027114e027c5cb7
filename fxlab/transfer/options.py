"""The transfer's options and their checks: expression groups, modes, compositing methods.

Plain Python without NumPy, so that a command's ``--help`` and its refused calls stay cheap;
:mod:`fxlab.transfer.params` and :mod:`fxlab.transfer.composite` use and re-export these names.
"""
from __future__ import annotations

import math

from ..core.errors import InvalidInputError

#: Expression modes of :func:`fxlab.transfer.params.transfer_beta`.
MODES = ("replace", "relative")
#: Compositing methods of :func:`fxlab.transfer.composite.composite` (its ``METHODS``).
COMPOSITE_METHODS = ("pyramid", "poisson", "alpha")
#: Where the output's mouth interior comes from.
MOUTH_FILLS = ("model", "source")

#: Expression groups and the blendshape-name prefixes (lower case) that belong to them.
REGION_PREFIXES = {
    "brows": ("brow",),
    "eyes": ("eye", "pupildilate"),
    "mouth": ("jaw", "mouth", "cheek", "nose"),
}
#: Other accepted spellings of the groups.
REGION_ALIASES = {"brow": "brows", "eye": "eyes", "jaw": "mouth", "mouth_jaw": "mouth", "mouth/jaw": "mouth"}
#: The ``--regions`` choices of every command (``fxlab transfer``, ``transfer-gallery``) and their help.
REGION_CHOICES = (*REGION_PREFIXES, "jaw")
REGION_HELP = ("transfer only these expression groups: brows, eyes, mouth (the jaw, mouth, cheek and nose "
               "blendshapes), jaw (same as mouth); default: all")


def normalise_regions(regions):
    """``None`` (all) or an iterable of group names -> sorted tuple of canonical names."""
    if regions is None:
        return tuple(sorted(REGION_PREFIXES))
    if isinstance(regions, str):
        regions = [r for r in regions.replace(",", " ").split() if r]
    out = set()
    for r in regions:
        key = REGION_ALIASES.get(str(r).lower(), str(r).lower())
        if key not in REGION_PREFIXES:
            raise InvalidInputError(f"unknown expression region {r!r}; choose from "
                                    f"{', '.join(REGION_PREFIXES)} (alias: jaw = mouth)")
        out.add(key)
    return tuple(sorted(out))


def check_options(*, intensity=1.0, regions=None, mode="replace", composite_method="pyramid",
                  mouth_fill="source"):
    """Refuse bad transfer options at the door (InvalidInputError naming the argument).

    Checks ``intensity`` (finite, >= 0), ``regions`` (names of :data:`REGION_PREFIXES` or
    aliases), ``mode``, ``composite_method`` (:data:`COMPOSITE_METHODS`) and
    ``mouth_fill`` without importing the fitting stack (the command line calls it first).
    """
    try:
        ok = math.isfinite(float(intensity)) and float(intensity) >= 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InvalidInputError(f"intensity must be a finite number >= 0, got {intensity!r}")
    if mode not in MODES:
        raise InvalidInputError(f"mode must be {' or '.join(map(repr, MODES))}, got {mode!r}")
    if composite_method not in COMPOSITE_METHODS:
        raise InvalidInputError(f"composite_method must be one of {', '.join(COMPOSITE_METHODS)}, got {composite_method!r}")
    if mouth_fill not in MOUTH_FILLS:
        raise InvalidInputError(f"mouth_fill must be {' or '.join(map(repr, MOUTH_FILLS))}, got {mouth_fill!r}")
    if regions is not None:
        normalise_regions(regions)  # raises on an unknown name
