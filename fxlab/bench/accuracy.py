"""Accuracy on synthetic faces with ground truth: one pure function per sample, mapped over a set.

:func:`evaluate_sample` is the unit of work of the benchmark. It is a **pure function** of
``(item, settings)``: ``item`` is the path of one sample's ground-truth file in a ``data_synth``
dataset (``ROOT/gt/face_0003.json`` for a face, ``ROOT/gt/pair_0001_transfer.json`` for a
transfer pair) and ``settings`` a dict of plain values (:data:`DEFAULT_SETTINGS`); it reads
everything it needs from disk and returns a dict of plain numbers. Nothing depends on the calling
process, so :func:`fxlab.bench.parallel.map_samples` can run it in a process pool or on a Dask
cluster unchanged (:func:`evaluate_set` does exactly that).

Metrics (keys of :data:`fxlab.bench.report.METRICS`; lower is better):

face samples
    ``landmark_nme`` (% of the outer-eye-corner distance, dlib detector vs the true 68 points),
    ``fit_landmark_px`` (sparse fit's reprojection RMSE), ``vertex_rmse_mm`` (face region, after a
    rigid alignment), ``expression_mae`` (blendshape weights), ``identity_rmse`` (identity
    coefficients, prior standard deviations), ``rotation_err_deg``, ``fov_err_deg``,
    ``photometric_rmse`` (render of the fit vs the photo over the skin, sRGB),
    ``albedo_rmse`` (linear RGB over the face vertices);
pair samples
    ``transfer_rmse`` (the transferred photo vs the true render of the target wearing the
    source's expression, sRGB RMSE over the face), with ``transfer_rmse_unchanged`` (the same for
    the untouched target photo: the error of doing nothing) for scale.

Every result also carries ``item``, ``id``, ``kind`` (``"face"`` / ``"pair"``), ``yaw_deg``,
``pitch_deg`` (true pose), ``expression`` and ``time_ms`` (stage timings of the fits).
"""
from __future__ import annotations

import functools
import math
import time
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError, NoFaceError
from ..model import load_model
from ..landmarks import detect_landmarks
from ..metrics import coefficient_errors, geometry_error, nme, pose_error_deg
from .parallel import map_samples

#: Settings of :func:`evaluate_sample` (all plain values, so they pickle and travel to workers).
DEFAULT_SETTINGS = {
    "model": None,          # model file (None: fxlab's default / $FXLAB_MODEL)
    "landmarks": "truth",   # fit to the true landmarks ("truth") or to the detector's ("detect")
    "detect": True,         # run the landmark detector and report its error
    "dense": True,          # colour + lighting fit
    "refine": False,        # photometric refinement
    "photometric": True,    # render the fit and compare it with the photo
    "fit_max_side": 1024,   # longest side the fits run at (px)
}


def _settings(settings):
    s = dict(DEFAULT_SETTINGS)
    if settings:
        unknown = set(settings) - set(DEFAULT_SETTINGS)
        if unknown:
            raise InvalidInputError(f"unknown accuracy settings {sorted(unknown)}; known: {sorted(DEFAULT_SETTINGS)}")
        s.update(settings)
    if s["landmarks"] not in ("truth", "detect"):
        raise InvalidInputError(f"settings['landmarks'] must be 'truth' or 'detect', got {s['landmarks']!r}")
    return s


@functools.lru_cache(maxsize=8)
def _dataset_cached(root, stamp):
    from ..data import load_dataset
    return load_dataset(root)


def _dataset(root):
    """The dataset at ``root``, opened once per process (again if its manifest changes)."""
    try:
        st = (Path(root) / "manifest.json").stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None  # load_dataset raises the DatasetError that explains it
    return _dataset_cached(str(root), stamp)


_dataset.cache_clear = _dataset_cached.cache_clear


def _model(path):
    return load_model(path)  # cached per file by load_model


