"""The sparse fit on landmarks given as surface correspondences, and the expression prior.

A correspondence puts each landmark on the model's surface (a triangle and barycentric
coordinates); the model's 68 vertex landmarks are the special case of a coordinate 1 at one
corner, so the fit with them must be the old fit bit for bit. The expression prior
``w_b * sum_k c_k (beta_k - mu_k)^2`` must pull beta onto mu as ``w_b`` grows.
"""
import numpy as np
import pytest

import fxlab
from fxlab.bench.peer_eos import make_faces
from fxlab.core.errors import InvalidInputError, LandmarkFileError
from fxlab.fitting import SparseFit, fit_landmarks, silhouette_landmarks, synthetic_face
from fxlab.metrics import pose_error_deg
from fxlab.model import LandmarkCorrespondence
from fxlab.model.correspondence import load_correspondence

SIZE = (512, 512)


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def _same_fit(a, b):
    assert np.array_equal(a.alpha, b.alpha)
    assert np.array_equal(a.beta, b.beta)
    assert np.array_equal(a.camera.rvec, b.camera.rvec)
    assert np.array_equal(a.camera.t, b.camera.t)
    assert a.camera.focal_px == b.camera.focal_px
    assert np.array_equal(a.correspondence, b.correspondence)


def test_vertex_correspondence_reproduces_the_default_fit(model):
    corr = LandmarkCorrespondence.from_vertices(model.triangles, model.landmark_ids, contour=np.arange(17))
    assert np.array_equal(corr.vertex_ids(model.triangles), model.landmark_ids)
    moved = False
    for seed, kw in ((0, {}), (4, {}), (5, {"robust": "huber"}), (1, {"jaw": "fixed"})):
        face = synthetic_face(model, seed, noise_px=1.0)
        a = fit_landmarks(model, face.noisy, SIZE, **kw)
        b = fit_landmarks(model, face.noisy, SIZE, correspondence=corr, **kw)
        _same_fit(a, b)
        moved |= bool(np.any(a.correspondence[:17] != model.landmark_ids[:17]))
    # a turned head moves jaw points onto the silhouette: the contour choice is exercised
    assert moved


#: Tight fits (``TIGHT``) of code before this one, run there: per case, sum(alpha), sum(beta),
#: sum(rvec), t_z (mm), focal_px and (478 points) the final energy.
#: - ``("ibug68", seed, kw)``: synthetic_face(seed, noise_px=1), the code before the surface
#:   correspondences (commit 8248057), which ran the camera-fixed shape stage (``shape_stage``);
#: - ``("mediapipe478", i, ())``: face i of ``bench.peer_eos.make_faces(seed=0)`` on 478 barycentric
#:   points, the code before the float32 bases, the kernels' row indexing and the predicted stop
#:   without history (commit e3b3a2b).
#: At the default ftol the last iterate depends on the solver's path (the normal matrix's shape
#: block in float32, the jaw contour re-chosen inside the solver, the predicted stop); the minimum
#: itself does not.
OLD_FITS = {("ibug68", 0, ()): (2.5710040584870337, 3.495209908751714, 0.4350330163783066, 462.7792055203022,
                                869.060765513818),
            ("ibug68", 5, (("robust", "huber"),)): (-6.264228815291961, 2.6131320846547204, -0.25491112340231487,
                                                    556.5576137437083, 1056.1923367488116),
            ("mediapipe478", 0, ()): (15.365609839907044, 6.736448565786148, 0.4203773450108159,
                                      408.59710840785175, 751.7890345773554, 574.0845002160946),
            ("mediapipe478", 1, ()): (-0.20620714227207027, 4.867430707399555, -0.16713354936391692,
                                      488.4419270535521, 751.6061135252852, 517.6086980105393)}
TIGHT = dict(ftol=1e-12, max_iter_camera=200, max_iter_shape=200, max_iter_joint=200)
#: Agreement the stop rule allows: each run stops where the energy still to gain is below about
#: ftol * E (the last relative decrease, or its extrapolated rest); at a least-squares minimum that
#: gap is quadratic in the parameters' error, so each run's parameters (well scaled: coefficients
#: in prior standard deviations, a camera of one face) lie within about sqrt(ftol) of the minimum,
#: relative, and the two runs within 2 sqrt(ftol) = 2e-6 of each other. Rounding the bases to
#: float32 (relative 6e-8) moves the minimum and its energy by less (measured: 4e-7 on sum(alpha),
#: 2e-8 relative on the camera and the energy). Used as rtol, and as atol
#: for the sums (of terms of both signs, which can be near 0).
OLD_FIT_TOL = 2.0 * np.sqrt(TIGHT["ftol"])


