"""Accuracy of the sparse landmark fit on synthetic ground truth made from the model itself.

Faces: identity alpha ~ N(0, I), 2-6 random blendshapes with weights U(0, 1), yaw in [-30, 30],
pitch in [-15, 15], roll in [-10, 10] degrees, 45-90 cm away, 15-35 degree fov, 512 x 512 pixels
(``fxlab.data.synthetic.synthetic_face``). Tolerances for the 1 px noise runs come from 20 seeds measured
once (mean, standard deviation): each asserted mean over N seeds is the measured mean plus four
standard errors (sd / sqrt(N)), rounded up; the figures are in the comments.
"""
import numpy as np
import pytest

import fxlab
from fxlab.fitting import (SparseFit, expression_prior_moments, fit_camera, fit_joint, fit_landmarks, fit_shape,
                           initial_fit, map_shape_given_camera, silhouette_landmarks, synthetic_face)
from fxlab.metrics import (expression_displacement_error, geometry_error, landmark_rmse, nme, pose_error_deg)

SIZE = (512, 512)


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def test_noise_free_known_focal_is_exact(model):
    # with sigma tiny the data term dominates: landmarks are matched, and with the focal length
    # known the pose is pinned (the remaining freedom trades identity against expression only)
    for seed in range(6):
        face = synthetic_face(model, seed)
        fit = fit_landmarks(model, face.landmarks, SIZE, jaw="fixed", landmark_sigma=0.05,
                            focal_px=face.camera.focal_px)
        assert fit.rmse_px < 0.05, seed
        assert pose_error_deg(fit.camera.R, face.camera.R) < 0.5, seed


def test_noise_free_estimated_focal(model):
    # focal length, distance and face size trade off against each other through the identity
    # prior; measured pose errors over seeds 0-11 (deg): 0.32 0.10 0.22 0.24 0.42 0.21 0.27 0.04
    # 0.14 0.34 0.27 0.46 -- the bound of 0.5 deg holds for every face
    errs, rms = [], []
    for seed in range(12):
        face = synthetic_face(model, seed)
        fit = fit_landmarks(model, face.landmarks, SIZE, jaw="fixed", landmark_sigma=0.05)
        errs.append(pose_error_deg(fit.camera.R, face.camera.R))
        rms.append(fit.rmse_px)
    assert max(rms) < 0.05
    assert np.median(errs) < 0.35
    assert max(errs) < 0.5


@pytest.fixture(scope="module")
def noisy_runs(model):
    mean_b, cov_b = expression_prior_moments(model)
    rows = []
    for seed in range(10):
        face = synthetic_face(model, seed, noise_px=1.0)
        fit = fit_landmarks(model, face.noisy, SIZE, jaw="fixed", landmark_sigma=1.0)
        a_ref, b_ref = map_shape_given_camera(model, face.noisy, face.camera, landmark_sigma=1.0,
                                              beta_mean=mean_b, beta_cov=cov_b)
        Vt, Vf = model.geometry(face.alpha, face.beta), model.geometry(fit.alpha, fit.beta)
        ex = expression_displacement_error(model, fit.beta, face.beta)
        ex_ref = expression_displacement_error(model, b_ref, face.beta)
        rows.append(dict(rmse=fit.rmse_px, rmse_true=landmark_rmse(fit.landmarks_fit, face.landmarks),
                         nme=nme(fit.landmarks_fit, face.landmarks), pose=pose_error_deg(fit.camera.R, face.camera.R),
                         geo=geometry_error(model, Vf, Vt)["mean"], exp=ex["mean"], exp_rel=ex["relative"],
                         exp_ref=ex_ref["mean"], exp_ref_rel=ex_ref["relative"]))
    out = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    print("\n1 px noise, 10 faces (mean / median / max):")
    for k, v in out.items():
        print(f"  {k:12s} {v.mean():8.3f} {np.median(v):8.3f} {v.max():8.3f}")
    return out


def test_noisy_landmark_errors(noisy_runs):
    r = noisy_runs
    # residual to the noisy input: 136 values minus ~70 effective parameters leave about
    # sqrt(2 * 66 / 136) ~ 1 px (measured 0.97 +- 0.13); to the noise-free truth 0.98 +- 0.10
    assert 0.75 < r["rmse"].mean() < 1.15
    assert r["rmse_true"].mean() < 1.15
    assert r["nme"].mean() < 0.0065          # measured 0.0050 +- 0.0010


def test_noisy_pose_and_geometry(noisy_runs):
    r = noisy_runs
    assert r["pose"].mean() < 2.6            # measured 1.32 +- 1.04 deg
    assert np.median(r["pose"]) < 1.6        # measured median 0.94
    assert r["geo"].mean() < 5.5             # measured 3.9 +- 1.5 mm over the face region


