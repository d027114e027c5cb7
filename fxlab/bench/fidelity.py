"""Expression fidelity: does the source's expression arrive in the output?

Two measurements, one with ground truth and one without:

* :func:`evaluate_synthetic` - ``data_synth`` Mitsuba renders (realistic mode) with known
  geometry: each :data:`METHODS` entry fits the detector's landmarks (and scores), and the fit is
  compared with the truth: the **expression relative error** (RMS over the face region of the
  fitted minus the true expression displacement ``E_exp beta``, relative to the true
  displacement's RMS: :func:`fxlab.metrics.expression_displacement_error`) and the **face vertex
  error** (RMS over the face region after a similarity alignment, mm, as in
  ``tests/test_dense_mitsuba.py``).
* :func:`evaluate_photos` - real photos, every ordered pair of distinct people (dlib identity
  distance >= :data:`SAME_PERSON`) whose expressions clearly differ: the transfer's output is
  measured with MediaPipe's blendshape scores (gaze left out) and with an independent detector's
  geometry (dlib's 68 points: mouth opening and width, eye opening, brow height, each over the
  inter-ocular distance, :func:`expression_features`). **Expression moved** is
  ``1 - |out - src| / |tgt - src|`` in either space (1: the source's expression arrived, 0: the
  output looks like the target); the **identity distance** of output to target is dlib's
  face-recognition distance (:func:`fxlab.transfer.quality.identity_distance`); the background
  outside the blend mask must be the target's, bit for bit.

:func:`synthetic_table` and :func:`photo_table` print the tables; ``tests/test_expression_fidelity.py``
asserts the floors and holds a slow benchmark that prints both.

**Which face is measured.** :func:`prepare_photos` selects and fits each photo's face as the
default transfer path does (:func:`fxlab.transfer.pipeline.prepare_photo`: its detector, its
largest face); dlib's points and the identity embedding are taken on that face (the detected face
nearest it; none farther than its eye distance counts), and the output is read where the target's
transferred face is (dlib's shape predictor in the target's own dlib box, MediaPipe's face nearest
the target's). On a photo with two people, a second face never stands in for the transferred one,
even where dlib's detector misses the transferred face in the output.

**Where the expression is lost** (:func:`intended_points`, ``moved_intended_delta``,
:func:`feature_slopes`): beside the output's measured geometry, each pair has the geometry the
transfer asks for, the model's 68 points (at their calibrated dlib places) of the target's camera
and identity with the source's fitted expression. The per-feature share of the source-target gap
that arrives separates the fit (does the fitted beta carry the source's expression?) from the
render (does the output show the geometry asked for?). The gap also holds the two people's
differences at rest, which no transfer should carry, so 1.0 is not reachable for eyes and brows.
:func:`fit_detector_slopes` splits the fit's share further, per photo: how MediaPipe's points
follow dlib's, how the fit's points follow MediaPipe's (the points it was fitted to), and which
part of the fit's feature its expression carries and which its face at rest.

**Where the synthetic error comes from** (:func:`evaluate_oracles`): the same fit with parts of
it given their true values (the camera, the identity, both, or one group of expression weights),
so that the error each part leaves is measured rather than guessed.

The **pooled** relative error (:func:`summarize`) is the whole set's error relative to its
expressions; the per-face mean is dominated by near-neutral faces (``data_synth``'s ``neutral``
preset has only small random weights: a true displacement of 0.2-0.6 mm RMS, so a fitted error
of 0.3-1.2 mm reads as 1.2-2.4).

Measured figures (held-out renders, the 208 photo pairs, synthetic pairs) and what was tried
to lower the error are in ``docs/benchmark.md`` ("Expression fidelity"); the test floors are in
``tests/test_expression_fidelity.py``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.errors import NoFaceError
from ..fitting import expression_prior as EP
from ..fitting import fit_landmarks
from ..fitting.sparse import fit_shape
from ..metrics.geometry import expression_displacement_error, geometry_error
from ..metrics.image import psnr
from ..core.images import read_image, to_uint8
from ..landmarks import detect_landmarks
from ..landmarks.mediapipe_backend import get_landmarker
from ..model.correspondence import load_correspondence
from ..transfer.params import REGION_PREFIXES, region_of_blendshape
from ..transfer.quality import embedding_distance, face_embedding
from ..landmarks.scheme import default_point_weights, mediapipe_to_ibug68
from .batch import shared_photos

#: The fits compared. ``dlib68``: dlib's 68 points at the model's landmark vertices (fxlab's
#: fit before MediaPipe); ``dlib68-calibrated``: the same points at their calibrated places;
#: ``mp68``: the 68 iBUG points taken from MediaPipe's 478
#: (:func:`fxlab.landmarks.scheme.mediapipe_to_ibug68`) at the model's landmark vertices; ``mp478``: MediaPipe's 478 points with their correspondence; ``mp478+prior``: plus the
#: blendshape scores as the expression prior.
METHODS = ("dlib68", "dlib68-calibrated", "mp68", "mp478", "mp478+prior")
#: The best combination measured (the default transfer path uses it).
DEFAULT_METHOD = "mp478+prior"
#: dlib face-recognition distance below which two faces are the same person (dlib's rule).
SAME_PERSON = 0.6
#: Least L2 distance between the source's and the target's (non-gaze) blendshape scores for a
#: pair to count as having clearly different expressions.
MIN_SCORE_GAP = 0.3
#: Least distance of the geometric features (over the inter-ocular distance) for the geometric
#: moved score of a pair (smaller gaps make the ratio noise).
MIN_GEOMETRY_GAP = 0.04

#: The shared photos, in their one order (re-exported from :mod:`fxlab.bench.batch` for the
#: tests and notebooks that read them through this module).
photo_paths = shared_photos


@dataclass
class Detection:
    """Both detectors' results on one face (None where a detector found no face).

    Attributes
    ----------
    dlib68 : (68, 2) px or None; mp478 : (478, 3) px or None; scores : (52,) or None.
    dlib_box : (4,) px, the face box dlib's shape predictor ran in (x0, y0, x1, y1 edges), or None.
    """

    dlib68: np.ndarray = None
    mp478: np.ndarray = None
    scores: np.ndarray = None
    dlib_box: np.ndarray = None


def face_centre(points):
    """``(centre (2,) px, eye distance px)``: the midpoint of the outer eye corners of 68 iBUG
    (36, 45) or 478 MediaPipe (33, 263) points and their distance."""
    p = np.asarray(points, np.float64)[:, :2]
    a, b = (36, 45) if len(p) == 68 else (33, 263)
    return 0.5 * (p[a] + p[b]), float(np.linalg.norm(p[b] - p[a]))


def _nearest(candidates, points_of, near):
    """The candidate whose face centre is nearest the face at ``near`` (points, 68 or 478), or None
    when even the nearest lies farther than that face's eye distance (another face)."""
    if not candidates:
        return None
    c, iod = face_centre(near)
    best = min(candidates, key=lambda x: np.linalg.norm(face_centre(points_of(x))[0] - c))
    return best if np.linalg.norm(face_centre(points_of(best))[0] - c) <= iod else None


