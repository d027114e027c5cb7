"""A landmark detector's blendshape scores as a prior on the model's expression coefficients.

MediaPipe's blendshape model gives 52 ARKit scores in [0, 1] (:data:`ARKIT_NAMES`); ICT-FaceKit
names its 57 expression blendshapes after the same ARKit shapes. :data:`ARKIT_TO_MODEL` maps one
onto the other by name:

* ``<name>Left`` / ``<name>Right`` -> ``<name>_L`` / ``<name>_R``. Both sides mean the
  *subject's* side in MediaPipe as in ARKit and in ICT (whose ``_L`` shapes move the vertices at
  x > 0, the subject's left): checked on MediaPipe's reference results, where ``eyeLookOutRight``
  goes with the subject's right iris (image left on a frontal photo) lying towards the outer eye
  corner (``tests/test_expression_fidelity.py`` checks it on every reference face).
* ``browInnerUp`` and ``cheekPuff`` (one score each) -> both ICT halves ``_L`` and ``_R``.
* ``jawForward``, ``jawLeft``, ``jawOpen``, ``jawRight``, ``mouthClose``, ``mouthFunnel``,
  ``mouthLeft``, ``mouthPucker``, ``mouthRight``, ``mouthRoll*``, ``mouthShrug*``: the same name.
* ``_neutral`` maps to nothing; ICT's ``cheekRaiser_L/R`` and ``PupilDilate_L/R`` have no score
  and get no prior.

ARKit scores and ICT blendshape weights are not the same amplitude (a score of 0.5 is not half of
ICT's sculpted shape), so each model shape has a gain and an offset, ``beta_k ~ gain_k * score +
offset_k``, fitted by least squares on renders with known expression (:func:`calibrate_gain`:
``data_synth`` Mitsuba faces, MediaPipe run on each render), with the residual's standard
deviation ``s_k`` as the measurement's uncertainty. They ship in
``fxlab/model/data/blendshape_gain.json`` (rebuilt by ``fxlab build-correspondence``).

The prior enters the sparse fit (:class:`fxlab.fitting.sparse.SparseSettings`) as
``w_b sum_k c_k (beta_k - mu_k)^2`` with ``mu_k = clip(gain_k score + offset_k, 0, 1)`` and
``w_b c_k = EXPRESSION_PRIOR_WEIGHT / s_k^2``: a Gaussian measurement of ``beta_k`` with standard
deviation ``s_k / sqrt(EXPRESSION_PRIOR_WEIGHT)``, in the data term's units (squared pixel
residuals over ``landmark_sigma^2``). With the default weight 1 this is the calibration's own
likelihood, and the landmark term is the detector's measured likelihood
(:func:`landmark_fit_kwargs`): the fit explains the scores and the landmarks together, each with
its measured uncertainty.
"""
from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError
from ..core.io import write_json
from ..landmarks.mediapipe_backend import BLENDSHAPE_NAMES
from ..model.correspondence import landmark_sigma_px, load_correspondence
from .sparse import generic_expression_prior

#: MediaPipe's 52 blendshape names in output order (the detector's table, under its ARKit name here).
ARKIT_NAMES = BLENDSHAPE_NAMES


def _model_names(arkit):
    if arkit == "_neutral":
        return ()
    if arkit in ("browInnerUp", "cheekPuff"):
        return (arkit + "_L", arkit + "_R")
    for side, suffix in (("Left", "_L"), ("Right", "_R")):
        # jawLeft / mouthLeft are movements towards a side, not one side's half of a shape
        if arkit.endswith(side) and arkit not in ("jawLeft", "jawRight", "mouthLeft", "mouthRight"):
            return (arkit[: -len(side)] + suffix,)
    return (arkit,)


#: ARKit score name -> the ICT-FaceKit expression names it measures (see the module docstring).
ARKIT_TO_MODEL = {n: _model_names(n) for n in ARKIT_NAMES}