def test_noisy_expression_against_the_map_bound(noisy_runs):
    r = noisy_runs
    # the reference: true camera, true noise, exact prior moments, MAP (0.69 +- 0.16 mm)
    assert r["exp_ref"].mean() < 0.9
    # the full fit (unknown camera, no knowledge of the generator): measured 0.94 +- 0.39 mm
    assert r["exp"].mean() < 1.45
    assert r["exp"].mean() < 2.0 * r["exp_ref"].mean()
    # both remove a large part of the expression (zero expression has relative error 1)
    assert np.median(r["exp_rel"]) < 0.7     # measured median 0.41
    assert np.median(r["exp_ref_rel"]) < 0.5  # measured median 0.34


def test_contour_matching_beats_fixed_jaw_on_silhouette_landmarks(model):
    fixed, contour, jaw_f, jaw_c = [], [], [], []
    for seed in range(8):
        face = synthetic_face(model, seed, yaw_range=(-40, 40))
        L = silhouette_landmarks(model, face.alpha, face.beta, face.camera)
        for jaw, errs, jerr in (("fixed", fixed, jaw_f), ("contour", contour, jaw_c)):
            fit = fit_landmarks(model, L, SIZE, jaw=jaw, landmark_sigma=0.3)
            errs.append(pose_error_deg(fit.camera.R, face.camera.R))
            jerr.append(landmark_rmse(fit.landmarks_fit[:17], L[:17]))
    print(f"\nsilhouette jaw, median pose error: fixed {np.median(fixed):.2f}, contour {np.median(contour):.2f} deg; "
          f"jaw rmse fixed {np.median(jaw_f):.2f}, contour {np.median(jaw_c):.2f} px")
    # measured: median pose 4.4 (fixed) vs 0.54 deg (contour); jaw rmse 2.0 vs 0.12 px
    assert np.median(contour) < 0.5 * np.median(fixed)
    assert np.median(jaw_c) < np.median(jaw_f)


def test_pnp_init_is_closer_than_seed_init(model):
    # the mean face cannot match an unknown identity and expression: over 20 seeds the PnP pose
    # error was median 2.4, max 8.9 deg; the seed's frontal guess is off by the whole head pose
    errs = []
    for seed in range(6):
        face = synthetic_face(model, seed, noise_px=1.0)
        pnp = initial_fit(model, face.noisy, SIZE, init="pnp")
        seed_fit = initial_fit(model, face.noisy, SIZE, init="seed")
        assert pnp.rmse_px < 0.5 * seed_fit.rmse_px
        errs.append(pose_error_deg(pnp.camera.R, face.camera.R))
    assert max(errs) < 12.0 and np.median(errs) < 5.0


def test_stages_one_by_one_lower_the_energy(model):
    face = synthetic_face(model, 4, noise_px=1.0)
    f0 = initial_fit(model, face.noisy, SIZE, landmark_sigma=1.0, jaw="fixed")
    f1 = fit_camera(model, f0)
    f2 = fit_shape(model, f1)
    f3 = fit_joint(model, f2)
    for f, st in ((f1, "camera"), (f2, "shape"), (f3, "joint")):
        e = np.array(f.energy[st])
        assert len(e) >= 2 and np.all(np.diff(e) <= 1e-9 * e[0]), st
    assert f3.rmse_px < f2.rmse_px < f1.rmse_px < f0.rmse_px
    assert np.all((f3.beta >= 0) & (f3.beta <= 1))
    # the camera stage does not touch the shape, the shape stage does not touch the camera
    assert np.all(f1.alpha == 0) and np.allclose(f2.camera.t, f1.camera.t)
    assert set(f3.timings_ms) >= {"init", "camera", "shape", "joint"}