@pytest.mark.parametrize("scheme, case, kw", list(OLD_FITS))
def test_default_fit_matches_the_code_before(model, scheme, case, kw):
    """An anchor outside the new code paths: the same minimum as the old code, default (contour)
    jaw, on the model's 68 vertex landmarks and on 478 barycentric points (:data:`OLD_FIT_TOL`)."""
    if scheme == "ibug68":
        f = synthetic_face(model, case, noise_px=1.0)
        r = fit_landmarks(model, f.noisy, SIZE, shape_stage=True, **TIGHT, **dict(kw))
    else:
        corr = load_correspondence(scheme, model)
        f = make_faces(model, 2, seed=0, corr=corr)[case]
        r = fit_landmarks(model, f["noisy"], SIZE, correspondence=corr.landmark_correspondence(), **TIGHT, **dict(kw))
    want = OLD_FITS[(scheme, case, kw)]
    got = (np.sum(r.alpha), np.sum(r.beta), np.sum(r.camera.rvec), r.camera.t[2], r.camera.focal_px,
           r.energy["joint"][-1])[:len(want)]
    np.testing.assert_allclose(got, want, rtol=OLD_FIT_TOL, atol=OLD_FIT_TOL)


def test_correspondence_basis_interpolates(model):
    rng = np.random.default_rng(3)
    tri = rng.choice(model.region_triangles("face") if "face" in model.triangle_regions else model.n_triangles, 20)
    b = rng.dirichlet(np.ones(3), size=20)
    corr = LandmarkCorrespondence(triangles=tri, bary=b, name="random")
    alpha, beta = rng.standard_normal(model.n_identity), rng.uniform(0, 1, model.n_expression)
    V = model.geometry(alpha, beta)
    mu, Ei, Ee = model.correspondence_basis(corr)
    P = mu + Ei @ alpha + Ee @ beta
    ref = np.einsum("nk,nkc->nc", b, V[model.triangles[tri]])
    # float32 bases: the mesh product rounds at ~1e-5 relative of its ~100 mm values
    assert np.max(np.abs(P - ref)) < 1e-3


def _random_surface_points(model, n, seed):
    rng = np.random.default_rng(seed)
    face = model.region_vertices("face")
    # triangles whose corners are all face vertices, in front (z above the median): visible on a
    # face turned by up to 30 degrees
    inside = np.all(np.isin(model.triangles, face), axis=1)
    cz = model.mean[model.triangles].mean(axis=1)[:, 2]
    cand = np.nonzero(inside & (cz > np.median(cz[inside])))[0]
    tri = rng.choice(cand, n, replace=False)
    return LandmarkCorrespondence(triangles=tri, bary=rng.dirichlet(np.ones(3) * 2, size=n), name="random")


def test_barycentric_landmarks_recover_ground_truth(model):
    corr = _random_surface_points(model, 120, seed=7)
    errs = []
    for seed in range(4):
        face = synthetic_face(model, seed)
        mu, Ei, Ee = model.correspondence_basis(corr)
        L = face.camera.project(mu + Ei @ face.alpha + Ee @ face.beta)
        fit = fit_landmarks(model, L, SIZE, correspondence=corr, jaw="fixed", landmark_sigma=0.05,
                            focal_px=face.camera.focal_px)
        assert fit.landmarks_fit.shape == (120, 2)
        # noise-free and 240 equations for the camera: points matched to a few hundredths of a pixel
        assert fit.rmse_px < 0.05, seed
        errs.append(pose_error_deg(fit.camera.R, face.camera.R))
        assert np.all(fit.correspondence == -1)  # no point sits on a vertex
    assert max(errs) < 0.5, errs


