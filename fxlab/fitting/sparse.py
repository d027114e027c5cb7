"""The sparse fit: camera, identity and expression from image landmarks.

Energy (all stages; ``f_j`` the given landmarks, ``v_j`` the corresponding model surface points)::

    E = sum_j w_j ||Pi(R v_j + t) - f_j||^2 / sigma^2            data (pixels / sigma)
        + lambda_identity * ||alpha||^2                          identity prior N(0, I)
        + lambda_expression * ||beta||^2 + expression_l1 * sum(beta)   blendshape prior, beta in [0, 1]
        + w_b * sum_k c_k (beta_k - mu_k)^2                      expression prior (off by default)

with ``v = mean + E_id alpha + E_exp beta`` at the landmark points only (their rows are
precomputed; no full-mesh product happens in the loop). ``sigma`` (``landmark_sigma``, pixels) is
the assumed landmark noise: it sets the weight of the data term against the priors. The
expression prior (``expression_prior_weight`` ``w_b``, ``beta_prior_mean`` ``mu``,
``beta_prior_weight`` ``c``) lets expression estimates from elsewhere, such as a detector's
blendshape scores, enter the fit.

The landmarks are the 68 iBUG points at the model's landmark vertices by default, or any scheme
given as a :class:`~fxlab.model.morphable.LandmarkCorrespondence` (a triangle and barycentric
coordinates per point, and which points are silhouette points), with per-point weights.

Stages, usable one by one (each takes and returns a :class:`~fxlab.fitting.result.SparseFit`):

1. :func:`fit_camera` - rotation, translation and focal length (log-parametrised) with the shape
   fixed (the mean face at first), Levenberg-Marquardt with the analytic Jacobians of
   :meth:`fxlab.camera.Camera.jacobians`. Its start is :func:`initial_fit` (``init="pnp"``: SQPnP
   with a field-of-view search, :func:`fxlab.fitting.camera_init.pnp_camera`; ``init="seed"``: the
   seed's frontal 40 cm / 60 degree guess).
2. :func:`fit_shape` - identity and expression with the camera fixed: Gauss-Newton on the
   linearised projection (``d_points`` Jacobian times the landmark bases), bounded blendshape
   weights handled exactly by a box-constrained step (:func:`fxlab.fitting.solver.box_qp`).
3. :func:`fit_joint` - camera, identity and expression together (bounded LM).

:func:`fit_landmarks` runs the initial camera, stage 1 and stage 3 (stage 2 too with
``SparseSettings.shape_stage``). The contour points (the jaw points 0-16 by default) either
keep their surface points (``jaw="fixed"``) or are matched to the model's silhouette on the
turned-away side, re-chosen at every point the solver accepts (``jaw="contour"``, :mod:`fxlab.fitting.contour`). ``robust="huber"``
down-weights outlying landmarks (iteratively re-weighted).
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass, replace

import numpy as np

from ..camera import FLIP, Camera, focal_from_fov, fov_from_focal
from ..camera import kernels as _ck
from ..camera.rotation import rodrigues
from ..core.errors import InvalidInputError, LandmarkFileError
from ..core.numba_cache import compile_kernels
from ..core.settings import make_settings
from ..model.morphable import LandmarkCorrespondence
from . import contour as _contour
from .blas import with_blas_threads
from .camera_init import pnp_camera, seed_camera
from .solver import levenberg_marquardt, warmup as _lm_warmup
from .result import SparseFit

N_LANDMARKS = 68

#: Blendshapes that 68 landmarks cannot observe, or only confounded with identity: gaze and pupil
#: size move no landmark; cheekPuff widens the cheeks, which on the jaw contour looks like a wider
#: face (on real photos an unweighted fit drove cheekPuff to 1 on nearly every face); ICT leaves
#: cheekRaiser out of its own fitting set. Their prior weight is multiplied by
#: ``SparseSettings.unobservable_weight``. Names match by prefix.
LANDMARK_UNOBSERVABLE = ("cheekPuff", "cheekRaiser", "eyeLook", "PupilDilate")


@dataclass(frozen=True)
class SparseSettings:
    """Named weights and switches of the sparse fit, with their defaults.

    Attributes
    ----------
    landmark_sigma : float, px (default 2.0)
        Assumed landmark noise (standard deviation per coordinate). The data term is
        ``sum w_j |r_j|^2 / sigma^2``; smaller values trust the landmarks more against the priors.
        2 px suits detector landmarks on photos of faces about 200-300 px wide.
    lambda_identity : float (default 1.0)
        Weight of ``||alpha||^2``; 1 is the model's own N(0, I) prior (MAP).
    lambda_expression : float (default 3.0)
        Weight of ``||beta||^2`` (blendshape weights; for PCA expressions 1 is the N(0, I) prior).
    expression_l1 : float (default 1.0)
        Weight of ``sum(beta)`` for blendshapes (an L1 penalty, since beta >= 0): favours few active
        blendshapes. Ignored for PCA expression models. The defaults of both expression weights gave
        the smallest expression-displacement error of the settings tried on synthetic faces with
        1 px noise (``tests/test_sparse_fit.py`` holds the figures).
    unobservable_weight : float (default 10.0)
        Multiplies both expression prior weights of the blendshapes in
        :data:`LANDMARK_UNOBSERVABLE` (gaze, pupils, cheek puff/raise), which landmarks do not
        determine; 1 treats them like the others.
    jaw : ``"contour"`` (default) or ``"fixed"``
        Match jaw landmarks 0-16 to the silhouette on the turned-away side, or keep fixed vertices.
    jaw_weight : float (default 1.0)
        Multiplies the weights of the jaw points 0-16 (less reliable on photos).
    robust : None (default) or ``"huber"``
        Huber loss on each point's residual distance, threshold ``huber_k * landmark_sigma``.
    huber_k : float (default 2.0).
    init : ``"pnp"`` (default) or ``"seed"``.
    fix_focal : bool (default False), keep the initial focal length in every stage.
    fov_prior_deg : float or None (default 30.0)
        Centre of a weak log-normal prior on the focal length, as a horizontal field of view in
        degrees: ``((log f - log f0) / fov_prior_sigma)^2`` joins the energy. Landmarks alone
        hardly tell a long lens far away from a wide one close by (photos gave 1-80 degrees
        without it); None switches it off.
    fov_prior_sigma : float (default 0.7), its standard deviation in log focal length
        (0.7: a factor of 2 either way).
    focal_px : float or None: a known focal length (px); implies a fixed focal.
    max_iter_camera, max_iter_shape, max_iter_joint : int (default 30, 10, 30).
    shape_stage : bool (default False), run :func:`fit_shape` (camera held) between the camera and
        the joint stage in :func:`fit_landmarks` (the seed's order). Off, the joint stage starts
        from the camera stage's result; it reaches the same energies with fewer iterations
        (``docs/benchmark.md``).
    contour_rounds : int (default 4), with ``jaw="contour"`` the jaw correspondences are chosen at
        the start of each stage and re-chosen at every point its solver accepts; at most
        ``contour_rounds - 1`` of those re-choices may change them (choices can cycle).
    ftol : float (default 1e-4), relative energy decrease at which a stage stops (each solver run
        also stops once the decrease still expected, extrapolated from the last two or predicted by
        the last Gauss-Newton model, is below ftol / 10;
        :func:`fxlab.fitting.solver.levenberg_marquardt`, ``extrapolate`` and ``predict``). 1e-6 gave the same
        landmark and pose errors on the benchmark faces with about 40 % more iterations.
    blas_threads : int or None (default 1), BLAS threads while fitting (:mod:`fxlab.fitting.blas`;
        more threads only slow these small solves down); None leaves the process setting.
    expression_prior_weight : float (default 0.0: off)
        ``w_b`` of the expression prior ``w_b * sum_k c_k (beta_k - mu_k)^2``, which joins the energy
        besides the Tikhonov term; with it, expression estimates from elsewhere (e.g. blendshape
        scores of a landmark detector) enter the fit. In units of the data term's squared
        residuals over sigma^2: ``w_b c_k = 1 / s_k^2`` is a Gaussian measurement of ``beta_k`` with
        standard deviation ``s_k``.
    beta_prior_mean : (M,) sequence of float or None, ``mu`` (default: no expression prior).
    beta_prior_weight : (M,) sequence of non-negative float or None, ``c`` (default: all 1); 0
        leaves a component out (e.g. an expression the scores do not measure).
    """

    landmark_sigma: float = 2.0
    lambda_identity: float = 1.0
    lambda_expression: float = 3.0
    expression_l1: float = 1.0
    unobservable_weight: float = 10.0
    jaw: str = "contour"
    jaw_weight: float = 1.0
    robust: str | None = None
    huber_k: float = 2.0
    init: str = "pnp"
    fix_focal: bool = False
    fov_prior_deg: float | None = 30.0
    fov_prior_sigma: float = 0.7
    focal_px: float | None = None
    max_iter_camera: int = 30
    max_iter_shape: int = 10
    max_iter_joint: int = 30
    shape_stage: bool = False
    contour_rounds: int = 4
    ftol: float = 1e-4
    blas_threads: int | None = 1
    expression_prior_weight: float = 0.0
    beta_prior_mean: tuple | None = None
    beta_prior_weight: tuple | None = None

    def validate(self):
        if not (np.isfinite(self.landmark_sigma) and self.landmark_sigma > 0):
            raise InvalidInputError(f"landmark_sigma must be a positive number of pixels, got {self.landmark_sigma}")
        for nm in ("lambda_identity", "lambda_expression", "expression_l1", "unobservable_weight", "jaw_weight",
                   "huber_k"):
            v = getattr(self, nm)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"{nm} must be a non-negative number, got {v}")
        if self.jaw not in ("contour", "fixed"):
            raise InvalidInputError(f"jaw must be 'contour' or 'fixed', got {self.jaw!r}")
        if self.robust not in (None, "huber"):
            raise InvalidInputError(f"robust must be None or 'huber', got {self.robust!r}")
        if self.init not in ("pnp", "seed"):
            raise InvalidInputError(f"init must be 'pnp' or 'seed', got {self.init!r}")
        if self.fov_prior_deg is not None and not 0 < self.fov_prior_deg < 180:
            raise InvalidInputError(f"fov_prior_deg must be in (0, 180) degrees or None, got {self.fov_prior_deg}")
        if not (np.isfinite(self.fov_prior_sigma) and self.fov_prior_sigma > 0):
            raise InvalidInputError(f"fov_prior_sigma must be positive, got {self.fov_prior_sigma}")
        if self.focal_px is not None and not (np.isfinite(self.focal_px) and self.focal_px > 0):
            raise InvalidInputError(f"focal_px must be positive, got {self.focal_px}")
        if not (np.isfinite(self.expression_prior_weight) and self.expression_prior_weight >= 0):
            raise InvalidInputError(f"expression_prior_weight must be a non-negative number, "
                                    f"got {self.expression_prior_weight}")
        for nm, nonneg in (("beta_prior_mean", False), ("beta_prior_weight", True)):
            v = getattr(self, nm)
            if v is None:
                continue
            try:
                a = np.asarray(v, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise InvalidInputError(f"{nm} must be a sequence of numbers (one per expression)") from None
            if not np.all(np.isfinite(a)) or (nonneg and np.any(a < 0)):
                raise InvalidInputError(f"{nm} must be finite{' and non-negative' if nonneg else ''}")
            object.__setattr__(self, nm, tuple(float(x) for x in a))
        if self.beta_prior_weight is not None and self.beta_prior_mean is None:
            raise InvalidInputError("beta_prior_weight needs beta_prior_mean (the prior's centre)")
        if (self.beta_prior_weight is not None and len(self.beta_prior_weight) != len(self.beta_prior_mean)):
            raise InvalidInputError(f"beta_prior_weight has {len(self.beta_prior_weight)} entries, "
                                    f"beta_prior_mean {len(self.beta_prior_mean)}")
        return self


_FIELDS = tuple(SparseSettings.__dataclass_fields__)


def _settings(settings=None, **overrides):
    return make_settings(SparseSettings, settings, what="sparse-fit setting", **overrides)


# -- input checks ---------------------------------------------------------------------------------
def check_landmarks(landmarks, image_size=None, *, weights=None, margin=1.0, correspondence=None):
    """Validate landmarks (and optional weights) for fitting.

    Parameters
    ----------
    landmarks : (N, 2) array-like, pixels (N = 68 without a correspondence).
    image_size : (W, H) or None. Points further than ``margin`` image sizes outside the image are
        rejected (a sign of the wrong image or of normalised coordinates).
    weights : (N,) non-negative per-point weights or None.
    correspondence : LandmarkCorrespondence or None (the iBUG 68 scheme, jaw points 0-16 as contour).

    Returns
    -------
    landmarks (N, 2) float64, weights (N,) float64.

    Raises
    ------
    LandmarkFileError for a wrong shape, NaNs or points far outside the image;
    InvalidInputError for a bad image size or weights.
    """
    if correspondence is None:
        n, inner, scheme = N_LANDMARKS, np.arange(17, N_LANDMARKS), "the full iBUG 68-point scheme"
    else:
        n, inner = len(correspondence), np.nonzero(~correspondence.contour)[0]
        scheme = f"one point per point of the correspondence {correspondence.name!r}"
    try:
        L = np.asarray(landmarks, dtype=np.float64)
    except (TypeError, ValueError):
        raise LandmarkFileError(f"landmarks must be {n} numeric (x, y) pairs in pixels") from None
    if L.ndim != 2 or L.shape != (n, 2):
        raise LandmarkFileError(f"expected {n} landmarks of shape ({n}, 2), got shape {L.shape}; "
                                f"the fit needs {scheme}")
    if not np.all(np.isfinite(L)):
        bad = np.nonzero(~np.all(np.isfinite(L), axis=1))[0]
        raise LandmarkFileError(f"landmarks {bad.tolist()} are not finite (NaN or inf); "
                                f"give all {n} points (use weights=0 for missing ones)")
    if image_size is not None:
        try:
            W, H = (float(v) for v in image_size)
        except (TypeError, ValueError):
            raise InvalidInputError(f"image_size must be (width, height), got {image_size!r}") from None
        if not (W >= 8 and H >= 8 and np.isfinite(W) and np.isfinite(H)):
            raise InvalidInputError(f"image size must be at least 8x8 pixels, got {image_size}")
        out = ((L[:, 0] < -margin * W) | (L[:, 0] > (1 + margin) * W)
               | (L[:, 1] < -margin * H) | (L[:, 1] > (1 + margin) * H))
        if np.any(out):
            bad = np.nonzero(out)[0].tolist()
            which = f"landmarks {bad}" if len(bad) <= 8 else f"{len(bad)} of {n} landmarks (e.g. {bad[:4]})"
            raise LandmarkFileError(f"{which} lie far outside the {int(W)}x{int(H)} image; "
                                    f"are they in pixels of this image?")
        if np.ptp(L[:, 0]) < 2 and np.ptp(L[:, 1]) < 2:
            raise LandmarkFileError("the landmarks span less than 2 pixels; are they normalised to [0, 1]? "
                                    "give them in pixels")
    if weights is None:
        w = np.ones(n)
    else:
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InvalidInputError(f"weights must be {n} finite non-negative numbers")
        if np.count_nonzero(w[inner]) < 6:
            raise InvalidInputError("at least 6 inner (non-contour) landmarks need a positive weight")
    return L, w


# -- the problem: landmark bases, weights, residuals --------------------------------------------
class _Problem:
    """The landmark rows of the model, the observations and the weights (internal)."""

    def __init__(self, model, landmarks, weights, settings, correspondence=None):
        self.model = model
        self.s = settings
        self.L = np.ascontiguousarray(landmarks, dtype=np.float64)
        self.cache = _contour.candidate_cache(model, correspondence)
        self.correspondence = self.cache.correspondence
        w = np.array(weights, dtype=np.float64)
        w[self.correspondence.contour] *= settings.jaw_weight
        self.w = w
        self.n = len(w)
        self.K, self.M = model.n_identity, model.n_expression
        self.blend = model.expression_kind == "blendshape"
        self.names = list(model.expression_names)
        for nm in ("beta_prior_mean", "beta_prior_weight"):
            v = getattr(settings, nm)
            if v is not None and len(v) != self.M:
                raise InvalidInputError(f"{nm} has {len(v)} entries; the model has {self.M} expressions")
        self.set_correspondence(self.cache.landmark_index.copy())

    def set_correspondence(self, idx):
        """Use the cache rows ``idx`` (N,) as the landmarks' surface points. The kernels read the
        bases through ``idx`` from the cache itself (:attr:`E_rows`), so a change copies nothing
        but the means (a full gather of the bases took a tenth of a 478-point fit)."""
        c = self.cache
        self.corr = np.array(idx, np.int64)
        self.mu = c.mean[self.corr]

    @property
    def E_rows(self):
        """(N + C, 3, K + M) float32, the cache's bases, of which ``corr`` picks the landmarks' rows."""
        return self.cache.E_shape

    @property
    def Es(self):
        """(N, 3, K + M) the landmarks' bases (a gathered copy; the kernels index :attr:`E_rows`)."""
        return self.cache.E_shape[self.corr]

    def points(self, alpha, beta):
        """(N, 3) mm, the landmarks' model points of the shape ``(alpha, beta)``."""
        return _points_kernel(self.mu, self.E_rows, self.corr, np.ascontiguousarray(np.concatenate([alpha, beta]),
                                                                                  dtype=np.float64))

    # priors over the shape block [alpha, beta]
    def shape_priors(self):
        """``(p, m, lin, lo, hi, const)`` over ``[alpha, beta]``: the quadratic priors as one
        ``sum p (x - m)^2 + const`` (Tikhonov plus the expression prior), the linear (L1) term and
        the bounds."""
        s = self.s
        quad, l1 = generic_expression_prior(self.names, s, blend=self.blend)
        p = np.concatenate([np.full(self.K, s.lambda_identity), quad])
        m = np.zeros(self.K + self.M)
        const = 0.0
        if s.beta_prior_mean is not None and s.expression_prior_weight > 0:
            mu = np.asarray(s.beta_prior_mean, dtype=np.float64)
            c = np.ones(self.M) if s.beta_prior_weight is None else np.asarray(s.beta_prior_weight, np.float64)
            # p1 b^2 + p2 (b - mu)^2 = (p1 + p2) (b - p2 mu / (p1 + p2))^2 + p1 p2 mu^2 / (p1 + p2)
            p1, p2 = p[self.K:], s.expression_prior_weight * c
            tot = p1 + p2
            safe = np.where(tot > 0, tot, 1.0)
            m[self.K:] = np.where(tot > 0, p2 * mu / safe, 0.0)
            const = float(np.sum(np.where(tot > 0, p1 * p2 * mu * mu / safe, 0.0)))
            p[self.K:] = tot
        lin = np.zeros(self.K + self.M)
        lo = np.full(self.K + self.M, -np.inf)
        hi = np.full(self.K + self.M, np.inf)
        if self.blend:
            lin[self.K:] = l1
            lo[self.K:] = 0.0
            hi[self.K:] = 1.0
        return p, m, lin, lo, hi, const


def generic_expression_prior(names, settings=None, *, blend=True):
    """The sparse fit's generic prior on each expression coefficient.

    Parameters
    ----------
    names : sequence of M expression names (the model's).
    settings : :class:`SparseSettings`, a dict of its fields, or None (its defaults).
    blend : bool, the model's expressions are blendshapes (weights in [0, 1]; False: PCA modes,
        no L1 term and no extra weight for unobservable shapes).

    Returns
    -------
    quad : (M,) float64, the weights of ``quad * beta^2`` (``lambda_expression``, times
        ``unobservable_weight`` for the shapes 2D landmarks do not see).
    l1 : (M,) float64, the weights of ``l1 * beta`` (``expression_l1``, scaled alike; zeros unless
        ``blend``).
    """
    s = _settings(settings)
    scale = np.ones(len(names))
    if blend:
        scale[unobservable_mask(names)] = s.unobservable_weight
    return s.lambda_expression * scale, (s.expression_l1 * scale if blend else np.zeros(len(names)))


def unobservable_mask(names):
    """(M,) bool: which expression names start with one of :data:`LANDMARK_UNOBSERVABLE`."""
    return _unobservable_mask(tuple(names)).copy()


@functools.lru_cache(maxsize=16)
def _unobservable_mask(names):
    # once per model's name list: every stage of every fit asks
    return np.array([n.startswith(LANDMARK_UNOBSERVABLE) for n in names], bool)


def _camera_from(cam0, x):
    """Camera from the fit's camera vector ``x = (rvec (3), u, v, log s, log f)``.

    ``u = t_x / t_z`` and ``v = t_y / t_z`` place the model origin in the image, ``s = f / t_z``
    (px per mm) is the image scale and ``f`` the focal length, so that ``log f`` alone only changes
    the perspective distortion: this removes most of the focal-length / distance ambiguity from
    the solver's valley.
    """
    f = float(np.exp(x[6]))
    tz = float(np.exp(x[6] - x[5]))
    return Camera(rvec=x[:3], t=(x[3] * tz, x[4] * tz, tz), focal_px=f, cx=cam0.cx, cy=cam0.cy,
                  width=cam0.width, height=cam0.height)


class _CamParams:
    """The projection parameters :func:`_data_block` reads, without building a validated
    :class:`Camera` at every solver evaluation (a non-finite trial step gives a non-finite
    energy, which the solver rejects, instead of an error)."""

    __slots__ = ("rvec", "t", "focal_px", "cx", "cy", "cam0", "x")

    def __init__(self, cam0, x):
        f = np.exp(x[6])
        tz = np.exp(x[6] - x[5])
        self.rvec = np.ascontiguousarray(x[:3], dtype=np.float64)
        self.t = np.array([x[3] * tz, x[4] * tz, tz])
        self.focal_px, self.cx, self.cy = float(f), cam0.cx, cam0.cy
        self.cam0, self.x = cam0, x

    @property
    def R(self):
        """(3, 3) model-to-camera rotation, :attr:`Camera.R`'s formula in NumPy (the compiled
        ``camera_rotation`` is a kernel helper, slow to call from Python)."""
        return FLIP @ rodrigues(self.rvec)

    def camera(self):
        """The validated :class:`Camera` (:func:`_camera_from`)."""
        return _camera_from(self.cam0, self.x)


def _cam_vector(cam):
    tz = cam.t[2]
    return np.concatenate([cam.rvec, [cam.t[0] / tz, cam.t[1] / tz, np.log(cam.focal_px / tz),
                                      np.log(cam.focal_px)]])


def _model_point(mu, Es, x, n, e):
    """``mu[n] + Es[e] @ x`` (3 floats). Compiled with re-association allowed, so that the three
    dot products vectorise (twice as fast as the ordered sums; the result moves by round-off)."""
    p0 = 0.0
    p1 = 0.0
    p2 = 0.0
    for k in range(x.shape[0]):
        p0 += Es[e, 0, k] * x[k]
        p1 += Es[e, 1, k] * x[k]
        p2 += Es[e, 2, k] * x[k]
    return mu[n, 0] + p0, mu[n, 1] + p1, mu[n, 2] + p2


def _points_python(mu, Es, idx, x):
    """(N, 3) model points ``mu_n + Es[idx_n] x`` (:func:`_model_point`), compiled."""
    N = mu.shape[0]
    X = np.empty((N, 3))
    for n in range(N):
        X[n, 0], X[n, 1], X[n, 2] = model_point(mu, Es, x, n, idx[n])
    return X


def _data_python(rvec, t, f, cx, cy, mu, Es, idx, x, L, w, sigma, huber, want_cam, want_shape, want_jac):
    """Residuals, Jacobian and data energy of :func:`_data_block` as plain loops over the points
    (compiled, :func:`fxlab.core.numba_cache.compile_kernels`: the NumPy version spent most of its
    time in the overhead of small array operations). The projection and its Jacobians come from :mod:`fxlab.camera.kernels`.

    The model points are ``X_n = mu_n + Es_{idx_n} x`` (``x`` of length 0: ``X = mu``), formed point
    by point in the same pass that reads the bases ``Es_{idx_n}`` for the Jacobian; ``idx`` (N,)
    picks each landmark's rows of the candidate cache, so a changed contour choice copies no bases. ``want_jac`` False returns an
    empty (0, 0) Jacobian: the solver asks for it only at accepted points (:func:`_lazy`).
    ``huber`` > 0 is the Huber threshold in px (0: squared loss): the IRLS weight of point ``n`` is
    ``h = min(1, huber / e_n)`` and its energy ``rho = e^2`` (``e <= huber``) or
    ``2 huber e - huber^2``. The camera columns are those of the fit's camera vector
    ``(rvec, u, v, log s, log f)`` (:func:`_camera_from`).
    """
    N = mu.shape[0]
    KM = Es.shape[2]
    nx = x.shape[0]
    nc = 7 if want_cam else 0
    ncol = nc + (KM if want_shape else 0)
    R, dR = _ck.camera_rotation(rvec)
    r = np.empty(2 * N)
    J = np.empty((2 * N, ncol)) if want_jac else np.empty((0, 0))
    e_data = 0.0
    uv = np.empty(2)
    Dt = np.empty((2, 3))
    Dr = np.empty((2, 3))
    Dp = np.empty((2, 3))
    for n in range(N):
        row = idx[n]
        if nx > 0:
            p0, p1, p2 = model_point(mu, Es, x, n, row)
        else:
            p0, p1, p2 = mu[n, 0], mu[n, 1], mu[n, 2]
        _, _, _, xn, yn = _ck.project_point(R, dR, t, f, cx, cy, p0, p1, p2, uv, Dt, Dr, Dp)
        du = uv[0] - L[n, 0]
        dv = uv[1] - L[n, 1]
        e2 = du * du + dv * dv
        h, rho = 1.0, e2
        if huber > 0.0:
            e = np.sqrt(e2)
            if e > huber:
                h, rho = huber / max(e, 1e-300), 2.0 * huber * e - huber * huber
        e_data += w[n] * rho
        sw = np.sqrt(w[n] * h) / sigma
        r[2 * n] = du * sw
        r[2 * n + 1] = dv * sw
        if not want_jac:
            continue
        if want_cam:
            for i in range(3):
                J[2 * n, i] = Dr[0, i] * sw
                J[2 * n + 1, i] = Dr[1, i] * sw
            tz = t[2]
            # d uv / d(u, v, log s, log f) through t = (u tz, v tz, tz), tz = f / s
            Jt0 = Dt[0, 0] * t[0] + Dt[0, 1] * t[1] + Dt[0, 2] * t[2]
            Jt1 = Dt[1, 0] * t[0] + Dt[1, 1] * t[1] + Dt[1, 2] * t[2]
            J[2 * n, 3] = Dt[0, 0] * tz * sw
            J[2 * n + 1, 3] = Dt[1, 0] * tz * sw
            J[2 * n, 4] = Dt[0, 1] * tz * sw
            J[2 * n + 1, 4] = Dt[1, 1] * tz * sw
            J[2 * n, 5] = -Jt0 * sw
            J[2 * n + 1, 5] = -Jt1 * sw
            J[2 * n, 6] = (Jt0 + xn * f) * sw
            J[2 * n + 1, 6] = (Jt1 + yn * f) * sw
        if want_shape:
            a0, a1, a2 = Dp[0, 0] * sw, Dp[0, 1] * sw, Dp[0, 2] * sw
            b0, b1, b2 = Dp[1, 0] * sw, Dp[1, 1] * sw, Dp[1, 2] * sw
            for k in range(KM):
                e0, e1_, e2_ = Es[row, 0, k], Es[row, 1, k], Es[row, 2, k]
                J[2 * n, nc + k] = a0 * e0 + a1 * e1_ + a2 * e2_
                J[2 * n + 1, nc + k] = b0 * e0 + b1 * e1_ + b2 * e2_
    return r, J, e_data / (sigma * sigma)


_kernels = compile_kernels(__name__, {"model_point": (_model_point, None, {"fastmath": {"reassoc", "contract"}}),
                                      "_points_kernel": (_points_python, "f8[:, ::1](f8[:, ::1], f4[:, :, ::1], i8[::1], "
                                                                         "f8[::1])", {}),
                                      "_data_kernel": (
    _data_python, "Tuple((f8[::1], f8[:, ::1], f8))(f8[::1], f8[::1], f8, f8, f8, f8[:, ::1], f4[:, :, ::1], i8[::1], "
                   "f8[::1], f8[:, ::1], f8[::1], f8, f8, b1, b1, b1)", {})})
model_point = _kernels.model_point
_points_kernel = _kernels._points_kernel
_data_kernel = _kernels._data_kernel

_NO_SHAPE = np.zeros(0)


def _huber(prob):
    return prob.s.huber_k * prob.s.landmark_sigma if prob.s.robust == "huber" else 0.0


def _data_block(prob, cam, X, want_cam, want_shape):
    """Residuals (2N,), Jacobian (2N, n) (camera block, then shape block) and data energy at
    model points X (N, 3)."""
    return _data_kernel(cam.rvec, cam.t, float(cam.focal_px), float(cam.cx), float(cam.cy), np.ascontiguousarray(X),
                        prob.E_rows, prob.corr, _NO_SHAPE, prob.L, prob.w, float(prob.s.landmark_sigma), float(_huber(prob)),
                        bool(want_cam), bool(want_shape), True)


def _lazy(prob, cam, mu, x, want_cam, want_shape, cols=None):
    """``(r, J, e)`` for :func:`~fxlab.fitting.solver.levenberg_marquardt` at the points ``mu + Es x``
    (``x`` empty: at ``mu``), with ``J`` a callable: the solver forms the Jacobian only at the
    points it accepts, not at rejected trial steps nor at the last one. ``cols`` selects Jacobian
    columns (a fixed focal length drops the log-f column)."""
    args = (cam.rvec, cam.t, float(cam.focal_px), float(cam.cx), float(cam.cy), np.ascontiguousarray(mu), prob.E_rows,
            prob.corr, np.ascontiguousarray(x), prob.L, prob.w,
            float(prob.s.landmark_sigma), float(_huber(prob)), bool(want_cam), bool(want_shape))
    r, _, e = _data_kernel(*args, False)

    def jacobian():
        J = _data_kernel(*args, True)[1]
        return J if cols is None else J[:, cols]

    return r, jacobian, e


#: Largest estimated relative error of a Gauss-Newton step that float32 may add to the shape
#: block of the normal matrix (:func:`_normal_matrix`): at 0.1 every step still shrinks the error
#: of the exact step tenfold, so convergence holds. An estimate, not a worst case: the rounding of
#: a sum over ``m`` rows grows about like ``sqrt(m)`` (random rounding; ``m`` in the worst case),
#: which the estimate leaves out.
F32_STEP_ERROR = 0.1


def _normal_matrix(J, nc, prior_min):
    """``J^T J`` (n, n) of a Jacobian whose first ``nc`` columns are the camera's.

    The camera rows and columns are formed in float64; the shape block ``J_s^T J_s``, the largest
    product, in float32 (half the time) when that is safe: the block's condition number (with the
    shape priors, smallest weight ``prior_min``) is at most ``trace / prior_min``, and float32's
    rounding moves a step by about ``eps * trace / prior_min`` of its length (an estimate, see
    :data:`F32_STEP_ERROR`); above :data:`F32_STEP_ERROR` (a small ``landmark_sigma`` makes the
    data term dominate the priors) the block is formed in float64. The trace is computed first, so
    only the block it selects is formed. The solver forms
    the gradient in float64, so the minimum does not depend on it.

    Parameters
    ----------
    J : (m, n) float64 array, the Jacobian (camera columns first).
    nc : int, number of camera columns.
    prior_min : float, smallest weight of the shape priors (same units as ``J^T J``).

    Returns
    -------
    (n, n) float64 array.
    """
    n = J.shape[1]
    H = np.empty((n, n))
    Jc = J[:, :nc]
    H[:nc] = Jc.T @ J
    H[nc:, :nc] = H[:nc, nc:].T
    Js = J[:, nc:]
    Js32 = Js.astype(np.float32)
    # the trace, the sum of squares of the shape columns, in float32: its rounding (relative, about
    # eps32 * log2(m n)) is far inside the test's margin, an order-of-magnitude bound
    trace = float(np.einsum("ij,ij->", Js32, Js32))
    H[nc:, nc:] = Js32.T @ Js32 if np.finfo(np.float32).eps * trace <= F32_STEP_ERROR * prior_min else Js.T @ Js
    return H


def warmup():
    """Compile (or load from numba's disk cache) the sparse fit's kernels (the solver's, the data
    kernel and the contour choice), so that timings leave the JIT out. Called by the benchmark; a first fit does the same implicitly."""
    _lm_warmup()
    X = np.zeros((1, 3))
    E = np.zeros((1, 3, 2), np.float32)
    _data_kernel(np.full(3, 0.1), np.array([0.0, 0.0, 400.0]), 500.0, 0.0, 0.0, X, E, np.zeros(1, np.int64),
                 np.ones(2), np.zeros((1, 2)), np.ones(1), 1.0, 0.0, True, True, True)
    _points_kernel(X, E, np.zeros(1, np.int64), np.ones(2))
    _contour._pick_kernel(np.eye(3), np.array([0.0, 0.0, 400.0]), 500.0, 0.0, 0.0, X, np.array([[0.0, 0.0, -1.0]]),
                          np.zeros((1, 1), np.int64), np.ones((1, 1), bool), np.array([[1.0, 0.0, 0.0]]), 0.0)


# -- stages ---------------------------------------------------------------------------------------
def _new_fit(model, L, w, cam, alpha, beta, s, prob):
    fit = SparseFit(camera=cam, alpha=alpha, beta=beta, expression_names=list(model.expression_names),
                    landmarks=L, landmarks_fit=np.zeros_like(L), correspondence=prob.cache.ids[prob.corr], weights=w,
                    settings=_settings_dict(s), landmark_correspondence=prob.correspondence)
    return fit


def _settings_dict(s):
    # the fields are scalars, strings or None: a shallow copy equals dataclasses.asdict, faster
    return {k: getattr(s, k) for k in _FIELDS}


def _finish(prob, fit, cam, alpha, beta, stage, energy, n_iter, t0):
    out = fit.copy()
    out.camera, out.alpha, out.beta = cam, alpha, beta
    out.correspondence = prob.cache.ids[prob.corr]
    out.landmark_correspondence = prob.correspondence
    out.landmarks_fit = cam.project(prob.points(alpha, beta))
    out.energy[stage] = energy
    out.iterations[stage] = n_iter
    out.timings_ms[stage] = 1e3 * (time.perf_counter() - t0)
    out.settings = _settings_dict(prob.s)
    return out


@with_blas_threads
def initial_fit(model, landmarks, image_size, *, init=None, weights=None, settings=None, correspondence=None,
                **kw):
    """Stage 0: the starting camera (mean face, ``alpha = beta = 0``) as a :class:`SparseFit`.

    Parameters
    ----------
    model : MorphableModel (with 68 landmark ids unless ``correspondence`` is given).
    landmarks : (N, 2) pixels.
    image_size : (W, H) pixels.
    init : ``"pnp"`` (SQPnP on the mean face's landmarks with a field-of-view search) or
        ``"seed"`` (frontal, 40 cm, 60 degrees); default: ``settings.init`` (``"pnp"``).
    weights : (N,) per-point weights or None.
    settings : SparseSettings or None; ``**kw`` override its fields.
    correspondence : LandmarkCorrespondence or None: where each landmark lies on the model's
        surface (default: the model's 68 landmark vertices, jaw points 0-16 as contour). The later
        stages take it from the fit.

    Returns
    -------
    SparseFit (stage ``"init"`` in ``timings_ms``).
    """
    t0 = time.perf_counter()
    if init is not None:
        kw["init"] = init
    s = _settings(settings, **kw)
    prob, L, w, cam = _initial(model, landmarks, image_size, weights, s, correspondence)
    fit = _new_fit(model, L, w, cam, np.zeros(model.n_identity), np.zeros(model.n_expression), s, prob)
    return _finish(prob, fit, cam, fit.alpha, fit.beta, "init", [], 0, t0)


def _initial(model, landmarks, image_size, weights, s, correspondence):
    """The problem of a fit and its starting camera: ``(prob, landmarks (N, 2), weights (N,), camera)``."""
    if correspondence is None:
        correspondence = LandmarkCorrespondence.ibug68(model)
    L, w = check_landmarks(landmarks, image_size, weights=weights, correspondence=correspondence)
    prob = _Problem(model, L, w, s, correspondence)
    W, H = int(image_size[0]), int(image_size[1])
    if s.init == "seed":
        cam = seed_camera((W, H))
    else:
        mu = prob.mu
        # every point with a weight: on synthetic faces with random expressions all 68 gave a median
        # pose error of 2.4 deg against 6.6 for the inner points 17-67 (the jaw carries the depth)
        sel = np.nonzero(w > 0)[0]
        if s.focal_px is not None:
            cam = pnp_camera(mu[sel], L[sel], (W, H), fov_candidates=(fov_from_focal(s.focal_px, W),))
        else:
            cam = pnp_camera(mu[sel], L[sel], (W, H))
    if s.focal_px is not None:
        cam = replace(cam, focal_px=float(s.focal_px))
    return prob, L, w, cam


def _update_contour(prob, cam, alpha, beta):
    """Re-choose the jaw contour (``jaw="contour"``) at this state; True when the choice changed."""
    new = _contour.choose_contour(prob.cache, cam, alpha, beta)
    changed = not np.array_equal(new, prob.corr)
    if changed:
        prob.set_correspondence(new)
    return changed


def _rounds(prob, cam, alpha, beta, run_once):
    """One LM solve ``run_once(cam, alpha, beta, hook)`` with the jaw correspondences chosen at the
    start and, with ``jaw="contour"``, re-chosen at every accepted point (``hook(cam, alpha, beta,
    E) -> changed``, at most ``contour_rounds - 1`` changes). The energy list jumps where they
    change. Re-choices can cycle between two sets, so the state of lowest energy is returned: the
    solve's end, or a point where the correspondences were about to change. Returns ``(cam,
    alpha, beta, energies, iterations)``."""
    hook, best = None, []
    if prob.s.jaw == "contour":
        _update_contour(prob, cam, alpha, beta)
        left = [prob.s.contour_rounds - 1]

        def hook(c, a, b, e):
            if left[0] <= 0:
                return False
            old = prob.corr.copy()
            if not _update_contour(prob, c, a, b):
                return False
            left[0] -= 1
            if not best or e < best[0]:
                best[:] = [e, c, a.copy(), b.copy(), old]
            return True

    cam, alpha, beta, res = run_once(cam, alpha, beta, hook)
    if best and best[0] < res.energy[-1]:
        _, cam, alpha, beta, corr = best
        prob.set_correspondence(corr)
        if isinstance(cam, _CamParams):
            cam = cam.camera()
    return cam, alpha, beta, list(res.energy), res.n_iter


def _problem_for(model, fit, settings, kw):
    base = dict(fit.settings) if fit.settings else {}
    s = _settings(SparseSettings(**{k: v for k, v in base.items() if k in SparseSettings.__dataclass_fields__})
                  if settings is None else settings, **kw)
    prob = _Problem(model, fit.landmarks, fit.weights, s, fit.landmark_correspondence)
    # keep the contour choices found so far (vertex ids; a point's own row where it is not a candidate)
    c = prob.cache
    if len(fit.correspondence) == prob.n:
        idx = c.landmark_index.copy()
        for j, pos in c.rows.items():
            hit = pos[c.ids[pos] == fit.correspondence[j]]
            if len(hit) and fit.correspondence[j] >= 0:
                idx[j] = hit[0]
        prob.set_correspondence(idx)
    return prob


def _focal_prior(s, cam):
    """Prior weight and mean (7,) over the camera vector: only on log f, when enabled."""
    pw, pm = np.zeros(7), np.zeros(7)
    if s.fov_prior_deg is not None and not s.fix_focal and s.focal_px is None:
        pw[6] = 1.0 / s.fov_prior_sigma ** 2
        pm[6] = np.log(focal_from_fov(s.fov_prior_deg, cam.width))
    return pw, pm


@with_blas_threads
def fit_camera(model, fit, *, settings=None, **kw):
    """Stage 1: camera (rotation, translation, focal length) with the shape of ``fit`` held fixed.

    Levenberg-Marquardt over ``(rvec, t, log f)`` with the analytic Jacobians of
    :meth:`Camera.jacobians`; the principal point stays at the image centre.

    Parameters
    ----------
    model : MorphableModel.
    fit : SparseFit, e.g. from :func:`initial_fit` (its camera is the start).
    settings, **kw : SparseSettings fields (``landmark_sigma``, ``jaw``, ``robust``, ``fix_focal``, ...).

    Returns
    -------
    SparseFit with stage ``"camera"`` in ``energy``, ``iterations`` and ``timings_ms``.
    """
    t0 = time.perf_counter()
    prob = _problem_for(model, fit, settings, kw)
    cam, alpha, beta, energy, n_iter = _camera_stage(prob, fit.camera, fit.alpha, fit.beta)
    return _finish(prob, fit, cam, alpha, beta, "camera", energy, n_iter, t0)


def _camera_stage(prob, cam, alpha, beta):
    """:func:`fit_camera` on a problem: ``(camera, alpha, beta, energies, iterations)``."""
    fix_f = prob.s.fix_focal or prob.s.focal_px is not None

    def run_once(cam, alpha, beta, hook):
        X = [np.ascontiguousarray(prob.points(alpha, beta))]  # the shape's points at the current correspondences
        cam0 = cam
        cols = slice(0, 6) if fix_f else None
        x0 = _cam_vector(cam)

        def full(v):
            return np.r_[v, x0[6]] if fix_f else v

        def fun(v):
            return _lazy(prob, _CamParams(cam0, full(v)), X[0], _NO_SHAPE, True, False, cols)

        def update(v, e):
            if not hook(_CamParams(cam0, full(v)), alpha, beta, e):
                return False
            X[0] = np.ascontiguousarray(prob.points(alpha, beta))
            return True

        pw, pm = _focal_prior(prob.s, cam0)
        nc = 6 if fix_f else 7
        res = levenberg_marquardt(fun, x0[:nc], prior_weight=None if fix_f else pw, prior_mean=None if fix_f else pm,
                                  max_iter=prob.s.max_iter_camera, ftol=prob.s.ftol, extrapolate=True,
                                  update=None if hook is None else update, predict=True)
        return _camera_from(cam0, full(res.x)), alpha, beta, res

    return _rounds(prob, cam, alpha, beta, run_once)


@with_blas_threads
def fit_shape(model, fit, *, settings=None, **kw):
    """Stage 2: identity and expression with the camera of ``fit`` held fixed.

    Gauss-Newton on the linearised projection (``d_points`` Jacobian times the landmark bases) with
    the Tikhonov priors; blendshape weights stay in [0, 1] (each step is a box-constrained
    least-squares problem). Damping starts tiny, so this is Gauss-Newton unless a step fails.

    Returns
    -------
    SparseFit with stage ``"shape"``.
    """
    t0 = time.perf_counter()
    prob = _problem_for(model, fit, settings, kw)
    cam, alpha, beta, energy, n_iter = _shape_stage(prob, fit.camera, fit.alpha, fit.beta)
    return _finish(prob, fit, cam, alpha, beta, "shape", energy, n_iter, t0)


def _shape_stage(prob, cam, alpha, beta):
    """:func:`fit_shape` on a problem: ``(camera, alpha, beta, energies, iterations)``."""
    p, m, lin, lo, hi, const = prob.shape_priors()
    K = prob.K

    def run_once(cam, alpha, beta, hook):
        def fun(x):
            r, J, e = _lazy(prob, cam, prob.mu, x, False, True)
            return r, J, e + const

        res = levenberg_marquardt(fun, np.r_[alpha, beta], prior_weight=p, prior_mean=m, linear=lin, lower=lo,
                                  upper=hi,
                                  max_iter=prob.s.max_iter_shape, ftol=prob.s.ftol, extrapolate=True, damping=1e-8, predict=True,
                                  update=None if hook is None else lambda x, e: hook(cam, x[:K], x[K:], e))
        return cam, res.x[:K].copy(), res.x[K:].copy(), res

    return _rounds(prob, cam, alpha, beta, run_once)


@with_blas_threads
def fit_joint(model, fit, *, settings=None, **kw):
    """Stage 3: camera, identity and expression refined together (bounded Levenberg-Marquardt).

    Returns
    -------
    SparseFit with stage ``"joint"``.
    """
    t0 = time.perf_counter()
    prob = _problem_for(model, fit, settings, kw)
    cam, alpha, beta, energy, n_iter = _joint_stage(prob, fit.camera, fit.alpha, fit.beta)
    return _finish(prob, fit, cam, alpha, beta, "joint", energy, n_iter, t0)


def _joint_stage(prob, cam, alpha, beta):
    """:func:`fit_joint` on a problem: ``(camera, alpha, beta, energies, iterations)``."""
    p_s, m_s, lin_s, lo_s, hi_s, const = prob.shape_priors()
    prior_min = float(np.min(p_s, initial=np.inf))  # of the float32 test in _normal_matrix
    fix_f = prob.s.fix_focal or prob.s.focal_px is not None
    nc = 6 if fix_f else 7
    pw, pm = _focal_prior(prob.s, cam)
    p = np.r_[pw[:nc], p_s]
    m0 = np.r_[pm[:nc], m_s]
    lin = np.r_[np.zeros(nc), lin_s]
    lo = np.r_[np.full(nc, -np.inf), lo_s]
    hi = np.r_[np.full(nc, np.inf), hi_s]
    K = prob.K

    def run_once(cam, alpha, beta, hook):
        cam0 = cam
        logf = np.log(cam0.focal_px)

        def unpack(x, make=_camera_from):
            xc = np.r_[x[:6], logf] if fix_f else x[:7]
            return make(cam0, xc), x[nc:nc + K], x[nc + K:]

        cols = np.r_[0:6, 7:7 + K + prob.M] if fix_f else None

        def fun(x):
            xc = np.r_[x[:6], logf] if fix_f else x[:7]
            r, J, e = _lazy(prob, _CamParams(cam0, xc), prob.mu, x[nc:], True, True, cols)
            return r, J, e + const

        x0 = np.r_[_cam_vector(cam)[:nc], alpha, beta]
        res = levenberg_marquardt(fun, x0, prior_weight=p, prior_mean=m0, linear=lin, lower=lo, upper=hi,
                                  max_iter=prob.s.max_iter_joint, ftol=prob.s.ftol, extrapolate=True,
                                  update=None if hook is None else lambda x, e: hook(*unpack(x, _CamParams), e),
                                  normal=lambda J: _normal_matrix(J, nc, prior_min), predict=True)
        c, a, b = unpack(res.x)
        return c, a.copy(), b.copy(), res

    return _rounds(prob, cam, alpha, beta, run_once)


@with_blas_threads
def fit_landmarks(model, landmarks, image_size, *, landmark_sigma=None, jaw=None, robust=None, init=None,
                  weights=None, settings=None, correspondence=None, **kw):
    """The whole sparse fit: initial camera, camera, joint refinement (and the camera-fixed shape
    stage before it with ``shape_stage=True``).

    Parameters
    ----------
    model : MorphableModel with 68 landmark ids (e.g. ``fxlab.load_model()``).
    landmarks : (68, 2) image points in pixels (iBUG order, 0-based, pixel centres at integers).
    image_size : (W, H) pixels.
    landmark_sigma : float px, assumed landmark noise (default ``SparseSettings.landmark_sigma``).
    jaw : ``"contour"`` or ``"fixed"`` (default contour).
    robust : None or ``"huber"``.
    init : ``"pnp"`` or ``"seed"``.
    weights : (68,) (or (N,)) per-point weights from the detector, or None.
    settings : SparseSettings; ``**kw`` override any of its fields.
    correspondence : LandmarkCorrespondence or None: N landmarks of any scheme, each a triangle and
        barycentric coordinates on the model's surface, with their contour (silhouette) points;
        default the model's 68 landmark vertices with the jaw 0-16 as contour.

    Returns
    -------
    SparseFit with the energies, iterations and timings of the stages ``init``, ``camera``,
    ``shape`` (empty, 0 and 0 ms unless ``shape_stage``), ``joint`` and ``total`` (ms).

    Examples
    --------
    >>> import fxlab
    >>> from fxlab.fitting import fit_landmarks, synthetic_face
    >>> model = fxlab.load_model()                                 # doctest: +SKIP
    >>> face = synthetic_face(model, seed=0, noise_px=1.0)         # doctest: +SKIP
    >>> fit = fit_landmarks(model, face.noisy, (512, 512))          # doctest: +SKIP
    >>> fit.rmse_px < 2                                            # doctest: +SKIP
    True
    """
    t0 = time.perf_counter()
    over = {k: v for k, v in dict(landmark_sigma=landmark_sigma, jaw=jaw, init=init).items() if v is not None}
    if robust is not None:
        over["robust"] = robust
    s = _settings(settings, **over, **kw)
    # the stages of initial_fit, fit_camera, fit_shape and fit_joint on one problem (each of those
    # rebuilds it from the fit it is given, which here would only repeat work)
    prob, L, w, cam = _initial(model, landmarks, image_size, weights, s, correspondence)
    alpha, beta = np.zeros(model.n_identity), np.zeros(model.n_expression)
    fit = _new_fit(model, L, w, cam, alpha, beta, s, prob)
    fit.energy["init"], fit.iterations["init"] = [], 0
    t = time.perf_counter()
    fit.timings_ms["init"] = 1e3 * (t - t0)
    for stage, run in (("camera", _camera_stage), ("shape", _shape_stage), ("joint", _joint_stage)):
        if stage == "shape" and not s.shape_stage:
            fit.energy[stage], fit.iterations[stage], fit.timings_ms[stage] = [], 0, 0.0
            continue
        cam, alpha, beta, fit.energy[stage], fit.iterations[stage] = run(prob, cam, alpha, beta)
        t, t_prev = time.perf_counter(), t
        fit.timings_ms[stage] = 1e3 * (t - t_prev)
    fit.camera, fit.alpha, fit.beta = cam, alpha, beta
    fit.correspondence = prob.cache.ids[prob.corr]
    fit.landmarks_fit = cam.project(prob.points(alpha, beta))
    fit.timings_ms["total"] = 1e3 * (time.perf_counter() - t0)
    return fit


# -- the reference: MAP shape given the true camera -----------------------------------------------
def map_shape_given_camera(model, landmarks, camera, *, landmark_sigma=1.0, beta_mean=None, beta_cov=None,
                           n_iter=5, correspondence=None):
    """MAP identity and expression with a known camera under Gaussian priors (the accuracy reference).

    Minimises ``sum_j |Pi(v_j) - f_j|^2 / sigma^2 + |alpha|^2 + (beta - m)^T C^-1 (beta - m)`` by
    Gauss-Newton (the projection is nonlinear only through the perspective divide), without
    bounds: with the true camera, the true noise sigma and the true first two moments of the
    expression distribution this is the linear minimum-mean-square-error estimate, i.e. the best
    any fit that uses only the 68 landmarks can do on average, up to the nonlinearity.

    Parameters
    ----------
    model : MorphableModel.
    landmarks : (68, 2) px.
    camera : Camera (the true one).
    landmark_sigma : float px.
    beta_mean : (M,) prior mean of beta (default 0); beta_cov : (M, M) prior covariance (default I).
    n_iter : int, Gauss-Newton iterations.
    correspondence : (68,) vertex ids (default the model's landmark ids).

    Returns
    -------
    alpha (K,), beta (M,).
    """
    L, _ = check_landmarks(landmarks)
    ids = model.landmark_ids if correspondence is None else np.asarray(correspondence)
    mu, Ei, Ee = model.subset(ids)
    K, M = model.n_identity, model.n_expression
    m = np.zeros(M) if beta_mean is None else np.asarray(beta_mean, float)
    C = np.eye(M) if beta_cov is None else np.asarray(beta_cov, float)
    Cinv = np.linalg.inv(C + 1e-6 * np.eye(M))
    P = np.zeros((K + M, K + M))
    P[:K, :K] = np.eye(K)
    P[K:, K:] = Cinv
    x = np.r_[np.zeros(K), m]
    E = np.concatenate([Ei, Ee], axis=2)  # (68, 3, K+M)
    for _ in range(n_iter):
        X = mu + E @ x
        jac = camera.jacobians(X)
        A = np.einsum("nac,nck->nak", jac["d_points"], E).reshape(2 * N_LANDMARKS, -1) / landmark_sigma
        b = (L - jac["uv"]).reshape(-1) / landmark_sigma + A @ x
        prior_c = np.r_[np.zeros(K), Cinv @ m]
        x = np.linalg.solve(A.T @ A + P, A.T @ b + prior_c)
    return x[:K], x[K:]