@pytest.mark.parametrize("jaw", ["fixed", "contour"])
def test_fit_landmarks_equals_its_stages_one_by_one(model, jaw):
    """fit_landmarks runs the stages on one problem; the public stages rebuild it from each fit:
    the same result, energies, iterations and correspondences (a turned head, so the contour moves)."""
    face = synthetic_face(model, 6, noise_px=1.0, yaw_range=(35, 45))
    f = fit_joint(model, fit_shape(model, fit_camera(model, initial_fit(model, face.noisy, SIZE, jaw=jaw))))
    g = fit_landmarks(model, face.noisy, SIZE, jaw=jaw, shape_stage=True)
    for a, b in ((f.camera.rvec, g.camera.rvec), (f.camera.t, g.camera.t), (f.alpha, g.alpha), (f.beta, g.beta),
                 (f.landmarks_fit, g.landmarks_fit)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    assert f.camera.focal_px == pytest.approx(g.camera.focal_px, rel=1e-12)
    assert np.array_equal(f.correspondence, g.correspondence)
    for st in ("init", "camera", "shape", "joint"):
        assert f.iterations[st] == g.iterations[st], st
        np.testing.assert_allclose(f.energy[st], g.energy[st], rtol=1e-12, err_msg=st)
    assert f.settings == {**g.settings, "shape_stage": False}
    if jaw == "contour":
        assert not np.array_equal(g.correspondence, model.landmark_ids)
    # the default goes from the camera stage to the joint one
    f = fit_joint(model, fit_camera(model, initial_fit(model, face.noisy, SIZE, jaw=jaw)))
    g = fit_landmarks(model, face.noisy, SIZE, jaw=jaw)
    np.testing.assert_allclose(f.beta, g.beta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f.camera.t, g.camera.t, rtol=1e-12)
    assert g.iterations["shape"] == 0 and g.energy["shape"] == [] and f.energy["joint"] == g.energy["joint"]


def test_robust_loss_resists_outliers(model):
    face = synthetic_face(model, 2, noise_px=0.5)
    L = face.noisy.copy()
    L[[36, 48, 30]] += [[40, -30], [-35, 25], [30, 30]]  # three gross outliers
    plain = fit_landmarks(model, L, SIZE, jaw="fixed", landmark_sigma=1.0)
    robust = fit_landmarks(model, L, SIZE, jaw="fixed", landmark_sigma=1.0, robust="huber")
    inl = np.setdiff1d(np.arange(68), [36, 48, 30])
    e_plain = landmark_rmse(plain.landmarks_fit[inl], face.landmarks[inl])
    e_rob = landmark_rmse(robust.landmarks_fit[inl], face.landmarks[inl])
    assert e_rob < 0.8 * e_plain


def test_weights_zero_ignore_points(model):
    face = synthetic_face(model, 5, noise_px=0.0)
    L = face.landmarks.copy()
    L[10] += [60.0, 60.0]
    w = np.ones(68); w[10] = 0.0
    fit = fit_landmarks(model, L, SIZE, jaw="fixed", landmark_sigma=0.1, weights=w)
    err = np.linalg.norm(fit.landmarks_fit - face.landmarks, axis=1)
    assert np.max(np.delete(err, 10)) < 0.5
    assert err[10] < 2.0  # the ignored point is still predicted where it belongs


def test_save_load_round_trip(model, tmp_path):
    face = synthetic_face(model, 1, noise_px=1.0)
    fit = fit_landmarks(model, face.noisy, SIZE)
    p = fit.save(tmp_path / "fit.json")
    back = SparseFit.load(p)
    np.testing.assert_allclose(back.camera.R, fit.camera.R, atol=1e-12)
    np.testing.assert_allclose(back.alpha, fit.alpha)
    np.testing.assert_allclose(back.landmarks_fit, fit.landmarks_fit)
    assert back.rmse_px == pytest.approx(fit.rmse_px)
    assert back.expression_names == model.expression_names
    assert back.energy.keys() == fit.energy.keys()
    import json
    d = json.loads(p.read_text())
    for k in ("camera", "alpha", "beta", "expression_names", "landmarks_fit", "rmse_px", "timings_ms"):
        assert k in d
    for k in ("R", "t", "focal_px", "principal_point", "units"):
        assert k in d["camera"]
    assert d["camera"]["units"] == "mm"


def test_init_setting_reaches_the_initial_camera(model):
    face = synthetic_face(model, 8, noise_px=1.0)
    fit = fit_landmarks(model, face.noisy, SIZE, init="seed", max_iter_camera=0, max_iter_shape=0, max_iter_joint=0)
    assert fit.settings["init"] == "seed"
    assert fit.camera.fov_deg == pytest.approx(60.0) and fit.camera.t[2] == pytest.approx(400.0)


def test_unobservable_blendshapes_are_held_back(model):
    """A face wider than the model's identity prior likes (jaw contour pushed out by 4 %, as dlib's
    contour sits on real photos) must not be explained by puffed cheeks: with the default
    ``unobservable_weight`` cheekPuff stays small, with the plain prior (weight 1) it grows."""
    from fxlab.fitting import synthetic_face
    from fxlab.fitting.sparse import unobservable_mask
    puff = unobservable_mask(model.expression_names) & np.array(
        [n.startswith("cheekPuff") for n in model.expression_names])
    assert puff.sum() == 2
    held, plain = [], []
    for seed in range(4):
        face = synthetic_face(model, 100 + seed, beta=np.zeros(model.n_expression), yaw_range=(-10, 10))
        lm = face.landmarks.copy()
        centre = lm[27:36].mean(0)
        lm[:17] = centre + 1.04 * (lm[:17] - centre)
        size = (face.camera.width, face.camera.height)
        held.append(fit_landmarks(model, lm, size).beta[puff].max())
        plain.append(fit_landmarks(model, lm, size, unobservable_weight=1.0).beta[puff].max())
    print("cheekPuff max: held", np.round(held, 2), "plain", np.round(plain, 2))
    assert np.mean(held) < 0.5 * np.mean(plain)
