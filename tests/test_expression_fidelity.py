"""Expression fidelity: blendshape scores as an expression prior, and the fit measured with and
without ground truth (fxlab.fitting.expression_prior, fxlab.bench.fidelity)."""
import json
import subprocess
import sys

import numpy as np
import pytest

import fxlab
from fxlab.bench import fidelity as F
from fxlab.fitting import expression_prior as EP
from fxlab.landmarks import mediapipe_backend


def _mediapipe_or_skip():
    if not mediapipe_backend.available():
        pytest.skip("MediaPipe files (../shared/models/mediapipe) not found")


def test_names_match_mediapipe():
    assert EP.ARKIT_NAMES == mediapipe_backend.BLENDSHAPE_NAMES


def test_mapping_covers_the_model(model):
    A = EP.mapping_matrix(model.expression_names)
    per_shape = A.sum(1)
    unmapped = [n for n, k in zip(model.expression_names, per_shape) if k == 0]
    assert sorted(unmapped) == ["PupilDilate_L", "PupilDilate_R", "cheekRaiser_L", "cheekRaiser_R"]
    assert per_shape.max() == 1  # every model shape has at most one score
    # every score but _neutral measures something; the split shapes measure both halves
    assert A.sum(0)[0] == 0 and np.all(A.sum(0)[1:] >= 1)
    assert EP.ARKIT_TO_MODEL["browInnerUp"] == ("browInnerUp_L", "browInnerUp_R")
    assert EP.ARKIT_TO_MODEL["eyeBlinkLeft"] == ("eyeBlink_L",)
    assert EP.ARKIT_TO_MODEL["jawLeft"] == ("jawLeft",)


def test_model_left_is_the_subjects_left(model):
    """ICT's _L shapes move the subject's left (x > 0)."""
    for name in ("eyeBlink_L", "mouthSmile_L", "browDown_L"):
        d = np.linalg.norm(model.expression_basis[:, model.expression_names.index(name)].reshape(-1, 3), axis=1)
        moved = d > 0.5 * d.max()
        assert np.mean(model.mean[moved, 0]) > 10


def test_mediapipe_left_is_the_subjects_left():
    """On MediaPipe's own results, eyeLookOut<Side> goes with that side's iris lying towards its
    outer eye corner, where <Side> is the *subject's* side: 468 (iris of the eye at landmarks 33 /
    133, image left on a frontal photo, the subject's right eye) with eyeLookOutRight."""
    from pathlib import Path
    ref = Path(mediapipe_backend.candidate_dirs()[0][1]) / "reference"
    files = sorted(ref.glob("*.json")) if ref.is_dir() else []
    if len(files) < 5:
        pytest.skip("MediaPipe reference results not found")
    t_r, t_l, out_r, out_l = [], [], [], []
    for f in files:
        for face in json.loads(f.read_text())["faces"]:
            L = np.array(face["landmarks_px"])[:, :2]
            bs = face["blendshapes"]
            # position of the iris along the eye, 0 at the inner corner, 1 at the outer one
            for iris, inner, outer, t in ((468, 133, 33, t_r), (473, 362, 263, t_l)):
                e = L[outer] - L[inner]
                t.append(float((L[iris] - L[inner]) @ e / (e @ e)))
            out_r.append(bs["eyeLookOutRight"] - bs["eyeLookInRight"])
            out_l.append(bs["eyeLookOutLeft"] - bs["eyeLookInLeft"])
    c = lambda a, b: float(np.corrcoef(a, b)[0, 1])  # noqa: E731
    print(f"corr(out-in Right, right iris outward) {c(out_r, t_r):.2f}, (.., left iris) {c(out_r, t_l):.2f}; "
          f"corr(out-in Left, left iris outward) {c(out_l, t_l):.2f}, (.., right iris) {c(out_l, t_r):.2f}")
    assert c(out_r, t_r) > 0.5 and c(out_l, t_l) > 0.5
    assert c(out_r, t_r) > c(out_r, t_l) + 0.5 and c(out_l, t_l) > c(out_l, t_r) + 0.5


