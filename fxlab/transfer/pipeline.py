"""The whole transfer, photos in, photo out: landmarks -> sparse fit -> colour fit -> transfer -> composite.

:func:`transfer_expression` runs every stage on both photos and times them (milliseconds, the
stage names of the seed's Table 1, :data:`fxlab.bench.report.STAGES`); :func:`transfer_fits`
does the last two stages for fits you already have (e.g. in a notebook with sliders: fit once,
transfer many times).
"""
from __future__ import annotations

import inspect
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import cv2

from ..core.errors import FxlabError, InvalidInputError, NoFaceError
from ..core.images import as_rgb_float, read_image, write_image
from ..fitting import fit_landmarks
from ..fitting.dense import fit_dense
from ..fitting.expression_prior import landmark_fit_kwargs
from ..landmarks import LandmarkResult, find_face, read_landmarks
from ..model import MorphableModel, load_model
from .composite import composite
from .params import FaceParams, check_options, transfer_parameters
from . import formation
from .formation import render_transfer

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


#: Smallest photo side (px) a face is fitted in, and smallest ``fit_max_side``.
MIN_IMAGE_SIDE = 32
MIN_FIT_SIDE = 64


def check_model(model):
    """The model to use: ``None`` -> :func:`fxlab.load_model`, a path -> that file, a model as is.

    Raises
    ------
    InvalidInputError, ModelFileError
    """
    if model is None or isinstance(model, (str, Path)):
        return load_model(model)
    if isinstance(model, MorphableModel):
        return model
    raise InvalidInputError(f"model must be a MorphableModel or the path of a model file, "
                            f"got {type(model).__name__}")


def check_image(x, what):
    """A photo argument (path or array) as (H, W, 3) float32 sRGB, refused with a message naming ``what``."""
    if isinstance(x, (str, Path)):
        img = read_image(x)
    elif isinstance(x, np.ndarray) or (isinstance(x, (list, tuple)) and len(x)):
        img = as_rgb_float(x, what=what)
    else:
        raise InvalidInputError(f"{what} must be a file path or an image array (H, W[, C]), got "
                                f"{type(x).__name__}")
    H, W = img.shape[:2]
    if min(H, W) < MIN_IMAGE_SIDE:
        raise InvalidInputError(f"{what} is {W}x{H} pixels; fitting a face needs at least "
                                f"{MIN_IMAGE_SIDE}x{MIN_IMAGE_SIDE}")
    return img


def check_fit_max_side(fit_max_side):
    """``fit_max_side`` as int (or None: no downscaling)."""
    if fit_max_side is None:
        return None
    if isinstance(fit_max_side, bool) or not isinstance(fit_max_side, (int, np.integer, float)) \
            or not np.isfinite(fit_max_side) or int(fit_max_side) != fit_max_side:
        raise InvalidInputError(f"fit_max_side must be a whole number of pixels or None, got {fit_max_side!r}")
    if fit_max_side < MIN_FIT_SIDE:
        raise InvalidInputError(f"fit_max_side must be at least {MIN_FIT_SIDE} pixels (the face must stay "
                                f"large enough to fit), got {fit_max_side}")
    return int(fit_max_side)


def check_landmarks(given, what, image_size):
    """A landmarks argument -> ``(points (68, 2), weights (68,) or None, LandmarkResult or None)``,
    or None when they are to be detected.

    ``given``: None, a landmark file path (checked against ``image_size`` (W, H) when the file
    stores one), a :class:`~fxlab.landmarks.LandmarkResult` or an array-like (68, 2) of pixels.
    """
    if given is None:
        return None
    if isinstance(given, (str, Path)):
        res = read_landmarks(given, image_size=image_size, image_name=f"the {what} photo", scheme="ibug68")
        return res.points, res.weights, res
    if isinstance(given, LandmarkResult):
        given.check_image_size(image_size, name=f"the {what} photo")
        if given.scheme != "ibug68":  # keep the 478-point result: prepare_photo fits all of them
            r68 = given.to_ibug68()
            return r68.points, r68.weights, given
        return given.points, given.weights, given
    if isinstance(given, (dict, str, bytes)):
        raise InvalidInputError(f"landmarks_{what} must be a landmark file path, a LandmarkResult or a "
                                f"(68, 2) array of pixels, got a {type(given).__name__}")
    try:
        pts = np.asarray(given, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"landmarks_{what} must be 68 numeric (x, y) points in pixels") from None
    if pts.shape != (68, 2) or not np.all(np.isfinite(pts)):
        raise InvalidInputError(f"landmarks_{what} must be 68 finite (x, y) points in pixels, got shape {pts.shape}")
    return pts, None, None


