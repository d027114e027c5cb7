"""Transfer on data_synth's Mitsuba pairs (an independent renderer), with ground truth (slow).

``python -m data_synth generate --pairs`` renders faces 2k (source) and 2k+1 (target) and the
target wearing the source's expression (same render seed). Run with
``python3 -m pytest -m slow -s tests/test_transfer_mitsuba.py``; prints one line per pair and fit.

The images are path traced (64 spp here): to compare structure rather than Monte Carlo noise,
PSNR and SSIM are taken on images blurred with a 1 px Gaussian, PSNR over the region where the
truth differs from the target (> 0.03 after blurring, dilated 2 px), SSIM over the face mask.

Measured (seed 3, 320 px, 4 pairs), output vs unchanged target:

====================  ===============  ===============  ===============  ===============
pair                  oracle fits      sparse fits      dense fits       refined fits
====================  ===============  ===============  ===============  ===============
sneer_r -> jaw_r      30.9 vs 21.6 dB  24.2 vs 21.6 dB  24.5 vs 21.6 dB  24.5 vs 21.6 dB
blink -> open_smile   30.8 vs 20.4 dB  25.4 vs 20.4 dB  25.5 vs 20.4 dB  25.5 vs 20.4 dB
open_smile -> smirk   24.8 vs 20.2 dB  18.2 vs 20.2 dB  17.8 vs 20.2 dB  19.3 vs 20.2 dB
surprise -> sadness   26.1 vs 17.0 dB  17.2 vs 17.0 dB  16.9 vs 17.0 dB  21.8 vs 17.0 dB
====================  ===============  ===============  ===============  ===============

("dense" = colour and lighting on the sparse geometry, as in the default path; "refined" adds
the photometric refinement, which changes the geometry.)

With the true parameters the transfer is 5-10 dB closer to the truth than the input photo (SSIM
0.98-0.99 vs 0.93-0.96): the renderer and compositor are sound. With fitted parameters (sparse
fit to detector-like landmarks: 1.5-4.4 mm mean error of the expression displacement), it wins
on two pairs and loses on the two whose *target* already has an expression: the fits' expression
errors move pixels that should stay; the photometric refinement recovers most of it (+4.8 dB
on surprise -> sadness). Bounding the change by the target's landmark outline
(``outline=``, the default of :func:`~fxlab.transfer.transfer_expression`) gains 0.1-2.3 dB on
each pair with sparse fits (24.5, 27.6, 18.2, 17.6 dB: +0.2, +2.3, +0.1, +0.4 dB). Better fits (landmarks, photometric
refinement) are what closes the rest of the gap.
(No outline in the first four columns.)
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


def test_mitsuba_pairs(dataset):
    model = fxlab.load_model()
    gains = {"oracle": [], "sparse": [], "dense": [], "refined": [], "sparse+outline": []}
    for pr in dataset.pairs:
        S, T, G = pr.source, pr.target, pr.transfer
        Tb, Gb = _blur(T.image), _blur(G.image)
        ch = cv2.dilate((np.abs(Gb - Tb).max(-1) > 0.03).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        for kind in gains:
            if kind == "oracle":
                ft, fs = _truth_params(T), _truth_params(S)
            else:
                dense, refine = kind in ("dense", "refined"), kind == "refined"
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
            print(f"pair {pr.index} {S.entry.get('expression')} -> {T.entry.get('expression')} {kind:6s}: "
                  f"PSNR {p_out:.2f} vs {p_in:.2f} dB, SSIM {s_out:.3f} vs {s_in:.3f}, expression {e:.2f} mm")
            if kind == "oracle":
                assert p_out > p_in + 3.0 and s_out > s_in
    print({k: np.round(v, 2).tolist() for k, v in gains.items()})
    assert np.median(gains["sparse"]) > -1.0  # fitted: no worse than the input photo on typical pairs
    # the landmark outline (transfer_expression's default) keeps fitted meshes from dragging background
    assert np.mean(gains["sparse+outline"]) > np.mean(gains["sparse"])