def test_expression_prior_settings(model):
    rng = np.random.default_rng(0)
    scores = rng.uniform(0, 1, 52)
    w = 2.0
    kw = EP.expression_prior(model, scores, weight=w)
    mu, c = np.array(kw["beta_prior_mean"]), np.array(kw["beta_prior_weight"])
    assert kw["expression_prior_weight"] == w and mu.shape == c.shape == (model.n_expression,)
    g, o, s = EP.load_gain(model.expression_names)
    A = EP.mapping_matrix(model.expression_names)
    measured = A.sum(1) > 0
    target = np.clip(g * (A @ scores) + o, 0, 1)
    calibrated = measured & (s < EP.DEFAULT_SCORE_SIGMA)
    assert calibrated.sum() >= 20 and np.all(c[~measured] == 0) and np.all(s >= EP.MIN_SCORE_SIGMA)
    # uncalibrated shapes: the score's weak pull on top of the generic prior
    np.testing.assert_allclose(mu[measured & ~calibrated], target[measured & ~calibrated])
    np.testing.assert_allclose(c[measured & ~calibrated], 1.0 / s[measured & ~calibrated] ** 2)
    # calibrated shapes: generic prior + the returned prior = the calibration's N(target, s^2 / w)
    # in the fit's energy, up to a constant in beta
    from fxlab.fitting.sparse import SparseSettings, unobservable_mask
    st = SparseSettings()
    scale = np.where(unobservable_mask(model.expression_names), st.unobservable_weight, 1.0)
    b = np.linspace(0, 1, 7)[:, None]
    total = st.lambda_expression * scale * b ** 2 + st.expression_l1 * scale * b + w * c * (b - mu) ** 2
    want = w / s ** 2 * (b - target) ** 2
    d = (total - want)[:, calibrated]
    np.testing.assert_allclose(d - d[0], 0, atol=1e-9)
    # the landmark fit's arguments compensate the generic prior they fit with
    lk = EP.landmark_fit_kwargs(model, rng.uniform(100, 300, (478, 2)), scores=scores)
    assert lk["lambda_expression"] == EP.LANDMARK_LAMBDA_EXPRESSION
    ref = EP.expression_prior(model, scores, settings={"lambda_expression": EP.LANDMARK_LAMBDA_EXPRESSION})
    assert lk["beta_prior_mean"] == ref["beta_prior_mean"] and lk["beta_prior_weight"] == ref["beta_prior_weight"]
    # a dict works the same; a short vector is refused
    kd = EP.expression_prior(model, dict(zip(EP.ARKIT_NAMES, scores)), weight=2.0)
    assert kd["beta_prior_mean"] == kw["beta_prior_mean"]
    with pytest.raises(fxlab.core.errors.InvalidInputError):
        EP.expression_prior(model, scores[:10])
    with pytest.raises(fxlab.core.errors.InvalidInputError):
        EP.expression_prior(model, scores, weight=-1)


def test_calibrate_gain_recovers_a_known_gain(model):
    rng = np.random.default_rng(1)
    n = 400
    S = rng.uniform(0, 0.3, (n, 52))
    B = np.zeros((n, model.n_expression))
    k = model.expression_names.index("jawOpen")
    j = EP.ARKIT_NAMES.index("jawOpen")
    S[:, j] = rng.uniform(0, 1, n)
    B[:, k] = np.clip(0.6 * S[:, j] + 0.05 + rng.normal(0, 0.02, n), 0, 1)
    t = EP.calibrate_gain(model.expression_names, S, B)
    assert abs(t["jawOpen"]["gain"] - 0.6) < 0.02 and abs(t["jawOpen"]["offset"] - 0.05) < 0.01
    assert abs(t["jawOpen"]["sigma"] - 0.02) < 0.005
    # never active in the renders: left at the neutral gain with a weak prior
    assert t["mouthRollUpper"] == {"gain": 1.0, "offset": 0.0, "sigma": EP.DEFAULT_SCORE_SIGMA, "n": 0}