def detect_photo(image, what, face_index):
    """The transfer's face detection and selection on one photo (:func:`fxlab.landmarks.find_face`:
    MediaPipe, dlib where MediaPipe finds no face, and a downscaled search for very large faces).

    Parameters
    ----------
    image : (H, W, 3) float32 sRGB photo.
    what : str, the photo's role in messages (``"source"``, ``"target"``, ``"photo"``).
    face_index : int or None, the face to take (None: the largest).

    Returns
    -------
    ``(points (68, 2) px, weights (68,) or None, LandmarkResult)``: with MediaPipe's files the
    result is the 478-point one (its ``to_ibug68()`` gives the 68 points returned).
    """
    try:
        res = find_face(image, face_index=face_index, scheme="native")
    except NoFaceError as e:
        raise NoFaceError(f"{what} photo: {e.finding}", e.advice) from None
    r68 = res.to_ibug68()
    return r68.points, r68.weights, res


def fit_photo(model, image, landmarks, *, weights=None, dense=True, refine=False,
              fit_max_side=FIT_MAX_SIDE):
    """Fit one photo: sparse fit to the landmarks, then colour and lighting (and refinement).

    Parameters
    ----------
    model : MorphableModel, or the path of a model file.
    image : path or (H, W[, C]) image (see :func:`fxlab.core.images.as_rgb_float`).
    landmarks : (68, 2) px in ``image``, a landmark file or a LandmarkResult; weights : (68,) or None.
    dense : also solve albedo and SH lighting (default); False: sparse fit only (no lighting).
    refine : photometric (analysis-by-synthesis) refinement of the geometry after the colour fit.
    fit_max_side : int >= 64 or None
        The fits run on a copy downscaled to this longest side (px), the camera is scaled back to
        the full image; None fits at full size.

    Returns
    -------
    params : FaceParams at the full resolution of ``image``.
    timings : dict ms with ``camera``, ``shape_expression``, ``colour`` (and ``photometric``).
    raw : list of the stages' result objects (SparseFit, DenseFit).

    Raises
    ------
    InvalidInputError (naming the argument), ModelFileError, LandmarkFileError
    """
    model = check_model(model)
    image = check_image(image, "image")
    fit_max_side = check_fit_max_side(fit_max_side)
    H, W = image.shape[:2]
    got = check_landmarks(landmarks, "image", (W, H))
    if got is None:
        raise InvalidInputError("landmarks are required by fit_photo (transfer_expression detects them)")
    pts, w_file, _ = got
    if weights is None:
        weights = w_file
    elif np.shape(weights) != (68,) or not np.all(np.isfinite(np.asarray(weights, float))):
        raise InvalidInputError(f"weights must be 68 finite numbers, got shape {np.shape(weights)}")
    return _fit_photo(model, image, pts, weights, dense, refine, fit_max_side)