def test_barycentric_contour_points_follow_the_silhouette(model):
    # the 68 landmarks moved off their vertices into a neighbouring triangle's interior: the jaw
    # still slides onto the silhouette, so the fit to silhouette landmarks stays accurate
    base = LandmarkCorrespondence.ibug68(model)
    b = 0.9 * base.bary + 0.1 / 3
    corr = LandmarkCorrespondence(triangles=base.triangles, bary=b, contour=base.contour, name="ibug68-moved")
    face = synthetic_face(model, 0)  # yaw 15 degrees
    L = silhouette_landmarks(model, face.alpha, face.beta, face.camera, correspondence=corr)
    mu, Ei, Ee = model.correspondence_basis(corr)
    own = face.camera.project(mu + Ei @ face.alpha + Ee @ face.beta)
    moved = np.linalg.norm(L - own, axis=1) > 0.5
    assert moved[:17].any() and not moved[17:].any()
    fc = fit_landmarks(model, L, SIZE, correspondence=corr, landmark_sigma=0.05, focal_px=face.camera.focal_px)
    ff = fit_landmarks(model, L, SIZE, correspondence=corr, landmark_sigma=0.05, focal_px=face.camera.focal_px,
                       jaw="fixed")
    assert fc.rmse_px < 0.5 * ff.rmse_px
    assert np.any(fc.correspondence[:17] >= 0)  # contour points moved onto candidate vertices


def test_correspondence_validation_and_json(model, tmp_path):
    with pytest.raises(InvalidInputError, match="sum to 1"):
        LandmarkCorrespondence(triangles=[0, 1], bary=[[1, 0, 0], [0.5, 0.2, 0.2]])
    with pytest.raises(InvalidInputError, match="contour_order"):
        LandmarkCorrespondence(triangles=[0, 1], bary=[[1, 0, 0], [0, 1, 0]], contour=[True, False],
                               contour_order=[1])
    corr = _random_surface_points(model, 30, seed=1)
    with pytest.raises(LandmarkFileError, match="30 landmarks"):
        fit_landmarks(model, np.zeros((68, 2)), SIZE, correspondence=corr)
    face = synthetic_face(model, 2)
    mu, Ei, Ee = model.correspondence_basis(corr)
    fit = fit_landmarks(model, face.camera.project(mu + Ei @ face.alpha + Ee @ face.beta), SIZE,
                        correspondence=corr, jaw="fixed")
    back = SparseFit.load(fit.save(tmp_path / "fit.json"))
    assert np.array_equal(back.landmark_correspondence.triangles, corr.triangles)
    assert np.array_equal(back.landmark_correspondence.bary, corr.bary)
    assert back.landmark_correspondence.name == "random"


# -- the expression prior -------------------------------------------------------------------------
def test_expression_prior_off_by_default(model):
    face = synthetic_face(model, 3, noise_px=1.0)
    mu = tuple(np.full(model.n_expression, 0.5))
    a = fit_landmarks(model, face.noisy, SIZE)
    b = fit_landmarks(model, face.noisy, SIZE, beta_prior_mean=mu, expression_prior_weight=0.0)
    _same_fit(a, b)