def detect_dlib(image, near=None, box=None):
    """dlib's 68 points on one face: ``(points (68, 2) px, box (4,) px)`` or ``(None, None)``.

    Parameters
    ----------
    image : (H, W, 3) float32 sRGB.
    near : (68 or 478, 2+) px or None: the face to measure is the detected face nearest these
        points (none: when no detected face lies within their eye distance); None: the largest.
    box : (4,) px or None: run dlib's shape predictor in this box instead of its detector (the
        same face box on a photo and on a transfer's output of it).
    """
    try:
        if box is not None:
            r = detect_landmarks(image, backend="dlib", box=tuple(np.asarray(box, float)))
            return r.points, np.asarray(r.box, np.float64)
        r = detect_landmarks(image, backend="dlib")
        if near is not None:
            cands = [r] + [detect_landmarks(image, backend="dlib", face_index=k) for k in range(1, r.n_faces)]
            r = _nearest(cands, lambda c: c.points, near)
            if r is None:
                return None, None
        return r.points, np.asarray(r.box, np.float64)
    except NoFaceError:
        return None, None


def detect(image, near=None, dlib_box=None):
    """dlib's 68 points and MediaPipe's 478 points and scores of one face in an image.

    Parameters
    ----------
    image : (H, W, 3) float32 sRGB.
    near : (68 or 478, 2+) px or None: the face to measure is each detector's face nearest these
        points (a face farther than their eye distance does not count); None: dlib's largest face
        and MediaPipe's face nearest to it (or MediaPipe's largest).
    dlib_box : (4,) px or None: dlib's shape predictor runs in this box (see :func:`detect_dlib`).

    Returns
    -------
    Detection
    """
    d = Detection()
    d.dlib68, d.dlib_box = detect_dlib(image, near=near, box=dlib_box)
    faces = get_landmarker()(to_uint8(image))
    ref = near if near is not None else d.dlib68
    if ref is not None:
        f = _nearest(faces, lambda f: f["points"], ref)
    else:
        f = max(faces, key=lambda f: (f["box"][2] - f["box"][0]) * (f["box"][3] - f["box"][1])) if faces else None
    if f is not None:
        d.mp478, d.scores = f["points"], f["blendshapes"]
    return d


def method_kwargs(model, method, det):
    """``fit_landmarks`` arguments (``landmarks`` and ``weights`` included) of a method, or None
    when its detector found no face."""
    if method.startswith("dlib68"):
        if det.dlib68 is None:
            return None
        if method == "dlib68":
            return {"landmarks": det.dlib68, "weights": default_point_weights()}
        return EP.landmark_fit_kwargs(model, det.dlib68, scheme="ibug68")
    if det.mp478 is None:
        return None
    if method == "mp68":
        return {"landmarks": mediapipe_to_ibug68(det.mp478[:, :2]), "weights": default_point_weights()}
    if method == "mp478":
        return EP.landmark_fit_kwargs(model, det.mp478, prior_weight=0.0)
    if method == "mp478+prior":
        return EP.landmark_fit_kwargs(model, det.mp478, scores=det.scores)
    raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")