def _fit_photo(model, image, landmarks, weights, dense, refine, fit_max_side, sparse_kw=None):
    H, W = image.shape[:2]
    s = min(1.0, float(fit_max_side) / max(H, W)) if fit_max_side else 1.0
    img = image
    # sparse_kw: more fit_landmarks arguments; its "landmarks" (N, 2) px and "weights" replace the
    # 68 points for the fit (another scheme, e.g. MediaPipe's 478 with their correspondence)
    sparse_kw = dict(sparse_kw or {})
    if "landmarks" in sparse_kw:
        landmarks, weights = sparse_kw.pop("landmarks"), sparse_kw.pop("weights", None)
    pts = np.asarray(landmarks, np.float64)
    if s < 1.0:
        img = cv2.resize(image, (int(round(W * s)), int(round(H * s))), interpolation=cv2.INTER_AREA)
        pts = (pts + 0.5) * s - 0.5
        if "landmark_sigma" in sparse_kw:  # a noise level in the photo's pixels shrinks with it
            sparse_kw["landmark_sigma"] = float(sparse_kw["landmark_sigma"]) * s
    h, w = img.shape[:2]
    timings = {}
    t0 = time.perf_counter()
    sp = fit_landmarks(model, pts, (w, h), weights=weights, **sparse_kw)
    tt = sp.timings_ms or {}
    total_sparse = (time.perf_counter() - t0) * 1e3
    timings["camera"] = tt.get("init", 0.0) + tt.get("camera", 0.0)
    timings["shape_expression"] = max(0.0, total_sparse - timings["camera"])
    raw = [sp]
    p = FaceParams.from_fit(sp, model)
    timings["colour"] = 0.0
    if dense:
        t1 = time.perf_counter()
        d = fit_dense(model, img, sp, refine=refine, residual=False)
        raw.append(d)
        timings["colour"] = (time.perf_counter() - t1) * 1e3
        if refine and "refine" in (d.timings_ms or {}):
            timings["photometric"] = float(d.timings_ms["refine"])
        p = FaceParams.from_fit(d, model)
        # the fitted mesh (model frame, so valid at any image scale) the colour fit computed: the
        # render of a transfer onto this photo takes it (fxlab.transfer.formation.render_transfer)
        p.meta["mesh"] = d.mesh
    if s < 1.0:
        c = p.camera.scaled(1.0 / s)
        if (c.width, c.height) != (W, H):
            c = type(c)(c.rvec, c.t, c.focal_px, c.cx, c.cy, W, H)
        p = FaceParams(c, p.alpha, p.beta, p.gamma, p.sh_coeffs, p.albedo, p.meta)
    return p, timings, raw


def transfer_fits(model, target_image, target_fit, source_fit, *, intensity=1.0, regions=None,
                  mode="replace", source_neutral=None, composite_method="pyramid", shading=True,
                  mouth_fill="model", source_image=None, outline=None, timings=None):
    """Transfer and composite for given fits (the last two stages of :func:`transfer_expression`).

    Parameters
    ----------
    model : MorphableModel or a model file path.
    target_image : path or (H, W[, C]) image, the photo ``target_fit`` belongs to.
    target_fit, source_fit : FaceParams (or a fit result with camera, alpha, beta ...).
    intensity, regions, mode, source_neutral : see :func:`fxlab.transfer.transfer_parameters`.
    composite_method, shading : see :func:`transfer_expression`.
    mouth_fill : ``"model"`` (default here, as no source photo is needed) or ``"source"`` (needs
        ``source_image``); :func:`transfer_expression` defaults to ``"source"``.
    source_image : the source photo (path or image), for ``mouth_fill="source"``.
    outline : the target's (68, 2) landmarks, see :func:`fxlab.transfer.formation.render_transfer`.
    timings : dict to fill, optional.

    Returns
    -------
    image (H, W, 3) float32, render (TransferRender), blend_mask (H, W) bool, params (FaceParams),
    timings (dict ms: ``transfer``, ``render``, ``composite``).

    Raises
    ------
    InvalidInputError naming the argument.
    """
    model = check_model(model)
    target_image = check_image(target_image, "target_image")
    if source_image is not None:
        source_image = check_image(source_image, "source_image")
    elif mouth_fill == "source":
        raise InvalidInputError("mouth_fill='source' needs source_image (the source photo)")
    check_options(intensity=intensity, regions=regions, mode=mode, composite_method=composite_method,
                  mouth_fill=mouth_fill)
    for name, f in (("target_fit", target_fit), ("source_fit", source_fit)):
        if not all(hasattr(f, a) for a in ("camera", "alpha", "beta")):
            raise InvalidInputError(f"{name} must be a FaceParams or a fit result (camera, alpha, beta), "
                                    f"got {type(f).__name__}")
    if outline is not None:
        outline = check_landmarks(outline, "target", None)[0]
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


@dataclass
class PhotoFit:
    """One photo, its landmarks and its fit (what :func:`prepare_photo` returns).

    Attributes
    ----------
    image : (H, W, 3) float32 sRGB.
    landmarks : (68, 2) px; weights : (68,) or None.
    detection : LandmarkResult or None (landmarks given as an array).
    params : FaceParams at the photo's resolution.
    timings_ms : dict with ``landmarks``, ``camera``, ``shape_expression``, ``colour`` (ms).
    raw : list of the fitting stages' results.
    """

    image: np.ndarray
    landmarks: np.ndarray
    weights: object
    detection: object
    params: FaceParams
    timings_ms: dict
    raw: list

    @property
    def n_faces(self):
        """Faces found in the photo (1 for given landmarks)."""
        return 1 if self.detection is None else int(self.detection.n_faces)