#: Global multiplier ``w`` of the prior's precisions ``1 / s_k^2``. 1 (the default) makes the prior
#: the calibration's own likelihood: ``s_k`` is the measured spread of the true weight around the
#: scores' prediction, just as the landmark term's noise is the detector's measured spread
#: (:func:`fxlab.model.correspondence.detector_noise`), so neither is tuned against the other. On the
#: development renders (data_synth seeds 1202 and 1210, 24 faces) 1 also measured best of 0, 1 and
#: 3 (:mod:`fxlab.bench.fidelity`).
EXPRESSION_PRIOR_WEIGHT = 1.0
#: Floor of the per-shape standard deviation ``s_k`` (weight units), so that a shape the
#: calibration renders happened to fit perfectly does not pin the fit.
MIN_SCORE_SIGMA = 0.05
#: Standard deviation given to a mapped shape the calibration could not measure (too few renders
#: with it): a weak pull only.
DEFAULT_SCORE_SIGMA = 0.5

GAIN_PATH = Path(__file__).resolve().parents[1] / "model" / "data" / "blendshape_gain.json"


def scores_vector(scores):
    """(52,) float64 scores in :data:`ARKIT_NAMES` order from a dict ``name -> score`` or a (52,) array."""
    if isinstance(scores, dict):
        missing = [n for n in ARKIT_NAMES[1:] if n not in scores]
        if missing:
            raise InvalidInputError(f"blendshape scores lack {missing[:5]}{'...' if len(missing) > 5 else ''}; "
                                    "give MediaPipe's 52 ARKit scores")
        s = np.array([float(scores.get(n, 0.0)) for n in ARKIT_NAMES])
    else:
        s = np.asarray(scores, np.float64).reshape(-1)
        if s.shape != (len(ARKIT_NAMES),):
            raise InvalidInputError(f"expected {len(ARKIT_NAMES)} blendshape scores, got {s.shape[0]}")
    if not np.all(np.isfinite(s)):
        raise InvalidInputError("blendshape scores must be finite")
    return s


def mapping_matrix(model_names):
    """(M, 52) 0/1 matrix ``A``: ``(A @ scores)_k`` is the score of model shape ``k`` (0 where none),
    and ``A.sum(1) > 0`` marks the shapes a score measures."""
    index = {n: i for i, n in enumerate(model_names)}
    A = np.zeros((len(model_names), len(ARKIT_NAMES)))
    for j, n in enumerate(ARKIT_NAMES):
        for m in ARKIT_TO_MODEL[n]:
            if m in index:
                A[index[m], j] = 1.0
    return A


@functools.lru_cache(maxsize=4)
def _gain_table(path, mtime_ns):
    """The calibration file's ``shapes`` table, read once per file version (the fit runs per face)."""
    return json.loads(Path(path).read_text()).get("shapes", {})


def load_gain(model_names, path=None):
    """``(gain (M,), offset (M,), sigma (M,))`` per model shape from the calibration file.

    Shapes the file does not list (or a missing file) get gain 1, offset 0 and
    :data:`DEFAULT_SCORE_SIGMA`.
    """
    p = Path(path) if path is not None else GAIN_PATH
    table = _gain_table(str(p), p.stat().st_mtime_ns) if p.is_file() else {}
    M = len(model_names)
    g, o, s = np.ones(M), np.zeros(M), np.full(M, DEFAULT_SCORE_SIGMA)
    for k, n in enumerate(model_names):
        if n in table:
            g[k], o[k], s[k] = table[n]["gain"], table[n]["offset"], max(table[n]["sigma"], MIN_SCORE_SIGMA)
    return g, o, s