def test_feature_slopes_are_the_share_of_the_gap_that_arrives():
    """Rows whose output carries a known share of each feature's gap (and the fit another) give
    those shares back exactly (a least-squares slope through the origin of a noiseless line)."""
    rng = np.random.default_rng(3)
    share_out, share_fit = np.array([0.7, 0.2, 1.0, 0.0]), np.array([1.0, 0.5, 0.4, 0.9])
    rows = []
    for _ in range(6):
        src, tgt, tfit = rng.normal(size=4), rng.normal(size=4), rng.normal(size=4)
        gap = src - tgt
        rows.append({"detected": True, "features": {
            "source": src, "target": tgt, "output": tgt + share_out * gap,
            "target_fit": tfit, "intended": tfit + share_fit * gap}})
    rows.append({"detected": False, "features": {}})  # left out
    got = F.feature_slopes(rows)
    np.testing.assert_allclose(got["output"], share_out, atol=1e-12)
    np.testing.assert_allclose(got["intended"], share_fit, atol=1e-12)


def test_expression_features_are_similarity_invariant():
    rng = np.random.default_rng(2)
    p = rng.uniform(100, 200, (68, 2))
    a = np.radians(20)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    q = 1.7 * p @ R.T + [40, -10]
    np.testing.assert_allclose(F.expression_features(q), F.expression_features(p), atol=1e-12)
    assert F.moved([1, 1], [1, 1], [0, 0]) == 1.0 and F.moved([0, 0], [1, 1], [0, 0]) == 0.0


# -- synthetic: Mitsuba renders with ground truth -------------------------------------------------
#: Held-out renders: data_synth seeds no development run looked at (development: 1202; the
#: calibration renders: 1201).
HELD_OUT_SEED = 1204
HELD_OUT_N = 6
#: Floors of the default method (mp478+prior) on the held-out renders. Measured (6 faces each,
#: 512 px, 8 spp; mean / pooled expression relative error, mean face vertex error): seed 1203
#: 0.86 / 0.70 / 3.45 mm, seed 1204 (this test) 1.07 / 0.73 / 3.78 mm (two renders: 1.07 / 0.73),
#: seed 1205 1.26 / 0.38 / 4.11 mm (seed 1220, 12 faces: 0.86 / 0.61 / 3.42 mm); dlib68 on the
#: same faces 3.04, 2.47, 6.33 (8.4, 7.7, 9.9 mm). The previous prior (uncompensated Tikhonov, weight 3):
#: 0.82, 1.02, 1.10 (3.5, 3.8, 4.1 mm). Bounds: the largest of the three plus a margin. The
#: issue's targets (0.35, 4 mm) are not reached for the expression: see fxlab.bench.fidelity.
EXPR_REL_MAX = 1.4
EXPR_POOLED_MAX = 0.9
VERTEX_MM_MAX = 4.6


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    pytest.importorskip("mitsuba")
    _mediapipe_or_skip()
    d = tmp_path_factory.mktemp("fidelity") / "renders"
    r = subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", str(HELD_OUT_N), "--seed",
                        str(HELD_OUT_SEED), "--size", "512", "--spp", "8", "--out", str(d), "--no-progress"],
                       capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        pytest.skip(f"data_synth could not render ({r.stderr.strip()[-300:]})")
    from fxlab.data import load_dataset
    return load_dataset(d)


def test_synthetic_fidelity(model, held_out):
    rows = F.evaluate_synthetic(model, held_out, methods=("dlib68", "mp478", "mp478+prior"))
    s = F.summarize(rows)
    print("\n" + F.synthetic_table(s))
    best = s[F.DEFAULT_METHOD]
    assert best["n"] == HELD_OUT_N
    # floors: see the figures in the module docstring of fxlab.bench.fidelity
    assert best["expression_relative_mean"] < EXPR_REL_MAX
    assert best["expression_relative_pooled"] < EXPR_POOLED_MAX
    assert best["vertex_mm_mean"] < VERTEX_MM_MAX
    # the 478 points and the scores beat dlib's 68 points on the same faces
    assert best["expression_relative_mean"] < s["dlib68"]["expression_relative_mean"] - 0.3
    assert s["mp478"]["vertex_mm_mean"] < s["dlib68"]["vertex_mm_mean"]


