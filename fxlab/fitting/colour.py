"""Colour and lighting from a photo: the dense fit's linear stage (the seed's section 3.2.2).

Every visible projected vertex reads the photo bilinearly (the seed's equation 6). The image is
**linearised** first (sRGB -> linear RGB) because the image formation model is
``image_srgb = linear_to_srgb(albedo * shading)`` with per-vertex albedo ``a`` and spherical-harmonic
shading ``s(n) = sh_basis(n) @ L`` of the vertex normal ``n`` in the **camera frame**
(``docs/conventions.md``). With the geometry fixed, the colour at sampled vertex ``i``, channel
``c`` is bilinear in the unknowns:

    I_ic  ~  (abar_ic + A_ic gamma) * (Y(n_i) . L_c)

so :func:`solve_colour` alternates two regularised linear least-squares problems:

1. albedo given light: ``min_gamma  sum_ic (s_ic (abar_ic + A_ic gamma) - I_ic)^2 + w_albedo * n * |gamma|^2``
2. light given albedo: ``min_L  sum_ic (a_ic Y_i L_c - I_ic)^2 + w_light * n * |L - L_prior|^2``

(``n`` = number of samples, so the weights do not depend on the image size), once, as the start of
a Gauss-Newton iteration on both together (alternation alone crawls along the albedo-light valley),
iteratively re-weighted with a Huber weight on each vertex's colour residual. Albedo and light are
only determined up to a per-channel scale ``k_c`` (``a k_c`` and ``L / k_c`` give the same image);
the albedo prior ``N(0, 1)`` on ``gamma`` pins it near the model's mean albedo.

:func:`fit_vertex_colours` is the seed's variant: the per-vertex colour is the sampled colour
itself, no lighting (shading 1), and the albedo model only fills in the vertices nobody sees.

This module holds the linear solves and their result; the skin and drawn-triangle selections live
with the model (:func:`fxlab.model.morphable.skin_vertex_ids`, :func:`~fxlab.model.morphable.render_triangles`),
visibility, occlusion-safe sampling and rendering in :mod:`fxlab.render.visibility`, ambient
occlusion in :mod:`fxlab.render.occlusion` (their names stay importable from here).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InvalidInputError
from ..core.settings import make_settings
from ..core.images import as_rgb_float, srgb_to_linear
from ..model.morphable import render_triangles, skin_vertex_ids  # noqa: F401  (re-exported for callers)
from ..render import sh as _sh
from ..render.occlusion import ambient_occlusion  # noqa: F401  (re-exported for callers)
from ..render.visibility import (SATURATION, camera_normals, render_colours, sample_vertices,  # noqa: F401
                                 visibility)
from .blas import blas_threads

#: Default weight of the albedo prior (per sample; see the module docstring).
W_ALBEDO = 1e-6
#: Default weight pulling the SH lighting towards its prior (per sample, tiny: keeps the 9x3 solve
#: well posed when few normals are seen).
W_LIGHT = 1e-7


@dataclass(frozen=True)
class ColourSettings:
    """Named weights and switches of the colour and lighting solve (:func:`solve_colour`).

    Attributes
    ----------
    w_albedo : float (default :data:`W_ALBEDO` = 1e-6), weight of the albedo prior ``|gamma|^2``
        per sample.
    w_light : float (default :data:`W_LIGHT` = 1e-7), weight of ``|L - L_prior|^2`` per sample.
    n_iter : int (default 6), Gauss-Newton iterations after one alternation.
    tol : float (default 1e-7), stop when the RMS residual changes less than this.
    min_cos : float (default 0.2), skip grazing vertices, ``cos(normal, line of sight) <= min_cos``
        (their colours mix with the background).
    huber : float or None (default 0.05, linear RGB), robust threshold on each vertex's colour
        residual: samples off by more (hair, shadows, highlights) get weight ``huber / |r|``.
    blas_threads : int or None (default 1), BLAS threads while solving (:mod:`fxlab.fitting.blas`:
        multi-threaded BLAS only slows these small systems down, badly on a busy machine); None
        leaves the process setting.
    """

    w_albedo: float = W_ALBEDO
    w_light: float = W_LIGHT
    n_iter: int = 6
    tol: float = 1e-7
    min_cos: float = 0.2
    huber: float | None = 0.05
    blas_threads: int | None = 1

    def validate(self):
        for nm in ("w_albedo", "w_light", "tol"):
            v = getattr(self, nm)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"{nm} must be a non-negative number, got {v}")
        if int(self.n_iter) != self.n_iter or self.n_iter < 0:
            raise InvalidInputError(f"n_iter must be a non-negative integer, got {self.n_iter}")
        if not -1.0 <= self.min_cos < 1.0:
            raise InvalidInputError(f"min_cos must be in [-1, 1), got {self.min_cos}")
        if self.huber is not None and not (np.isfinite(self.huber) and self.huber > 0):
            raise InvalidInputError(f"huber must be positive or None, got {self.huber}")
        if self.blas_threads is not None and not (int(self.blas_threads) == self.blas_threads >= 1):
            raise InvalidInputError(f"blas_threads must be a positive integer or None, got {self.blas_threads}")
        return self


def colour_settings(settings=None, **overrides):
    """A validated :class:`ColourSettings` from ``settings`` (object, dict or None) and overrides."""
    return make_settings(ColourSettings, settings, what="colour setting", **overrides)


def linearize(image):
    """sRGB image (H, W, 3) in [0, 1] (any layout :func:`~fxlab.core.images.as_rgb_float` takes) ->
    linear RGB float32 (H, W, 3)."""
    return srgb_to_linear(as_rgb_float(image))


# --------------------------------------------------------------------------------------------
# Albedo basis structure
# --------------------------------------------------------------------------------------------
def _channel_separable(model):
    """True when albedo column ``3 m + c`` only touches channel ``c`` (the generic basis)."""
    cache = model.meta.setdefault("_fxlab_cache", {})
    if "albedo_separable" not in cache:
        B = model.albedo_basis
        ok = B is not None and B.shape[1] % 3 == 0
        if ok:
            Bv = B.reshape(model.n_vertices, 3, -1)
            for c in range(3):
                other = [k for k in range(3) if k != c]
                if np.any(Bv[:, other][:, :, c::3] != 0):
                    ok = False
                    break
        cache["albedo_separable"] = bool(ok)
    return cache["albedo_separable"]


def _mixing(model):
    """(3, 3) ``M`` when the albedo basis is a per-channel basis whose three columns of each mode
    are mixed by ``M`` (``fxlab.model.albedo.colour_mixing``; the identity for a channel-separable
    basis), else None. The colour fit then solves per channel in the unmixed coefficients
    ``g_k = M gamma_k``, under the prior ``|gamma_k|^2 = g_k^T (M M^T)^-1 g_k``."""
    M = model.meta.get("albedo_colour_mixing")
    if M is not None and model.n_albedo and model.n_albedo % 3 == 0:
        M = np.asarray(M, np.float64)
        if M.shape == (3, 3) and np.all(np.abs(M[np.arange(3), np.argmax(np.abs(M), axis=1)]) > 0):
            return M
    return np.eye(3) if _channel_separable(model) else None


def _channel_blocks(A, M):
    """Per-channel basis blocks ``[(k, L/3)] * 3`` of mixed basis rows ``A (k, 3, L)``."""
    jc = np.argmax(np.abs(M), axis=1)
    return [np.ascontiguousarray(A[:, c, jc[c]::3] / M[c, jc[c]]) for c in range(3)]


def _unmix(g, M):
    """Unmixed coefficients ``g`` (L,) -> the model's ``gamma`` (L,): ``gamma_k = M^-1 g_k``."""
    return np.linalg.solve(M, np.asarray(g, np.float64).reshape(-1, 3).T).T.reshape(-1)


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------
@dataclass
class ColourFit:
    """Albedo coefficients and SH lighting fitted to one photo.

    Attributes
    ----------
    gamma : (L,) float64 albedo coefficients (prior N(0, 1)).
    sh_coeffs : (9, 3) float64 SH shading coefficients, camera frame (``shade(n, sh_coeffs)``).
    vertex_ids : (k,) int64 the sampled (visible skin) vertices.
    samples : (k, 3) float64 linear-RGB image colour at those vertices.
    predicted : (k, 3) float64 model colour ``albedo * shading`` there.
    visible : (N,) bool visibility of every vertex.
    variant : ``"sh"`` (albedo + lighting) or ``"seed"`` (per-vertex colour, no lighting).
    vertex_colours : (N, 3) float64 linear RGB: the seed variant's per-vertex colour (sampled where
        visible, albedo model elsewhere); for ``"sh"`` the fitted ``albedo * shading``.
    iterations : int; history : list of per-iteration RMS residuals (linear RGB).
    timings_ms : dict stage -> milliseconds.
    """

    gamma: np.ndarray
    sh_coeffs: np.ndarray
    vertex_ids: np.ndarray
    samples: np.ndarray
    predicted: np.ndarray
    visible: np.ndarray
    variant: str = "sh"
    vertex_colours: np.ndarray | None = None
    iterations: int = 0
    history: list = field(default_factory=list)
    timings_ms: dict = field(default_factory=dict)

    @property
    def residual(self):
        """(k, 3) ``predicted - samples`` (linear RGB)."""
        return self.predicted - self.samples

    @property
    def rmse(self):
        """RMS residual over samples and channels (linear RGB)."""
        return float(np.sqrt(np.mean(self.residual ** 2))) if len(self.samples) else float("nan")

    def albedo(self, model):
        """Per-vertex linear albedo (N, 3) of the fitted ``gamma`` (unclipped)."""
        return albedo_unclipped(model, self.gamma)