def beta_from_scores(model, scores, *, gain=None):
    """The expression the scores imply: ``(beta (M,) in [0, 1], measured (M,) bool)``.

    Parameters
    ----------
    model : MorphableModel with ARKit-named blendshapes (ICT-FaceKit).
    scores : dict name -> score or (52,) array (:data:`ARKIT_NAMES` order).
    gain : ``(gain, offset, sigma)`` arrays (M,) or None for :func:`load_gain`.
    """
    s = scores_vector(scores)
    A = mapping_matrix(model.expression_names)
    g, o, _ = load_gain(model.expression_names) if gain is None else gain
    measured = A.sum(1) > 0
    beta = np.where(measured, np.clip(g * (A @ s) + o, 0.0, 1.0), 0.0)
    return beta, measured


#: Weight of the fit's generic blendshape prior ``lambda_expression ||beta||^2`` when the blendshape
#: scores join the fit (:func:`landmark_fit_kwargs`): 1, a unit Gaussian per weight (its standard
#: deviation the weights' whole range [0, 1], as the identity's N(0, 1)). The calibrated shapes do
#: not feel it (:func:`expression_prior` compensates it); the shapes the renders could not
#: calibrate (brow raises, squints, sneers, presses) then follow their score's own weak pull
#: (``N(score, DEFAULT_SCORE_SIGMA^2)``) instead of being held at neutral by
#: :class:`~fxlab.fitting.sparse.SparseSettings`' default 3, which was chosen for 68 points with
#: 1 px noise and no scores and stays the prior where no scores are given.
LANDMARK_LAMBDA_EXPRESSION = 1.0


def expression_prior(model, scores, *, weight=EXPRESSION_PRIOR_WEIGHT, gain=None, settings=None):
    """Sparse-fit settings that put the scores' expression into the fit as a prior.

    For a shape the calibration measured (``s_k <`` :data:`DEFAULT_SCORE_SIGMA`) the prior *is*
    the calibration's predictive distribution ``N(mu_k, s_k^2 / weight)`` in the fit's total
    energy: ``mu_k`` is a regression of the true weight on the score over the calibration
    renders, i.e. already the expected weight given the score over a population of faces, so the
    fit's generic blendshape prior (Tikhonov and L1, which the sparse fit applies to every shape)
    would count a population prior twice. Its quadratic and linear parts are therefore
    compensated exactly in ``beta_prior_mean`` and ``beta_prior_weight`` (same energy up to a
    constant, the bounds [0, 1] unchanged) wherever the prior's precision exceeds them. The other
    mapped shapes keep the generic prior plus the score's weak pull.

    Parameters
    ----------
    model : MorphableModel (ICT-FaceKit's ARKit-named blendshapes).
    scores : dict name -> score or (52,) array, MediaPipe's blendshape scores of the face.
    weight : float >= 0, :data:`EXPRESSION_PRIOR_WEIGHT` (0 switches the prior off).
    gain : ``(gain, offset, sigma)`` or None for the shipped calibration.
    settings : :class:`~fxlab.fitting.sparse.SparseSettings` or a dict of its fields, the fit's
        settings whose generic prior is compensated (default: its defaults).

    Returns
    -------
    dict of :class:`~fxlab.fitting.sparse.SparseSettings` fields: ``expression_prior_weight``,
    ``beta_prior_mean`` (M,) and ``beta_prior_weight`` (M,) (0 for shapes no score measures).
    Pass them as keyword arguments to :func:`~fxlab.fitting.sparse.fit_landmarks`, with the same
    ``settings``.

    Examples
    --------
    >>> kw = expression_prior(model, faces[0]["blendshapes"])      # doctest: +SKIP
    >>> fit = fit_landmarks(model, pts, (W, H), correspondence=corr, **kw)   # doctest: +SKIP
    """
    w = float(weight)
    if not (np.isfinite(w) and w >= 0):
        raise InvalidInputError(f"the expression prior weight must be a non-negative number, got {weight}")
    gain = load_gain(model.expression_names) if gain is None else gain
    beta, measured = beta_from_scores(model, scores, gain=gain)
    sg = np.asarray(gain[2], np.float64)
    c = np.where(measured, 1.0 / sg ** 2, 0.0)
    mu = beta.copy()
    if w > 0:
        p1, l1 = generic_expression_prior(model.expression_names, settings,
                                          blend=model.expression_kind == "blendshape")
        P = w * c  # the precision the calibration gives
        ok = measured & (sg < DEFAULT_SCORE_SIGMA) & (P > p1)
        # p1 b^2 + l1 b + (P - p1) (b - mu')^2 = P (b - mu)^2 + const  for  mu' = (P mu + l1 / 2) / (P - p1)
        mu[ok] = (P[ok] * beta[ok] + 0.5 * l1[ok]) / (P[ok] - p1[ok])
        c[ok] = (P[ok] - p1[ok]) / w
    return {"expression_prior_weight": w, "beta_prior_mean": tuple(mu), "beta_prior_weight": tuple(c)}


