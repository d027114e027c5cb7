"""Loading face models: ICT-FaceKit (fxlab's HDF5 layout), BFM 2017 (.h5) and BFM 2009 (.mat).

Every loader returns a :class:`~fxlab.model.MorphableModel` in millimetres with bases pre-scaled
to an N(0, 1) coefficient prior. A wrong, truncated or unrelated file raises
:class:`~fxlab.core.ModelFileError` naming the file and what is missing.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path
import json

import numpy as np

from ..core import cache as _disk
from ..core.errors import ModelFileError
from ..core.images import srgb_to_linear
from ..core.paths import REPO_ROOT  # noqa: F401  (the anchor of the default data folders)
from .morphable import MorphableModel, _fresh_meta

#: Environment variable naming a model file.
ENV_VAR = "FXLAB_MODEL"
#: The default model, relative to the repository root.
DEFAULT_MODEL = REPO_ROOT.parent / "shared" / "models" / "ict-facekit" / "ict_facekit_light.h5"

HOW_TO_GET = (
    "fxlab needs a 3D morphable face model. Either\n"
    "  * ICT-FaceKit (MIT): clone the public GitHub repository ICT-VGL/ICT-FaceKit and run\n"
    "      fxlab convert-ict PATH/TO/ICT-FaceKit ict_facekit_light.h5\n"
    "  * or BFM 2017 (Basel Face Model, free after registration at the University of Basel):\n"
    "      model2017-1_face12_nomouth.h5 (give 68 landmark vertex ids with landmarks=...)\n"
    f"then pass the file as load_model(path) / --model PATH, or set {ENV_VAR}=/path/to/file.")

#: The datasets an ICT-layout (fxlab) model file holds, in the order a wrong file is told about.
ICT_DATASETS = ("mesh/vertices", "identity/deltas", "expression/deltas")
_UNIT_SCALE = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "um": 1e-3, "micrometre": 1e-3}
_CACHE = {}

#: ICT regions drawn as transparent overlays in the original asset (excluded from rendering).
ICT_OVERLAY_REGIONS = ("eye_blend_left", "eye_blend_right", "eye_occlusion_left", "eye_occlusion_right",
                       "lacrimal_fluid_left", "lacrimal_fluid_right")


def resolve_model_path(path=None):
    """The model file to use: ``path``, else ``$FXLAB_MODEL``, else :data:`DEFAULT_MODEL` if it exists."""
    if path is not None:
        p = Path(path).expanduser()
        if p.is_dir():
            raise ModelFileError(f"model {p} is a folder, give the .h5 file (e.g. {p / DEFAULT_MODEL.name})")
        if not p.is_file():
            raise ModelFileError(f"model file not found: {p}\n{HOW_TO_GET}")
        return p
    env = os.environ.get(ENV_VAR)
    if env:
        p = Path(env).expanduser()
        if p.is_dir():
            raise ModelFileError(f"{ENV_VAR}={env} is a folder, give the .h5 file (e.g. {p / DEFAULT_MODEL.name})")
        if not p.is_file():
            raise ModelFileError(f"{ENV_VAR}={env} does not name a file.\n{HOW_TO_GET}")
        return p
    if DEFAULT_MODEL.is_file():
        return DEFAULT_MODEL
    raise ModelFileError(f"no face model given, {ENV_VAR} is not set and the default "
                         f"{DEFAULT_MODEL} does not exist.\n{HOW_TO_GET}")


def load_model(path=None, *, albedo="auto", landmarks=None, cache=True):
    """Load a morphable face model.

    The first load of a file decodes it (and builds the generic albedo basis, about 2 s for
    ICT-FaceKit) and stores the result in fxlab's cache folder (:mod:`fxlab.core.cache`:
    ``$FXLAB_CACHE``, default ``~/.cache/fxlab``), keyed by the SHA-256 of the file; later loads,
    in any process, memory-map it (tens of milliseconds; large arrays are read when first used).

    Parameters
    ----------
    path : str or Path, optional
        Model file. When omitted: ``$FXLAB_MODEL``, else the ICT-FaceKit Light file at
        ``../shared/models/ict-facekit/ict_facekit_light.h5`` beside the repository.
    albedo : ``"auto"`` | ``"generic"`` | ``None``
        ``"auto"`` keeps the model's own albedo PCA and adds the generic one
        (:func:`fxlab.model.albedo.generic_albedo`) where there is none; ``None`` adds nothing.
    landmarks : array (68,) of vertex ids, or path to a JSON/text file with them, optional
        For models whose file has no ``landmarks/ibug68`` (BFM).
    cache : bool
        Return the same object for the same file within a process (models are treated as
        read-only) and use the on-disk cache; False decodes the file afresh.

    Returns
    -------
    MorphableModel, in millimetres.

    Raises
    ------
    ModelFileError
        Missing, unreadable, unrecognised or invalid file (non-finite values, ids out of range);
        the message says how to get a model.

    Examples
    --------
    >>> import fxlab
    >>> m = fxlab.load_model()                     # doctest: +SKIP
    >>> m.n_vertices, m.n_identity, m.n_expression # doctest: +SKIP
    (26719, 100, 57)
    """
    if albedo not in ("auto", "generic", None):
        raise ModelFileError(f"albedo must be 'auto', 'generic' or None, got {albedo!r}")
    p = resolve_model_path(path)
    key = (str(p.resolve()), p.stat().st_mtime_ns, p.stat().st_size, albedo,
           None if landmarks is None else str(landmarks))
    if cache and key in _CACHE:
        return _CACHE[key]

    def build():
        model = _load_any(p, landmarks)
        validate_model(model, p)
        if albedo == "generic" or (albedo == "auto" and model.albedo_mean is None):
            model = with_generic_albedo(model)
        return model

    if cache and _disk_cacheable(landmarks):
        try:
            digest = _disk.file_digest(p)
        except OSError as e:
            raise ModelFileError(f"cannot read model file {p}: {e}") from None
        parts = [digest, f"loader{LOADER_VERSION}", str(albedo), _landmarks_key(landmarks)]
        ekey = hashlib.sha256("|".join(parts).encode()).hexdigest()[:32]
        built = []

        def compute():
            built.append(build())
            return model_to_arrays(built[0])

        arrays, info, hit = _disk.cached_arrays("models", ekey, compute)
        model = built[0] if built else model_from_arrays(arrays, info, source=str(p))
    else:
        model = build()
    if cache:
        _CACHE[key] = model
    return model


#: Bumped whenever what a loader produces changes, so that cached decoded models are rebuilt.
LOADER_VERSION = 1


def _disk_cacheable(landmarks):
    return landmarks is None or isinstance(landmarks, (str, os.PathLike, list, tuple, np.ndarray))


def _landmarks_key(landmarks):
    if landmarks is None:
        return "-"
    if isinstance(landmarks, (str, os.PathLike)):
        try:
            return _disk.file_digest(landmarks)
        except OSError:
            return "missing:" + str(landmarks)  # the loader reports it
    return hashlib.sha256(np.asarray(landmarks).astype(np.int64).tobytes()).hexdigest()


def model_to_arrays(model):
    """``(arrays, info)``: a MorphableModel as named arrays plus a JSON-able dict (for the cache).

    Inverse of :func:`model_from_arrays`; per-model transient caches (``meta`` keys starting with
    ``_``) are left out.
    """
    arrays, info = {}, {}
    for f in dataclasses.fields(model):
        v = getattr(model, f.name)
        if isinstance(v, np.ndarray):
            arrays[f.name] = v
        elif isinstance(v, dict) and f.name != "meta":
            info[f.name] = {"__dict__": list(v)}
            for k, a in v.items():
                arrays[f"{f.name}/{k}"] = np.asarray(a)
        elif f.name == "meta":
            meta = {}
            for k, a in _fresh_meta(v).items():
                if isinstance(a, np.ndarray):
                    arrays[f"meta/{k}"] = a
                else:
                    meta[k] = a
            info["meta"] = meta
        else:
            info[f.name] = v
    return arrays, info


def model_from_arrays(arrays, info, *, source=None):
    """The MorphableModel stored by :func:`model_to_arrays`."""
    kw = {}
    for f in dataclasses.fields(MorphableModel):
        if f.name in arrays:
            kw[f.name] = arrays[f.name]
        elif f.name == "meta":
            meta = dict(info.get("meta", {}))
            meta.update({k[5:]: a for k, a in arrays.items() if k.startswith("meta/")})
            kw["meta"] = meta
        elif isinstance(info.get(f.name), dict) and "__dict__" in info[f.name]:
            kw[f.name] = {k: arrays[f"{f.name}/{k}"] for k in info[f.name]["__dict__"]}
        elif f.name in info:
            kw[f.name] = info[f.name]
    if source is not None:
        kw["source"] = source
    return MorphableModel(**kw)


def validate_model(model, p):
    """Raise :class:`ModelFileError` unless the model's values are finite and its ids in range."""
    n, t = model.n_vertices, model.n_triangles
    for name in ("mean", "identity_basis", "expression_basis", "albedo_mean", "albedo_basis", "uv"):
        a = getattr(model, name)
        if a is not None and a.size and not np.all(np.isfinite(a)):
            bad = int(np.count_nonzero(~np.isfinite(a)))
            raise ModelFileError(f"{p}: {name} holds {bad} non-finite values (NaN or inf); the file is damaged")

    def ids_in(what, ids, hi):
        ids = np.asarray(ids)
        if ids.size and (ids.min() < 0 or ids.max() >= hi):
            raise ModelFileError(f"{p}: {what} ids out of range [0, {hi}) (min {ids.min()}, max {ids.max()})")

    ids_in("triangle vertex", model.triangles, n)
    if model.landmark_ids is not None:
        if np.asarray(model.landmark_ids).shape != (68,):
            raise ModelFileError(f"{p}: landmarks/ibug68 must hold 68 vertex ids, got shape "
                                 f"{np.asarray(model.landmark_ids).shape}")
        ids_in("landmark vertex", model.landmark_ids, n)
    for side, ids in model.contour_ids.items():
        ids_in(f"{side} jaw-contour vertex", ids, n)
    for name, ids in model.vertex_regions.items():
        ids_in(f"region {name!r} vertex", ids, n)
    for name, ids in model.triangle_regions.items():
        ids_in(f"region {name!r} triangle", ids, t)
    if model.uv is not None and model.triangle_uv is not None:
        ids_in("triangle uv", model.triangle_uv, len(model.uv))
    if model.triangle_material is not None:
        ids_in("triangle material", model.triangle_material, max(1, len(model.material_names)))
    for k in ("fitting_verts", "rigid_verts"):
        if k in model.meta:
            ids_in(k, model.meta[k], n)


