"""The whole transfer, photos in, photo out: landmarks -> sparse fit -> colour fit -> transfer -> composite.

:func:`transfer_expression` runs every stage on both photos and times them (milliseconds, the
stage names of the seed's Table 1, :data:`fxlab.bench.report.STAGES`); :func:`transfer_fits`
does the last two stages for fits you already have (e.g. in a notebook with sliders: fit once,
transfer many times).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError, NoFaceError
from ..core.images import as_rgb_float, read_image
from .composite import composite
from .params import FaceParams, transfer_parameters
from .render import render_transfer

#: Stage keys and labels of the timing table (the seed's Table 1 plus the details).
STAGE_LABELS = {
    "landmarks": "Landmark detection",
    "camera": "Camera fit",
    "shape_expression": "Shape + expression fit",
    "colour": "Colour fit",
    "render_composite": "Rendering and compositing",
    "total": "Total",
}
#: The seed's seconds per stage (None: not reported).
SEED_SECONDS = {"landmarks": 17.2, "camera": 57.0, "shape_expression": 1.3, "colour": 132.0,
                "render_composite": None, "total": 526.0}
#: Longest image side (px) the fits run at; larger photos are fitted on a downscaled copy and
#: rendered and composited at full resolution.
FIT_MAX_SIDE = 1024
#: Longest side (px) of the copy searched for a face when the detector finds none at full size.
DETECT_MAX_SIDE = 512


@dataclass
class TransferResult:
    """Output of :func:`transfer_expression`.

    Attributes
    ----------
    image : (H, W, 3) float32 sRGB, the target photo with the source's expression (full size).
    face_mask : (H, W) bool, pixels the old or new face covers.
    blend_mask : (H, W) bool, the dilated face mask; every pixel outside it equals the target's.
    render : TransferRender (warp, shading ratio, filled pixels ...).
    params : FaceParams of the output face (target identity, camera, colour, lighting; new beta).
    fit_source, fit_target : FaceParams of the two photos (at their full resolution).
    raw_fits : dict ``{"source": [...], "target": [...]}`` the fitting stages' own results.
    landmarks_source, landmarks_target : (68, 2) px.
    timings_ms : dict stage -> ms: the keys of :data:`STAGE_LABELS` (sums over both photos for
        the fitting stages) plus details (``render``, ``composite``, ``photometric``, ``transfer``).
    settings : dict of the options used.
    """

    image: np.ndarray
    face_mask: np.ndarray
    blend_mask: np.ndarray
    render: object
    params: FaceParams
    fit_source: FaceParams
    fit_target: FaceParams
    landmarks_source: np.ndarray
    landmarks_target: np.ndarray
    timings_ms: dict = field(default_factory=dict)
    raw_fits: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    def timing_table(self):
        """The per-stage table (text) in the seed's format, with the seed's seconds beside."""
        return timing_table(self.timings_ms)


def timing_table(timings_ms):
    """Text table: stage, the seed's time (s), fxlab's time (ms), speed-up."""
    lines = [f"{'stage':28s} {'seed (s)':>9s} {'fxlab (ms)':>11s} {'speed-up':>9s}"]
    for k, label in STAGE_LABELS.items():
        v = timings_ms.get(k)
        s = SEED_SECONDS.get(k)
        su = f"{s * 1e3 / v:9.0f}x" if (s and v) else f"{'':>10s}"
        lines.append(f"{label:28s} {(f'{s:9.1f}' if s else '     n.a.'):>9s} "
                     f"{(f'{v:11.1f}' if v is not None else '       n.a.'):>11s} {su}")
    return "\n".join(lines)


def _load_image(x, what):
    if isinstance(x, (str, Path)):
        return read_image(x)
    try:
        return as_rgb_float(x)
    except InvalidInputError as e:
        raise InvalidInputError(f"{what}: {e}") from None


def _landmarks(image, given, what, progress_t):
    """(points (68, 2), weights (68,) or None, ms spent)."""
    from ..landmarks import LandmarkResult, detect_landmarks, read_landmarks
    t0 = time.perf_counter()
    if given is None:
        # the HOG detector misses faces much larger than it was trained on: on a large photo,
        # find the face box on a copy with a DETECT_MAX_SIDE longest side, then place the 68
        # points at full resolution inside that box
        H, W = image.shape[:2]
        s = min(1.0, DETECT_MAX_SIDE / max(H, W))
        try:
            try:
                res = detect_landmarks(image)
            except NoFaceError:
                if s == 1.0:
                    raise
                import cv2
                small = cv2.resize(image, (int(round(W * s)), int(round(H * s))), interpolation=cv2.INTER_AREA)
                box = detect_landmarks(small).box / s
                res = detect_landmarks(image, box=tuple(box))
        except NoFaceError as e:
            raise NoFaceError(f"{what} photo: {e}") from None
        return res.points, res.weights, (time.perf_counter() - t0) * 1e3
    if isinstance(given, (str, Path)):
        res = read_landmarks(given)
        return res.points, res.weights, (time.perf_counter() - t0) * 1e3
    if isinstance(given, LandmarkResult):
        return given.points, given.weights, 0.0
    pts = np.asarray(given, np.float64)
    if pts.shape != (68, 2) or not np.all(np.isfinite(pts)):
        raise InvalidInputError(f"{what} landmarks must be 68 finite (x, y) points, got shape {pts.shape}")
    return pts, None, 0.0


def fit_photo(model, image, landmarks, *, weights=None, dense=True, refine=False,
              fit_max_side=FIT_MAX_SIDE):
    """Fit one photo: sparse fit to the landmarks, then colour and lighting (and refinement).

    Parameters
    ----------
    model : MorphableModel
    image : (H, W, 3) float32 sRGB photo.
    landmarks : (68, 2) px in ``image``; weights : (68,) or None.
    dense : also solve albedo and SH lighting (default); False: sparse fit only (no lighting).
    refine : photometric (analysis-by-synthesis) refinement of the geometry after the colour fit.
    fit_max_side : the fits run on a copy downscaled to this longest side (px), the camera is
        scaled back to the full image.

    Returns
    -------
    params : FaceParams at the full resolution of ``image``.
    timings : dict ms with ``camera``, ``shape_expression``, ``colour`` (and ``photometric``).
    raw : list of the stages' result objects (SparseFit, colour/dense fit ...).
    """
    import cv2
    from ..fitting import fit_landmarks

    H, W = image.shape[:2]
    s = min(1.0, float(fit_max_side) / max(H, W)) if fit_max_side else 1.0
    img = image
    pts = np.asarray(landmarks, np.float64)
    if s < 1.0:
        img = cv2.resize(image, (int(round(W * s)), int(round(H * s))), interpolation=cv2.INTER_AREA)
        pts = (pts + 0.5) * s - 0.5
    h, w = img.shape[:2]
    timings = {}
    t0 = time.perf_counter()
    sp = fit_landmarks(model, pts, (w, h), weights=weights)
    tt = getattr(sp, "timings_ms", {}) or {}
    total_sparse = (time.perf_counter() - t0) * 1e3
    if "camera" in tt:
        timings["camera"] = tt.get("init", 0.0) + tt.get("camera", 0.0)
        timings["shape_expression"] = max(0.0, total_sparse - timings["camera"])
    else:
        timings["camera"], timings["shape_expression"] = 0.0, total_sparse
    raw = [sp]
    p = FaceParams.from_fit(sp, model)
    if dense:
        t1 = time.perf_counter()
        fd = _dense_fit(model, img, sp, pts, weights, refine, raw, timings)
        timings["colour"] = (time.perf_counter() - t1) * 1e3
        p = fd
    else:
        timings["colour"] = 0.0
    if s < 1.0:
        p = FaceParams(p.camera.scaled(1.0 / s), p.alpha, p.beta, p.gamma, p.sh_coeffs, p.albedo, p.meta)
        if (p.camera.width, p.camera.height) != (W, H):
            c = p.camera
            p.camera = type(c)(c.rvec, c.t, c.focal_px, c.cx, c.cy, W, H)
    return p, timings, raw


def _dense_fit(model, img, sparse, pts, weights, refine, raw, timings):
    """Colour + lighting (+ photometric refinement) with whatever dense fit fxlab has."""
    try:
        from ..fitting.dense import fit_dense
    except ImportError:
        fit_dense = None
    if fit_dense is not None:
        try:
            d = fit_dense(model, img, sparse, refine=refine, residual=False)
        except TypeError:  # an older signature
            d = fit_dense(model, img, sparse, refine=refine)
        raw.append(d)
        tt = getattr(d, "timings_ms", {}) or {}
        if refine and "refine" in tt:
            timings["photometric"] = float(tt["refine"])
        return FaceParams.from_fit(d, model)
    from ..fitting.colour import solve_colour
    V = model.geometry(sparse.alpha, sparse.beta)
    c = solve_colour(model, img, V, sparse.camera)
    raw.append(c)
    p = FaceParams(sparse.camera, np.asarray(sparse.alpha, float), np.asarray(sparse.beta, float),
                   np.asarray(c.gamma, float), np.asarray(c.sh_coeffs, float))
    if refine:
        from ..fitting.photometric import refine as photometric_refine
        t = time.perf_counter()
        r = photometric_refine(model, img, p.camera, p.alpha, p.beta, p.gamma, p.sh_coeffs,
                               landmarks=pts, landmark_weights=weights)
        timings["photometric"] = (time.perf_counter() - t) * 1e3
        raw.append(r)
        p = FaceParams.from_fit(r, model)
    return p


def transfer_fits(model, target_image, target_fit, source_fit, *, intensity=1.0, regions=None,
                  mode="replace", source_neutral=None, composite_method="pyramid", shading=True,
                  mouth_fill="model", source_image=None, outline=None, timings=None):
    """Transfer and composite for given fits (the last two stages of :func:`transfer_expression`).

    ``outline``: the target's (68, 2) landmarks, see :func:`fxlab.transfer.render.render_transfer`.

    Returns
    -------
    image (H, W, 3) float32, render (TransferRender), blend_mask (H, W) bool, params (FaceParams),
    timings (dict ms: ``transfer``, ``render``, ``composite``).
    """
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    params = transfer_parameters(model, target_fit, source_fit, intensity=intensity, regions=regions,
                                 mode=mode, source_neutral=source_neutral)
    t1 = time.perf_counter()
    rend = render_transfer(model, target_image, target_fit, params, shading=shading, mouth_fill=mouth_fill,
                           source_image=source_image, source_fit=source_fit, outline=outline)
    t2 = time.perf_counter()
    out, dil = composite(target_image, rend.image, rend.mask, method=composite_method)
    t3 = time.perf_counter()
    timings.update(transfer=(t1 - t0) * 1e3, render=(t2 - t1) * 1e3, composite=(t3 - t2) * 1e3)
    return out, rend, dil, params, timings


def transfer_expression(source_image, target_image, *, model=None, landmarks_source=None,
                        landmarks_target=None, intensity=1.0, regions=None, mode="replace",
                        source_neutral=None, refine=False, dense=True, composite_method="pyramid",
                        shading=True, mouth_fill="source", use_outline=True, fit_max_side=FIT_MAX_SIDE,
                        progress=None):
    """Put the source photo's facial expression on the face in the target photo.

    Parameters
    ----------
    source_image, target_image : path or (H, W[, C]) image (gray, RGBA, 8/16-bit are converted).
    model : MorphableModel (default :func:`fxlab.load_model`).
    landmarks_source, landmarks_target : None (detect with dlib), a landmark JSON / ``.pts`` path,
        a :class:`~fxlab.landmarks.LandmarkResult` or a (68, 2) array in pixels.
    intensity, regions, mode, source_neutral : see :func:`fxlab.transfer.transfer_parameters`.
    refine : photometric refinement of both fits (slower, tighter geometry).
    dense : colour and lighting fit (default True); False: sparse only, frontal lighting assumed
        for the shading change.
    composite_method : ``"pyramid"``, ``"poisson"`` or ``"alpha"`` (:func:`composite`).
    shading : apply the change of shading (default True).
    mouth_fill : ``"source"`` (default: a newly visible mouth interior comes from the source photo
        where it shows it, from the model elsewhere) or ``"model"`` (see
        :func:`fxlab.transfer.render.render_transfer`).
    use_outline : let the target's landmarks bound the face (default True; see ``outline`` of
        :func:`fxlab.transfer.render.render_transfer`). With *fitted* meshes it helps: on four
        data_synth Mitsuba pairs +0.1 to +2.3 dB over the changed region (the fitted outline is
        not the face's); with the *true* mesh (oracle) it costs 1.6 dB (outline changes beyond
        the landmark contour are lost).
    fit_max_side : longest side (px) the fits run at (output stays at full resolution).
    progress : callable ``progress(stage, ms)`` called after each stage (stage keys of
        :data:`STAGE_LABELS` plus ``"source"``/``"target"`` qualifiers in ``stage``).

    Returns
    -------
    TransferResult

    Raises
    ------
    ImageReadError, NoFaceError, InvalidInputError, LandmarkFileError

    Examples
    --------
    >>> res = transfer_expression("smile.jpg", "neutral.jpg")      # doctest: +SKIP
    >>> print(res.timing_table())                                  # doctest: +SKIP
    """
    t_start = time.perf_counter()
    if model is None:
        from ..model import load_model
        model = load_model()
    say = progress or (lambda stage, ms: None)
    src = _load_image(source_image, "source image")
    tgt = _load_image(target_image, "target image")
    T = {k: 0.0 for k in STAGE_LABELS}
    lms, fits, raws = {}, {}, {}
    for who, img, given in (("source", src, landmarks_source), ("target", tgt, landmarks_target)):
        pts, w, ms = _landmarks(img, given, who, None)
        T["landmarks"] += ms
        say(f"landmarks ({who})", ms)
        lms[who] = (pts, w)
    for who, img in (("source", src), ("target", tgt)):
        pts, w = lms[who]
        p, tt, raw = fit_photo(model, img, pts, weights=w, dense=dense, refine=refine,
                               fit_max_side=fit_max_side)
        for k in ("camera", "shape_expression", "colour"):
            T[k] += tt.get(k, 0.0)
            say(f"{k} ({who})", tt.get(k, 0.0))
        if "photometric" in tt:
            T["photometric"] = T.get("photometric", 0.0) + tt["photometric"]
        fits[who], raws[who] = p, raw
    out, rend, dil, params, tt = transfer_fits(
        model, tgt, fits["target"], fits["source"], intensity=intensity, regions=regions, mode=mode,
        source_neutral=source_neutral, composite_method=composite_method, shading=shading,
        mouth_fill=mouth_fill, source_image=src, outline=lms["target"][0] if use_outline else None)
    T.update(tt)
    T["render_composite"] = tt["transfer"] + tt["render"] + tt["composite"]
    say("render_composite", T["render_composite"])
    T["total"] = (time.perf_counter() - t_start) * 1e3
    settings = dict(intensity=float(intensity), regions=regions, mode=mode, refine=bool(refine),
                    dense=bool(dense), composite_method=composite_method, shading=bool(shading),
                    mouth_fill=mouth_fill, use_outline=bool(use_outline))
    return TransferResult(image=out, face_mask=rend.mask, blend_mask=dil, render=rend, params=params,
                          fit_source=fits["source"], fit_target=fits["target"],
                          landmarks_source=lms["source"][0], landmarks_target=lms["target"][0],
                          timings_ms=T, raw_fits=raws, settings=settings)
