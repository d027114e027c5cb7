"""Analytic Jacobians of the photometric refinement against central finite differences.

Two images isolate the two chains of the Jacobian:

* a constant image: the image term has no gradient, so every geometry derivative comes from the
  model colour: albedo * SH(normal), through the normalised area-weighted normals (``normals="full"``)
  and their rotation into the camera frame. This is exact, so the tolerance is 1e-6 (relative).
* a linear ramp image: bilinear sampling of a linear function is exact and its central-difference
  gradient is exact, so the image chain (gradient x projection x bases) is exact too.
"""
import numpy as np
import pytest

import fxlab
from fxlab.fitting import photometric as P
from fxlab.data.synthetic import synthetic_photo


@pytest.fixture(scope="module")
def setup():
    model = fxlab.load_model()
    ph = synthetic_photo(model, 1, size=128)
    cam = ph.face.camera
    ids, _ = P.choose_samples(model, ph.vertices, cam, 300)
    lay = P.Layout(model.n_identity, model.n_expression, model.n_albedo)
    x = lay.pack(cam, ph.face.alpha + 0.1, np.clip(ph.face.beta * 0.8 + 0.05, 0, 1), ph.gamma * 0.5, ph.sh_coeffs)
    return model, ph, cam, ids, lay, x


def _check(prob, lay, x, tol, columns):
    r0, J, _ = prob(x)
    worst = 0.0
    for k in columns:
        h = 1e-6 if k < 3 else (1e-4 if k < 7 else 1e-5)
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        fd = (prob(xp, False)[0] - prob(xm, False)[0]) / (2 * h)
        nrm = np.linalg.norm(fd)
        if nrm < 1e-9:
            continue
        worst = max(worst, np.linalg.norm(fd - J[:, k]) / nrm)
    assert worst < tol, worst
    return worst


def _columns(lay):
    return (list(range(7)) + [lay.alpha.start, lay.alpha.start + 5, lay.beta.start + 30, lay.beta.start + 49,
                              lay.gamma.start, lay.gamma.start + 4, lay.light.start, lay.light.start + 13])


def test_full_normal_jacobian_exact(setup):
    model, ph, cam, ids, lay, x = setup
    img = np.full((cam.height, cam.width, 3), 0.4)  # float64: float32 sampling rounding would swamp the FD
    st = P.settings_from(huber=1e9, normals="full")
    prob = P.PhotometricProblem(model, lay, cam, img, 1.0, ids, ph.face.landmarks + 0.7, model.landmark_basis(),
                                np.ones(68), st)
    _check(prob, lay, x, 1e-6, _columns(lay))


def test_fixed_normals_differ(setup):
    """The documented approximation really drops the normal derivative (so the full one matters)."""
    model, ph, cam, ids, lay, x = setup
    img = np.full((cam.height, cam.width, 3), 0.4)
    prob = P.PhotometricProblem(model, lay, cam, img, 1.0, ids, None, None, None,
                                P.settings_from(huber=1e9, normals="fixed"))
    _, J, _ = prob(x)
    k = lay.alpha.start
    h = 1e-5
    xp, xm = x.copy(), x.copy()
    xp[k] += h
    xm[k] -= h
    fd = (prob(xp, False)[0] - prob(xm, False)[0]) / (2 * h)
    assert np.linalg.norm(fd - J[:, k]) / np.linalg.norm(fd) > 0.5


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_image_chain_exact_on_ramp(setup, scale):
    model, ph, cam, ids, lay, x = setup
    H, W = cam.height, cam.width
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    img = np.stack([0.2 + 0.002 * xx + 0.001 * yy, 0.3 - 0.001 * xx + 0.002 * yy, 0.25 + 0.0015 * xx],
                   axis=2).astype(np.float64)
    if scale != 1.0:  # the area-reduced ramp is a ramp again (in the reduced pixel grid)
        img = P.image_pyramid(img.astype(np.float32), [scale])[0].astype(np.float64)
    st = P.settings_from(huber=1e9, normals="full")
    prob = P.PhotometricProblem(model, lay, cam, img, scale, ids, ph.face.landmarks - 0.3, model.landmark_basis(),
                                np.ones(68), st)
    # the reduced level went through float32 (cv2.resize): about 1e-6 relative noise in the values
    _check(prob, lay, x, 1e-6 if scale == 1.0 else 1e-3, _columns(lay))


def test_layout_roundtrip(setup):
    model, ph, cam, ids, lay, x = setup
    c, a, b, g, L = lay.unpack(x, cam)
    np.testing.assert_allclose(lay.pack(c, a, b, g, L), x)
    assert lay.n == 7 + model.n_identity + model.n_expression + model.n_albedo + 27


def test_pyramid_sizes_match_scaled_camera():
    img = np.random.default_rng(0).random((100, 64, 3)).astype(np.float32)
    from fxlab.camera import Camera
    cam = Camera.from_fov(30, 64, 100)
    for s, im in zip((0.25, 0.5, 1.0), P.image_pyramid(img, (0.25, 0.5, 1.0))):
        c = cam.scaled(s)
        assert im.shape[:2] == (c.height, c.width)
        assert abs(float(im.mean()) - float(img.mean())) < 0.01


def test_settings_validation():
    from fxlab.core.errors import InvalidInputError
    with pytest.raises(InvalidInputError, match="unknown photometric"):
        P.settings_from(w_fhoto=1)
    with pytest.raises(InvalidInputError, match="normals"):
        P.settings_from(normals="approx")
    with pytest.raises(InvalidInputError, match="same length"):
        P.settings_from(levels=(0.5, 1.0), iterations=(3,))