def albedo_unclipped(model, gamma):
    """``albedo_mean + E_alb gamma`` (N, 3) without clipping (what the fit models):
    ``model.albedo(gamma, clip=False)``."""
    return model.albedo(None if gamma is None or not len(gamma) else gamma, clip=False)


def shaded_colours(albedo, normals_cam, sh_coeffs):
    """Linear colour (N, 3) = ``albedo * shade(normals_cam, sh_coeffs)``."""
    return np.asarray(albedo, np.float64) * _sh.shade(normals_cam, sh_coeffs)


# --------------------------------------------------------------------------------------------
# The linear solves
# --------------------------------------------------------------------------------------------
def _albedo_rows(model, ids):
    """(abar (k, 3), A (k, 3, L)) float64 at vertex ids."""
    abar = model.albedo_mean[ids].astype(np.float64)
    if not model.n_albedo:
        return abar, np.zeros((len(ids), 3, 0))
    rows = (3 * ids[:, None] + np.arange(3)).reshape(-1)
    A = model.albedo_basis[rows].astype(np.float64).reshape(len(ids), 3, -1)
    return abar, A


def solve_albedo(abar, A, shading, samples, *, w_albedo=W_ALBEDO, separable=None, weights=None, prior_q=None):
    """Albedo coefficients given shading: regularised linear least squares.

    Parameters
    ----------
    abar : (k, 3) mean albedo at the samples; A : (k, 3, L) albedo basis rows there.
    shading : (k, 3) linear shading; samples : (k, 3) linear image colours.
    w_albedo : prior weight per sample (``w_albedo * k * |gamma|^2`` is added).
    separable : bool or None, use the per-channel block structure (auto-detected when None); or
        a list of three per-channel blocks (k, L/3) (then gamma is in their coefficients).
    weights : (k,) optional per-sample weights.
    prior_q : (3, 3) or None, with blocks: the prior ``sum_k g_k^T Q g_k`` over each mode's three
        channel coefficients (default identity), solved by one Gauss-Seidel sweep over channels.

    Returns
    -------
    gamma : (L,) float64
    """
    k, _, L = A.shape
    if L == 0:
        return np.zeros(0)
    w = np.ones(k) if weights is None else np.asarray(weights, np.float64)
    lam = w_albedo * max(float(w.sum()), 1.0)
    rhs_res = samples - shading * abar  # (k, 3)
    if separable is None:
        separable = L % 3 == 0 and not np.any(A[:, 0, 1::3]) and not np.any(A[:, 1, 0::3])
    if separable is not False and separable is not None:
        Q = np.eye(3) if prior_q is None else np.asarray(prior_q, np.float64)
        blocks = separable if isinstance(separable, (list, tuple)) else [A[:, c, c::3] for c in range(3)]
        n = L // 3
        # the data term is separable per channel; the prior couples the channels of each mode:
        # assemble the (L, L) normal equations from the three blocks (mode-major order 3k + c)
        H = np.zeros((3, n, 3, n))
        b = np.zeros((3, n))
        for c in range(3):
            D = blocks[c] * shading[:, c:c + 1]
            Dw = D * w[:, None]
            H[c, :, c, :] = Dw.T @ D
            b[c] = Dw.T @ rhs_res[:, c]
        for c in range(3):
            for o in range(3):
                H[c, np.arange(n), o, np.arange(n)] += lam * Q[c, o]
        g = np.linalg.solve(H.reshape(L, L), b.reshape(-1)).reshape(3, n)
        return g.T.reshape(-1)
    D = (A * shading[:, :, None]).reshape(3 * k, L)
    ww = np.repeat(w, 3)
    H = (D * ww[:, None]).T @ D + lam * np.eye(L)
    return np.linalg.solve(H, (D * ww[:, None]).T @ rhs_res.reshape(-1))