def with_generic_albedo(model, **kwargs):
    """A copy of ``model`` with the generic Laplacian albedo model (see :mod:`fxlab.model.albedo`)."""
    from .albedo import colour_mixing, generic_albedo  # scipy.sparse and matplotlib: only when building

    mean, basis = generic_albedo(model, **kwargs)
    meta = dict(_fresh_meta(model.meta), albedo_colour_mixing=colour_mixing(kwargs.get("colour", "skin")))
    return model.copy_with(albedo_mean=mean, albedo_basis=basis, albedo_kind="generic", meta=meta)


def _load_any(p, landmarks):
    suffix = p.suffix.lower()
    if suffix == ".mat":
        return load_bfm2009(p, landmarks=landmarks)
    try:
        import h5py
        f = h5py.File(p, "r")
    except OSError as e:
        if suffix == ".mat" or _is_matlab5(p):
            return load_bfm2009(p, landmarks=landmarks)
        raise ModelFileError(f"{p} is not an HDF5 file ({' '.join(str(e).split())}), so not an fxlab model "
                             "file; give the .h5 that fxlab convert-ict writes") from None
    with f:
        if "mesh/vertices" in f and "identity/deltas" in f:
            return _read_ict(f, p)
        if "shape/model/mean" in f:
            return _read_bfm2017(f, p, landmarks)
        if "shapeMU" in f:  # MATLAB v7.3 (HDF5-based) BFM 2009 file
            return load_bfm2009(p, landmarks=landmarks)
        missing = next(n for n in ICT_DATASETS if n not in f)
        keys = ", ".join(sorted(f.keys())[:6]) or "nothing"
        raise ModelFileError(f"{p} is not an fxlab/ICT model file: it has no {missing} dataset (it holds {keys}); "
                             "give the .h5 that fxlab convert-ict writes (or a BFM 2017 file)")


