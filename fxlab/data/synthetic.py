"""Synthetic faces with ground truth, made from the model itself (no path tracer).

One generator for the tests, the notebooks and the benchmarks:

* :func:`synthetic_face` draws a face from the model's priors (identity ``alpha ~ N(0, I)``, a
  random combination of a few blendshapes, :func:`random_expression`), poses it with a random
  :class:`~fxlab.camera.Camera` (:func:`random_camera`) and projects its 68 landmark vertices;
* :func:`synthetic_photo` renders such a face with exactly the dense fit's image formation
  (per-vertex ``albedo * SH shading``, Gouraud, sRGB, no shadows);
* :func:`strong_expression`, :func:`uv_texture` and :func:`background_image` are the pieces of the
  transfer's synthetic pairs (:mod:`fxlab.transfer.synthetic` renders them with its textured
  image formation).

Photo-realistic faces rendered with Mitsuba live in ``data_synth``; reading its datasets back is
:mod:`fxlab.data.dataset` (re-exported here).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera
from ..core.images import linear_to_srgb
from ..model.morphable import render_triangles
from ..render import sh as _sh
from ..render.raster import rasterize
from ..render.visibility import camera_normals, skin_mask
from .dataset import DatasetError, Pair, SyntheticDataset, SyntheticSample, load_dataset  # noqa: F401


#: blendshapes left out of random expressions: they do not move the 68 landmark vertices
#: (pupil size, gaze)
STATIC_FOR_LANDMARKS = ("PupilDilate", "eyeLook")


@dataclass
class SyntheticFace:
    """A ground-truth face: coefficients, camera and its projected landmarks.

    Attributes
    ----------
    alpha : (K,) identity coefficients; beta : (M,) expression coefficients.
    camera : Camera (true pose, focal length, image size).
    landmarks : (68, 2) noise-free projected landmark vertices (px).
    noisy : (68, 2) landmarks with the requested Gaussian noise added (px).
    noise_px : float, the noise standard deviation per coordinate (px).
    seed : int.
    """

    alpha: np.ndarray
    beta: np.ndarray
    camera: Camera
    landmarks: np.ndarray
    noisy: np.ndarray
    noise_px: float
    seed: int


def expression_pool(model):
    """Indices of the expressions that :func:`random_expression` draws from (landmark-moving ones)."""
    return np.array([i for i, n in enumerate(model.expression_names)
                     if not any(n.startswith(s) for s in STATIC_FOR_LANDMARKS)])


def random_expression(model, rng, *, n_active=(2, 6)):
    """A random expression: ``n_active`` (inclusive range) blendshapes with weights ~ U(0, 1).

    For PCA expression models it returns ``beta ~ N(0, I)`` instead.

    Returns
    -------
    beta : (M,) float64.
    """
    M = model.n_expression
    if model.expression_kind == "pca":
        return rng.standard_normal(M)
    pool = expression_pool(model)
    k = int(rng.integers(n_active[0], n_active[1] + 1))
    beta = np.zeros(M)
    beta[rng.choice(pool, size=k, replace=False)] = rng.uniform(0.0, 1.0, size=k)
    return beta


def expression_prior_moments(model, *, n_active=(2, 6)):
    """Mean (M,) and covariance (M, M) of :func:`random_expression`'s distribution (exact).

    Each pool member is active with probability ``E[k] / P`` (k uniform in ``n_active``), and an
    active weight is U(0, 1) (mean 1/2, second moment 1/3). Used by the MAP bound
    (:func:`fxlab.fitting.sparse.map_shape_given_camera`).
    """
    M = model.n_expression
    if model.expression_kind == "pca":
        return np.zeros(M), np.eye(M)
    pool = expression_pool(model)
    P = len(pool)
    ks = np.arange(n_active[0], n_active[1] + 1)
    q1 = np.mean(ks / P)                             # P(i active)
    q2 = np.mean(ks * (ks - 1) / (P * (P - 1)))      # P(i and j active), i != j
    mean = np.zeros(M)
    mean[pool] = 0.5 * q1
    second = np.zeros((M, M))
    second[np.ix_(pool, pool)] = 0.25 * q2
    second[pool, pool] = q1 / 3.0
    cov = second - np.outer(mean, mean)
    return mean, cov


def random_camera(rng, *, width=512, height=512, yaw_range=(-30.0, 30.0), pitch_range=(-15.0, 15.0),
                  roll_range=(-10.0, 10.0), distance_range=(450.0, 900.0), fov_range=(15.0, 35.0),
                  offset_mm=20.0):
    """A random camera: head pose (degrees) uniform in the ranges, distance (mm), fov (degrees)."""
    yaw, pitch, roll = (rng.uniform(*r) for r in (yaw_range, pitch_range, roll_range))
    return Camera.from_pose(yaw, pitch, roll, distance=rng.uniform(*distance_range),
                            fov_deg=rng.uniform(*fov_range), width=width, height=height,
                            offset=tuple(rng.uniform(-offset_mm, offset_mm, size=2)))


def synthetic_face(model, seed, *, noise_px=0.0, camera=None, alpha=None, beta=None, **camera_kw):
    """Draw a ground-truth face and project its 68 landmark vertices.

    Parameters
    ----------
    model : MorphableModel.
    seed : int, the only source of randomness.
    noise_px : float, standard deviation of the Gaussian noise added to each coordinate (px).
    camera, alpha, beta : optional fixed values instead of random ones.
    **camera_kw : ranges passed to :func:`random_camera` (``yaw_range=(-30, 30)``, ...).

    Returns
    -------
    SyntheticFace

    Examples
    --------
    >>> face = synthetic_face(model, 0, noise_px=1.0)     # doctest: +SKIP
    >>> face.noisy.shape                                   # doctest: +SKIP
    (68, 2)
    """
    rng = np.random.default_rng(seed)
    a = rng.standard_normal(model.n_identity) if alpha is None else np.asarray(alpha, float)
    b = random_expression(model, rng) if beta is None else np.asarray(beta, float)
    cam = random_camera(rng, **camera_kw) if camera is None else camera
    lm = cam.project(model.landmark_geometry(a, b))
    noisy = lm + noise_px * rng.standard_normal(lm.shape)
    return SyntheticFace(alpha=a, beta=b, camera=cam, landmarks=lm, noisy=noisy, noise_px=float(noise_px),
                         seed=int(seed))


@dataclass
class SyntheticPhoto:
    """A synthetic face photo with exactly the dense fit's image formation (for tests and teaching).

    Attributes
    ----------
    image : (H, W, 3) float32 sRGB; face : :class:`SyntheticFace` (alpha, beta, camera, landmarks,
    noisy landmarks); gamma : (L,); sh_coeffs : (9, 3); vertices : (N, 3) mm; colours : (N, 3)
    linear per-vertex colour; mask : (H, W) bool coverage; skin_mask : (H, W) bool true skin pixels.
    """

    image: np.ndarray
    face: SyntheticFace
    gamma: np.ndarray
    sh_coeffs: np.ndarray
    vertices: np.ndarray
    colours: np.ndarray
    mask: np.ndarray
    skin_mask: np.ndarray


def synthetic_photo(model, seed, *, size=256, noise_px=0.0, albedo_scale=0.5, **camera_kw):
    """Render a random face with the fit's own image formation: per-vertex ``albedo * SH shading``
    (camera-frame normals), Gouraud-interpolated, sRGB-encoded, no shadows, black background.

    The same image formation as ``data_synth``'s ``exact`` mode; a fit that finds the true
    parameters reproduces the image up to the pixel grid.

    Parameters
    ----------
    model : MorphableModel with an albedo model; seed : int (the only randomness); size : image
    width = height (px); noise_px : landmark noise (px, per coordinate); albedo_scale : standard
    deviation of ``gamma``; camera_kw : ranges for :func:`random_camera`.

    Returns
    -------
    SyntheticPhoto
    """
    face = synthetic_face(model, seed, noise_px=noise_px, width=size, height=size, **camera_kw)
    rng = np.random.default_rng([seed, 7])
    gamma = albedo_scale * rng.standard_normal(model.n_albedo)
    L = _sh.random_lighting(rng)
    V = model.geometry(face.alpha, face.beta)
    cam = face.camera
    cols = model.albedo(gamma, clip=False) * _sh.shade(camera_normals(model, V, cam), L)
    r = rasterize(cam.to_camera(V), model.triangles[render_triangles(model)], camera=cam)
    img = linear_to_srgb(r.interpolate(cols)).astype(np.float32)
    return SyntheticPhoto(image=img, face=face, gamma=gamma, sh_coeffs=L, vertices=V, colours=cols,
                          mask=r.mask, skin_mask=skin_mask(model, r))


# -- pieces of the transfer's synthetic pairs ------------------------------------------------------
def uv_texture(seed=0, size=256, strength=0.25):
    """A procedural skin-like texture (size, size) of relative albedo modulations (zero mean)."""
    rng = np.random.default_rng(seed)
    t = np.zeros((size, size), np.float32)
    for sigma, amp in ((1.0, 0.5), (3.0, 0.35), (8.0, 0.25)):
        n = rng.normal(size=(size, size)).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        t += amp * n / (n.std() + 1e-9)
    return strength * t / (t.std() + 1e-9) / 3.0


def background_image(width, height, seed=0):
    """A smooth colour gradient with fine texture (H, W, 3) sRGB, reproducible."""
    rng = np.random.default_rng(seed + 1000)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    c0, c1 = rng.uniform(0.2, 0.8, 3), rng.uniform(0.2, 0.8, 3)
    a = (xx / max(width - 1, 1) * 0.6 + yy / max(height - 1, 1) * 0.4)[..., None]
    img = c0 * (1 - a) + c1 * a
    n = cv2.GaussianBlur(rng.normal(size=(height, width)).astype(np.float32), (0, 0), 1.5)
    img = img + 0.08 * (n / (n.std() + 1e-9))[..., None]
    return np.clip(img, 0, 1).astype(np.float32)


def strong_expression(model, rng):
    """An open-mouth smile with raised brows and wide eyes (blendshape weights, (M,))."""
    names = {n: i for i, n in enumerate(model.expression_names)}
    b = np.zeros(model.n_expression)
    for nm, (a, c) in {"jawOpen": (0.35, 0.6), "mouthSmile_L": (0.4, 0.8), "mouthSmile_R": (0.4, 0.8),
                       "browInnerUp_L": (0.3, 0.7), "browInnerUp_R": (0.3, 0.7),
                       "eyeWide_L": (0.2, 0.6), "eyeWide_R": (0.2, 0.6),
                       "mouthUpperUp_L": (0.0, 0.4), "mouthUpperUp_R": (0.0, 0.4)}.items():
        if nm in names:
            b[names[nm]] = rng.uniform(a, c)
    return b