# -- real photos: expression moved, identity kept, background untouched ---------------------------
#: Photos of the default-run check (different people, clear expressions: pucker, smiles, open
#: mouths, neutral); the slow benchmark takes every shared photo.
#: Floors on these 30 ordered pairs with the default path (the pipeline's own detection, face
#: selection and fit). Measured: expression moved 44 % on average by the blendshape scores (lowest
#: pair 4 %) and 50 % by dlib's geometry (lowest -18 %, between two near-neutral faces); the
#: geometry the fitted expression asks for (``moved_intended_delta``) 56 %; identity distance to
#: the target at most 0.52; background identical. The fits are deterministic; the margins are
#: the spread over the prior's settings measured (fit-side variants moved the means by 1-4 points,
#: the previous calibration gave 39-41 % / 46-48 % and identity 0.52-0.54). The issue's targets
#: (moved >= 70 % on average and never below 30 %, identity distance < 0.4) are not reached.
MOVED_SCORES_MEAN_MIN = 0.40
MOVED_SCORES_MIN = 0.0
MOVED_GEOMETRY_MEAN_MIN = 0.45
MOVED_INTENDED_MEAN_MIN = 0.50
IDENTITY_MAX = 0.56
PHOTOS = ("3ddfa_JianzhuGuo.jpg", "d3d_000031.jpg", "deca_AFLW2000_image00302.jpg", "deca_exp_0.jpg",
          "deca_exp_6.jpg", "lenna.png")


def _shared_photos_or_skip():
    try:
        return F.photo_paths()
    except fxlab.core.errors.InvalidInputError:
        pytest.skip("the shared photos (../shared/photos) are not available")


@pytest.fixture(scope="module")
def photos(model):
    _mediapipe_or_skip()
    paths = [p for p in _shared_photos_or_skip() if p.name in PHOTOS]
    if len(paths) < len(PHOTOS):
        pytest.skip("shared photos not found")
    return F.prepare_photos(model, paths)


@pytest.fixture(scope="module")
def photo_rows(model, photos):
    return F.evaluate_photos(model, photos)


def test_no_spurious_sneer_on_photos(model, photos):
    """dlib's 68 points at the model's vertices push expression into noseSneer and jawForward on
    real photos (their definitions differ from the model's); the default fit does not. Measured
    on these photos: mean noseSneer_L/R, jawForward 0.46 / 0.48 / 0.20 with dlib68, 0.04 / 0.04 /
    0.02 with the default (all 15 shared photos: 0.42 / 0.46 / 0.17 and 0.05 / 0.05 / 0.02)."""
    names = model.expression_names
    idx = [names.index(n) for n in ("noseSneer_L", "noseSneer_R", "jawForward")]
    ours = np.array([p.fit.params.beta[idx] for p in photos])
    dlib = np.array([F.fit_method(model, "dlib68", p.det, p.image.shape[1::-1]).beta[idx] for p in photos])
    print(f"\nmean noseSneer_L/R, jawForward: dlib68 {dlib.mean(0).round(3)}, default {ours.mean(0).round(3)}")
    assert np.all(ours.mean(0) < 0.12) and np.all(ours.max(0) < 0.3)
    assert ours[:, :2].mean() < 0.5 * dlib[:, :2].mean()