def test_expression_prior_pulls_beta_to_its_mean(model):
    rng = np.random.default_rng(11)
    M = model.n_expression
    mu = rng.uniform(0.1, 0.9, M)  # inside the blendshape box, so the bounds do not hold beta away
    face = synthetic_face(model, 6, noise_px=1.0)
    dist = []
    for w in (0.0, 1.0, 10.0, 100.0, 1e4):
        fit = fit_landmarks(model, face.noisy, SIZE, beta_prior_mean=tuple(mu), expression_prior_weight=w)
        dist.append(float(np.sqrt(np.mean((fit.beta - mu) ** 2))))
    assert all(d1 < d0 for d0, d1 in zip(dist, dist[1:])), dist
    # at w_b = 1e4 the prior outweighs the data by ~1e4 / (Tikhonov 3 + data): beta within 1e-2 of mu
    assert dist[-1] < 1e-2, dist
    # per-component weights: c_k = 0 leaves that component free of the prior
    c = np.ones(M)
    c[: M // 2] = 0.0
    fit = fit_landmarks(model, face.noisy, SIZE, beta_prior_mean=tuple(mu), beta_prior_weight=tuple(c),
                        expression_prior_weight=1e4)
    assert np.sqrt(np.mean((fit.beta[M // 2:] - mu[M // 2:]) ** 2)) < 1e-2
    assert np.sqrt(np.mean((fit.beta[: M // 2] - mu[: M // 2]) ** 2)) > 0.1


def test_expression_prior_validation(model):
    face = synthetic_face(model, 0)
    with pytest.raises(InvalidInputError, match="expressions"):
        fit_landmarks(model, face.landmarks, SIZE, beta_prior_mean=(0.1, 0.2), expression_prior_weight=1.0)
    with pytest.raises(InvalidInputError, match="non-negative"):
        fit_landmarks(model, face.landmarks, SIZE, beta_prior_mean=tuple(np.zeros(model.n_expression)),
                      beta_prior_weight=tuple(-np.ones(model.n_expression)), expression_prior_weight=1.0)


@pytest.mark.parametrize("scheme", ["ibug68", "mediapipe478"])
def test_candidate_cache_from_disk_equals_the_computed_one(model, tmp_path, monkeypatch, scheme):
    """The contour candidates are stored in fxlab's cache folder: a second model object (nothing in
    memory) reads them back and gets the same cache, array for array; a moved mean face gets its
    own entry."""
    import dataclasses

    from fxlab.fitting import contour
    from fxlab.model.correspondence import load_correspondence

    monkeypatch.setenv("FXLAB_CACHE", str(tmp_path))
    corr = None if scheme == "ibug68" else load_correspondence(scheme, model).landmark_correspondence()
    built = contour.candidate_cache(dataclasses.replace(model), corr)  # computed, then written
    assert len(list((tmp_path / "contour").iterdir())) == 1
    read = contour.candidate_cache(dataclasses.replace(model), corr)   # read back
    assert read is not built
    for f in ("ids", "mean", "E_shape", "normals", "outward", "landmark_index"):
        np.testing.assert_array_equal(getattr(read, f), getattr(built, f), err_msg=f)
    assert read.rows.keys() == built.rows.keys() and len(built.rows) > 0
    for j in built.rows:
        np.testing.assert_array_equal(read.rows[j], built.rows[j])
    for side in ("left", "right"):
        np.testing.assert_array_equal(read.sides[side], built.sides[side])
    moved = dataclasses.replace(model, mean=model.mean + np.float32(1.0))
    c = LandmarkCorrespondence.ibug68(moved) if corr is None else corr
    assert contour._topology_key(moved, c) != contour._topology_key(model, c)


def _choose_reference(cache, camera, shape):
    """The contour choice of fxlab.fitting.contour._choose in array form (its first, NumPy
    implementation), as the reference of the compiled per-row pick."""
    from fxlab.fitting import contour as C
    idx = cache.landmark_index.copy()
    R = camera.R
    yaw = np.degrees(np.arctan2(R[0, 2], -R[2, 2]))
    if abs(yaw) <= C.MIN_YAW_DEG:
        return idx
    side = "left" if yaw > 0 else "right"
    pts, pos, valid, slot, mean, E, normals, _ = C._side_rows(cache, side)
    Xc = (mean + (E @ shape).reshape(mean.shape)) @ R.T + camera.t
    cos = (np.sum((normals @ R.T) * Xc, axis=1) / np.linalg.norm(Xc, axis=1))[slot]
    front = (cos < C.FRONT_COS) & valid
    nrm = (cache.outward[pts] @ R.T)[:, :2]
    uv = (camera.focal_px * Xc[:, :2] / Xc[:, 2:3] + np.array([camera.cx, camera.cy]))[slot]
    score = np.where(front, np.sum(uv * nrm[:, None, :], axis=2), -np.inf)
    pick = np.where(front.any(axis=1), np.argmax(score, axis=1), np.argmin(np.where(valid, cos, np.inf), axis=1))
    idx[pts] = pos[np.arange(len(pts)), pick]
    return idx


@pytest.mark.parametrize("scheme", ["ibug68", "mediapipe478"])
def test_contour_choice_kernel_matches_the_array_reference(model, scheme):
    from fxlab.fitting import contour as C
    corr = None if scheme == "ibug68" else load_correspondence(scheme, model).landmark_correspondence()
    cache = C.candidate_cache(model, corr)
    moved = 0
    for seed in range(20):
        face = synthetic_face(model, seed, yaw_range=(-70, 70))
        rng = np.random.default_rng(seed)
        shape = np.r_[rng.standard_normal(model.n_identity), rng.uniform(0, 1, model.n_expression)]
        got = C._choose(cache, face.camera, shape, C.MIN_YAW_DEG)
        assert np.array_equal(got, _choose_reference(cache, face.camera, shape)), seed
        moved += bool(np.any(got != cache.landmark_index))
    assert moved >= 10  # turned heads: the rows are exercised