def fit_method(model, method, det, image_size, **overrides):
    """The sparse fit of one method (or None when its detector found no face)."""
    kw = method_kwargs(model, method, det)
    if kw is None:
        return None
    kw.update(overrides)
    pts = kw.pop("landmarks")
    return fit_landmarks(model, pts, image_size, **kw)


def evaluate_synthetic(model, dataset, methods=METHODS, *, detections=None, refine=False, fits=None):
    """Fit every render with every method and compare with the truth.

    Parameters
    ----------
    model : MorphableModel (the one the renders were made with).
    dataset : a ``data_synth`` dataset (:func:`fxlab.data.load_dataset`).
    methods : names from :data:`METHODS`.
    detections : dict id -> Detection (default: run :func:`detect` on each render).
    refine : also run the dense fit with photometric refinement after each sparse fit (rows with
        method ``"<method>+refine"``).
    fits : dict or None; where given, filled with ``method -> {id: SparseFit}``, the sparse fits
        (e.g. for :func:`evaluate_oracles`, which then fits nothing again).

    Returns
    -------
    list of dict rows: ``id``, ``method``, ``expression_relative``, ``expression_rmse_mm`` and
    ``expression_true_rmse_mm`` (the error's and the true displacement's RMS over the face),
    ``vertex_mm``, ``fit_ms`` (rows are missing where a detector found no face).
    """
    rows = []
    for s in dataset:
        det = detections[s.id] if detections is not None else detect(s.image)
        size = (s.image.shape[1], s.image.shape[0])
        V_true = s.geometry(model)
        for m in methods:
            t0 = time.perf_counter()
            fit = fit_method(model, m, det, size)
            if fit is None:
                continue
            if fits is not None:
                fits.setdefault(m, {})[s.id] = fit
            done = [(m, fit, (time.perf_counter() - t0) * 1e3)]
            if refine:
                from ..fitting.dense import fit_dense
                t1 = time.perf_counter()
                d = fit_dense(model, s.image, fit, refine=True, residual=False)
                done.append((m + "+refine", d, done[0][2] + (time.perf_counter() - t1) * 1e3))
            rows += [_synthetic_row(model, s, name, f.alpha, f.beta, V_true, ms) for name, f, ms in done]
    return rows


def _synthetic_row(model, sample, name, alpha, beta, V_true, ms):
    """One :func:`evaluate_synthetic` row: a fit's ``alpha`` (K,), ``beta`` (M,) against a render's truth."""
    ex = expression_displacement_error(model, beta, sample.beta)
    return {"id": sample.id, "method": name, "expression_relative": ex["relative"],
            "expression_rmse_mm": ex["rmse"], "expression_true_rmse_mm": ex["true_rmse"],
            "vertex_mm": geometry_error(model, model.geometry(alpha, beta), V_true, region="face",
                                        align="similarity")["rmse"],
            "fit_ms": ms}


#: :func:`evaluate_oracles` splits the transfer's ``"mouth"`` group (:data:`REGION_PREFIXES`) by
#: prefix, so that the jaw, the lips and the cheeks' and nose's share show apart; the prefixes
#: named here share one group.
_MOUTH_PARTS = {"cheek": "cheeks and nose", "nose": "cheeks and nose"}
#: Each name prefix of :data:`REGION_PREFIXES` -> its :func:`evaluate_oracles` group.
_PREFIX_GROUP = {p: _MOUTH_PARTS.get(p, p) if region == "mouth" else region
                 for region, prefixes in REGION_PREFIXES.items() for p in prefixes}
#: Expression groups of :func:`evaluate_oracles`: group -> lower-case name prefixes, those of
#: :data:`fxlab.transfer.params.REGION_PREFIXES` with its mouth group split (``jaw``, ``mouth``,
#: ``cheeks and nose``).
ORACLE_GROUPS = {g: tuple(p for p, h in _PREFIX_GROUP.items() if h == g) for g in dict.fromkeys(_PREFIX_GROUP.values())}


def oracle_group(name):
    """The :data:`ORACLE_GROUPS` entry of an expression name (matched as the transfer's
    :func:`~fxlab.transfer.params.region_of_blendshape` does, case-insensitively), or None."""
    region = region_of_blendshape(name)
    if region is None:
        return None
    low = name.lower()
    return next(_PREFIX_GROUP[p] for p in REGION_PREFIXES[region] if low.startswith(p))


def with_identity(model, alpha):
    """The model with one identity built into its mean and no identity modes left: fits with it
    hold that identity (the zero identity basis leaves the coefficients at their prior's 0).

    Parameters
    ----------
    model : MorphableModel; alpha : (K,) identity coefficients.

    Returns
    -------
    MorphableModel (a copy; the expression basis, landmarks and regions are shared).
    """
    mean = model.identity_geometry(alpha).astype(model.mean.dtype)
    return model.copy_with(mean=mean, identity_basis=np.zeros_like(model.identity_basis))