def split_item(item):
    """``ROOT/gt/ID.json`` (or ``ROOT/images/ID.png``) -> ``(ROOT, ID)``.

    Raises
    ------
    InvalidInputError
        The path is not inside a dataset's ``gt/`` or ``images/`` folder.
    """
    p = Path(item)
    if p.parent.name not in ("gt", "images", "landmarks"):
        raise InvalidInputError(f"{item} is not a sample of a data_synth dataset: expected ROOT/gt/ID.json")
    return str(p.parent.parent), p.stem


def list_samples(root, *, kind="all", limit=None):
    """The items of a dataset for :func:`evaluate_sample`: paths of ground-truth files, in order.

    Parameters
    ----------
    root : dataset folder (``python -m data_synth generate --out ROOT``).
    kind : ``"faces"``, ``"pairs"`` (one item per transfer pair) or ``"all"`` (faces, then pairs).
    limit : int, optional, at most this many faces and this many pairs.

    Returns
    -------
    list of str
    """
    if kind not in ("faces", "pairs", "all"):
        raise InvalidInputError(f"kind must be 'faces', 'pairs' or 'all', got {kind!r}")
    ds = _dataset(str(Path(root)))
    items = []
    if kind in ("faces", "all"):
        faces = ds.faces()[:limit] if limit is not None else ds.faces()
        items += [str(ds.root / "gt" / f"{s.id}.json") for s in faces]
    if kind in ("pairs", "all"):
        pairs = ds.pairs[:limit] if limit is not None else ds.pairs
        items += [str(ds.root / "gt" / f"{p.transfer.id}.json") for p in pairs]
    return items


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _rmse(a, b, mask):
    d = (np.asarray(a, np.float64) - np.asarray(b, np.float64))[np.asarray(mask, bool)]
    return float(np.sqrt(np.mean(d * d))) if d.size else None


def _fit(model, image, landmarks, s):
    from ..transfer.pipeline import fit_photo
    return fit_photo(model, image, landmarks, dense=s["dense"], refine=s["refine"],
                     fit_max_side=s["fit_max_side"])


def _detect(image):
    try:
        return detect_landmarks(image).points
    except NoFaceError:
        return None


def _evaluate_face(sample, model, s, out):
    image = sample.image
    truth = sample.landmarks
    detected = None
    if s["detect"] or s["landmarks"] == "detect":
        t0 = time.perf_counter()
        detected = _detect(image)
        out["time_ms"]["landmarks"] = (time.perf_counter() - t0) * 1e3
        out["detected"] = detected is not None
        if detected is not None:
            out["landmark_nme"] = 100.0 * nme(detected, truth)
    lm = detected if (s["landmarks"] == "detect" and detected is not None) else truth
    params, timings, raw = _fit(model, image, lm, s)
    out["time_ms"].update({k: float(v) for k, v in timings.items()})
    out["fit_landmark_px"] = _finite(raw[0].rmse_px)
    V_fit = model.geometry(params.alpha, params.beta)
    V_true = sample.geometry(model)
    out["vertex_rmse_mm"] = geometry_error(model, V_fit, V_true, region="face", align="rigid")["rmse"]
    if len(params.beta) == len(sample.beta) and len(params.alpha) == len(sample.alpha_id):
        ce = coefficient_errors(params.alpha, sample.alpha_id, params.beta, sample.beta)
        out["expression_mae"], out["identity_rmse"] = ce["beta_mae"], ce["alpha_rmse"]
    out["rotation_err_deg"] = pose_error_deg(params.camera.R, sample.camera.R)
    out["fov_err_deg"] = abs(float(params.camera.fov_deg) - float(sample.camera.fov_deg))
    if params.gamma is not None and model.albedo_mean is not None and len(params.gamma) == len(sample.gamma):
        ids = model.region_vertices("face") if "face" in model.vertex_regions else np.arange(model.n_vertices)
        a, b = model.albedo(params.gamma)[ids], model.albedo(sample.gamma)[ids]
        out["albedo_rmse"] = float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)))
    if s["photometric"] and s["dense"]:
        from ..transfer.synthetic import render_face
        rendered, _ = render_face(model, params, background=image)
        out["photometric_rmse"] = _rmse(rendered, image, sample.skin_mask)
    return out


