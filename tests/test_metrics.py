"""fxlab.metrics: known values on hand-made inputs."""
import numpy as np
import pytest

import fxlab
from fxlab.camera import Camera, euler_to_matrix
from fxlab.core.errors import InvalidInputError
from fxlab.metrics import (camera_errors, coefficient_errors, expression_displacement_error, geometry_error,
                           landmark_rmse, nme, pose_error_deg, psnr, rigid_align, ssim, mse)


def test_landmark_rmse_and_nme():
    true = np.zeros((68, 2))
    true[36] = [0.0, 0.0]
    true[45] = [100.0, 0.0]
    pred = true + np.array([3.0, 4.0])  # every point 5 px off
    assert landmark_rmse(pred, true) == pytest.approx(5.0)
    assert nme(pred, true) == pytest.approx(0.05)
    with pytest.raises(InvalidInputError):
        landmark_rmse(pred[:10], true)


def test_pose_error_is_the_rotation_angle():
    assert pose_error_deg(euler_to_matrix(10, 0, 0), euler_to_matrix(-5, 0, 0)) == pytest.approx(15.0)
    a = Camera.from_pose(20, 5, 0, distance=500)
    b = Camera.from_pose(20, 5, 3, distance=520)
    e = camera_errors(b, a)
    assert e["pose_deg"] == pytest.approx(3.0, abs=1e-9)
    assert e["roll_deg"] == pytest.approx(3.0, abs=1e-9)
    assert e["t_mm"] == pytest.approx(20.0)


def test_rigid_align_recovers_a_transform():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 3))
    R = euler_to_matrix(30, -10, 5)
    Y = 2.0 * X @ R.T + [1, 2, 3]
    Z, (R_, t_, s_) = rigid_align(X, Y, scale=True)
    np.testing.assert_allclose(Z, Y, atol=1e-10)
    assert s_ == pytest.approx(2.0)


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def test_geometry_and_expression_errors(model):
    V = model.geometry()
    shifted = V + [0.0, 0.0, 2.0]
    g = geometry_error(model, shifted, V)
    assert g["mean"] == pytest.approx(2.0) and g["max"] == pytest.approx(2.0)
    assert len(g["ids"]) == len(model.region_vertices("face"))
    assert geometry_error(model, shifted, V, align="rigid")["max"] < 1e-6
    b = model.expression_vector(jawOpen=0.8)
    ex = expression_displacement_error(model, 0.5 * b, b)
    assert ex["relative"] == pytest.approx(0.5, rel=1e-5)  # half the displacement is missing
    assert expression_displacement_error(model, b, b)["max"] == 0.0
    assert expression_displacement_error(model, np.zeros_like(b), b)["relative"] == pytest.approx(1.0)
    c = coefficient_errors(np.ones(4), np.zeros(4), np.array([0.5, 0.0]), np.array([0.0, 0.0]))
    assert c["alpha_rmse"] == 1.0 and c["beta_mae"] == 0.25


def test_psnr_ssim_over_a_mask():
    rng = np.random.default_rng(0)
    a = rng.uniform(0.2, 0.8, size=(64, 64, 3))
    b = a.copy()
    mask = np.zeros((64, 64), bool)
    mask[16:48, 16:48] = True
    b[~mask] = 0.0  # differences outside the mask do not count
    b[mask] += 0.01
    assert mse(a, b, mask) == pytest.approx(1e-4)
    assert psnr(a, b, mask) == pytest.approx(40.0)
    assert psnr(a, a) == float("inf")
    assert ssim(a, a, mask) == pytest.approx(1.0)
    assert ssim(a, rng.uniform(0.2, 0.8, size=a.shape), mask) < 0.1
    with pytest.raises(InvalidInputError):
        psnr(a, b, np.zeros((64, 64), bool))
