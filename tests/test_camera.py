"""Camera: projection against OpenCV, every analytic Jacobian against central finite differences,
rotation helpers (Rodrigues, Euler angles, axis-angle recovery near 0 and pi)."""
import cv2
import numpy as np
import pytest

from fxlab.camera import (FLIP, Camera, euler_to_matrix, euler_to_rvec, focal_from_fov, fov_from_focal,
                          matrix_to_euler, rodrigues, rodrigues_jacobian, rotation_angle_between,
                          rotation_to_rvec, skew)
from fxlab.core.errors import InvalidInputError

RNG = np.random.default_rng(1234)
# Points spread like a face (mm) around the model origin.
POINTS = RNG.uniform([-80, -110, -60], [80, 110, 110], size=(40, 3))

RVECS = {
    "zero": np.zeros(3),
    "tiny": np.array([1e-9, -2e-9, 5e-10]),
    "small": np.array([0.02, -0.05, 0.01]),
    "moderate": np.array([0.3, 0.6, -0.2]),
    "large": np.array([1.2, -1.9, 0.7]),          # |rvec| ~ 2.35 rad
    "near_pi": np.array([0.0, np.pi - 1e-3, 0.0]) / np.sqrt(1.0) * 1.0,
}


def _cam(rvec, f=900.0):
    return Camera(rvec=rvec, t=(12.0, -8.0, 520.0), focal_px=f, cx=311.5, cy=247.25, width=640, height=480)


@pytest.mark.parametrize("name", list(RVECS))
def test_projection_matches_opencv(name):
    cam = _cam(RVECS[name])
    rv, tv, K, dist = cam.to_opencv()
    ref, _ = cv2.projectPoints(POINTS.reshape(-1, 1, 3), rv, tv, K, dist)
    uv = cam.project(POINTS)
    # both are double precision: agreement to ~1e-9 px; 1e-6 leaves margin for cv2's rotation recovery
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)