def test_the_transferred_face_is_measured(model):
    """On a photo with two people every measurement reads the face the pipeline fitted and
    transferred (its own detection and face selection), never the other person: dlib's and
    MediaPipe's faces are the ones nearest the fitted face, a face farther than its eye distance
    does not stand in for it, and the output is read in the target's own dlib box."""
    _mediapipe_or_skip()
    path = [p for p in _shared_photos_or_skip() if p.name == "breakingbad.jpg"]
    if not path:
        pytest.skip("the shared two-person photo breakingbad.jpg not found")
    ph = F.prepare_photos(model, path)[0]
    assert ph.fit.n_faces >= 2
    c, iod = F.face_centre(ph.fit.landmarks)
    for pts in (ph.det.dlib68, ph.det.mp478):
        assert np.linalg.norm(F.face_centre(pts)[0] - c) < 0.1 * iod
    # the fitted face blanked out: the other person is not measured in its place
    img = ph.image.copy()
    lo, hi = ph.fit.landmarks.min(0) - 0.5 * iod, ph.fit.landmarks.max(0) + 0.5 * iod
    img[int(max(lo[1], 0)):int(hi[1]), int(max(lo[0], 0)):int(hi[0])] = 0.5
    d = F.detect(img, near=ph.det.mp478)
    assert d.dlib68 is None and d.mp478 is None
    # dlib's shape predictor in the face's own box gives its detected points again
    d = F.detect(ph.image, near=ph.det.mp478, dlib_box=ph.det.dlib_box)
    np.testing.assert_allclose(d.dlib68, ph.det.dlib68, atol=1e-9)
    np.testing.assert_allclose(d.mp478, ph.det.mp478, atol=1e-6)


#: Floors of the default fit's points on MediaPipe's features over the test's photos
#: (:func:`fxlab.bench.fidelity.fit_detector_slopes`; mouth opening, mouth width, eye opening,
#: brow height): the slopes measured on these six photos minus 0.1, rounded down to 0.05.
FIT_ON_MEDIAPIPE_MIN = (0.8, 0.65, 0.5, 0.4)
#: Least gain of the expression's part of the eye and brow features (on dlib's) that the prior
#: brings: half the difference measured with and without it on these photos, rounded down to
#: 0.01. The mouth follows the points with or without the prior: its part may differ by the
#: floors' 0.1.
PRIOR_EYE_GAIN_MIN, PRIOR_BROW_GAIN_MIN = 0.14, 0.05


def test_fit_follows_the_detector_and_the_prior_carries_the_eyes(model, photos):
    """The default fit follows MediaPipe's mouth in full and its eyes and brows in part; the
    eye and brow motion its expression carries comes mostly from the blendshape prior (the
    landmark term's noise, inflated for the points' correlated errors, hardly resolves a lid)."""
    s = F.fit_detector_slopes(model, photos)
    # without the prior, through the same path (the pipeline's detection, downscaled image and fit)
    b = F.fit_detector_slopes(model, F.prepare_photos(model, [p.path for p in photos], method="mp478"))
    print("\n" + "\n".join(f"{k:20s} {np.round(v, 3)} (no prior {np.round(b[k], 3)})" for k, v in s.items()))
    assert np.all(s["fit_on_mediapipe"] > FIT_ON_MEDIAPIPE_MIN)
    assert s["expression_on_dlib"][2] > b["expression_on_dlib"][2] + PRIOR_EYE_GAIN_MIN
    assert s["expression_on_dlib"][3] > b["expression_on_dlib"][3] + PRIOR_BROW_GAIN_MIN
    assert abs(s["expression_on_dlib"][0] - b["expression_on_dlib"][0]) < 0.1  # the mouth: the points


def test_photo_fidelity(photo_rows):
    print("\n" + F.photo_table(photo_rows))
    s = F.photo_summary(photo_rows)
    assert s["pairs"] >= 15 and s["detected"] == s["pairs"]
    assert s["background_identical"]
    assert s["moved_scores_mean"] > MOVED_SCORES_MEAN_MIN and s["moved_scores_min"] > MOVED_SCORES_MIN
    assert s["moved_geometry_mean"] > MOVED_GEOMETRY_MEAN_MIN
    assert s["moved_intended_delta_mean"] > MOVED_INTENDED_MEAN_MIN
    assert s["identity_distance_max"] < IDENTITY_MAX