def load_photo(image, landmarks=None, *, what="target"):
    """Read and check a photo and its landmark argument, before any fitting (and before the model).

    Returns
    -------
    image (H, W, 3) float32, landmarks: None (to be detected) or ``(points, weights, LandmarkResult)``.
    """
    img = check_image(image, f"{what} image")
    if what == "target":  # before its landmarks and fit, not after them
        formation.check_target_size(img.shape[1], img.shape[0])
    return img, check_landmarks(landmarks, what, (img.shape[1], img.shape[0]))


def prepare_photo(model, image, landmarks=None, *, what="target", face_index=None, dense=True, refine=False,
                  fit_max_side=FIT_MAX_SIDE, sparse_kw=None):
    """Landmarks (given or detected) and the fit of one photo; ``image`` and ``landmarks`` as
    returned by :func:`load_photo`. ``face_index``: which detected face (default: the largest)."""
    t0 = time.perf_counter()
    if landmarks is None:
        pts, w, res = detect_photo(image, what, face_index)
    else:
        pts, w, res = landmarks
    t_lm = (time.perf_counter() - t0) * 1e3
    if sparse_kw is None and res is not None and res.scheme == "mediapipe478":
        # the default: MediaPipe's 478 points at their calibrated places and its blendshape scores
        # as the expression prior (the best combination in fxlab.bench.fidelity)
        sparse_kw = landmark_fit_kwargs(model, res.points, scores=res.blendshapes)
    params, tt, raw = _fit_photo(model, image, pts, w, dense, refine, fit_max_side, sparse_kw)
    tt["landmarks"] = t_lm
    return PhotoFit(image, np.asarray(pts, np.float64), w, res, params, tt, raw)


def transfer_photos(model, source, target, *, intensity=1.0, regions=None, mode="replace",
                    source_neutral=None, composite_method="pyramid", shading=True, mouth_fill="source",
                    use_outline=True, t_start=None):
    """The transfer between two prepared photos (:class:`PhotoFit`) -> :class:`TransferResult`."""
    t_start = time.perf_counter() if t_start is None else t_start
    T = {k: 0.0 for k in STAGE_LABELS}
    for ph in (source, target):
        for k in ("landmarks", "camera", "shape_expression", "colour"):
            T[k] += ph.timings_ms.get(k, 0.0)
        if "photometric" in ph.timings_ms:
            T["photometric"] = T.get("photometric", 0.0) + ph.timings_ms["photometric"]
    out, rend, dil, params, tt = transfer_fits(
        model, target.image, target.params, source.params, intensity=intensity, regions=regions, mode=mode,
        source_neutral=source_neutral, composite_method=composite_method, shading=shading,
        mouth_fill=mouth_fill, source_image=source.image, outline=target.landmarks if use_outline else None)
    T.update(tt)
    T["render_composite"] = tt["transfer"] + tt["render"] + tt["composite"]
    T["total"] = (time.perf_counter() - t_start) * 1e3
    settings = dict(intensity=float(intensity), regions=regions, mode=mode, composite_method=composite_method,
                    shading=bool(shading), mouth_fill=mouth_fill, use_outline=bool(use_outline),
                    n_faces_source=source.n_faces, n_faces_target=target.n_faces)
    return TransferResult(image=out, face_mask=rend.mask, blend_mask=dil, render=rend, params=params,
                          fit_source=source.params, fit_target=target.params,
                          landmarks_source=source.landmarks, landmarks_target=target.landmarks,
                          timings_ms=T, raw_fits={"source": source.raw, "target": target.raw},
                          settings=settings)