def solve_lighting(albedo, Y, samples, *, w_light=W_LIGHT, prior=None, weights=None):
    """SH lighting (9, 3) given albedo: per-channel regularised linear least squares.

    Parameters
    ----------
    albedo : (k, 3) linear albedo at the samples; Y : (k, 9) ``sh_basis`` of their camera-frame
    normals; samples : (k, 3) linear colours; w_light : weight per sample of ``|L - prior|^2``;
    prior : (9, 3) or None (zeros); weights : (k,) optional.
    """
    k = len(Y)
    w = np.ones(k) if weights is None else np.asarray(weights, np.float64)
    lam = w_light * max(float(w.sum()), 1.0)
    P = np.zeros((9, 3)) if prior is None else np.asarray(prior, np.float64)
    L = np.zeros((9, 3))
    for c in range(3):
        D = Y * albedo[:, c:c + 1]
        Dw = D * w[:, None]
        H = Dw.T @ D + lam * np.eye(9)
        L[:, c] = np.linalg.solve(H, Dw.T @ samples[:, c] + lam * P[:, c])
    return L


def _albedo_at(abar, A, gamma, separable):
    """``abar + A gamma`` (k, 3); with per-channel blocks (a list) only their columns are used."""
    if isinstance(separable, (list, tuple)):
        return abar + np.stack([separable[c] @ gamma[c::3] for c in range(3)], axis=1)
    return abar + np.einsum("kcl,l->kc", A, gamma)


