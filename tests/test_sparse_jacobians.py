"""Analytic Jacobians of the sparse fit against finite differences (the default path uses none)."""
import numpy as np
import pytest

import fxlab
from fxlab.camera import Camera, rodrigues, rodrigues_jacobian
from fxlab.fitting import SparseSettings, synthetic_face
from fxlab.fitting.sparse import (_Problem, _cam_vector, _camera_from, _data_block, _rodrigues_with_jacobian,
                                  projection_jacobians)


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def test_rodrigues_with_jacobian_matches_camera_package():
    rng = np.random.default_rng(0)
    for v in [np.zeros(3), np.array([1e-9, 0, 0]), *rng.normal(size=(5, 3))]:
        R, dR = _rodrigues_with_jacobian(v)
        np.testing.assert_allclose(R, rodrigues(v), atol=1e-14)
        np.testing.assert_allclose(dR, rodrigues_jacobian(v), atol=1e-13)


def test_projection_jacobians_match_camera_jacobians():
    cam = Camera(rvec=[0.2, -0.4, 0.1], t=[10, -5, 600], focal_px=1200, cx=250, cy=260, width=512, height=512)
    X = np.random.default_rng(1).normal(scale=60, size=(68, 3))
    ref = cam.jacobians(X)
    uv, d_rvec, d_t, d_f, d_p = projection_jacobians(cam, X)
    for a, k in zip((uv, d_rvec, d_t, d_f, d_p), ("uv", "d_rvec", "d_t", "d_focal", "d_points")):
        np.testing.assert_allclose(a, ref[k], rtol=1e-12, atol=1e-10)


def _fd(fun, x, h):
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x); e[i] = h[i]
        cols.append((fun(x + e) - fun(x - e)) / (2 * h[i]))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("robust", [None, "huber"])
def test_data_jacobian_against_central_differences(model, robust):
    face = synthetic_face(model, 3, noise_px=2.0)
    s = SparseSettings(landmark_sigma=1.5, robust=robust, huber_k=1.0)
    L = face.noisy.copy()
    L[5] += 25.0  # an outlier, so Huber has both branches
    prob = _Problem(model, L, np.linspace(0.5, 1.5, 68), s)
    rng = np.random.default_rng(2)
    alpha, beta = 0.5 * rng.standard_normal(model.n_identity), rng.uniform(0, 1, model.n_expression)
    cam0 = face.camera.copy()
    cam0.rvec += 0.05
    x0 = np.r_[_cam_vector(cam0), alpha, beta]
    K = model.n_identity

    def parts(x):
        return _data_block(prob, _camera_from(cam0, x[:7]), prob.points(x[7:7 + K], x[7 + K:]), True, True)

    r, J, e = parts(x0)
    h = np.r_[1e-6 * np.ones(3), 1e-7, 1e-7, 1e-6, 1e-6, 1e-4 * np.ones(len(x0) - 7)]
    if robust is None:
        J_fd = _fd(lambda x: parts(x)[0], x0, h)
        # central differences are exact to O(h^2): relative to the column scale
        scale = np.max(np.abs(J_fd), axis=0) + 1e-12
        assert np.max(np.abs(J - J_fd) / scale) < 1e-5
        assert e == pytest.approx(r @ r, rel=1e-12)
    else:
        # IRLS: the re-weighted residuals give the exact gradient of the robust energy
        g_fd = _fd(lambda x: np.array([parts(x)[2]]), x0, h)[0]
        g = 2.0 * J.T @ r
        assert np.max(np.abs(g - g_fd)) < 1e-4 * np.max(np.abs(g_fd))


def test_camera_vector_round_trip():
    cam = Camera(rvec=[0.1, 0.2, -0.3], t=[12, -7, 650], focal_px=1400, width=640, height=480, cx=319.5, cy=239.5)
    back = _camera_from(cam, _cam_vector(cam))
    np.testing.assert_allclose(back.t, cam.t, rtol=1e-12)
    np.testing.assert_allclose(back.rvec, cam.rvec)
    assert back.focal_px == pytest.approx(cam.focal_px)


@pytest.mark.parametrize("robust", [None, "huber"])
@pytest.mark.parametrize("rvec", [(0.3, -0.5, 0.1), (0.0, 0.0, 0.0), (1e-9, 0.0, 0.0)])
def test_compiled_data_block_matches_numpy(model, robust, rvec):
    """The numba kernel of the solver loop computes the same residuals, Jacobian and energy as the
    NumPy formulation (projection_jacobians and _Problem.weights_sqrt), to round-off."""
    from fxlab.fitting.sparse import _CamParams, _data_block_numpy

    face = synthetic_face(model, 4, noise_px=2.0)
    L = face.noisy.copy()
    L[40] += 20.0  # an outlier: both Huber branches
    prob = _Problem(model, L, np.linspace(0.5, 1.5, 68), SparseSettings(robust=robust, huber_k=1.0))
    cam = face.camera.copy()
    cam.rvec = np.array(rvec)
    X = prob.points(face.alpha, face.beta)
    params = _CamParams(cam, _cam_vector(cam))
    for want_cam, want_shape in ((True, True), (True, False), (False, True)):
        r, J, e = _data_block(prob, params, X, want_cam, want_shape)
        r0, J0, e0 = _data_block_numpy(prob, cam, X, want_cam, want_shape)
        np.testing.assert_allclose(r, r0, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(J, J0, rtol=1e-9, atol=1e-9 * np.abs(J0).max())
        assert e == pytest.approx(e0, rel=1e-12)
