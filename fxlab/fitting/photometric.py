"""Photometric refinement (analysis by synthesis, as in Face2Face): camera, identity, expression,
albedo and lighting jointly, by Levenberg-Marquardt with analytic Jacobians.

Energy (``x`` = rotation ``rvec``, translation ``t``, focal ``f``, identity ``alpha``, expression
``beta``, albedo ``gamma``, SH lighting ``L`` (9 x 3))::

    E(x) = w_photo / sum_i o_i * sum_i o_i rho(|I(u_i) - a_i * s(n_i)|) / sigma_photo^2   photometric
         + w_landmarks * sum_j c_j |Pi(v_j) - f_j|^2 / landmark_sigma^2           landmarks
         + lambda_identity |alpha|^2 + lambda_expression |beta|^2 + expression_l1 sum(beta)
         + trust_identity |alpha - alpha_0|^2 + trust_expression |beta - beta_0|^2  (stay near the start)
         + lambda_albedo |gamma|^2 + lambda_light |L - L_0|^2 + lambda_focal ((f - f_0) / f_0)^2

``o_i = ao_i ** ao_power`` down-weights self-shadowed vertices (``ao_i`` the ambient visibility of
:func:`fxlab.fitting.colour.ambient_occlusion`; vertices with ``ao_i < ao_min`` are not sampled)
and ``I`` is the image pre-filtered by a Gaussian of ``blur_px`` pixels at each level; see
:class:`PhotometricSettings` for why and for the measurements behind the defaults.

* The photometric term lives on ``n`` **skin vertices** (:func:`fxlab.fitting.colour.skin_vertex_ids`:
  face minus eyes, brows, mouth interior), visible and not grazing, drawn at random (fixed seed)
  at each pyramid level; ``u_i`` is vertex ``i``'s projection, ``I`` the **linear-RGB** image sampled
  bilinearly, ``a_i`` the albedo, ``s(n_i) = sh_basis(n_i) L`` the SH shading of the camera-frame
  unit normal. Because the synthetic "exact" renders are Gouraud-shaded vertex colours, a vertex
  sample sees exactly the model's colour there (up to the pixel grid).
* ``rho`` is Huber's loss on the per-vertex colour distance (threshold ``huber * sigma_photo``):
  hair, beards, glasses, shadows and highlights that the model cannot explain get weight
  ``threshold / |r|`` instead of dragging the fit (iteratively re-weighted).
* Coarse to fine: the image is reduced by ``levels`` (area averaging; the camera follows with
  :meth:`fxlab.camera.Camera.scaled`), a few LM iterations per level; visibility and the vertex
  sample are recomputed at each level.
* Bounded blendshape weights ``0 <= beta <= 1`` are kept by the solver's clipped steps
  (:func:`fxlab.fitting.solver.levenberg_marquardt` with ``bounds="clip"``: active set at the
  bounds, then clipping).

Jacobians, all analytic: the image term chains the image gradient (central differences, sampled
bilinearly) through the projection (:meth:`~fxlab.camera.Camera.jacobians`) and the bases; the
model colour chains albedo, the SH basis derivative (:func:`fxlab.render.sh.sh_basis_jacobian`), the
rotation of the normal into the camera frame and -- with ``normals="full"`` -- the derivative of
the normalised area-weighted vertex normal with respect to all vertices of its 1-ring
(``d(e1 x e2) = skew(V_{k+2} - V_{k+1}) dV_k`` per corner, then ``(I - n n^T) / |N|``).
``normals="fixed"`` (faster, but it loses shape from shading and converges far worse) treats the model-frame normals as constant within an
iteration for the identity/expression part (they are recomputed at every evaluation, and their
rotation with ``rvec`` is always differentiated). The full derivative is checked against finite
differences in ``tests/test_dense_photometric.py``.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np

from ..camera import FLIP, Camera
from ..camera.rotation import rodrigues, rodrigues_jacobian, skew
from ..core.errors import InvalidInputError
from ..core.settings import make_settings
from ..model.morphable import skin_vertex_ids
from ..render import sh as _sh
from ..render.occlusion import ambient_occlusion
from ..render.sampling import image_gradients, sample_bilinear
from ..render.visibility import sample_vertices, visibility
from . import colour as _colour
from .solver import levenberg_marquardt


@dataclass(frozen=True)
class PhotometricSettings:
    """Named weights and switches of the photometric refinement, with their defaults.

    Attributes
    ----------
    w_photo : float (default 2000)
        Weight of the photometric term, which is a *mean* over the sampled vertices: it counts as
        about ``w_photo`` independent measurements of noise ``sigma_photo`` whatever the number of
        samples (neighbouring vertices are far from independent).
    sigma_photo : float (default 0.02, linear RGB)
        Assumed colour noise / model error per vertex.
    huber : float (default 2.0)
        Huber threshold in units of ``sigma_photo`` on the per-vertex colour distance.
    adaptive_sigma : bool (default True)
        At the start of each level, raise ``sigma_photo`` to a robust estimate of the actual
        residual level (median per-vertex distance / 1.538) when that is larger, so that on real
        photos (hair, make-up, specular skin) the photometric term weighs what the model can
        explain instead of overriding the priors and the landmarks.
    adaptive_weight : bool (default True)
        With ``adaptive_sigma``, also scale ``w_photo`` by ``(sigma_photo / sigma_hat)^2`` when the
        residual level ``sigma_hat`` exceeds ``sigma_photo``: residuals the model cannot explain
        are spatially correlated, so they are worth fewer independent measurements (without it the
        identity drifts to ``|alpha|`` ~ 20-25 on real photos, where the prior expects about 10).
    w_landmarks : float (default 1.0) and landmark_sigma : float px (default 2.0, as the sparse fit).
        Larger landmark weights (3, 10) made the geometry worse on synthetic renders: detector-like
        landmarks disagree with the model's landmark vertices by 1-3 px.
    lambda_identity : float (default 1.0, as the sparse fit), weight of ``|alpha|^2``.
    lambda_expression, expression_l1 : float (default 1.0 and 0.5), the expression prior towards
        neutral. Weaker than the sparse fit's (3 and 1) on purpose: the refinement starts from the
        sparse solution and holds beta near it with ``trust_expression`` (9), so the combined
        quadratic weight on beta is 10, centred at 0.9 ``beta_0``; and the photometric term observes
        the expression much better than 68 landmarks do.
    lambda_albedo : float (default 1.0), weight of ``|gamma|^2`` (the albedo model's N(0, 1) prior).
    lambda_light : float (default 1e-3), weight of ``|L - L_0|^2`` (``L_0`` the colour solve's light).
    lambda_focal : float (default 100), weight of the relative focal change squared.
    refine_camera, refine_focal, refine_identity, refine_expression, refine_colour : bool
        Which blocks are optimised (all True by default).
    levels : tuple of float (default (0.5, 1.0)), image scales coarse to fine; scales giving an
        image smaller than ``min_size`` px are skipped (a quarter-scale level mixes too much in each
        vertex sample of a 256 px face).
    iterations : tuple of int (default (5, 4)), LM iterations per level.
    n_samples : int (default 1500), sampled skin vertices at full resolution (scaled with the level,
        at least ``min_samples``); 2000 samples and (6, 6) iterations were not more accurate.
    min_samples : int (default 400).
    min_size : int (default 48).
    min_cos : float (default 0.2), skip vertices seen at grazing angles (cos(normal, view) <= min_cos).
    normals : ``"full"`` (default) or ``"fixed"``, see the module docstring.
    seed : int (default 0), vertex sampling.
    ao_min : float (default 0.8) and ao_power : float (default 4)
        Self-shadowing guard, with ``ao`` the ambient visibility of the model's mean shape
        (:func:`fxlab.render.occlusion.ambient_occlusion`): only skin vertices with ``ao >= ao_min``
        are sampled, and each sample weighs ``ao ** ao_power``. Nostrils, the crease under the nose,
        the lip line, eye-socket corners and the jaw's underside are self-shadowed in a path-traced
        or real face; the unshadowed SH model would explain their darkness by bending the normals
        (shadow read as shape). ``ao_min = 0`` and ``ao_power = 0`` switch it off.
    blur_px : float (default 1.0), Gaussian pre-filter (sigma, pixels of each pyramid level) of the
        image the refinement samples and differentiates, so that pixel noise (Monte-Carlo noise,
        sensor noise, pores) dominates neither the residual nor the image gradients. Applied only
        where the image has such noise: when the relative high-frequency content at the samples
        exceeds ``blur_min_noise`` (default 0.015; noise-free renders give 0.002-0.008, path-traced
        renders and photos 0.025-0.08), since blurring a noise-free image only loses detail. 0
        switches it off.
    trust_identity : float (default 2) and trust_expression : float (default 9)
        Trust region towards the start (the sparse fit): ``trust_identity |alpha - alpha_0|^2 +
        trust_expression |beta - beta_0|^2`` on top of the priors towards the mean. The
        photometric term cannot tell shading the model lacks (shadows, interreflection, make-up)
        from shape; without it the geometry moved away from a better sparse solution on
        path-traced renders, and the identity drifted on photos.

    The self-shadowing guard, the pre-filter and the trust region were chosen together on
    realistic ``data_synth`` renders (aligned face error dense / sparse 1.20 with all three off,
    0.77 with the defaults) and checked on held-out seeds and image sizes; the test suite
    (``tests/test_dense*.py``) holds the accuracy figures they must keep.
    """

    w_photo: float = 2000.0
    sigma_photo: float = 0.02
    huber: float = 2.0
    adaptive_sigma: bool = True
    adaptive_weight: bool = True
    w_landmarks: float = 1.0
    landmark_sigma: float = 2.0
    lambda_identity: float = 1.0
    lambda_expression: float = 1.0
    expression_l1: float = 0.5
    lambda_albedo: float = 1.0
    lambda_light: float = 1e-3
    lambda_focal: float = 100.0
    refine_camera: bool = True
    refine_focal: bool = True
    refine_identity: bool = True
    refine_expression: bool = True
    refine_colour: bool = True
    levels: tuple = (0.5, 1.0)
    iterations: tuple = (5, 4)
    n_samples: int = 1500
    min_samples: int = 400
    min_size: int = 48
    min_cos: float = 0.2
    normals: str = "full"
    seed: int = 0
    ao_min: float = 0.8
    ao_power: float = 4.0
    blur_px: float = 1.0
    blur_min_noise: float = 0.015
    trust_identity: float = 2.0
    trust_expression: float = 9.0

    def validate(self):
        for nm in ("w_photo", "sigma_photo", "huber", "w_landmarks", "landmark_sigma", "lambda_identity",
                   "lambda_expression", "expression_l1", "lambda_albedo", "lambda_light", "lambda_focal",
                   "ao_min", "ao_power", "blur_px", "blur_min_noise", "trust_identity",
                   "trust_expression"):
            v = getattr(self, nm)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"{nm} must be a non-negative number, got {v}")
        if self.sigma_photo <= 0 or self.landmark_sigma <= 0:
            raise InvalidInputError("sigma_photo and landmark_sigma must be positive")
        if self.normals not in ("fixed", "full"):
            raise InvalidInputError(f"normals must be 'fixed' or 'full', got {self.normals!r}")
        if len(self.levels) != len(self.iterations) or not self.levels:
            raise InvalidInputError("levels and iterations must be non-empty and of the same length")
        if any(not (0 < s <= 1) for s in self.levels):
            raise InvalidInputError(f"levels must be scales in (0, 1], got {self.levels}")
        return self


def settings_from(settings=None, **overrides):
    """A validated :class:`PhotometricSettings` from ``settings`` (object, dict or None) and overrides."""
    return make_settings(PhotometricSettings, settings, what="photometric setting", **overrides)


# --------------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------------
def image_pyramid(image_linear, scales):
    """Area-averaged reductions of an image, one per scale (a scale of 1 returns the image).

    Parameters
    ----------
    image_linear : (H, W, 3) float32; scales : sequence of float in (0, 1].

    Returns
    -------
    list of (h, w, 3) float32 with ``h = round(H s)``, ``w = round(W s)`` (the sizes
    :meth:`fxlab.camera.Camera.scaled` gives).
    """
    H, W = image_linear.shape[:2]
    out = []
    for s in scales:
        if s == 1.0:
            out.append(np.ascontiguousarray(image_linear, np.float32))
        else:
            size = (max(1, int(round(W * s))), max(1, int(round(H * s))))
            out.append(cv2.resize(np.asarray(image_linear, np.float32), size, interpolation=cv2.INTER_AREA))
    return out


# --------------------------------------------------------------------------------------------
# Mesh helpers
# --------------------------------------------------------------------------------------------
def _vertex_faces(model):
    """CSR (indptr, face ids) of the faces around each vertex (cached on the model)."""
    cache = model.meta.setdefault("_fxlab_cache", {})
    if "vertex_faces" not in cache:
        tri = np.asarray(model.triangles, np.int64)
        v = tri.reshape(-1)
        f = np.repeat(np.arange(len(tri)), 3)
        order = np.argsort(v, kind="stable")
        indptr = np.zeros(model.n_vertices + 1, np.int64)
        np.add.at(indptr, v + 1, 1)
        cache["vertex_faces"] = (np.cumsum(indptr), f[order])
    return cache["vertex_faces"]


class _SampleSet:
    """The sampled vertices, their 1-rings (for normals) and the model rows there."""

    def __init__(self, model, ids, geo_cols):
        self.ids = np.asarray(ids, np.int64)
        indptr, faces = _vertex_faces(model)
        counts = indptr[self.ids + 1] - indptr[self.ids]
        D = int(counts.max())
        adj = -np.ones((len(self.ids), D), np.int64)
        for d in range(D):
            has = counts > d
            adj[has, d] = faces[indptr[self.ids[has]] + d]
        uf, inv = np.unique(adj[adj >= 0], return_inverse=True)
        tri = np.asarray(model.triangles, np.int64)[uf]
        ring, tri_local = np.unique(tri, return_inverse=True)
        self.tri = tri_local.reshape(-1, 3)                     # (Fa, 3) ring-local
        adj_local = np.full(adj.shape, len(uf), np.int64)       # padding -> a zero face
        adj_local[adj >= 0] = inv
        self.adj = adj_local
        self.ring = ring
        pos = np.searchsorted(ring, self.ids)
        self.sample_in_ring = pos
        mu, Ei, Ee = model.subset(ring)
        E = np.concatenate([Ei, Ee], axis=2)[:, :, geo_cols]     # (R, 3, Pg)
        self.mu_ring = mu
        self.E_ring = np.ascontiguousarray(E)
        self.mu = mu[pos]
        self.E = np.ascontiguousarray(E[pos])
        self.abar, self.A = _colour._albedo_rows(model, self.ids)

    def normals(self, V_ring):
        """Unnormalised area-weighted normals (S, 3) at the samples, model frame."""
        t = self.tri
        fn = np.cross(V_ring[t[:, 1]] - V_ring[t[:, 0]], V_ring[t[:, 2]] - V_ring[t[:, 0]])
        fn = np.vstack([fn, np.zeros((1, 3))])
        return fn[self.adj].sum(axis=1)

    def _normal_pattern(self):
        """The fixed sparsity pattern of d N_s / d V_ring (built once per sample set)."""
        t = self.tri
        s_idx, d_idx = np.nonzero(self.adj < len(t))
        f_idx = self.adj[s_idx, d_idx]
        rows, cols = [], []
        for k in range(3):
            vk = t[f_idx, k]
            rows.append(np.repeat(3 * s_idx[:, None] + np.arange(3), 3, axis=1).reshape(-1))
            cols.append(np.tile(3 * vk[:, None] + np.arange(3), (1, 3)).reshape(-1))
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        ncol = 3 * len(self.ring)
        keys = rows * ncol + cols
        uniq, inv = np.unique(keys, return_inverse=True)   # sorted by row, then column: CSR order
        r_u = uniq // ncol
        indptr = np.zeros(3 * len(self.ids) + 1, np.int64)
        np.add.at(indptr, r_u + 1, 1)
        self._pattern = (f_idx, inv, len(uniq), (uniq % ncol).astype(np.int32), np.cumsum(indptr))

    def normal_jacobian(self, V_ring):
        """d N_s / d theta_geo (S, 3, Pg) of the unnormalised normals (the full derivative).

        For each face around a sample and each corner k, ``d(e1 x e2) = skew(V_{k+2} - V_{k+1}) dV_k``;
        the blocks form a sparse (3S, 3R) matrix (pattern cached) applied to the ring's bases.
        """
        if getattr(self, "_pattern", None) is None:
            self._normal_pattern()
        f_idx, inv, nnz, indices, indptr = self._pattern
        t = self.tri
        vals = []
        for k in range(3):
            e = V_ring[t[f_idx, (k + 2) % 3]] - V_ring[t[f_idx, (k + 1) % 3]]
            vals.append(skew(e).reshape(-1))
        data = np.bincount(inv, weights=np.concatenate(vals), minlength=nnz)
        import scipy.sparse as sp  # here, not at module top: 0.2-0.4 s of a cold transfer, which need not refine

        C = sp.csr_matrix((data, indices, indptr), shape=(3 * len(self.ids), 3 * len(self.ring)))
        return (C @ self.E_ring.reshape(3 * len(self.ring), -1)).reshape(len(self.ids), 3, -1)


# --------------------------------------------------------------------------------------------
# The parameter vector
# --------------------------------------------------------------------------------------------
class Layout:
    """Slices of the parameter vector ``x = [rvec 3, t 3, focal 1, alpha K, beta M, gamma Lg, L 27]``."""

    def __init__(self, K, M, Lg):
        self.K, self.M, self.Lg = K, M, Lg
        o = 0
        self.rvec = slice(o, o + 3); o += 3
        self.t = slice(o, o + 3); o += 3
        self.focal = slice(o, o + 1); o += 1
        self.alpha = slice(o, o + K); o += K
        self.beta = slice(o, o + M); o += M
        self.geo = slice(self.alpha.start, o)
        self.gamma = slice(o, o + Lg); o += Lg
        self.light = slice(o, o + 27); o += 27
        self.n = o

    def pack(self, camera, alpha, beta, gamma, L):
        x = np.zeros(self.n)
        x[self.rvec], x[self.t], x[self.focal] = camera.rvec, camera.t, camera.focal_px
        x[self.alpha], x[self.beta] = alpha, beta
        x[self.gamma] = gamma
        x[self.light] = np.asarray(L, np.float64).reshape(-1)
        return x

    def camera(self, x, like):
        return Camera(x[self.rvec], x[self.t], float(x[self.focal][0]), like.cx, like.cy, like.width, like.height)

    def unpack(self, x, like):
        return (self.camera(x, like), x[self.alpha].copy(), x[self.beta].copy(), x[self.gamma].copy(),
                x[self.light].reshape(9, 3).copy())


# --------------------------------------------------------------------------------------------
# One pyramid level: residuals and Jacobian
# --------------------------------------------------------------------------------------------
class PhotometricProblem:
    """Residuals ``r(x)`` and Jacobian ``J(x)`` of the refinement energy at one image scale.

    Parameters
    ----------
    model : MorphableModel
    layout : Layout
    camera0 : Camera, the full-resolution camera (intrinsics template).
    image_level : (h, w, 3) linear image at ``scale``.
    scale : float
    sample_ids : (S,) skin vertex ids.
    landmarks : (N, 2) px at full resolution, or None.
    landmark_rows : tuple ``(mean (N, 3), E_id (N, 3, K), E_exp (N, 3, M))`` of the landmark
        points (:meth:`fxlab.fitting.result.SparseFit.landmark_rows`).
    landmark_weights : (N,)
    settings : PhotometricSettings
    """

    def __init__(self, model, layout, camera0, image_level, scale, sample_ids, landmarks, landmark_rows,
                 landmark_weights, settings):
        self.model, self.lay, self.cam0, self.scale, self.s = model, layout, camera0, scale, settings
        im = np.asarray(image_level)
        # float32 keeps sampling cheap; a float64 image stays float64 (exact derivative checks)
        self.img = np.ascontiguousarray(im, np.float64 if im.dtype == np.float64 else np.float32)
        gx, gy = image_gradients(self.img)
        self.grad = np.ascontiguousarray(np.concatenate([gx, gy], axis=2))  # (h, w, 6)
        self.samples = _SampleSet(model, sample_ids, np.r_[np.arange(layout.K), model.n_identity + np.arange(layout.M)])
        self.lmk = None
        if landmarks is not None and settings.w_landmarks > 0:
            mu, Ei, Ee = landmark_rows
            self.lmk = (np.asarray(landmarks, np.float64), mu,
                        np.concatenate([Ei[:, :, :layout.K], Ee[:, :, :layout.M]], axis=2),
                        np.sqrt(np.asarray(landmark_weights, np.float64)))
        self.sigma = float(settings.sigma_photo)
        self.w_photo = float(settings.w_photo)
        self.vweight = np.ones(len(self.samples.ids))
        if settings.ao_power > 0:
            ao = ambient_occlusion(model)[self.samples.ids]
            self.vweight = np.clip(ao, 0.0, 1.0) ** settings.ao_power
        self.last = {}

    def robust_sigma(self, x):
        """Robust estimate of the per-channel colour noise at ``x``: median per-vertex residual
        distance / 1.538 (the median of a 3-D Gaussian's norm is 1.538 sigma)."""
        self(x, jacobian=False)
        return self.last["median_residual"] / 1.538

    def level_camera(self, cam):
        return cam.scaled(self.scale) if self.scale != 1.0 else cam

    def __call__(self, x, jacobian=True):
        lay, S, st = self.lay, self.samples, self.s
        cam = lay.camera(x, self.cam0)
        camL = self.level_camera(cam)
        theta = x[lay.geo]
        V_ring = S.mu_ring + S.E_ring @ theta
        Vs = V_ring[S.sample_in_ring]
        N = S.normals(V_ring)
        nN = np.linalg.norm(N, axis=1, keepdims=True)
        nm = N / np.maximum(nN, 1e-12)
        Rh = rodrigues(x[lay.rvec])
        R = FLIP @ Rh
        nc = nm @ R.T
        L = x[lay.light].reshape(9, 3)
        Y = _sh.sh_basis(nc)
        shade = Y @ L
        gam = x[lay.gamma]
        alb = S.abar + (S.A @ gam if lay.Lg else 0.0)
        pred = alb * shade
        jac = camL.jacobians(Vs)
        uv = jac["uv"]
        Ival, ok = sample_bilinear(self.img, uv)
        ok &= jac["points_cam"][:, 2] > 1.0
        r = np.where(ok[:, None], pred - Ival, 0.0)
        n_ok = max(int(ok.sum()), 1)
        # Huber on the per-vertex colour distance (IRLS weights)
        sigma = self.sigma
        delta = st.huber * sigma
        e = np.linalg.norm(r, axis=1)
        w = np.where(e <= delta, 1.0, delta / np.maximum(e, 1e-30))
        rho = np.where(e <= delta, e * e, 2.0 * delta * e - delta * delta)
        vw = self.vweight
        c_photo = self.w_photo / (max(float(vw[ok].sum()), 1e-12) * sigma ** 2)
        sw = np.sqrt(c_photo * w * vw) * ok
        r_photo = (r * sw[:, None]).reshape(-1)
        E_photo = c_photo * float((vw * rho)[ok].sum())
        # landmarks
        r_l = np.zeros(0)
        E_lmk = 0.0
        if self.lmk is not None:
            f_lm, mu_l, E_l, cw = self.lmk
            Vl = mu_l + E_l @ theta
            jl = cam.jacobians(Vl)
            cl = np.sqrt(st.w_landmarks) / st.landmark_sigma * cw
            r_l = ((jl["uv"] - f_lm) * cl[:, None]).reshape(-1)
            E_lmk = float(r_l @ r_l)
        self.last = {"E_photo": E_photo, "E_landmarks": E_lmk, "n_samples": n_ok,
                     "rms_photo": float(np.sqrt(np.mean(r[ok] ** 2))) if ok.any() else float("nan"),
                     "outlier_fraction": float(np.mean(e[ok] > delta)) if ok.any() else 0.0,
                     "median_residual": float(np.median(e[ok])) if ok.any() else 0.0, "sigma": sigma,
                     "w_photo": self.w_photo}
        rr = np.concatenate([r_photo, r_l])
        if not jacobian:
            return rr, None, E_photo + E_lmk
        # ---- Jacobian of the photometric rows (S, 3, n) ----
        n = lay.n
        n_l = 2 * len(self.lmk[0]) if self.lmk is not None else 0
        J_all = np.zeros((3 * len(Vs) + n_l, n))       # photometric rows, then landmark rows
        J = J_all[:3 * len(Vs)].reshape(len(Vs), 3, n)
        G = np.stack([sample_bilinear(self.grad[..., :3], uv)[0],
                      sample_bilinear(self.grad[..., 3:], uv)[0]], axis=2).astype(np.float64)  # (S,3,2)
        Jsh = _sh.sh_basis_jacobian(nc)                         # (S, 9, 3)
        dshade_dnc = np.einsum("kc,skj->scj", L, Jsh)           # (S, 3, 3)
        dpred_dnc = alb[:, :, None] * dshade_dnc
        if st.refine_camera:
            dR = rodrigues_jacobian(x[lay.rvec])                # (3, 3, 3): dRh / drvec_i
            dnc_drvec = np.einsum("ab,ibc,sc->sai", FLIP, dR, nm)
            J[:, :, lay.rvec] = (np.einsum("scj,sji->sci", dpred_dnc, dnc_drvec)
                                 - np.einsum("sca,sai->sci", G, jac["d_rvec"]))
            J[:, :, lay.t] = -np.einsum("sca,sai->sci", G, jac["d_t"])
            if st.refine_focal:
                J[:, :, lay.focal] = -self.scale * np.einsum("sca,sa->sc", G, jac["d_focal"])[:, :, None]
        if st.refine_identity or st.refine_expression:
            dI_dp = np.matmul(G, jac["d_points"])                   # (S, 3, 3)
            if st.normals == "full":
                dN = S.normal_jacobian(V_ring)                       # (S, 3, Pg)
                P = (np.eye(3)[None] - nm[:, :, None] * nm[:, None, :]) / np.maximum(nN, 1e-12)[:, :, None]
                # d pred / d theta = dpred/dn_c R (I - n n^T)/|N| dN  -  dI/dp E
                Jg = np.matmul(np.matmul(np.matmul(dpred_dnc, R), P), dN) - np.matmul(dI_dp, S.E)
            else:
                Jg = -np.matmul(dI_dp, S.E)
            if not st.refine_identity:
                Jg[:, :, :lay.K] = 0.0
            if not st.refine_expression:
                Jg[:, :, lay.K:] = 0.0
            J[:, :, lay.geo] = Jg
        if st.refine_colour:
            if lay.Lg:
                J[:, :, lay.gamma] = shade[:, :, None] * S.A
            Jl = J[:, :, lay.light].reshape(len(Vs), 3, 9, 3)
            for c in range(3):
                Jl[:, c, :, c] = alb[:, c:c + 1] * Y
            J[:, :, lay.light] = Jl.reshape(len(Vs), 3, 27)
        J *= sw[:, None, None]
        if self.lmk is not None:
            Jl_ = J_all[3 * len(Vs):].reshape(-1, 2, n)
            if st.refine_camera:
                Jl_[:, :, lay.rvec] = jl["d_rvec"]
                Jl_[:, :, lay.t] = jl["d_t"]
                if st.refine_focal:
                    Jl_[:, :, lay.focal] = jl["d_focal"][:, :, None]
            Jg_l = np.matmul(jl["d_points"], E_l)
            if not st.refine_identity:
                Jg_l[:, :, :lay.K] = 0.0
            if not st.refine_expression:
                Jg_l[:, :, lay.K:] = 0.0
            Jl_[:, :, lay.geo] = Jg_l
            Jl_ *= cl[:, None, None]
        return rr, J_all, E_photo + E_lmk


def choose_samples(model, vertices, camera, n, *, min_cos=0.2, rng=None, candidates=None):
    """Visible, non-grazing skin vertices (up to ``n``, at random) and the visibility raster.

    Parameters
    ----------
    model, vertices (N, 3) mm, camera (at the level's resolution); n : int.
    candidates : vertex ids to draw from (default :func:`~fxlab.fitting.colour.skin_vertex_ids`).

    Returns
    -------
    ids : (k,) sorted vertex ids; visible : (N,) bool.
    """
    vis, raster, Vc, nc = visibility(model, vertices, camera, min_cos=min_cos)
    cand = skin_vertex_ids(model) if candidates is None else np.asarray(candidates, np.int64)
    cand = cand[vis[cand]]
    img_dummy = np.zeros((camera.height, camera.width, 3), np.float32)
    _, ok = sample_vertices(img_dummy, camera, vertices, cand, raster)
    cand = cand[ok]
    rng = np.random.default_rng(0) if rng is None else rng
    if len(cand) > n:
        cand = np.sort(rng.choice(cand, size=n, replace=False))
    return cand, vis


def _prefilter(image, uv, sigma_px, min_noise):
    """Gaussian pre-filter of a level image when it has pixel-level noise or texture.

    The relative high-frequency content at the sample points, ``median |I - G*I| / median |I|``
    (``G`` a Gaussian of ``sigma_px``, nearest pixel), is about 0.002-0.008 on noise-free
    renders of the fit's own image formation (Gouraud-smooth), 0.025-0.06 on path-traced renders
    at 8-32 spp and 0.03-0.08 on the annotated photos. Above ``min_noise`` the blurred image is
    returned, else the image itself: blurring a noise-free image only costs detail.

    Returns
    -------
    image (h, w, 3) float32, noise : float (the relative high-frequency content).
    """
    bl = cv2.GaussianBlur(image, (0, 0), sigma_px)
    h, w = image.shape[:2]
    x = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, w - 1)
    y = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, h - 1)
    d = np.median(np.linalg.norm((image - bl)[y, x], axis=1))
    v = np.median(np.linalg.norm(image[y, x], axis=1))
    noise = float(d / max(v, 1e-12))
    return (bl if noise > min_noise else image), noise


@dataclass
class RefineResult:
    """Output of :func:`refine`: the refined parameters and what happened on the way."""

    camera: Camera
    alpha: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    sh_coeffs: np.ndarray
    energy_history: list = field(default_factory=list)
    levels: list = field(default_factory=list)
    timings_ms: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)