def _gauss_newton_step(abar, A, Y, samples, gamma, L, w, w_albedo, w_light, L_prior, separable, Q=None):
    """One Gauss-Newton step on ``sum_i w_i |(abar + A gamma) * (Y L) - I|^2 + priors`` for gamma and L."""
    k, _, Lg = A.shape
    lam_a = w_albedo * max(float(w.sum()), 1.0)
    lam_l = w_light * max(float(w.sum()), 1.0)
    alb = _albedo_at(abar, A, gamma, separable)
    shading = Y @ L
    res = alb * shading - samples
    if separable:
        n_a = Lg // 3
        m = n_a + 9  # per channel: its albedo coefficients, then its 9 SH coefficients
        Q = np.eye(3) if Q is None else Q
        H = np.zeros((3, m, 3, m))
        g = np.zeros((3, m))
        for c in range(3):
            Ac = separable[c] if isinstance(separable, (list, tuple)) else A[:, c, c::3]
            J = np.hstack([Ac * shading[:, c:c + 1], Y * alb[:, c:c + 1]])    # (k, Lg/3 + 9)
            Jw = J * w[:, None]
            H[c, :, c, :] = Jw.T @ J
            H[c, np.arange(n_a, m), c, np.arange(n_a, m)] += lam_l
            g[c] = Jw.T @ res[:, c]
            g[c, n_a:] += lam_l * (L[:, c] - L_prior[:, c])
        # the albedo prior couples the channels of each mode through Q (exact Newton step)
        gc = gamma.reshape(n_a, 3).T  # (3, n_a)
        for c in range(3):
            for o in range(3):
                H[c, np.arange(n_a), o, np.arange(n_a)] += lam_a * Q[c, o]
            g[c, :n_a] += lam_a * (Q[c] @ gc)
        d = np.linalg.solve(H.reshape(3 * m, 3 * m), -g.reshape(-1)).reshape(3, m)
        return gamma + d[:, :n_a].T.reshape(-1), L + d[:, n_a:].T
    J = np.zeros((k, 3, Lg + 27))
    J[:, :, :Lg] = A * shading[:, :, None]
    for c in range(3):
        J[:, c, Lg + c:Lg + 27:3] = Y * alb[:, c:c + 1]
    J = J.reshape(3 * k, -1)
    ww = np.repeat(w, 3)
    H = (J * ww[:, None]).T @ J
    H[np.diag_indices(Lg)] += lam_a
    H[np.arange(Lg, Lg + 27), np.arange(Lg, Lg + 27)] += lam_l
    g = (J * ww[:, None]).T @ res.reshape(-1)
    g[:Lg] += lam_a * gamma
    g[Lg:] += lam_l * (L - L_prior).reshape(-1)
    d = np.linalg.solve(H, -g)
    return gamma + d[:Lg], L + d[Lg:].reshape(9, 3)