def transfer_expression(source_image, target_image, *, model=None, landmarks_source=None,
                        landmarks_target=None, intensity=1.0, regions=None, mode="replace",
                        source_neutral=None, refine=False, dense=True, composite_method="pyramid",
                        shading=True, mouth_fill="source", use_outline=True, fit_max_side=FIT_MAX_SIDE,
                        source_face=None, target_face=None, progress=None):
    """Put the source photo's facial expression on the face in the target photo.

    Every argument is checked before any work (landmark files before the model is loaded); a bad
    one raises :class:`~fxlab.core.InvalidInputError` (or the file's error) naming it.

    Parameters
    ----------
    source_image, target_image : path or (H, W[, C]) image
        Gray, RGB or RGBA; floats in [0, 1], uint8, or any integer type read by its values
        (0..255 as 8-bit, 0..65535 as 16-bit; see :func:`fxlab.core.images.as_rgb_float`).
        At least 32 x 32 pixels.
    model : MorphableModel, a model file path, or None (:func:`fxlab.load_model`'s default).
    landmarks_source, landmarks_target : None (detect them), a landmark JSON / ``.pts`` path (its
        stored ``image_size`` must match the photo), a :class:`~fxlab.landmarks.LandmarkResult`
        or a (68, 2) array in pixels.
    intensity, regions, mode, source_neutral : see :func:`fxlab.transfer.transfer_parameters`.
    refine : photometric refinement of both fits (slower, tighter geometry).
    dense : colour and lighting fit (default True); False: sparse only, frontal lighting assumed
        for the shading change.
    composite_method : ``"pyramid"``, ``"poisson"`` or ``"alpha"`` (:func:`composite`).
    shading : apply the change of shading (default True).
    mouth_fill : ``"source"`` (default: a newly visible mouth interior comes from the source photo
        where it shows it, from the model elsewhere) or ``"model"`` (see
        :func:`fxlab.transfer.formation.render_transfer`).
    use_outline : let the target's landmarks bound the face (default True; see ``outline`` of
        :func:`fxlab.transfer.formation.render_transfer`). With *fitted* meshes it helps: on four
        data_synth Mitsuba pairs +0.1 to +2.3 dB over the changed region (the fitted outline is
        not the face's); with the *true* mesh (oracle) it costs 1.6 dB (outline changes beyond
        the landmark contour are lost).
    fit_max_side : int >= 64 or None
        Longest side (px) the fits run at (output stays at full resolution); None: full size.
    source_face, target_face : int or None
        Which detected face of each photo (faces numbered by decreasing size; default the
        largest). ``result.settings`` records how many faces each photo held.
    progress : callable ``progress(stage, ms)`` called after each stage (stage keys of
        :data:`STAGE_LABELS` plus ``"source"``/``"target"`` qualifiers in ``stage``).

    Returns
    -------
    TransferResult

    Raises
    ------
    ImageReadError, NoFaceError, InvalidInputError, LandmarkFileError, ModelFileError

    Examples
    --------
    >>> res = transfer_expression("smile.jpg", "neutral.jpg")      # doctest: +SKIP
    >>> print(res.timing_table())                                  # doctest: +SKIP
    """
    t_start = time.perf_counter()
    check_options(intensity=intensity, regions=regions, mode=mode, composite_method=composite_method,
                  mouth_fill=mouth_fill)
    fit_max_side = check_fit_max_side(fit_max_side)
    for name, k in (("source_face", source_face), ("target_face", target_face)):
        if k is not None and (isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0):
            raise InvalidInputError(f"{name} must be a face number >= 0 or None, got {k!r}")
    src, lm_src = load_photo(source_image, landmarks_source, what="source")
    tgt, lm_tgt = load_photo(target_image, landmarks_target, what="target")
    model = check_model(model)
    say = progress or (lambda stage, ms: None)
    photos = {}
    for who, img, lm, face in (("source", src, lm_src, source_face), ("target", tgt, lm_tgt, target_face)):
        ph = prepare_photo(model, img, lm, what=who, face_index=face, dense=dense, refine=refine,
                           fit_max_side=fit_max_side)
        for k in ("landmarks", "camera", "shape_expression", "colour"):
            say(f"{k} ({who})", ph.timings_ms.get(k, 0.0))
        photos[who] = ph
    res = transfer_photos(model, photos["source"], photos["target"], intensity=intensity, regions=regions,
                          mode=mode, source_neutral=source_neutral, composite_method=composite_method,
                          shading=shading, mouth_fill=mouth_fill, use_outline=use_outline, t_start=t_start)
    res.settings.update(refine=bool(refine), dense=bool(dense))
    say("render_composite", res.timings_ms["render_composite"])
    return res


