"""Face analysis trained on real photos, run on realistic synthetic renders (data_synth.measure).

Default run: a few faces, with tolerances from repeated small runs. The 100-face benchmark
(``python3 -m pytest -m slow -s tests/test_synth_measure.py``) prints the issue's figures.
"""
import numpy as np
import pytest


from fxlab.core.errors import FxlabError

from data_synth.measure import KEY_SHAPES, arkit_name, measure_faces, pearson, summarise


def _mediapipe_or_skip():
    try:
        from fxlab.landmarks import mediapipe_backend
    except ImportError as e:
        pytest.skip(f"fxlab.landmarks has no MediaPipe backend ({e})")
    pytest.importorskip("onnxruntime")
    if not mediapipe_backend.available():
        pytest.skip("MediaPipe's ONNX files were not found (../shared/models/mediapipe or $FXLAB_MEDIAPIPE)")


def _dlib_or_skip():
    pytest.importorskip("dlib")


def test_names_and_pearson():
    assert arkit_name("mouthSmile_L") == "mouthSmileLeft" and arkit_name("jawOpen") == "jawOpen"
    assert arkit_name("eyeBlink_R") == "eyeBlinkRight"
    assert set(KEY_SHAPES) == {"jawOpen", "mouthSmile", "eyeBlink", "browInnerUp", "mouthPucker"}
    assert abs(pearson([1, 2, 3, 4], [2, 4, 6, 8.5]) - 1) < 0.01
    assert np.isnan(pearson([1, 1, 1], [1, 2, 3]))


def test_summary_nme_by_yaw():
    """NME medians per |yaw| bin over the faces each detector found (empty bins None)."""
    rec = [{"yaw_deg": y, "render_s": 1.0, "render_cpu_s": 0.5, "dlib": {"found": f, "nme": e}}
           for y, f, e in ((5.0, True, 0.04), (-12.0, True, 0.02), (-33.0, True, 0.07), (-25.0, False, None))]
    s = summarise(rec)["dlib"]
    assert s["rate"] == 0.75 and abs(s["nme_median"] - 0.04) < 1e-12
    assert s["nme_median_by_yaw"] == {"0-20": 0.03, "20-30": None, "30-45": 0.07}


def test_mediapipe_reads_the_eyebrows(model):
    """Raising the inner brows (0.9) raises MediaPipe's browInnerUp on the textured look (eyebrows to
    read) much more than on the untextured one, and version 4's forehead lines add to it on every
    face. Seed 7, faces 0-3, 320 px, 8 spp; the renders are deterministic, so each margin is half
    the measured effect (a change that halves an effect fails): with the lines the gains were
    +0.32 / +0.51 / +0.11 / +0.44, 0.018-0.069 more than without them (mean +0.037); the untextured
    look gained +0.086 less on faces 0 and 2."""
    _mediapipe_or_skip()
    from fxlab.landmarks import detect_landmarks
    from data_synth.render import FaceRenderer, RenderSettings
    from data_synth.sampler import SamplerSettings, face_rng, sample_face
    r = FaceRenderer(model, RenderSettings(spp=8))
    up = model.expression_vector(browInnerUp_L=0.9, browInnerUp_R=0.9)

    def score(p, appearance, beta):
        p.appearance, p.beta = appearance, beta
        img = np.round(r.render(p, maps=False).image * 255).astype(np.uint8)
        return detect_landmarks(img, backend="mediapipe").blendshapes["browInnerUp"]

    gains = {"new": [], "no_lines": [], "old": []}
    for i in range(4):
        p = sample_face(model, face_rng(7, i), 320, settings=SamplerSettings(yaw=(-25, 25)))
        app = p.appearance
        no_lines = {k: v for k, v in app.items() if k != "wrinkles"}
        rest = score(p, app, np.zeros(model.n_expression))  # no raise: the lines are absent, one render
        gains["new"].append(score(p, app, up) - rest)
        gains["no_lines"].append(score(p, no_lines, up) - rest)
        if i in (0, 2):
            gains["old"].append(score(p, None, up) - score(p, None, np.zeros(model.n_expression)))
    print("browInnerUp gain from raising the brows:", {k: np.round(v, 3) for k, v in gains.items()})
    new, lines_off = np.array(gains["new"]), np.array(gains["no_lines"])
    assert new.min() > 0.05
    assert np.all(new > lines_off) and np.mean(new - lines_off) > 0.018
    assert np.mean(new[[0, 2]]) > np.mean(gains["old"]) + 0.043