def test_frontal_camera_axes():
    """rvec = 0 is a frontal face: model +x (subject's left) -> image right, +y (up) -> image up."""
    cam = Camera.from_fov(30.0, 512, 512, t=(0, 0, 400))
    c, px, py, pz = cam.project([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
    assert np.allclose(c, [255.5, 255.5])
    assert px[0] > c[0] and abs(px[1] - c[1]) < 1e-9
    assert py[1] < c[1] and abs(py[0] - c[0]) < 1e-9
    # a point towards the viewer is nearer the camera
    assert cam.to_camera([[0, 0, 10]])[0, 2] == pytest.approx(390.0)
    # exact pinhole value: f * 10 / 400
    assert px[0] - c[0] == pytest.approx(focal_from_fov(30.0, 512) * 10 / 400)


def test_fov_focal_round_trip():
    f = focal_from_fov(40.0, 640)
    assert f == pytest.approx(320.0 / np.tan(np.radians(20.0)))
    assert fov_from_focal(f, 640) == pytest.approx(40.0)
    with pytest.raises(InvalidInputError):
        focal_from_fov(180.0, 640)


def _fd(fun, x, h):
    """Central differences of fun (R^n -> array) at x: (..., n)."""
    x = np.asarray(x, dtype=np.float64)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e.flat[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def _rel_err(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12)


@pytest.mark.parametrize("name", list(RVECS))
def test_jacobian_rvec(name):
    rv = RVECS[name]
    cam = _cam(rv)
    J = cam.jacobians(POINTS)
    num = _fd(lambda r: Camera(r, cam.t, cam.focal_px, cam.cx, cam.cy, 640, 480).project(POINTS), rv, 1e-6)
    # central differences have O(h^2) truncation ~1e-12 and round-off ~eps*|uv|/h ~ 1e-7 px/rad
    # against entries of ~1e3 px/rad: 1e-7 relative is a safe bound.
    assert _rel_err(J["d_rvec"], num) < 1e-7, name


@pytest.mark.parametrize("name", ["zero", "moderate", "large"])
def test_jacobian_t_focal_points_principal(name):
    cam = _cam(RVECS[name])
    J = cam.jacobians(POINTS)
    np.testing.assert_allclose(J["uv"], cam.project(POINTS), atol=1e-9)
    np.testing.assert_allclose(J["points_cam"], cam.to_camera(POINTS), atol=1e-9)
    num_t = _fd(lambda t: Camera(cam.rvec, t, cam.focal_px, cam.cx, cam.cy, 640, 480).project(POINTS), cam.t, 1e-4)
    assert _rel_err(J["d_t"], num_t) < 1e-7
    num_f = _fd(lambda f: Camera(cam.rvec, cam.t, f[0], cam.cx, cam.cy, 640, 480).project(POINTS),
                np.array([cam.focal_px]), 1e-3)[..., 0]
    assert _rel_err(J["d_focal"], num_f) < 1e-8
    num_pp = _fd(lambda c: Camera(cam.rvec, cam.t, cam.focal_px, c[0], c[1], 640, 480).project(POINTS),
                 np.array([cam.cx, cam.cy]), 1e-3)
    assert _rel_err(J["d_principal"], num_pp) < 1e-8
    # d_points: perturb each point's coordinates (one point at a time, all at once by independence)
    num_p = np.stack([(cam.project(POINTS + h) - cam.project(POINTS - h)) / 2e-4
                      for h in np.eye(3) * 1e-4], axis=-1)
    assert _rel_err(J["d_points"], num_p) < 1e-7


@pytest.mark.parametrize("name", list(RVECS))
def test_rodrigues_jacobian_fd(name):
    rv = RVECS[name]
    dR = rodrigues_jacobian(rv)
    num = _fd(lambda r: rodrigues(r), rv, 1e-6)          # (3, 3, 3) with the last axis = i
    np.testing.assert_allclose(np.moveaxis(dR, 0, -1), num, atol=1e-8)


def test_rodrigues_properties():
    for rv in list(RVECS.values()) + [RNG.normal(size=3) for _ in range(5)]:
        R = rodrigues(rv)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        Rcv, _ = cv2.Rodrigues(np.asarray(rv, dtype=np.float64))
        np.testing.assert_allclose(R, Rcv, atol=1e-12)
    v = RNG.normal(size=3)
    w = RNG.normal(size=3)
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.5, 2.0, np.pi - 1e-3, np.pi - 1e-6, np.pi])
def test_rotation_to_rvec_round_trip(angle):
    for axis in [np.array([0, 1.0, 0]), np.array([1.0, 2.0, -0.5]), np.array([-0.3, 0.1, 1.0])]:
        axis = axis / np.linalg.norm(axis)
        R = rodrigues(axis * angle)
        rv = rotation_to_rvec(R)
        # the same rotation (at pi, +axis and -axis are both correct)
        np.testing.assert_allclose(rodrigues(rv), R, atol=1e-9)
        assert np.linalg.norm(rv) == pytest.approx(angle, abs=1e-8)
        assert rotation_angle_between(R, rodrigues(rv)) < 1e-4


def test_euler_round_trip_and_conventions():
    for yaw, pitch, roll in [(0, 0, 0), (30, -10, 5), (-75, 40, -20), (150, 60, 170), (10, 89, 0.0)]:
        R = euler_to_matrix(yaw, pitch, roll)
        np.testing.assert_allclose(rodrigues(euler_to_rvec(yaw, pitch, roll)), R, atol=1e-12)
        if abs(pitch) < 89:
            np.testing.assert_allclose(matrix_to_euler(R), (yaw, pitch, roll), atol=1e-9)
        else:  # gimbal lock: angles not unique, the rotation is
            np.testing.assert_allclose(euler_to_matrix(*matrix_to_euler(R)), R, atol=1e-6)
    # positive yaw turns the nose (+z) towards the subject's left (+x): image right
    cam = Camera.from_pose(yaw=20, distance=400)
    nose = np.array([[0, 0, 100.0]])
    assert cam.project(nose)[0, 0] > cam.cx + 1
    # positive pitch tilts the nose down (image y grows)
    assert Camera.from_pose(pitch=20).project(nose)[0, 1] > Camera.from_pose().project(nose)[0, 1] + 1
    # positive roll: the top of the head goes to the subject's right (image left)
    top = np.array([[0, 100.0, 0]])
    assert Camera.from_pose(roll=20).project(top)[0, 0] < Camera.from_pose().cx - 1
    assert Camera.from_pose(yaw=12, pitch=-7, roll=3).pose_angles() == pytest.approx((12, -7, 3))
    assert rotation_angle_between(euler_to_matrix(10), euler_to_matrix(25)) == pytest.approx(15.0)


def test_dict_round_trip_and_scaled():
    cam = _cam(RVECS["moderate"])
    d = cam.to_dict()
    np.testing.assert_allclose(d["R"], FLIP @ rodrigues(cam.rvec))
    c2 = Camera.from_dict(d)
    np.testing.assert_allclose(c2.project(POINTS), cam.project(POINTS), atol=1e-9)
    d2 = {k: v for k, v in d.items() if k != "rvec"}
    np.testing.assert_allclose(Camera.from_dict(d2).project(POINTS), cam.project(POINTS), atol=1e-6)
    with pytest.raises(InvalidInputError):
        Camera.from_dict({"t": [0, 0, 1]})
    # resizing an image by s maps pixel x to (x + 0.5) s - 0.5
    s = 0.5
    np.testing.assert_allclose(cam.scaled(s).project(POINTS), (cam.project(POINTS) + 0.5) * s - 0.5, atol=1e-9)
    assert cam.scaled(s).width == 320


def test_bad_camera_input():
    with pytest.raises(InvalidInputError):
        Camera(focal_px=-1.0)
    with pytest.raises(InvalidInputError):
        Camera(t=(0, np.nan, 1))
    with pytest.raises(InvalidInputError):
        Camera().project(np.zeros((4, 2)))


@pytest.mark.parametrize("fov", [8.0, 2.0])
def test_pnp_camera_small_face_long_focal(fov):
    """A face spanning about 150 of 4000 px seen at a narrow field of view: SQPnP refuses points whose
    normalised coordinates vary by less than its threshold; the start must still recover the pose."""
    from fxlab.fitting.camera_init import pnp_camera, reprojection_rmse

    W = H = 4000
    f = focal_from_fov(fov, W)
    true = Camera(rvec=(0.1, -0.3, 0.05), t=(30.0, -20.0, 160.0 * f / 150.0), focal_px=f,
                  cx=(W - 1) / 2, cy=(H - 1) / 2, width=W, height=H)
    rng = np.random.default_rng(5)
    q = true.project(POINTS) + rng.normal(scale=0.5, size=(len(POINTS), 2))
    assert np.ptp(q[:, 0]) < 300  # a small face
    cam = pnp_camera(POINTS, q, (W, H), fov_candidates=(fov,))
    # 0.5 px noise per coordinate: the RMS of the residual of a 6-parameter pose is about 0.7 px
    assert reprojection_rmse(cam, POINTS, q) < 1.0
    assert rotation_angle_between(cam.R, true.R) < 1.0  # degrees
