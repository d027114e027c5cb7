"""Synthetic ground truth for the sparse fit, made directly from the model (no renderer).

A face is drawn from the model's priors (identity ``alpha ~ N(0, I)``, a random combination of a
few blendshapes), posed with a known :class:`~fxlab.camera.Camera`, and its 68 landmark vertices
are projected. The accuracy tests and notebook 04 use it; photo-realistic synthetic faces rendered
with Mitsuba live in ``data_synth``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera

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
