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
sneer_right -> jaw_right    +5.2    +1.7    +2.1    +4.5     +2.2
blink -> open_smile         +8.8    +4.5    +5.2    +3.7     +5.1
open_smile -> smirk_left    +2.8    -3.7    -3.7    +1.1     -3.6
surprise -> sadness         +13.3   +0.1    -0.1    +1.5     +0.2
==========================  ======  ======  ======  =======  ==============

("dense" = colour and lighting on the sparse geometry, as in the default path; "refined" adds
the photometric refinement, which changes the geometry; "outline": the target's landmarks bound
what is read and what changes, as :func:`~fxlab.transfer.transfer_expression` does.)

With the true parameters the transfer moves every pair towards the truth (SSIM 0.97-0.99 vs
0.88-0.95): the image formation is sound. With fitted parameters it wins on the pairs whose
target is near neutral and loses where the target already has an expression: the fits'
expression errors (1.1-3.5 mm) move pixels that should stay; better fits close the gap.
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
    print({k: np.round(v, 2).tolist() for k, v in gains.items()})
    # the true parameters: the renderer and compositor move the face towards the truth on every pair
    # (measured +2.8 to +13.3 dB, mean +7.5)
    assert min(gains["oracle"]) > 2.0 and np.mean(gains["oracle"]) > 6.0, gains["oracle"]
    # fitted, with the landmark outline (transfer_expression's default): better than the input
    # photo on typical pairs -- measured +2.2, +5.1, -3.6, +0.2 dB, median +1.2 (was: median
    # above -1 dB); the loss is the pair whose target already smiles (the fit's 1.1 mm expression
    # error moves pixels that should stay)
    assert np.median(gains["sparse+outline"]) > 0.5, gains["sparse+outline"]
    assert np.mean(gains["sparse+outline"]) >= np.mean(gains["sparse"]) - 0.1