#: Range of gains :func:`calibrate_gain` accepts. Outside it the score does not follow the shape on
#: the renders (a gain near 0: brow raises, squints, presses, sneers, the last three without skin
#: wrinkles on the renders; a huge gain: a score that hardly moves, fitted to outliers), so they
#: cannot calibrate it and it keeps the neutral gain 1 with :data:`DEFAULT_SCORE_SIGMA`.
MIN_GAIN = 0.2
MAX_GAIN = 3.0


def _side_partner(name):
    for a, b in (("_L", "_R"), ("_R", "_L")):
        if name.endswith(a):
            return name[: -len(a)] + b
    return None


def calibrate_gain(model_names, scores, betas, *, min_active=6, active=0.1, min_gain=MIN_GAIN, max_gain=MAX_GAIN):
    """Per-shape gain, offset and residual standard deviation of ``beta ~ gain * score + offset``.

    The two halves of a shape (``_L``, ``_R``) share one fit, over both sides' renders (the
    detector and the model are left-right symmetric; pooling halves the noise).

    Parameters
    ----------
    model_names : the model's M expression names.
    scores : (S, 52) blendshape scores of S renders; betas : (S, M) their true expression weights.
    min_active : fewest (pooled) renders in which the shape is truly active (weight above
        ``active``) for a fit; otherwise the shape keeps gain 1, offset 0 and
        :data:`DEFAULT_SCORE_SIGMA` (the renders cannot tell, e.g. gaze, which ``data_synth``
        does not vary).
    min_gain, max_gain : the accepted range of gains (:data:`MIN_GAIN`, :data:`MAX_GAIN`).

    Returns
    -------
    dict name -> ``{"gain", "offset", "sigma", "n"}`` for the mapped shapes: least squares over
    every render (``min_gain <= gain <= max_gain``, else as unmeasured), ``sigma`` the RMS residual over the renders where the
    shape or its score is active (where the prior matters), ``n`` the number of truly active
    (pooled) renders.
    """
    S = np.asarray(scores, np.float64)
    B = np.asarray(betas, np.float64)
    A = mapping_matrix(model_names)
    X = S @ A.T  # (S, M): the score of each model shape
    index = {n: k for k, n in enumerate(model_names)}
    out = {}
    for k, n in enumerate(model_names):
        if A[k].sum() == 0:
            continue
        cols = [k] + ([index[_side_partner(n)]] if _side_partner(n) in index else [])
        x, y = X[:, cols].T.reshape(-1), B[:, cols].T.reshape(-1)
        n_act = int(np.sum(y > active))
        if n_act < min_active:
            out[n] = {"gain": 1.0, "offset": 0.0, "sigma": DEFAULT_SCORE_SIGMA, "n": n_act}
            continue
        g, o = np.linalg.lstsq(np.c_[x, np.ones_like(x)], y, rcond=None)[0]
        if not min_gain <= g <= max_gain:
            # the score does not follow the shape on the renders (no skin wrinkles there):
            # the renders cannot calibrate it
            out[n] = {"gain": 1.0, "offset": 0.0, "sigma": DEFAULT_SCORE_SIGMA, "n": n_act}
            continue
        r = y - np.clip(g * x + o, 0, 1)
        act = (y > active) | (x > active)
        out[n] = {"gain": float(g), "offset": float(o), "sigma": float(np.sqrt(np.mean(r[act] ** 2))), "n": n_act}
    return out