def _is_matlab5(p):
    with open(p, "rb") as fh:
        return fh.read(10).startswith(b"MATLAB")


def _need(f, p, names, layout):
    missing = [n for n in names if n not in f]
    if missing:
        raise ModelFileError(f"{p} looks like a {layout} file but lacks {', '.join(missing)} "
                             "(truncated or a different version?)")


def _arr(f, p, name, dtype=None):
    try:
        a = f[name][()]
    except Exception as e:  # h5py raises OSError/KeyError/ValueError on truncated data
        raise ModelFileError(f"cannot read {name} from {p}: {e} (truncated file?)") from None
    return a if dtype is None else np.asarray(a, dtype=dtype)


def _strs(a):
    return [x.decode() if isinstance(x, bytes) else str(x) for x in np.asarray(a).reshape(-1)]


def split_polygons(polys):
    """(P, 4) polygons with -1 padding (quads and triangles) -> (triangles (T, 3), polygon id of each)."""
    polys = np.asarray(polys, np.int64)
    is_tri = polys[:, 3] < 0
    a = polys[:, [0, 1, 2]]
    b = polys[~is_tri][:, [0, 2, 3]]
    pid_a = np.arange(len(polys))
    pid_b = np.nonzero(~is_tri)[0]
    tris = np.concatenate([a, b])
    pid = np.concatenate([pid_a, pid_b])
    order = np.argsort(pid, kind="stable")  # both halves of a quad stay together, in polygon order
    return tris[order], pid[order]