def _check_inputs(model, image, vertices, camera):
    if model.albedo_mean is None:
        raise InvalidInputError(f"model {model.name!r} has no albedo model; load it with "
                                "fxlab.load_model(albedo='auto') or fxlab.model.with_generic_albedo")
    V = np.asarray(vertices, np.float64)
    if V.shape != (model.n_vertices, 3):
        raise InvalidInputError(f"vertices must have shape ({model.n_vertices}, 3), got {V.shape}")
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InvalidInputError(f"image must be (H, W, 3) RGB, got shape {img.shape}")
    if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
        raise InvalidInputError(f"camera is for {camera.width}x{camera.height} images but the image is "
                                f"{img.shape[1]}x{img.shape[0]}; use camera.scaled(...)")
    return V


def solve_colour(model, image, vertices, camera, *, vertex_ids=None, linear=False, light_init=None,
                 visible=None, normals_cam=None, raster=None, normals=None, settings=None, **overrides):
    """Fit albedo coefficients and SH lighting to a photo for a fixed mesh and camera.

    Parameters
    ----------
    model : MorphableModel with an albedo model.
    image : (H, W, 3) float in [0, 1], sRGB-encoded (``linear=True``: already linear RGB).
    vertices : (N, 3) fitted vertices (model frame, mm); camera : its Camera (image size = image's).
    vertex_ids : vertex ids to use (default :func:`skin_vertex_ids`); only the visible ones are sampled.
    light_init : (9, 3) start lighting (default: ambient at the mean brightness).
    visible, normals_cam, raster : precomputed (N,) visibility, (N, 3) camera normals and the
        Raster from :func:`visibility` (all three skip the rasterisation).
    normals : (N, 3) model-frame unit vertex normals of ``vertices`` on ``model.triangles``, when
        the caller has them (:func:`visibility` then does not compute them); None: computed.
    settings : :class:`ColourSettings` (or dict); ``**overrides`` change single fields
        (``w_albedo``, ``w_light``, ``n_iter``, ``tol``, ``min_cos``, ``huber``, ``blas_threads``).

    Returns
    -------
    ColourFit

    Examples
    --------
    >>> fit = solve_colour(model, image, model.geometry(alpha, beta), camera)   # doctest: +SKIP
    >>> fit.rmse < 0.01                                                        # doctest: +SKIP
    True
    """
    cs = colour_settings(settings, **overrides)
    with blas_threads(cs.blas_threads):
        return _solve_colour(model, image, vertices, camera, vertex_ids, linear, light_init, visible, normals_cam,
                             raster, normals, cs)