def test_detectors_find_realistic_faces(model):
    """Four realistic 512-px faces (seed 1, yaw +-40): MediaPipe finds all, dlib at least 3, and
    dlib's median NME against the detector-like truth stays under 6 % (measured at 8 spp: all four
    found, median 4.2 %, mean 6.4 %, the one face beyond 30 degrees of yaw at 14.2 %; 25.8 % there
    in the first textured version, with the old contour truth, at 16 spp)."""
    _dlib_or_skip()
    _mediapipe_or_skip()
    rec = measure_faces(4, seed=1, size=512, spp=8, model=model)
    s = summarise(rec)
    print(s)
    assert s["mediapipe"]["rate"] == 1.0
    assert s["dlib"]["rate"] >= 0.75
    assert s["dlib"]["nme_median"] < 0.06
    assert 0 < s["render_cpu_s_median"]


@pytest.mark.slow
def test_realism_benchmark(model):
    """The issue's figures on 100 realistic 512-px renders (yaw +-40, default samples): dlib and
    MediaPipe detection rates, dlib NME, blendshape r per shape, Mitsuba seconds per face."""
    _dlib_or_skip()
    _mediapipe_or_skip()
    rec = measure_faces(100, seed=0, size=512, model=model)
    s = summarise(rec)
    print(f"dlib: found {s['dlib']['rate']:.0%}, NME median {s['dlib']['nme_median']:.2%}, "
          f"mean {s['dlib']['nme_mean']:.2%} (targets >= 97 %, <= 5 %); by |yaw|: "
          + ", ".join(f"{k} deg {v:.2%}" for k, v in s["dlib"]["nme_median_by_yaw"].items() if v is not None))
    print(f"MediaPipe: found {s['mediapipe']['rate']:.0%} (target >= 99 %); its 68-point NME median "
          f"{s['mediapipe']['nme_median']:.2%}")
    for k, v in s["r_key"].items():
        print(f"  r {k:12s} {v:+.2f} (target >= 0.8); MediaPipe's network on the true points (the bound): "
              f"{s['r_key_true_points'][k]:+.2f}")
    print("  every mappable shape whose truth varies:", {k: round(v, 2) for k, v in s["r_all"].items()})
    print("brow heights over the eye-mouth distance (inner, middle, outer), dlib on the renders:",
          {k: round(v, 3) for k, v in s["dlib"]["brow_heights_median"].items()}, "the truth:",
          {k: round(v, 3) for k, v in s["brow_heights_true_median"].items()})
    print(f"Mitsuba render per face: median {s['render_s_median']:.2f} s wall, {s['render_cpu_s_median']:.2f} s CPU "
          "(target <= 2 s)")
    assert s["n"] == 100 and 0 <= s["dlib"]["rate"] <= 1


def test_reader_bound_on_true_points(model):
    """MediaPipe's blendshape network on the true projected 478 points (no render): what a look read
    with perfect landmarks would give. Measured over 40 faces of seeds 0-3: eyeBlink r 0.89-0.94; at a zero expression
    jawOpen reads 0.004-0.018 on average, but browInnerUp 0.21-0.28 (the identity alone reads as
    raised brows; the 13 shared photos without a brow raise read 0.00-0.24, median 0.02) and
    mouthPucker 0.07-0.09 (the 13 without a pucker: 0.00-0.25, median 0.00)."""
    _mediapipe_or_skip()
    from data_synth.measure import reader_bound
    rec = reader_bound(40, seed=0, model=model)
    assert all(set(r) == {"index", "expression", "truth", "true_points", "true_points_neutral"} for r in rec)
    s = summarise(rec)
    assert "render_s_median" not in s and "r_key" not in s
    assert s["r_key_true_points"]["eyeBlink"] > 0.8
    neutral = s["true_points_neutral"]
    assert neutral["jawOpen"]["mean"] < 0.03
    assert 0.12 < neutral["browInnerUp"]["mean"] < 0.4
    # net of each face's own neutral reading, browInnerUp's r rises from 0.50-0.74 to 0.84-0.90
    # (seeds 0-3, 40 faces; seed 0: 0.735 -> 0.896): the identity's offset is what holds the bound down
    net = s["r_key_true_points_net"]
    assert net["browInnerUp"] > 0.8 and net["browInnerUp"] - s["r_key_true_points"]["browInnerUp"] > 0.08