def in_target_mode(image, target):
    """The output in the target's colour mode: one channel when the target photo is gray.

    ``read_image`` repeats a gray file into three equal channels, so equal channels mean a gray target;
    the transfer gives such a target a gray interior, and the mean of the channels loses nothing.

    Parameters
    ----------
    image : (H, W, 3) float32 sRGB, the transfer's output.
    target : (H, W, 3) the target photo.

    Returns
    -------
    (H, W) float32 for a gray target, else ``image`` itself.
    """
    t = np.asarray(target)
    if t.ndim == 3 and np.array_equal(t[..., 0], t[..., 1]) and np.array_equal(t[..., 0], t[..., 2]):
        return np.asarray(image, np.float32).mean(axis=2)
    return image


#: The options a :class:`BatchWorker` takes (the keyword arguments of :func:`transfer_expression` it passes on).
BATCH_OPTIONS = ("intensity", "regions", "mode", "refine", "dense", "composite_method", "mouth_fill", "use_outline")


def default_options():
    """:class:`BatchWorker`'s ``options`` at :func:`transfer_expression`'s defaults (a plain ``fxlab transfer``)."""
    params = inspect.signature(transfer_expression).parameters
    return {k: params[k].default for k in BATCH_OPTIONS}


class BatchWorker:
    """Many transfers in one process: the model loaded once, each photo fitted once.

    What ``fxlab transfer SRC TGT... -o DIR`` and ``--pairs`` run in each of their processes. A
    photo's fit does not depend on its role (source or target), only on the face chosen in it, so
    a photo is fitted once whichever role it plays first; the ``keep`` most recently used fits are
    kept, the least recently used is dropped first.

    Parameters
    ----------
    model : MorphableModel, a model file path or None (the default model).
    options : dict
        ``intensity``, ``regions``, ``mode``, ``refine``, ``dense``, ``composite_method``,
        ``mouth_fill``, ``use_outline`` (:data:`BATCH_OPTIONS`; see :func:`transfer_expression` and
        :func:`default_options`).
    faces : dict ``{"source": int or None, "target": int or None}``, which face of each photo.
    keep : int, fits kept.
    no_face_advice : str, optional, what a "no face found" error advises instead of the Python
        API's words (:meth:`fxlab.core.errors.NoFaceError.with_advice`; a command's options).
    """

    def __init__(self, model, options, faces=None, keep=16, no_face_advice=None):
        self.no_face_advice = no_face_advice
        self.model = check_model(model)
        self.opts = dict(options)
        self.faces = dict(faces or {"source": None, "target": None})
        self.keep = int(keep)
        self.fits = {}

    def photo(self, path, who):
        """The :class:`PhotoFit` of the photo file ``path`` in the role ``who`` (``"source"``/``"target"``)."""
        key = (str(Path(path).resolve()), self.faces[who])
        if key not in self.fits:
            img, lm = load_photo(path, None, what=who)
            self.fits[key] = prepare_photo(self.model, img, lm, what=who, face_index=self.faces[who],
                                           dense=self.opts["dense"], refine=self.opts["refine"])
            while len(self.fits) > self.keep:
                self.fits.pop(next(iter(self.fits)))
        else:
            self.fits[key] = self.fits.pop(key)  # most recently used last: the oldest is dropped first
        fit = self.fits[key]
        if who == "target":  # fitted first as a source: the target's own check still applies
            formation.check_target_size(fit.image.shape[1], fit.image.shape[0])
        return fit

    def run(self, k, source, target, out):
        """Transfer one pair and write the output image; errors are returned, not raised.

        Returns
        -------
        tuple ``(k, error message or None, note, wall s, process id, CPU s)``: ``note`` says which
        face of a target with several was used; CPU is this process's (all its threads).
        """
        t0, c0 = time.perf_counter(), time.process_time()
        note = ""
        try:
            s, t = self.photo(source, "source"), self.photo(target, "target")
            res = transfer_photos(self.model, s, t, **{a: v for a, v in self.opts.items()
                                                       if a not in ("refine", "dense")})
            write_image(out, in_target_mode(res.image, t.image))
            if t.n_faces > 1:
                note = f"target holds {t.n_faces} faces, used face {t.detection.face_index}"
            err = None
        except NoFaceError as e:
            err = str(e.with_advice(self.no_face_advice))
        except FxlabError as e:
            err = str(e)
        except Exception as e:  # noqa: BLE001 -- a bug must not stop the batch either: reported with its type
            err = f"{type(e).__name__}: {e}"
        return k, err, note, time.perf_counter() - t0, os.getpid(), time.process_time() - c0