def _solve_colour(model, image, vertices, camera, vertex_ids, linear, light_init, visible, normals_cam, raster,
                  normals, cs):
    """The work of :func:`solve_colour` (under its BLAS thread limit)."""
    t0 = time.perf_counter()
    w_albedo, w_light, n_iter, tol, huber = cs.w_albedo, cs.w_light, int(cs.n_iter), cs.tol, cs.huber
    V = _check_inputs(model, image, vertices, camera)
    img = np.asarray(image, np.float32) if linear else linearize(image)
    t1 = time.perf_counter()
    if visible is None or normals_cam is None or raster is None:
        visible, raster, _, normals_cam = visibility(model, V, camera, min_cos=cs.min_cos, normals=normals)
    t2 = time.perf_counter()
    ids = skin_vertex_ids(model) if vertex_ids is None else np.asarray(vertex_ids, np.int64)
    ids = ids[visible[ids]]
    samples, ok = sample_vertices(img, camera, V, ids, raster)
    ids, samples = ids[ok], samples[ok].astype(np.float64)
    if len(ids) < 30:
        raise InvalidInputError(f"only {len(ids)} skin vertices are visible; is the camera looking at the face?")
    abar, A = _albedo_rows(model, ids)
    Y = _sh.sh_basis(normals_cam[ids])
    # per-channel blocks, gathered once; the fit works in the unmixed coefficients (see _mixing)
    M = _mixing(model)
    sep = _channel_blocks(A, M) if M is not None else False
    Q = None if M is None else np.linalg.inv(M @ M.T)
    t3 = time.perf_counter()
    L = _sh.ambient(float(np.mean(samples / np.maximum(abar, 1e-3)))) if light_init is None \
        else np.asarray(light_init, np.float64)
    gamma = np.zeros(model.n_albedo)
    history = []
    prev = np.inf
    it = 0
    # one alternation (albedo | light) to start, then Gauss-Newton on both jointly (the problem is
    # bilinear: alternating alone converges slowly along the albedo-light valley)
    shading = Y @ L
    gamma = solve_albedo(abar, A, shading, samples, w_albedo=w_albedo, separable=sep, prior_q=Q)
    alb = _albedo_at(abar, A, gamma, sep)
    L = solve_lighting(alb, Y, samples, w_light=w_light, prior=L)
    L_prior = L.copy()
    w = np.ones(len(ids))
    history = []
    prev = np.inf
    it = 0
    for it in range(1, n_iter + 1):
        alb = _albedo_at(abar, A, gamma, sep)
        res = alb * (Y @ L) - samples
        rms = float(np.sqrt(np.mean(res ** 2)))
        history.append(rms)
        if huber is not None:
            rn = np.linalg.norm(res, axis=1)
            w = np.minimum(1.0, huber / np.maximum(rn, 1e-12))
        if abs(prev - rms) < tol:
            break
        prev = rms
        gamma, L = _gauss_newton_step(abar, A, Y, samples, gamma, L, w, w_albedo, w_light, L_prior, sep, Q)
    t4 = time.perf_counter()
    alb = _albedo_at(abar, A, gamma, sep)
    pred = alb * (Y @ L)
    if M is not None:
        gamma = _unmix(gamma, M)
    full = shaded_colours(albedo_unclipped(model, gamma), normals_cam, L)
    t5 = time.perf_counter()
    ms = lambda a, b: 1e3 * (b - a)  # noqa: E731
    return ColourFit(gamma=gamma, sh_coeffs=L, vertex_ids=ids, samples=samples, predicted=pred,
                     visible=visible, variant="sh", vertex_colours=full, iterations=it,
                     history=history,
                     timings_ms={"linearize": ms(t0, t1), "visibility": ms(t1, t2),
                                 "sample": ms(t2, t3), "solve": ms(t3, t4), "colours": ms(t4, t5),
                                 "total": ms(t0, t5)})