@pytest.mark.slow
def test_fidelity_benchmark(model, tmp_path):
    """Every method on three held-out render sets, and every photo pair (prints the tables)."""
    pytest.importorskip("mitsuba")
    _mediapipe_or_skip()
    from fxlab.data import load_dataset
    rows, oracles = [], []
    for seed in (1203, 1204, 1205):
        d = tmp_path / str(seed)
        subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", "6", "--seed", str(seed), "--size",
                        "512", "--spp", "8", "--out", str(d), "--no-progress"], check=True, capture_output=True)
        ds = load_dataset(d)
        dets, fits = {s.id: F.detect(s.image) for s in ds}, {}
        rows += F.evaluate_synthetic(model, ds, detections=dets, fits=fits)
        oracles += F.evaluate_oracles(model, ds, detections=dets, fits=fits[F.DEFAULT_METHOD])
    print("\nheld-out renders (data_synth seeds 1203-1205, 18 faces, 512 px, 8 spp)")
    print(F.synthetic_table(F.summarize(rows)))
    print(f"\nthe default fit with parts of it true ({F.DEFAULT_METHOD}, the same renders)")
    print(F.synthetic_table(F.summarize(oracles)))
    photos = F.prepare_photos(model, _shared_photos_or_skip())
    prow = F.evaluate_photos(model, photos)
    print(f"\nshared photos: {len(photos)} faces, {len(prow)} ordered pairs of distinct people with clearly "
          f"different expressions ({F.DEFAULT_METHOD})")
    print(F.photo_table(prow))
    print("per feature (mouth opening, mouth width, eye opening, brow height): share of the pairs' gap",
          {k: np.round(v, 2).tolist() for k, v in F.feature_slopes(prow).items()})
    print("per photo, slopes:", {k: np.round(v, 2).tolist() for k, v in F.fit_detector_slopes(model, photos).items()})


#: Synthetic transfer pairs (``data_synth --pairs``, seed 7, 6 pairs, 320 px, 32 spp), the default
#: transfer path with its detectors: PSNR gain over the unchanged target, changed region.
#: Measured +1.70, +2.46, +1.04, +1.09, +2.83, +0.49 dB (median +1.40; true parameters +2.5 to
#: +7.9, median +4.7); with the previous prior +0.94, +2.09, +1.09, +1.03, +2.68, +0.73 (median
#: +1.06; Mitsuba's samples differ between runs by up to 0.4 dB on a pair). The issue's median
#: target (+3 dB) is not reached.
PAIRS_SEED = 7
PAIR_GAIN_MIN_DB = 0.3
PAIR_GAIN_MEDIAN_DB = 0.8


@pytest.mark.slow
def test_synthetic_pairs_beat_the_unchanged_target(model, tmp_path):
    pytest.importorskip("mitsuba")
    _mediapipe_or_skip()
    from fxlab.data import load_dataset
    d = tmp_path / "pairs"
    subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", "12", "--seed", str(PAIRS_SEED), "--size",
                    "320", "--spp", "32", "--pairs", "--out", str(d), "--no-progress"], check=True, capture_output=True)
    rows = F.evaluate_pairs(model, load_dataset(d))
    for r in rows:
        print(f"pair {r['index']} {r['source']} -> {r['target']}: gain {r['gain_db']:+.2f} dB (true parameters "
              f"{r['oracle_db']:+.2f}); moved scores / geometry: output {100 * r['moved_scores']:.0f} / "
              f"{100 * r['moved_geometry']:.0f} %, true transfer render {100 * r['moved_scores_truth']:.0f} / "
              f"{100 * r['moved_geometry_truth']:.0f} %; identity distance to the target: output "
              f"{r['identity_distance']:.3f}, true transfer render {r['identity_distance_truth']:.3f}, source "
              f"render {r['identity_distance_source']:.3f}")
    g = np.array([r["gain_db"] for r in rows])
    assert len(g) == 6 and np.all(np.isfinite(g))
    # the identity measure's floor, within each pair: the true transfer render (the target's
    # identity with another expression) is nearer the target's person than the source render is
    # (another person in the same scene)
    t = np.array([[r["identity_distance_truth"], r["identity_distance_source"]] for r in rows])
    t = t[np.isfinite(t).all(1)]
    assert len(t) >= 2 and np.all(t[:, 0] < t[:, 1])
    assert g.min() > PAIR_GAIN_MIN_DB and np.median(g) > PAIR_GAIN_MEDIAN_DB