def test_brow_heights_are_similarity_invariant():
    """Heights above the eye line over the eye-mouth distance: exact on a drawn face, unchanged by
    an in-plane rotation, scale and shift; wrong shapes are refused."""
    from data_synth.measure import brow_heights
    P = np.zeros((68, 2))
    P[[36, 39, 42, 45]] = [[0, 0], [20, 0], [40, 0], [60, 0]]
    P[[62, 66]] = [30, 70]
    P[[21, 22]], P[[19, 24]], P[[17, 26]] = [25, -14], [10, -21], [0, -7]
    want = {"inner": 0.2, "middle": 0.3, "outer": 0.1}
    th = 0.3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    for Q in (P, 2.5 * P @ R.T + [100, 50]):
        got = brow_heights(Q)
        assert all(abs(got[k] - v) < 1e-12 for k, v in want.items()), got
    with pytest.raises(FxlabError):
        brow_heights(P[:60])


def test_paired_response_reads_a_pure_brow_raise(model):
    """Each face rendered neutral and with only browInnerUp 0.8 (seed 7, faces 0-1, 256 px, 8 spp;
    deterministic). The neutral true points are :func:`reader_bound`'s (same identity and camera).
    Measured: true points 0.20 / 0.25 -> 0.86 / 0.92 (response +0.67), renders 0.25 / 0.35 ->
    0.56 / 0.65 (+0.30): the renders follow 0.45 of it. Margins are half the measured values."""
    _mediapipe_or_skip()
    from data_synth.measure import paired_response, reader_bound, summarise_paired
    w = {"browInnerUp_L": 0.8, "browInnerUp_R": 0.8}
    rec = paired_response(w, 2, seed=7, size=256, spp=8, model=model)
    bound = reader_bound(2, seed=7, size=256, model=model)
    for r, b in zip(rec, bound):
        assert r["index"] == b["index"]
        assert abs(r["true_points"]["neutral"]["browInnerUp"] - b["true_points_neutral"]["browInnerUp"]) < 1e-4
    s = summarise_paired(rec, "browInnerUp")
    assert s["true_points"]["n"] == 2 and s["render"]["n"] == 2
    assert s["true_points"]["response_mean"] > 0.33
    assert s["render"]["response_mean"] > 0.15
    assert s["followed"] > 0.22
    with pytest.raises(FxlabError):
        paired_response({"browInnerUp": 0.8}, 1, model=model)


def test_summarise_paired_arithmetic():
    """Response = expressed - neutral per face; separation = its mean over the pooled sd of the
    neutral and expressed scores; followed = render response / true-point response."""
    from data_synth.measure import summarise_paired

    def pair(n, e):
        return {"neutral": {"browInnerUp": n}, "expressed": {"browInnerUp": e}}
    rec = [{"index": 0, "render": pair(0.1, 0.3), "true_points": pair(0.0, 0.6)},
           {"index": 1, "render": pair(0.3, 0.7), "true_points": pair(0.2, 0.6)},
           {"index": 2, "render": None, "true_points": pair(0.1, 0.9)}]
    s = summarise_paired(rec, "browInnerUp")
    assert s["render"]["n"] == 2 and s["true_points"]["n"] == 3
    assert abs(s["render"]["response_mean"] - 0.3) < 1e-12 and abs(s["render"]["response_sd"] - 0.1) < 1e-12
    assert abs(s["render"]["separation"] - 0.3 / np.sqrt(0.5 * (0.01 + 0.04))) < 1e-12
    assert abs(s["followed"] - 0.3 / 0.6) < 1e-12
