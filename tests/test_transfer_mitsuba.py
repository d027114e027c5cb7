"""Transfer on data_synth's Mitsuba pairs (an independent renderer), with ground truth (slow).

``python -m data_synth generate --pairs`` renders faces 2k (source) and 2k+1 (target) and the
target wearing the source's expression (same render seed). Run with
``python3 -m pytest -m slow -s tests/test_transfer_mitsuba.py``; prints one line per pair and fit.

The images are path traced (64 spp here): to compare structure rather than Monte Carlo noise,
PSNR and SSIM are taken on images blurred with a 1 px Gaussian, PSNR over the region where the
truth differs from the target (> 0.03 after blurring, dilated 2 px), SSIM over the face mask.

Measured (seed 3, 320 px, 4 pairs, 64 spp), output vs unchanged target, PSNR over the changed
region (gain in dB):

==========================  ======  ======  ======  =======  ==============
pair                        oracle  sparse  dense   refined  sparse+outline
==========================  ======  ======  ======  =======  ==============
sneer_right -> jaw_right    +6.7    +2.3    +2.7    +5.9     +2.3
blink -> open_smile         +7.7    +5.1    +6.6    +3.3     +4.2
open_smile -> smirk_left    +4.1    -0.4    -0.2    +0.7     -0.3
surprise -> sadness         +11.5   +4.9    +5.0    +6.4     +5.1
==========================  ======  ======  ======  =======  ==============

("dense" = colour and lighting on the sparse geometry, as in the default path; "refined" adds
the photometric refinement, which changes the geometry; "outline": the target's landmarks bound
what is read and what changes, as :func:`~fxlab.transfer.transfer_expression` does.)

The mouth region alone (:func:`_mouth_region`), mean PSNR of the 4 pairs against the truth: true
parameters 24.30 dB (the code before issue 13: 23.54; per pair 23.77 / 28.88 / 18.95 / 25.59),
dense fits with the outline 21.14 dB (before: 20.08); before the warp's discontinuities were
anti-aliased (:func:`fxlab.transfer.warp.antialias_discontinuities`) 24.21 and 21.01 dB. In data_synth's earlier look the same pairs
gave 24.68 vs 24.62 and 17.63 vs 17.45, seed 4 gives 34.64 vs 35.18 and 25.51 vs 25.52: on
average +0.07 and +0.37 dB over the code before issue 13, so the mouth is better here, not on
every data set. The mouth terms: the source's interior takes the
target's light through the two fits' shadings; a closed target mouth's lip line is read as lip;
sub-pixel mouth slivers show the lips.

With the true parameters the transfer moves every pair towards the truth (SSIM 0.97-0.99 vs
0.88-0.95): the image formation is sound. With fitted parameters it wins on the pairs whose
target is near neutral and loses where the target already has an expression: the fits'
expression errors (0.8-2.6 mm) move pixels that should stay; better fits close the gap.
"""
import subprocess
import sys

import cv2
import numpy as np
import pytest

import fxlab
from fxlab.transfer.params import FaceParams
from fxlab.transfer.pipeline import fit_photo, transfer_fits
from fxlab.metrics import psnr, ssim
from fxlab.transfer.quality import vertex_error

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from fxlab.data import load_dataset
    out = tmp_path_factory.mktemp("mitsuba_pairs")
    r = subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", "8", "--seed", "3", "--size", "320",
                        "--spp", "64", "--pairs", "--no-progress", "--out", str(out)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    return load_dataset(out)


def _blur(x):
    return cv2.GaussianBlur(np.asarray(x, np.float32), (0, 0), 1.0)


def _truth_params(s):
    return FaceParams(s.camera, s.alpha_id, s.beta, s.gamma, s.lighting)


def _mouth_region(*landmarks, shape):
    """The mouth: the convex hulls of the outer lip (landmarks 48-59) of each face, united, dilated 2 px
    (the blur's reach)."""
    m = np.zeros(shape, np.uint8)
    for L in landmarks:
        cv2.fillConvexPoly(m, cv2.convexHull(np.round(np.asarray(L)[48:60]).astype(np.int32)), 1)
    return cv2.dilate(m, np.ones((5, 5), np.uint8)) > 0


#: Mouth-region PSNR (dB, mean of the 4 pairs; :func:`_mouth_region` of the target's and the truth's
#: landmarks, images blurred as here) of the code before issue 13 (transfer/render.py at commit
#: 8248057, ``mouth_fill="source"``) on this data set as data_synth renders it now (its look's
#: version 2: vermilion colour, ground light), with the true parameters and with the dense fits and
#: the landmark outline (the default path); per pair 25.25 / 27.48 / 21.05 / 20.37 and
#: 19.96 / 24.74 / 16.78 / 18.82. Re-measure it when data_synth's look changes: the same pairs in
#: the look of version 1 gave 24.62 and 17.45 (the current code 24.68 and 17.63), and seed 4 gives
#: 35.18 and 25.52 (current 34.64 and 25.51): the mouth is better on average (+0.07 and +0.37 dB
#: over the three), not on every data set.
MOUTH_PSNR_BEFORE = {"oracle": 23.54, "dense+outline": 20.08}
#: Spread (dB, standard deviation) of the current code's mean over repeated runs: its only random
#: part is the interior's grain (``render_transfer(seed=...)``), 0.02 dB over seeds; the data set
#: renders the same on a repeat. The improvement asserted is 3 of them.
MOUTH_PSNR_SD = 0.02