def _read_ict(f, p):
    names = ["mesh/vertices", "mesh/polygons", "identity/deltas", "expression/deltas", "expression/names"]
    _need(f, p, names, "ICT-FaceKit")
    unit = f.attrs.get("units", "cm")
    unit = unit.decode() if isinstance(unit, bytes) else str(unit)
    if unit not in _UNIT_SCALE:
        raise ModelFileError(f"{p}: unknown units attribute {unit!r}")
    s = _UNIT_SCALE[unit]
    verts = _arr(f, p, "mesh/vertices", np.float32) * s
    n = verts.shape[0]
    idd = _arr(f, p, "identity/deltas", np.float32)
    exd = _arr(f, p, "expression/deltas", np.float32)
    if idd.ndim != 3 or idd.shape[1:] != (n, 3) or exd.ndim != 3 or exd.shape[1:] != (n, 3):
        raise ModelFileError(f"{p}: deltas must have shape (K, {n}, 3); got identity {idd.shape}, "
                             f"expression {exd.shape}")
    id_basis = np.ascontiguousarray((idd * s).reshape(idd.shape[0], -1).T)
    ex_basis = np.ascontiguousarray((exd * s).reshape(exd.shape[0], -1).T)
    del idd, exd
    tris, pid = split_polygons(_arr(f, p, "mesh/polygons"))
    if tris.min() < 0 or tris.max() >= n:
        raise ModelFileError(f"{p}: polygon vertex ids out of range [0, {n})")
    uv = tri_uv = mat = None
    mat_names = []
    if "mesh/uv" in f and "mesh/polygon_uv" in f:
        uv = _arr(f, p, "mesh/uv", np.float32)
        puv = _arr(f, p, "mesh/polygon_uv", np.int64)
        tri_uv, _ = split_polygons(puv)
        tri_uv = tri_uv.astype(np.int32)
    if "mesh/polygon_material" in f:
        mat = _arr(f, p, "mesh/polygon_material", np.int16)[pid]
        mat_names = _strs(_arr(f, p, "mesh/material_names"))
    vregions, tregions = {}, {}
    if "regions" in f:
        for name in f["regions"]:
            v0, v1, p0, p1 = (int(x) for x in _arr(f, p, f"regions/{name}"))
            vregions[name] = np.arange(v0, v1)
            tregions[name] = np.nonzero((pid >= p0) & (pid < p1))[0]
    lmk = _arr(f, p, "landmarks/ibug68", np.int64) if "landmarks/ibug68" in f else None
    contour = {}
    for side in ("left", "right"):
        for key in (f"landmarks/extended_jawline_{side}", f"landmarks/jawline_{side}"):
            if key in f:
                contour[side] = _arr(f, p, key, np.int64)
                break
    meta = {"overlay_regions": [r for r in ICT_OVERLAY_REGIONS if r in vregions], "file_units": unit}
    for k in ("vertex_sets/fitting_verts", "vertex_sets/rigid_verts"):
        if k in f:
            meta[k.split("/")[1]] = _arr(f, p, k, np.int64)
    if "expression/arkit_fitting_set" in f:
        meta["arkit_fitting_set"] = _strs(_arr(f, p, "expression/arkit_fitting_set"))
    name = f.attrs.get("name", "ICT-FaceKit")
    return MorphableModel(
        mean=np.ascontiguousarray(verts), identity_basis=id_basis, expression_basis=ex_basis,
        triangles=tris.astype(np.int32), expression_kind="blendshape",
        expression_names=_strs(_arr(f, p, "expression/names")), landmark_ids=lmk, contour_ids=contour,
        vertex_regions=vregions, triangle_regions=tregions, uv=uv, triangle_uv=tri_uv,
        triangle_material=mat, material_names=mat_names,
        name=name.decode() if isinstance(name, bytes) else str(name), source=str(p), meta=meta)