def _evaluate_pair(pair, model, s, out):
    from ..transfer.pipeline import transfer_fits
    fits = []
    for who in (pair.source, pair.target):
        params, timings, _ = _fit(model, who.image, who.landmarks, s)
        for k, v in timings.items():
            out["time_ms"][k] = out["time_ms"].get(k, 0.0) + float(v)
        fits.append(params)
    t0 = time.perf_counter()
    image, _, _, _, _ = transfer_fits(model, pair.target.image, fits[1], fits[0], source_image=pair.source.image)
    out["time_ms"]["render_composite"] = (time.perf_counter() - t0) * 1e3
    mask = pair.transfer.face_mask | pair.target.face_mask
    out["transfer_rmse"] = _rmse(image, pair.transfer.image, mask)
    out["transfer_rmse_unchanged"] = _rmse(pair.target.image, pair.transfer.image, mask)
    return out


def evaluate_sample(item, settings=None):
    """Fit (and for a pair, transfer) one synthetic sample and compare with its ground truth.

    Parameters
    ----------
    item : str or Path
        ``ROOT/gt/ID.json`` of a ``data_synth`` dataset: a face (``face_0003``) or a transfer
        pair's truth render (``pair_0001_transfer``, which names its source and target faces).
    settings : dict, optional
        Overrides of :data:`DEFAULT_SETTINGS`.

    Returns
    -------
    dict of plain values: the metrics of the module docstring (floats; a metric is ``None`` or
    absent when it does not apply), ``item``, ``id``, ``kind``, ``yaw_deg``, ``pitch_deg``,
    ``expression``, ``time_ms`` (dict stage -> ms, the fit's timings) and ``wall_ms``.

    Raises
    ------
    InvalidInputError
        ``item`` is not a sample path, or unknown settings.
    fxlab.data.synthetic.DatasetError
        The dataset or one of the sample's files is missing.
    """
    s = _settings(settings)
    root, sid = split_item(item)
    ds = _dataset(root)
    model = _model(s["model"])
    t0 = time.perf_counter()
    sample = ds[sid]
    out = {"item": str(item), "id": sid, "time_ms": {}}
    pair = next((p for p in ds.pairs if p.transfer.id == sid), None)
    if pair is not None:
        pose = pair.target.camera.pose_angles()
        out.update(kind="pair", source=pair.source.id, target=pair.target.id,
                   expression=pair.source.expression)
        _evaluate_pair(pair, model, s, out)
    else:
        pose = sample.camera.pose_angles()
        out.update(kind="face", expression=sample.expression)
        _evaluate_face(sample, model, s, out)
    out["yaw_deg"], out["pitch_deg"] = float(pose[0]), float(pose[1])
    out["wall_ms"] = (time.perf_counter() - t0) * 1e3
    return {k: (_finite(v) if isinstance(v, (float, np.floating)) else v) for k, v in out.items()}


def evaluate_set(root, settings=None, *, kind="all", limit=None, scheduler="process", jobs=None,
                 client=None, address=None, progress=True):
    """:func:`evaluate_sample` over a dataset with :func:`fxlab.bench.parallel.map_samples`.

    Parameters
    ----------
    root : dataset folder.
    settings : dict, optional, see :data:`DEFAULT_SETTINGS`.
    kind, limit : which samples (see :func:`list_samples`).
    scheduler, jobs, client, address, progress : see :func:`fxlab.bench.parallel.map_samples`.

    Returns
    -------
    list of dict, one per sample, in dataset order (failed samples: ``{"item", "error"}``).
    """
    s = _settings(settings)
    items = list_samples(root, kind=kind, limit=limit)
    return map_samples(evaluate_sample, items, s, scheduler=scheduler, jobs=jobs, client=client,
                       address=address, progress=progress, desc="accuracy")