def fit_vertex_colours(model, image, vertices, camera, *, w_albedo=W_ALBEDO, min_cos=0.0,
                       linear=False, normals=None):
    """The seed's colour stage: per-vertex colour sampled from the photo, no lighting model.

    Every visible vertex (any region) takes the bilinearly sampled colour at its projection (the
    seed's equation 6); ``gamma`` is fitted to the visible skin with shading 1 (so the "albedo"
    absorbs the light), and the albedo model fills in the vertices nobody sees.

    Parameters
    ----------
    model, image, vertices, camera, linear : as for :func:`solve_colour`.
    w_albedo : weight of the albedo prior per sample; min_cos : as :func:`visibility`'s.
    normals : (N, 3) model-frame unit vertex normals of ``vertices`` (on ``model.triangles``) or
        None (computed).

    Returns
    -------
    ColourFit with ``variant="seed"``, ``sh_coeffs = ambient(1)`` and ``vertex_colours`` (N, 3)
    linear RGB.
    """
    t0 = time.perf_counter()
    V = _check_inputs(model, image, vertices, camera)
    img = np.asarray(image, np.float32) if linear else linearize(image)
    visible, r, _, n_c = visibility(model, V, camera, min_cos=min_cos, normals=normals)
    t1 = time.perf_counter()
    all_ids = np.nonzero(visible)[0]
    cols, ok = sample_vertices(img, camera, V, all_ids, r)
    all_ids, cols = all_ids[ok], cols[ok].astype(np.float64)
    skin = skin_vertex_ids(model)
    in_skin = np.zeros(model.n_vertices, bool)
    in_skin[skin] = True
    sel = in_skin[all_ids]
    ids, samples = all_ids[sel], cols[sel]
    abar, A = _albedo_rows(model, ids)
    M = _mixing(model)
    if not len(ids):
        gamma = np.zeros(model.n_albedo)
    elif M is not None:
        gamma = _unmix(solve_albedo(abar, A, np.ones_like(samples), samples, w_albedo=w_albedo,
                                    separable=_channel_blocks(A, M), prior_q=np.linalg.inv(M @ M.T)), M)
    else:
        gamma = solve_albedo(abar, A, np.ones_like(samples), samples, w_albedo=w_albedo, separable=False)
    colours = albedo_unclipped(model, gamma)
    colours[all_ids] = cols
    pred = colours[ids]
    t2 = time.perf_counter()
    vis = np.zeros(model.n_vertices, bool)
    vis[all_ids] = True
    return ColourFit(gamma=gamma, sh_coeffs=_sh.ambient(1.0), vertex_ids=ids, samples=samples,
                     predicted=pred, visible=vis, variant="seed", vertex_colours=colours,
                     iterations=1, history=[0.0],
                     timings_ms={"visibility": 1e3 * (t1 - t0), "solve": 1e3 * (t2 - t1),
                                 "total": 1e3 * (t2 - t0)})