def _landmark_ids(landmarks, n, p):
    if landmarks is None:
        return None
    if isinstance(landmarks, (str, os.PathLike)):
        lp = Path(landmarks)
        try:
            if lp.suffix == ".json":
                d = json.loads(lp.read_text())
                ids = d["ibug68"] if isinstance(d, dict) else d
            else:
                ids = np.loadtxt(lp, dtype=np.int64)
        except Exception as e:
            raise ModelFileError(f"cannot read landmark vertex ids from {lp}: {e}") from None
    else:
        ids = landmarks
    ids = np.asarray(ids, np.int64).reshape(-1)
    if ids.shape != (68,) or ids.min() < 0 or ids.max() >= n:
        raise ModelFileError(f"landmark vertex ids for {p} must be 68 ids in [0, {n}), got shape {ids.shape}")
    return ids


def _pca_block(f, p, prefix, n, scale):
    mean = _arr(f, p, f"{prefix}/mean", np.float64).reshape(-1)
    basis = _arr(f, p, f"{prefix}/pcaBasis", np.float64)
    var = _arr(f, p, f"{prefix}/pcaVariance", np.float64).reshape(-1)
    if mean.shape[0] != 3 * n or basis.shape[0] != 3 * n or basis.shape[1] != var.shape[0]:
        raise ModelFileError(f"{p}: {prefix} has inconsistent shapes: mean {mean.shape}, basis "
                             f"{basis.shape}, variance {var.shape} for {n} points")
    if np.any(var < 0):
        raise ModelFileError(f"{p}: {prefix}/pcaVariance has negative values")
    return mean * scale, basis * np.sqrt(var)[None, :] * scale


def _read_bfm2017(f, p, landmarks):
    _need(f, p, ["shape/model/mean", "shape/model/pcaBasis", "shape/model/pcaVariance",
                 "shape/representer/points", "shape/representer/cells"], "BFM 2017")
    pts = _arr(f, p, "shape/representer/points", np.float64)
    if pts.ndim != 2 or 3 not in pts.shape:
        raise ModelFileError(f"{p}: shape/representer/points must be (3, N), got {pts.shape}")
    n = pts.shape[1] if pts.shape[0] == 3 else pts.shape[0]
    cells = _arr(f, p, "shape/representer/cells", np.int64)
    tris = cells.T if cells.shape[0] == 3 and cells.shape[1] != 3 else cells
    mean, id_basis = _pca_block(f, p, "shape/model", n, 1.0)  # BFM 2017 is in millimetres
    if "expression/model/mean" in f:
        emean, ex_basis = _pca_block(f, p, "expression/model", n, 1.0)
        mean = mean + emean
        names = [f"exp_pc{k:02d}" for k in range(ex_basis.shape[1])]
    else:
        ex_basis = np.zeros((3 * n, 0))
        names = []
    alb_mean = alb_basis = None
    kind = None
    if "color/model/mean" in f:
        cmean, cbasis = _pca_block(f, p, "color/model", n, 1.0)
        # BFM colours are sRGB-encoded in [0, 1]; fxlab's albedo is linear: linearise around the mean.
        cm = np.clip(cmean, 0, 1)
        alb_mean = srgb_to_linear(cm).reshape(n, 3)
        eps = 1e-4
        slope = (srgb_to_linear(np.clip(cm + eps, 0, 1)) - srgb_to_linear(np.clip(cm - eps, 0, 1))) / (2 * eps)
        alb_basis = cbasis * slope[:, None]
        kind = "pca"
    lmk = _landmark_ids(landmarks, n, p)
    if lmk is None and "landmarks/ibug68" in f:
        lmk = _landmark_ids(_arr(f, p, "landmarks/ibug68"), n, p)
    return MorphableModel(
        mean=mean.reshape(n, 3).astype(np.float32), identity_basis=id_basis.astype(np.float32),
        expression_basis=ex_basis.astype(np.float32), triangles=tris.astype(np.int32),
        expression_kind="pca", expression_names=names, landmark_ids=lmk,
        vertex_regions={"face": np.arange(n)}, triangle_regions={"face": np.arange(len(tris))},
        albedo_mean=None if alb_mean is None else alb_mean.astype(np.float32),
        albedo_basis=None if alb_basis is None else alb_basis.astype(np.float32), albedo_kind=kind,
        name="BFM 2017", source=str(p), meta={"file_units": "mm"})