def evaluate_oracles(model, dataset, method=DEFAULT_METHOD, *, detections=None, fits=None, **overrides):
    """Where the fit's expression error comes from: the same fit with parts of it given their true
    values, per render.

    Rows (``method``): ``fit`` (the method's sparse fit); ``true camera`` (its identity and
    expression re-fitted with the true camera held, :func:`fxlab.fitting.sparse.fit_shape`);
    ``true identity`` (the fit with the true identity held, :func:`with_identity`); ``true
    identity and camera``; and per :data:`ORACLE_GROUPS` entry ``true <group>`` (the fit's
    expression with that group's weights replaced by the true ones: the error the group leaves
    when it alone is made right). ``vertex_mm`` is the face vertex error of each row's identity
    and expression (for the identity rows, of the held true identity).

    Parameters
    ----------
    model : MorphableModel (the renders' model); dataset : a ``data_synth`` dataset.
    method : a :data:`METHODS` name.
    detections : dict id -> Detection (default: :func:`detect` on each render).
    fits : dict id -> SparseFit or None, the method's fits of the renders made with the same
        ``overrides`` (e.g. ``fits[method]`` of :func:`evaluate_synthetic`): used instead of
        fitting again; a render without one is left out. Default: fit each render here.
    **overrides : sparse-fit settings that replace the method's (e.g. ``landmark_sigma``).

    Returns
    -------
    list of dict rows as :func:`evaluate_synthetic`'s (``fit_ms`` 0), for :func:`summarize`.
    """
    of = [oracle_group(n) for n in model.expression_names]
    groups = {g: np.array([k for k, h in enumerate(of) if h == g], np.int64) for g in ORACLE_GROUPS}
    rows = []
    for s in dataset:
        det = detections[s.id] if detections is not None else detect(s.image)
        size = (s.image.shape[1], s.image.shape[0])
        fit = fit_method(model, method, det, size, **overrides) if fits is None else fits.get(s.id)
        if fit is None:
            continue
        V_true = s.geometry(model)
        a_true = np.asarray(s.alpha_id, np.float64)
        held = fit.copy()
        held.camera = s.camera
        tc = fit_shape(model, held)
        mi = with_identity(model, a_true)
        ti = fit_method(mi, method, det, size, **overrides)
        held = ti.copy()
        held.camera = s.camera
        tic = fit_shape(mi, held)
        out = [("fit", fit.alpha, fit.beta), ("true camera", tc.alpha, tc.beta), ("true identity", a_true, ti.beta),
               ("true identity and camera", a_true, tic.beta)]
        for g, ix in groups.items():
            b = np.array(fit.beta, np.float64)
            b[ix] = np.asarray(s.beta, np.float64)[ix]
            out.append((f"true {g}", fit.alpha, b))
        rows += [_synthetic_row(model, s, name, a, b, V_true, 0.0) for name, a, b in out]
    return rows


def summarize(rows, key="method"):
    """Per method: ``n``, mean and median of the per-face expression relative error, the pooled
    relative error (``sqrt(sum_faces err^2 / sum_faces true^2)``: the error of the whole set
    relative to its expressions, which a near-neutral face cannot dominate), mean vertex error
    (mm), median fit time (ms)."""
    out = {}
    for m in dict.fromkeys(r[key] for r in rows):
        r = [x for x in rows if x[key] == m]
        e = np.array([x["expression_relative"] for x in r])
        v = np.array([x["vertex_mm"] for x in r])
        pooled = (np.sqrt(sum(x["expression_rmse_mm"] ** 2 for x in r) / sum(x["expression_true_rmse_mm"] ** 2 for x in r))
                  if all("expression_rmse_mm" in x for x in r) else float("nan"))
        out[m] = {"n": len(r), "expression_relative_mean": float(e.mean()),
                  "expression_relative_median": float(np.median(e)), "expression_relative_pooled": float(pooled),
                  "vertex_mm_mean": float(v.mean()), "fit_ms_median": float(np.median([x["fit_ms"] for x in r]))}
    return out


def synthetic_table(summary):
    """Text table of :func:`summarize`."""
    lines = [f"{'method':24s} {'n':>3s} {'expr. rel. err. mean':>21s} {'median':>7s} {'pooled':>7s} {'vertex mm':>10s} "
             f"{'fit ms':>7s}"]
    for m, s in summary.items():
        lines.append(f"{m:24s} {s['n']:3d} {s['expression_relative_mean']:21.3f} {s['expression_relative_median']:7.3f} "
                     f"{s['expression_relative_pooled']:7.3f} {s['vertex_mm_mean']:10.2f} {s['fit_ms_median']:7.0f}")
    return "\n".join(lines)


# -- synthetic transfer pairs --------------------------------------------------------------------
#: A pixel belongs to the region a transfer should change where the true transfer render and the
#: target differ by more than this (after a 1 px Gaussian blur, which compares structure rather
#: than the path tracer's noise), dilated 2 px.
CHANGED_THRESHOLD = 0.03