def refine(model, image, camera, alpha, beta, gamma, sh_coeffs, *, landmarks=None, landmark_ids=None,
           landmark_rows=None, landmark_weights=None, settings=None, linear=False, **overrides):
    """Photometric refinement of a fitted face (see the module docstring for the energy).

    Parameters
    ----------
    model : MorphableModel with an albedo model.
    image : (H, W, 3) float in [0, 1] sRGB (``linear=True``: linear RGB).
    camera : Camera at the image's resolution; alpha (K,), beta (M,), gamma (Lg,), sh_coeffs (9, 3):
        the start (e.g. the sparse fit and :func:`fxlab.fitting.colour.solve_colour`).
    landmarks : (N, 2) px or None (no landmark term); landmark_ids : (N,) vertex ids (default
        the model's 68), or landmark_rows : ``(mean (N, 3), E_id (N, 3, K), E_exp (N, 3, M))`` of
        surface points (:meth:`fxlab.fitting.result.SparseFit.landmark_rows`); landmark_weights :
        (N,) (default 1).
    settings : PhotometricSettings or dict; ``**overrides`` change single fields.

    Returns
    -------
    RefineResult with ``energy_history`` (one dict per accepted LM step: level, scale, E and its
    parts) and per-level timings in ms.
    """
    t_start = time.perf_counter()
    st = settings_from(settings, **overrides)
    img = np.asarray(image, np.float32) if linear else _colour.linearize(image)
    if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
        raise InvalidInputError(f"camera is for {camera.width}x{camera.height} but the image is "
                                f"{img.shape[1]}x{img.shape[0]}")
    K, M, Lg = model.n_identity, model.n_expression, model.n_albedo
    lay = Layout(K, M, Lg)
    a0, b0 = model.check_coefficients(alpha, beta)
    g0 = np.zeros(Lg) if gamma is None else np.asarray(gamma, np.float64)
    L0 = np.asarray(sh_coeffs, np.float64).reshape(9, 3)
    x = lay.pack(camera, a0, b0, g0, L0)
    f0 = camera.focal_px
    if landmarks is not None:
        landmarks = np.asarray(landmarks, np.float64).reshape(-1, 2)
        if landmark_rows is None:
            ids = model.landmark_ids if landmark_ids is None else np.asarray(landmark_ids, np.int64)
            landmark_rows = model.subset(ids)
        if len(landmark_rows[0]) != len(landmarks):
            raise InvalidInputError(f"{len(landmarks)} landmarks but {len(landmark_rows[0])} landmark points")
        landmark_weights = (np.ones(len(landmarks)) if landmark_weights is None
                            else np.asarray(landmark_weights, np.float64))
    # priors, bounds, L1
    p = np.zeros(lay.n)
    m = np.zeros(lay.n)
    lin = np.zeros(lay.n)
    p[lay.focal] = st.lambda_focal / f0 ** 2
    m[lay.focal] = f0
    lo_b, hi_b = (0.0, 1.0) if model.expression_kind == "blendshape" else (-np.inf, np.inf)
    # Tikhonov towards the mean plus a trust region towards the start (the sparse fit): one
    # quadratic with the combined weight, centred at the weighted mean of the two centres
    p[lay.alpha] = st.lambda_identity + st.trust_identity
    m[lay.alpha] = st.trust_identity * a0 / max(p[lay.alpha][0], 1e-300) if K else 0.0
    p[lay.beta] = st.lambda_expression + st.trust_expression
    m[lay.beta] = st.trust_expression * np.clip(b0, lo_b, hi_b) / max(p[lay.beta][0], 1e-300) if M else 0.0
    p[lay.gamma] = st.lambda_albedo
    p[lay.light] = st.lambda_light
    m[lay.light] = L0.reshape(-1)
    lo = np.full(lay.n, -np.inf)
    hi = np.full(lay.n, np.inf)
    lo[lay.focal] = 0.2 * f0
    hi[lay.focal] = 5.0 * f0
    if model.expression_kind == "blendshape":
        lo[lay.beta], hi[lay.beta] = 0.0, 1.0
        lin[lay.beta] = st.expression_l1
        x[lay.beta] = np.clip(x[lay.beta], 0.0, 1.0)
    # frozen blocks: pin them with bounds
    frozen = np.zeros(lay.n, bool)
    if not st.refine_camera:
        frozen[lay.rvec] = frozen[lay.t] = frozen[lay.focal] = True
    if not st.refine_focal:
        frozen[lay.focal] = True
    if not st.refine_identity:
        frozen[lay.alpha] = True
    if not st.refine_expression:
        frozen[lay.beta] = True
    if not st.refine_colour:
        frozen[lay.gamma] = frozen[lay.light] = True
    rng = np.random.default_rng(st.seed)
    scales = [s for s in st.levels if min(camera.width, camera.height) * s >= st.min_size] or [st.levels[-1]]
    iters = [it for s, it in zip(st.levels, st.iterations) if s in scales]
    pyr = image_pyramid(img, scales)
    history, levels, timings = [], [], {}
    for li, (s, n_it, im_l) in enumerate(zip(scales, iters, pyr)):
        t0 = time.perf_counter()
        cam, a, b, g, L = lay.unpack(x, camera)
        camL = cam.scaled(s) if s != 1.0 else cam
        V = model.geometry(a, b)
        n_s = max(st.min_samples, int(round(st.n_samples * s)))
        cand = None
        if st.ao_min > 0:
            sk = skin_vertex_ids(model)
            cand = sk[ambient_occlusion(model)[sk] >= st.ao_min]
        ids, _ = choose_samples(model, V, camL, n_s, min_cos=st.min_cos, rng=rng, candidates=cand)
        if len(ids) < 30:
            raise InvalidInputError(f"only {len(ids)} skin vertices are visible at scale {s}; "
                                    "is the start pose right?")
        noise = None
        if st.blur_px > 0:
            im_l, noise = _prefilter(im_l, camL.project(V[ids]), st.blur_px, st.blur_min_noise)
        prob = PhotometricProblem(model, lay, camera, im_l, s, ids, landmarks, landmark_rows,
                                  landmark_weights, st)
        if st.adaptive_sigma:
            sig = prob.robust_sigma(x)
            prob.sigma = max(st.sigma_photo, sig)
            if st.adaptive_weight and sig > st.sigma_photo:
                prob.w_photo = st.w_photo * (st.sigma_photo / sig) ** 2
        t1 = time.perf_counter()

        lo_f = np.where(frozen, x, lo)
        hi_f = np.where(frozen, x, hi)
        res = levenberg_marquardt(prob, x, prior_weight=p, prior_mean=m, linear=lin, lower=lo_f, upper=hi_f,
                                  max_iter=n_it, damping=1e-3, ftol=1e-6, bounds="clip")
        x = res.x
        prob(x, jacobian=False)
        info = dict(prob.last)
        for k, E in enumerate(res.energy):
            history.append({"level": li, "scale": s, "step": k, "E": float(E)})
        t2 = time.perf_counter()
        levels.append({"scale": s, "size": [camL.width, camL.height], "n_samples": int(len(ids)),
                       "pixel_noise": noise, "blurred": bool(noise is not None and noise > st.blur_min_noise),
                       "iterations": res.n_iter, "evaluations": res.n_eval, "E_start": float(res.energy[0]),
                       "E_end": float(res.energy[-1]), **info, "message": res.message,
                       "setup_ms": 1e3 * (t1 - t0), "solve_ms": 1e3 * (t2 - t1)})
        timings[f"level{li}_{camL.width}px"] = 1e3 * (t2 - t0)
    timings["total"] = 1e3 * (time.perf_counter() - t_start)
    cam, a, b, g, L = lay.unpack(x, camera)
    return RefineResult(camera=cam, alpha=a, beta=b, gamma=g, sh_coeffs=L, energy_history=history,
                        levels=levels, timings_ms=timings, settings=asdict(st))