def load_bfm2009(path, *, landmarks=None):
    """Load the Basel Face Model 2009 ``01_MorphableModel.mat`` (micrometres, colours 0..255, 1-based ``tl``).

    Shape = ``shapeMU + shapePC (alpha * shapeEV)`` (``shapeEV`` are standard deviations, as in
    the BFM's own ``coef2object``); no expressions.
    """
    p = Path(path)
    need = ["shapeMU", "shapePC", "shapeEV", "tl"]
    try:
        import scipy.io
        d = scipy.io.loadmat(p)
    except NotImplementedError:  # v7.3 MAT file = HDF5
        import h5py
        with h5py.File(p, "r") as f:
            d = {k: np.asarray(f[k]).T for k in f.keys() if isinstance(f[k], h5py.Dataset)}
    except Exception as e:
        raise ModelFileError(f"cannot read {p} as a MATLAB file ({e}); expected BFM 2009 "
                             "01_MorphableModel.mat") from None
    missing = [k for k in need if k not in d]
    if missing:
        raise ModelFileError(f"{p} is not a BFM 2009 model: it lacks {', '.join(missing)}")
    um = 1e-3  # micrometres -> mm
    mu = np.asarray(d["shapeMU"], np.float64).reshape(-1)
    n = mu.shape[0] // 3
    pc = np.asarray(d["shapePC"], np.float64)
    ev = np.asarray(d["shapeEV"], np.float64).reshape(-1)
    if mu.shape[0] != 3 * n or pc.shape != (3 * n, ev.shape[0]):
        raise ModelFileError(f"{p}: inconsistent shapes shapeMU {mu.shape}, shapePC {pc.shape}, shapeEV {ev.shape}")
    tl = np.asarray(d["tl"], np.int64)
    if tl.shape[1] != 3 and tl.shape[0] == 3:
        tl = tl.T
    tris = tl - 1
    if tris.min() < 0 or tris.max() >= n:
        raise ModelFileError(f"{p}: tl must hold 1-based vertex ids in [1, {n}]")
    alb_mean = alb_basis = kind = None
    if all(k in d for k in ("texMU", "texPC", "texEV")):
        tmu = np.asarray(d["texMU"], np.float64).reshape(-1) / 255.0
        tpc = np.asarray(d["texPC"], np.float64) * np.asarray(d["texEV"], np.float64).reshape(1, -1) / 255.0
        cm = np.clip(tmu, 0, 1)
        eps = 1e-4
        slope = (srgb_to_linear(np.clip(cm + eps, 0, 1)) - srgb_to_linear(np.clip(cm - eps, 0, 1))) / (2 * eps)
        alb_mean = srgb_to_linear(cm).reshape(n, 3).astype(np.float32)
        alb_basis = (tpc * slope[:, None]).astype(np.float32)
        kind = "pca"
    return MorphableModel(
        mean=(mu * um).reshape(n, 3).astype(np.float32), identity_basis=(pc * ev[None] * um).astype(np.float32),
        expression_basis=np.zeros((3 * n, 0), np.float32), triangles=tris.astype(np.int32),
        expression_kind="pca", expression_names=[], landmark_ids=_landmark_ids(landmarks, n, p),
        vertex_regions={"face": np.arange(n)}, triangle_regions={"face": np.arange(len(tris))},
        albedo_mean=alb_mean, albedo_basis=alb_basis, albedo_kind=kind, name="BFM 2009", source=str(p),
        meta={"file_units": "um"})