def test_fit_detector_slopes_read_the_fit_against_each_detector(model):
    """Photos whose detections start as the fit's own model points: the expression carries the
    mouth's and eyes' spread; with MediaPipe's points made to carry half of the features' spread
    (a blend towards a fixed face), MediaPipe follows dlib at 0.5 and the fit follows MediaPipe
    at 2."""
    from types import SimpleNamespace
    from fxlab.camera.pinhole import Camera
    rng = np.random.default_rng(4)
    names = model.expression_names
    active = [names.index(n) for n in ("jawOpen", "mouthSmile_L", "mouthSmile_R", "eyeBlink_L", "eyeBlink_R",
                                       "browInnerUp_L", "browInnerUp_R", "eyeWide_L", "eyeWide_R")]
    photos = []
    for _ in range(8):
        beta = np.zeros(model.n_expression)
        beta[active] = rng.uniform(0, 0.8, len(active))
        cam = Camera.from_pose(yaw=rng.uniform(-10, 10), pitch=rng.uniform(-5, 5), distance=450.0)
        p = SimpleNamespace(camera=cam, alpha=rng.normal(0, 0.5, model.n_identity), beta=beta)
        mp = F.model_points(model, p, "mediapipe478")
        det = F.Detection(dlib68=F.model_points(model, p, "ibug68"), mp478=np.c_[mp, np.zeros(478)])
        photos.append(SimpleNamespace(fit=SimpleNamespace(params=p), det=det))
    s = F.fit_detector_slopes(model, photos)
    assert np.all(s["expression_on_dlib"][[0, 2]] > 0.5)  # mouth opening and eyes move with beta
    # MediaPipe's points halfway towards one fixed face: they carry half of every feature's spread
    # (features are near-linear in such small blends), and the fit (the truth) follows them at 2
    ref = photos[0].det.mp478.copy()
    for ph in photos:
        ph.det.mp478 = 0.5 * (ph.det.mp478 + ref)
    s = F.fit_detector_slopes(model, photos)
    np.testing.assert_allclose(s["fit_on_mediapipe"], 2.0, rtol=0.1)
    np.testing.assert_allclose(s["mediapipe_on_dlib"][[0, 2]], 0.5, rtol=0.1)
    with pytest.raises(ValueError):
        F.fit_detector_slopes(model, photos[:2])


def test_with_identity_holds_the_identity(model):
    """The model with an identity built in has that identity's geometry for every expression
    whatever identity coefficients it is given (so a fit with it cannot move the identity), and
    leaves the original model as it was."""
    rng = np.random.default_rng(3)
    alpha = rng.normal(0, 1, model.n_identity)
    beta = np.zeros(model.n_expression)
    beta[model.expression_names.index("jawOpen")] = 0.6
    mi = F.with_identity(model, alpha)
    np.testing.assert_allclose(mi.geometry(rng.normal(0, 3, model.n_identity), beta), model.geometry(alpha, beta),
                               atol=1e-3)
    assert not mi.identity_basis.any() and model.identity_basis.any()  # the original is untouched