def test_mitsuba_pairs(dataset):
    model = fxlab.load_model()
    gains = {"oracle": [], "sparse": [], "dense": [], "refined": [], "sparse+outline": [], "dense+outline": []}
    mouth, mouth_in = {"oracle": [], "dense+outline": []}, []
    for pr in dataset.pairs:
        S, T, G = pr.source, pr.target, pr.transfer
        Tb, Gb = _blur(T.image), _blur(G.image)
        ch = cv2.dilate((np.abs(Gb - Tb).max(-1) > 0.03).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        mo = _mouth_region(T.landmarks, G.landmarks, shape=ch.shape)
        mouth_in.append(psnr(Tb, Gb, mo))
        for kind in gains:
            if kind == "oracle":                ft, fs = _truth_params(T), _truth_params(S)
            else:
                dense, refine = kind.startswith("dense") or kind == "refined", kind == "refined"
                fs, _, _ = fit_photo(model, S.image, S.landmarks, dense=dense, refine=refine)
                ft, _, _ = fit_photo(model, T.image, T.landmarks, dense=dense, refine=refine)
            outline = T.landmarks if kind.endswith("outline") else None
            out, rend, dil, par, _ = transfer_fits(model, T.image, ft, fs, mouth_fill="source", source_image=S.image,
                                                   outline=outline)
            assert np.array_equal(out[~dil], T.image[~dil])
            ob = _blur(out)
            p_out, p_in = psnr(ob, Gb, ch), psnr(Tb, Gb, ch)
            s_out, s_in = ssim(ob, Gb, G.face_mask), ssim(Tb, Gb, G.face_mask)
            e = vertex_error(model.expression_displacement(par.beta), model.expression_displacement(G.beta),
                             model.region_vertices("face"))["mean_mm"]
            gains[kind].append(p_out - p_in)
            m_out = psnr(ob, Gb, mo)
            if kind in mouth:
                mouth[kind].append(m_out)
            print(f"pair {pr.index} {S.entry.get('expression')} -> {T.entry.get('expression')} {kind:6s}: "
                  f"PSNR {p_out:.2f} vs {p_in:.2f} dB, mouth {m_out:.2f} vs {mouth_in[-1]:.2f} dB, "
                  f"SSIM {s_out:.3f} vs {s_in:.3f}, expression {e:.2f} mm")
    print({k: np.round(v, 2).tolist() for k, v in gains.items()})
    print("mouth PSNR", {k: np.round(v, 2).tolist() for k, v in mouth.items()}, "before", MOUTH_PSNR_BEFORE)
    # the true parameters: the renderer and compositor move the face towards the truth on every pair
    # (measured +4.1 to +11.5 dB, mean +7.5)
    assert min(gains["oracle"]) > 2.0 and np.mean(gains["oracle"]) > 6.0, gains["oracle"]
    # fitted, with the landmark outline (transfer_expression's default): better than the input
    # photo on typical pairs -- measured +2.4, +4.2, -0.3, +5.2 dB, median +3.3; the loss is the
    # pair whose target already smiles (the fit's 1.3 mm expression error moves pixels that should
    # stay). The outline does not help here (mean 2.89 vs 2.99 dB without): on these renders the
    # fitted mesh's edge is the face's; it is there for photos, where it keeps hair and background
    # out of the face
    assert np.median(gains["sparse+outline"]) > 0.5, gains["sparse+outline"]
    # the mouth alone, against the unchanged target: with the true parameters better on every pair
    # (measured +8.1 / +14.2 / +2.6 / +12.0 dB), with the default fits on the median pair (+4.0 /
    # +10.1 / -0.2 / +10.0: the smiling target's fit error again)
    for kind, v in mouth.items():
        print(kind, "mouth gain", np.round(np.subtract(v, mouth_in), 2).tolist())
    assert min(np.subtract(mouth["oracle"], mouth_in)) > 1.0 and np.mean(np.subtract(mouth["oracle"], mouth_in)) > 5.0
    assert np.median(np.subtract(mouth["dense+outline"], mouth_in)) > 0.0
    # and better than the code before issue 13 by more than the spread of repeated runs (measured
    # 24.21 and 21.01 dB: +0.67 and +0.93)
    for kind, v in mouth.items():
        assert np.mean(v) >= MOUTH_PSNR_BEFORE[kind] + 3 * MOUTH_PSNR_SD, (kind, v)
