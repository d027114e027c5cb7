"""Speed per stage of one transfer on a real photo pair: the seed's Table 1, measured.

:func:`benchmark_speed` runs :func:`fxlab.transfer.transfer_expression` (landmark detection on
both photos, sparse fit, colour fit, transfer, rendering and compositing) several times on the
same pair and keeps every run's stage timings in **seconds**, under the stage keys of
:data:`fxlab.bench.report.STAGES`. A first, untimed warm-up run compiles the numba kernels and
loads the landmark model, so that the timed runs measure the method, not the start-up; its
figures are kept apart (``"warmup"``). The fitting stages are summed over both photos, as a
transfer needs both. Report medians: the machine is shared and noisy.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..core.errors import InvalidInputError
from .report import STAGES
from ..model import load_model

#: Folder of the development photos beside the repository.
PHOTOS_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "photos"
#: Default real pair (source expression -> target person), file names in :data:`PHOTOS_DIR`.
DEFAULT_PAIR = ("deca_exp_6.jpg", "d3d_000055.jpg")


def default_pair(photos_dir=None):
    """Paths ``(source, target)`` of the default real photo pair.

    Raises
    ------
    InvalidInputError
        The photos are not there (give ``--source`` and ``--target``).
    """
    d = Path(photos_dir) if photos_dir is not None else PHOTOS_DIR
    paths = tuple(d / n for n in DEFAULT_PAIR)
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise InvalidInputError(f"default benchmark photos not found: {', '.join(missing)}; "
                                "pass --source PHOTO --target PHOTO")
    return paths


def time_pipeline(source, target, *, model=None, refine=False, **options):
    """One timed transfer: ``(seconds per stage, TransferResult)``.

    Parameters
    ----------
    source, target : photo paths or (H, W, 3) images.
    model : MorphableModel, optional (default :func:`fxlab.load_model`).
    refine : photometric refinement of both fits.
    **options : passed to :func:`fxlab.transfer.transfer_expression`.

    Returns
    -------
    timings : dict stage -> seconds with the keys of :data:`fxlab.bench.report.STAGES` (and the
        pipeline's detail keys such as ``render``, ``composite``, ``photometric``).
    result : fxlab.transfer.TransferResult
    """
    from ..transfer import transfer_expression
    res = transfer_expression(source, target, model=model, refine=refine, **options)
    return {k: float(v) / 1e3 for k, v in res.timings_ms.items()}, res


def benchmark_speed(source=None, target=None, *, runs=3, warmup=True, model=None, refine=False,
                    progress=True, **options):
    """Time the whole transfer ``runs`` times on one photo pair.

    Parameters
    ----------
    source, target : photo paths (default :func:`default_pair`).
    runs : int >= 1, timed runs (the report gives their median).
    warmup : do one untimed run first (numba compilation, model loading).
    model : MorphableModel, optional.
    refine : photometric refinement (slower).
    progress : tqdm progress bar over the runs.
    **options : passed to :func:`fxlab.transfer.transfer_expression`.

    Returns
    -------
    dict with ``runs`` (list of dict stage -> s), ``warmup`` (dict or None), ``cores``
    (``os.cpu_count()``), ``source``, ``target`` (str), ``result`` (the last TransferResult).
    """
    if int(runs) < 1:
        raise InvalidInputError(f"runs must be at least 1, got {runs}")
    if source is None or target is None:
        ds, dt = default_pair()
        source = ds if source is None else source
        target = dt if target is None else target
    if model is None:
        model = load_model()
    from tqdm.auto import tqdm
    first = None
    total = int(runs) + (1 if warmup else 0)
    bar = tqdm(total=total, desc="speed", unit="run", disable=not progress)
    try:
        if warmup:
            first, res = time_pipeline(source, target, model=model, refine=refine, **options)
            bar.update(1)
        timings = []
        for _ in range(int(runs)):
            t, res = time_pipeline(source, target, model=model, refine=refine, **options)
            timings.append(t)
            bar.update(1)
    finally:
        bar.close()
    return {"runs": timings, "warmup": first, "cores": os.cpu_count(), "source": str(source),
            "target": str(target), "result": res, "stages": list(STAGES)}