def write_gain(table, path=None, **meta):
    """Write a :func:`calibrate_gain` table to the JSON file :func:`load_gain` reads."""
    p = Path(path) if path is not None else GAIN_PATH
    write_json(p, {"format": "fxlab-blendshape-gain/1", "meta": meta, "shapes": table})
    return p


#: Landmark noise (px, per coordinate) for MediaPipe's 478 points when the correspondence file has
#: no measured noise model (built without calibration renders); with one, the fit's noise is
#: :func:`fxlab.model.correspondence.landmark_sigma_px` (the measured noise at the face's size).
MEDIAPIPE_LANDMARK_SIGMA = 6.0


def landmark_fit_kwargs(model, points, *, scheme="mediapipe478", scores=None, prior_weight=EXPRESSION_PRIOR_WEIGHT,
                        correspondence=None):
    """The sparse-fit arguments for a detector's landmarks (and blendshape scores).

    Parameters
    ----------
    model : MorphableModel (ICT-FaceKit).
    points : (N, 2) px, the detector's landmarks in ``scheme`` order (478 or 68 points).
    scheme : ``"mediapipe478"`` or ``"ibug68"`` (dlib's points with their calibrated places).
    scores : MediaPipe's blendshape scores (dict or (52,)) or None: with them and
        ``prior_weight > 0`` the expression prior joins the fit (:func:`expression_prior`).
    prior_weight : float >= 0 (dimensionless), the prior's weight relative to its calibrated
        likelihood (default :data:`EXPRESSION_PRIOR_WEIGHT`); 0 leaves it out.
    correspondence : a :class:`~fxlab.model.correspondence.SurfaceCorrespondence` instead of
        the shipped one.

    Returns
    -------
    dict for :func:`~fxlab.fitting.sparse.fit_landmarks` (and ``sparse_kw`` of
    :func:`fxlab.transfer.pipeline.prepare_photo`): ``landmarks``, ``weights``,
    ``correspondence`` (a LandmarkCorrespondence), ``landmark_sigma`` and, with scores, the prior
    and ``lambda_expression`` (:data:`LANDMARK_LAMBDA_EXPRESSION`).

    Notes
    -----
    The landmark noise ``landmark_sigma`` (px) is the correspondence's measured noise model at
    this face's size (:func:`~fxlab.model.correspondence.landmark_sigma_px`), and the weights are
    its per-point weights (each point's measured noise); without a noise model, 2 px (68 points)
    or :data:`MEDIAPIPE_LANDMARK_SIGMA`.
    """
    c = load_correspondence(scheme, model) if correspondence is None else correspondence.check_model(model)
    pts = np.asarray(points, np.float64)[:, :2]
    if pts.shape != (c.n_points, 2):
        raise InvalidInputError(f"the {scheme} scheme has {c.n_points} points, got {pts.shape[0]}")
    kw = {"landmarks": pts, "weights": c.weights.copy(), "correspondence": c.landmark_correspondence()}
    sigma = landmark_sigma_px(c, pts)
    if sigma is not None:
        kw["landmark_sigma"] = sigma
    elif scheme == "mediapipe478":
        kw["landmark_sigma"] = MEDIAPIPE_LANDMARK_SIGMA
    if scores is not None and prior_weight > 0:
        kw["lambda_expression"] = LANDMARK_LAMBDA_EXPRESSION
        kw.update(expression_prior(model, scores, weight=prior_weight,
                                   settings={"lambda_expression": LANDMARK_LAMBDA_EXPRESSION}))
    return kw