def changed_region_gain(output, target, truth):
    """PSNR gain (dB) of a transfer's output over leaving the target unchanged, against the true
    transfer render, over the region the truth changes (:data:`CHANGED_THRESHOLD`).

    Parameters
    ----------
    output, target, truth : (H, W, 3) float sRGB images of one size.

    Returns
    -------
    float dB: ``psnr(output, truth) - psnr(target, truth)`` over that region (both blurred).
    """
    blur = lambda x: cv2.GaussianBlur(np.asarray(x, np.float32), (0, 0), 1.0)  # noqa: E731
    Ob, Tb, Gb = blur(output), blur(target), blur(truth)
    ch = cv2.dilate((np.abs(Gb - Tb).max(-1) > CHANGED_THRESHOLD).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    return float(psnr(Ob, Gb, ch) - psnr(Tb, Gb, ch))


def evaluate_pairs(model, dataset, method=DEFAULT_METHOD):
    """The default transfer path on ``data_synth --pairs`` renders: detectors, fits, transfer.

    Parameters
    ----------
    model : MorphableModel; dataset : a ``data_synth`` dataset with pairs.
    method : a :data:`METHODS` name for both fits (the outline is dlib's 68 points, else the 68
        taken from MediaPipe's 478).

    Returns
    -------
    list of dict rows: ``index``, ``source``, ``target`` (preset names), ``gain_db``
    (:func:`changed_region_gain`; NaN where a detector found no face), ``oracle_db`` (the same
    transfer with the true parameters), and the photo measures of :func:`evaluate_photos` for
    the output and for the true transfer render (``moved_scores``, ``moved_geometry``,
    ``moved_scores_truth``, ``moved_geometry_truth``; NaN where a detector found no face): what
    the photo measures give a transfer that is exactly right; likewise ``identity_distance`` and
    ``identity_distance_truth``, dlib's identity distance of the output and of the true transfer
    render to the target render (the latter is the measure's floor: the same identity with
    another expression), and ``identity_distance_source``, the source render's (another person
    in the same scene: the distance of a wrong identity).
    """
    from ..transfer.params import FaceParams
    from ..transfer.pipeline import prepare_photo, transfer_fits, transfer_photos
    rows = []
    nan = float("nan")
    for pr in dataset.pairs:
        S, T, G = pr.source, pr.target, pr.transfer
        truth = [FaceParams(x.camera, x.alpha_id, x.beta, x.gamma, x.lighting) for x in (T, S)]
        out = transfer_fits(model, T.image, truth[0], truth[1], mouth_fill="source", source_image=S.image,
                            outline=T.landmarks)[0]
        row = {"index": pr.index, "source": S.expression, "target": T.expression,
               "oracle_db": changed_region_gain(out, T.image, G.image), "gain_db": nan,
               "moved_scores": nan, "moved_geometry": nan, "moved_scores_truth": nan, "moved_geometry_truth": nan,
               "identity_distance": nan, "identity_distance_truth": nan, "identity_distance_source": nan}
        fits, dets = [], []
        for x in (S, T):
            d = detect(x.image)
            kw = method_kwargs(model, method, d)
            if kw is None:
                break
            l68 = d.dlib68 if d.dlib68 is not None else mediapipe_to_ibug68(d.mp478[:, :2])
            fits.append(prepare_photo(model, x.image, (l68, None, None), sparse_kw=kw))
            dets.append(d)
        if len(fits) == 2:
            res = transfer_photos(model, fits[0], fits[1])
            row["gain_db"] = changed_region_gain(res.image, T.image, G.image)
            dS, dT = dets
            if all(x.dlib68 is not None and x.mp478 is not None for x in dets):
                eT = face_embedding(T.image, dT.dlib68)
                row["identity_distance_source"] = embedding_distance(face_embedding(S.image, dS.dlib68), eT)
                for key, img in (("", res.image), ("_truth", G.image)):
                    do = detect(img, near=dT.mp478, dlib_box=dT.dlib_box)
                    if do.dlib68 is None or do.mp478 is None:
                        continue
                    row["moved_scores" + key] = moved(score_vector(do.scores), score_vector(dS.scores),
                                                      score_vector(dT.scores))
                    row["moved_geometry" + key] = moved(*(expression_features(x.dlib68) for x in (do, dS, dT)))
                    row["identity_distance" + key] = embedding_distance(face_embedding(img, do.dlib68), eT)
        rows.append(row)
    return rows


# -- real photos --------------------------------------------------------------------------------
#: Blendshape scores compared on photos: all but ``_neutral`` and gaze (``eyeLook*``).
SCORE_NAMES = tuple(n for n in EP.ARKIT_NAMES if n != "_neutral" and not n.startswith("eyeLook"))
_SCORE_INDEX = np.array([EP.ARKIT_NAMES.index(n) for n in SCORE_NAMES])
FEATURE_NAMES = ("mouth_opening", "mouth_width", "eye_opening", "brow_height")


def score_vector(scores):
    """The compared scores (:data:`SCORE_NAMES`) from MediaPipe's 52."""
    return np.asarray(scores, np.float64)[_SCORE_INDEX]


def expression_features(points):
    """Expression geometry of 68 iBUG points, each over the inter-ocular distance (eye centres).

    Returns
    -------
    (4,) float64: mouth opening (mean of the inner-lip gaps 61-67, 62-66, 63-65), mouth width
    (48-54), eye opening (mean lid gap 37-41, 38-40, 43-47, 44-46), brow height (mean distance of
    the brow points 17-26 above the line through the eye centres).
    """
    p = np.asarray(points, np.float64)
    le, re = p[36:42].mean(0), p[42:48].mean(0)
    iod = float(np.linalg.norm(re - le))
    d = lambda a, b: np.linalg.norm(p[a] - p[b], axis=-1)  # noqa: E731
    mouth_open = d([61, 62, 63], [67, 66, 65]).mean()
    width = d(48, 54)
    eye = d([37, 38, 43, 44], [41, 40, 47, 46]).mean()
    u = (re - le) / iod
    n = np.array([u[1], -u[0]])  # the eye line's normal pointing up in the image
    brow = ((p[17:27] - 0.5 * (le + re)) @ n).mean()
    return np.array([mouth_open, width, eye, brow]) / iod


def moved(out, src, tgt):
    """``1 - |out - src| / |tgt - src|``: 1 when the output shows the source's expression, 0 when it
    still shows the target's (NaN when source and target agree)."""
    out, src, tgt = (np.asarray(x, np.float64) for x in (out, src, tgt))
    gap = np.linalg.norm(tgt - src)
    return float(1.0 - np.linalg.norm(out - src) / gap) if gap > 0 else float("nan")


@dataclass
class PhotoInfo:
    """One photo with its detections, its identity embedding and its fit."""

    path: Path
    image: np.ndarray
    det: Detection
    embedding: np.ndarray
    fit: object = None


def prepare_photos(model, paths, method=DEFAULT_METHOD):
    """Read each photo, select and fit its face as the default transfer path does, and detect the
    same face with both detectors (photos where one finds it not are skipped).

    The face is the one the pipeline selects and fits (:func:`fxlab.transfer.pipeline.prepare_photo`
    with detected landmarks: the default detector's largest face); dlib's 68 points and the
    identity embedding are taken on that face (:func:`detect_dlib` with ``near``), so that every
    measurement reads the face that was transferred.

    Parameters
    ----------
    model : MorphableModel; paths : photo files.
    method : a :data:`METHODS` name: :data:`DEFAULT_METHOD` is the default path's own fit; another
        name fits the same face with that method's sparse-fit arguments.

    Returns
    -------
    list of PhotoInfo
    """
    from ..transfer.pipeline import detect_photo, prepare_photo
    out = []
    for p in paths:
        img = read_image(p)
        try:
            pts, w, res = detect_photo(img, "photo", None)  # the pipeline's detection and face selection
        except NoFaceError:
            continue
        det = Detection()
        if res.scheme == "mediapipe478" and res.blendshapes is not None:
            det.mp478 = np.c_[res.points, res.points_z]
            det.scores = EP.scores_vector(res.blendshapes)
        det.dlib68, det.dlib_box = detect_dlib(img, near=res.points)
        if det.dlib68 is None or det.mp478 is None:
            continue
        kw = None if method == DEFAULT_METHOD else method_kwargs(model, method, det)
        fit = prepare_photo(model, img, (pts, w, res), sparse_kw=kw)
        out.append(PhotoInfo(Path(p), img, det, face_embedding(img, det.dlib68), fit))
    return out


def photo_pairs(photos, *, min_score_gap=MIN_SCORE_GAP, same_person=SAME_PERSON):
    """Ordered pairs ``(i, j)`` (source i, target j) of distinct people with clearly different
    expressions."""
    pairs = []
    for i, a in enumerate(photos):
        for j, b in enumerate(photos):
            if i == j or embedding_distance(a.embedding, b.embedding) < same_person:
                continue
            if np.linalg.norm(score_vector(a.det.scores) - score_vector(b.det.scores)) >= min_score_gap:
                pairs.append((i, j))
    return pairs


def model_points(model, params, scheme="ibug68", beta=None):
    """A face's points of a landmark scheme, where that scheme's detector would put them:
    ``params``' geometry at the scheme's calibrated surface places
    (:func:`~fxlab.model.correspondence.load_correspondence`), projected by its camera.

    Parameters
    ----------
    model : MorphableModel; params : FaceParams (or a fit: ``camera``, ``alpha``, ``beta``).
    scheme : ``"ibug68"`` or ``"mediapipe478"``.
    beta : (M,) expression weights instead of ``params.beta`` (e.g. zeros: the face at rest).

    Returns
    -------
    (n, 2) float64 px in the camera's image (n = 68 or 478).
    """
    mu, Ei, Ee = load_correspondence(scheme, model).basis(model)
    b = np.asarray(params.beta if beta is None else beta, np.float64)
    return params.camera.project(mu + Ei @ np.asarray(params.alpha, np.float64) + Ee @ b)


def intended_points(model, params):
    """The model's 68 iBUG points of a face, where dlib would put them (:func:`model_points` with
    ``ibug68``).

    Parameters
    ----------
    model : MorphableModel; params : FaceParams (or a fit: ``camera``, ``alpha``, ``beta``).

    Returns
    -------
    (68, 2) float64 px in the camera's image.
    """
    return model_points(model, params, "ibug68")


def evaluate_photos(model, photos, pairs=None):
    """Transfer each pair and measure the output (see the module docstring).

    The output's face is measured where the target's transferred face is: dlib's shape predictor
    runs in the target's own dlib box, MediaPipe's face is the one nearest the target's
    (:func:`detect`), so a second face in the photo is never compared.

    Parameters
    ----------
    model : MorphableModel.
    photos : list of PhotoInfo from :func:`prepare_photos`.
    pairs : list of ``(source index, target index)`` (default :func:`photo_pairs`).

    Returns
    -------
    list of dict rows: ``source``, ``target``, ``moved_scores``, ``moved_geometry`` (NaN where the
    geometric gap is under :data:`MIN_GEOMETRY_GAP`), ``moved_intended`` (the geometric moved
    score of the geometry the transfer asks for: :func:`intended_points` of the output's
    parameters, i.e. the target's camera and identity with the transferred expression, against
    the source's and target's detected points; NaN as ``moved_geometry``),
    ``moved_intended_delta`` (the same with the target's detected features moved by the model's
    change of features only, ``ft + f(intended) - f(target's own fit)``, which leaves out how
    far the model's points of the target's own fit lie from dlib's), ``features`` (dict
    ``source``, ``target``, ``output``, ``intended``, ``target_fit``: (4,) arrays of
    :func:`expression_features`), ``identity_distance``, ``background_identical``, ``detected``
    (the output's face was found by both detectors), ``transfer_ms``.
    """
    from ..transfer.pipeline import transfer_photos
    rows = []
    for i, j in (photo_pairs(photos) if pairs is None else pairs):
        src, tgt = photos[i], photos[j]
        t0 = time.perf_counter()
        res = transfer_photos(model, src.fit, tgt.fit)
        ms = (time.perf_counter() - t0) * 1e3
        out = res.image
        od = detect(out, near=tgt.det.mp478, dlib_box=tgt.det.dlib_box)
        row = {"source": src.path.name, "target": tgt.path.name, "transfer_ms": ms,
               "background_identical": bool(np.array_equal(out[~res.blend_mask], tgt.image[~res.blend_mask])),
               "detected": od.dlib68 is not None and od.mp478 is not None}
        fs, ft = expression_features(src.det.dlib68), expression_features(tgt.det.dlib68)
        fi = expression_features(intended_points(model, res.params))
        fti = expression_features(intended_points(model, res.fit_target))
        geo = np.linalg.norm(ft - fs) >= MIN_GEOMETRY_GAP
        nan = float("nan")
        row["moved_intended"] = moved(fi, fs, ft) if geo else nan
        row["moved_intended_delta"] = moved(ft + fi - fti, fs, ft) if geo else nan
        row["features"] = {"source": fs, "target": ft, "intended": fi, "target_fit": fti}
        if row["detected"]:
            row["moved_scores"] = moved(score_vector(od.scores), score_vector(src.det.scores),
                                        score_vector(tgt.det.scores))
            fo = expression_features(od.dlib68)
            row["features"]["output"] = fo
            row["moved_geometry"] = moved(fo, fs, ft) if geo else nan
            row["identity_distance"] = embedding_distance(face_embedding(out, od.dlib68), tgt.embedding)
        rows.append(row)
    return rows


def _finite(rows, key):
    x = np.array([r.get(key, np.nan) for r in rows], np.float64)
    return x[np.isfinite(x)]


def photo_summary(rows):
    """Means, minima and counts of :func:`evaluate_photos` rows (``moved_intended*``: over every
    pair with a geometric gap, detected output or not)."""
    ok = [r for r in rows if r["detected"]]
    ms, mg, idd = _finite(ok, "moved_scores"), _finite(ok, "moved_geometry"), _finite(ok, "identity_distance")
    mi, md = _finite(rows, "moved_intended"), _finite(rows, "moved_intended_delta")
    f = lambda x, op: float(op(x)) if len(x) else float("nan")  # noqa: E731
    return {"pairs": len(rows), "detected": len(ok),
            "moved_scores_mean": f(ms, np.mean), "moved_scores_min": f(ms, np.min),
            "moved_geometry_mean": f(mg, np.mean), "moved_geometry_min": f(mg, np.min),
            "geometry_pairs": int(len(mg)),
            "moved_intended_mean": f(mi, np.mean), "moved_intended_min": f(mi, np.min),
            "moved_intended_delta_mean": f(md, np.mean), "moved_intended_delta_min": f(md, np.min),
            "identity_distance_max": f(idd, np.max), "identity_distance_mean": f(idd, np.mean),
            "background_identical": all(r["background_identical"] for r in rows)}


def photo_table(rows):
    """Text table of :func:`evaluate_photos` rows and their summary (moved in %; ``intended``
    and ``intended d``: ``moved_intended`` and ``moved_intended_delta``)."""
    pc = lambda r, k: f"{100 * r.get(k, np.nan):.0f}%"  # noqa: E731
    lines = [f"{'source':34s} {'target':34s} {'scores':>7s} {'geom.':>6s} {'intended':>8s} {'intended d':>10s} "
             f"{'identity':>8s} {'bg':>3s}"]
    for r in rows:
        if not r["detected"]:
            lines.append(f"{r['source']:34s} {r['target']:34s} {'output face not found':>14s} "
                         f"{pc(r, 'moved_intended'):>8s} {pc(r, 'moved_intended_delta'):>10s}")
            continue
        lines.append(f"{r['source']:34s} {r['target']:34s} {pc(r, 'moved_scores'):>7s} {pc(r, 'moved_geometry'):>6s} "
                     f"{pc(r, 'moved_intended'):>8s} {pc(r, 'moved_intended_delta'):>10s} "
                     f"{r['identity_distance']:8.3f} {'ok' if r['background_identical'] else 'NO':>3s}")
    s = photo_summary(rows)
    lines.append(f"mean moved: scores {100 * s['moved_scores_mean']:.0f}% (min {100 * s['moved_scores_min']:.0f}%), "
                 f"geometry {100 * s['moved_geometry_mean']:.0f}% (min {100 * s['moved_geometry_min']:.0f}%, "
                 f"{s['geometry_pairs']} pairs); intended {100 * s['moved_intended_mean']:.0f}% "
                 f"(min {100 * s['moved_intended_min']:.0f}%), intended d {100 * s['moved_intended_delta_mean']:.0f}% "
                 f"(min {100 * s['moved_intended_delta_min']:.0f}%); identity distance max "
                 f"{s['identity_distance_max']:.3f}; background identical: {s['background_identical']}")
    return "\n".join(lines)


def feature_slopes(rows):
    """How much of each feature's source-target gap arrives, per stage.

    The least-squares slope of the change against the gap over the pairs,
    ``sum (x - ft) (fs - ft) / sum (fs - ft)^2``, per :data:`FEATURE_NAMES` (1: the whole gap
    arrives, 0: nothing moves).

    Parameters
    ----------
    rows : :func:`evaluate_photos` rows (pairs without a detected output are left out).

    Returns
    -------
    dict stage -> (4,) float64 slopes (dimensionless), one per feature.
        ``intended``: the fit's change, the features of the intended points minus those of the
        target's own fit (how much of the source's expression the fitted betas carry).
        ``output``: the measured output's change (the whole chain).
    """
    ok = [r for r in rows if r["detected"] and "output" in r["features"]]
    f = {k: np.array([r["features"][k] for r in ok]) for k in ("source", "target", "output", "intended", "target_fit")}
    gap = f["source"] - f["target"]
    den = np.maximum(np.sum(gap * gap, 0), 1e-12)
    return {"intended": np.sum((f["intended"] - f["target_fit"]) * gap, 0) / den,
            "output": np.sum((f["output"] - f["target"]) * gap, 0) / den}


def _slope(y, x):
    """Least-squares slope of ``y`` on ``x`` per column, both centred over the rows."""
    x = x - x.mean(0)
    y = y - y.mean(0)
    return np.sum(x * y, 0) / np.maximum(np.sum(x * x, 0), 1e-12)


def fit_detector_slopes(model, photos):
    """Where the fit loses a feature, per photo rather than per pair: how the fit's own points
    follow each detector's points over a set of photos.

    Each photo's features (:func:`expression_features`) are read from dlib's 68 points, from
    MediaPipe's 478 points (taken to 68, :func:`fxlab.landmarks.scheme.mediapipe_to_ibug68`) and
    from the fit (:func:`model_points` of its parameters, in either scheme; and with its
    expression set to zero, the face at rest). A slope of 1 means the quantity follows the
    detector's feature over the photos in full.

    Parameters
    ----------
    model : MorphableModel; photos : list of PhotoInfo (:func:`prepare_photos`), at least 3.

    Returns
    -------
    dict name -> (4,) float64 slopes (dimensionless, :data:`FEATURE_NAMES` order):
    ``mediapipe_on_dlib`` (the two detectors' agreement), ``fit_on_mediapipe`` (the fit's 478
    points on MediaPipe's, the points it was fitted to: the fit's own loss),
    ``fit_on_dlib`` (the fit's 68 points on dlib's), ``expression_on_dlib`` (the part of the fit's
    68-point feature its expression carries, fit minus the face at rest, on dlib's feature: what
    :func:`feature_slopes`' ``intended`` measures over pairs) and ``rest_on_dlib`` (the face at
    rest's part).
    """
    if len(photos) < 3:
        raise ValueError("fit_detector_slopes needs at least 3 photos")
    f = {k: [] for k in ("dlib", "mp", "fit68", "fit478", "rest68")}
    for ph in photos:
        p = ph.fit.params
        zero = np.zeros(len(np.asarray(p.beta)))
        f["dlib"].append(expression_features(ph.det.dlib68))
        f["mp"].append(expression_features(mediapipe_to_ibug68(ph.det.mp478[:, :2])))
        f["fit68"].append(expression_features(model_points(model, p, "ibug68")))
        f["fit478"].append(expression_features(mediapipe_to_ibug68(model_points(model, p, "mediapipe478"))))
        f["rest68"].append(expression_features(model_points(model, p, "ibug68", beta=zero)))
    f = {k: np.array(v) for k, v in f.items()}
    return {"mediapipe_on_dlib": _slope(f["mp"], f["dlib"]), "fit_on_mediapipe": _slope(f["fit478"], f["mp"]),
            "fit_on_dlib": _slope(f["fit68"], f["dlib"]),
            "expression_on_dlib": _slope(f["fit68"] - f["rest68"], f["dlib"]),
            "rest_on_dlib": _slope(f["rest68"], f["dlib"])}