def test_oracles_on_exact_points(model, monkeypatch):
    """Renders whose detections are the model's own 478 points, trusted (0.05 px noise): with the
    camera and identity fitted, the expression takes part of the face's shape (their ambiguity);
    with the true identity and camera held, most of that error goes. Given the faces' fits, the
    oracles fit again only with the true identity held (one fit per face). Measured (4 faces, mouth and
    jaw shapes): pooled error 0.41 fitted, 0.16 with both held; face vertex error 3.2 and 0.45 mm;
    the eyes, which the truth leaves at rest, made true change the error by 0.002."""
    from types import SimpleNamespace
    from fxlab.camera.pinhole import Camera
    rng = np.random.default_rng(5)
    names = model.expression_names
    mouth = [names.index(n) for n in ("jawOpen", "mouthSmile_L", "mouthSmile_R", "mouthPucker")]
    faces = []
    for k in range(4):
        beta = np.zeros(model.n_expression)
        beta[mouth] = rng.uniform(0.2, 0.7, len(mouth))
        cam = Camera.from_pose(yaw=rng.uniform(-20, 20), pitch=rng.uniform(-5, 5), distance=450.0, width=512,
                               height=512)
        alpha = rng.normal(0, 0.7, model.n_identity)
        p = SimpleNamespace(camera=cam, alpha=alpha, beta=beta)
        mp = F.model_points(model, p, "mediapipe478")
        faces.append(SimpleNamespace(id=f"f{k}", image=np.zeros((512, 512, 3), np.float32), camera=cam, alpha_id=alpha,
                                     beta=beta, geometry=lambda m, a=alpha, b=beta: m.geometry(a, b),
                                     det=F.Detection(mp478=np.c_[mp, np.zeros(478)])))
    fits = {f.id: F.fit_method(model, "mp478", f.det, (512, 512), landmark_sigma=0.05) for f in faces}
    fitted = []
    fit_method = F.fit_method
    monkeypatch.setattr(F, "fit_method", lambda m, *a, **kw: fitted.append(m) or fit_method(m, *a, **kw))
    rows = F.evaluate_oracles(model, faces, "mp478", detections={f.id: f.det for f in faces}, fits=fits,
                              landmark_sigma=0.05)
    assert len(fitted) == 4 and all(m is not model and not m.identity_basis.any() for m in fitted)
    for r in rows:
        if r["method"] == "fit":  # the given fits' rows
            assert r["expression_relative"] == F.expression_displacement_error(model, fits[r["id"]].beta,
                                                                               faces[int(r["id"][1:])].beta)["relative"]
    s = F.summarize(rows)
    print("\n" + F.synthetic_table(s))
    fit, held = s["fit"], s["true identity and camera"]
    assert all(s[k]["n"] == 4 for k in s) and len(s) == 4 + len(F.ORACLE_GROUPS)
    assert held["expression_relative_pooled"] < 0.6 * fit["expression_relative_pooled"]
    assert held["vertex_mm_mean"] < 0.3 * fit["vertex_mm_mean"]
    assert s["true mouth"]["expression_relative_pooled"] < fit["expression_relative_pooled"]
    assert abs(s["true eyes"]["expression_relative_pooled"] - fit["expression_relative_pooled"]) < 0.05


def test_oracle_groups_split_the_transfer_regions(model):
    """The oracle groups are the transfer's expression regions (``REGION_PREFIXES``, matched
    case-insensitively), the mouth region split into jaw, mouth, cheeks and nose."""
    from fxlab.transfer.params import region_of_blendshape
    top = {"brows": "brows", "eyes": "eyes", "jaw": "mouth", "mouth": "mouth", "cheeks and nose": "mouth"}
    assert set(F.ORACLE_GROUPS) == set(top)
    for n in model.expression_names:
        g = F.oracle_group(n)
        assert (g is None and region_of_blendshape(n) is None) or top[g] == region_of_blendshape(n), n
    assert F.oracle_group("PupilDilate_L") == "eyes" and F.oracle_group("JAWOPEN") == "jaw"
    assert F.oracle_group("cheekPuff") == F.oracle_group("noseSneer_L") == "cheeks and nose"
    assert {F.oracle_group(n) for n in model.expression_names} == set(top)
