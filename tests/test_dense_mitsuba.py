"""The dense fit on Mitsuba renders from ``data_synth`` (exact and realistic modes).

``exact`` mode renders the fit's own image formation through Mitsuba, so the re-rendered face
must match (PSNR over the true skin mask: measured 41-46 dB on these two faces, threshold 36);
``realistic`` mode adds what the fit cannot express (self-shadowing, interreflection, specular
skin), which caps the PSNR (measured 29-32 dB, threshold 25) -- and the dense fit must improve
the geometry over the sparse fit on average, on both (face region, after a similarity alignment
that removes the scale ambiguity; see ``test_dense.py``).

Realistic renders: shape from shading reads self-shadowing as shape. Before the refinement
down-weighted self-shadowed vertices, pre-filtered the image and kept a trust region around the
sparse fit (:class:`fxlab.fitting.photometric.PhotometricSettings`), the dense fit was worse than
the sparse one on 10 of 12 realistic faces (seed 0; mean dense / sparse ratio 1.20, face_0000
4.6 -> 6.4 mm). Measured with the current defaults (and the sparse fit of 5ebe6ce), seed 0, faces
0-11: ratios 0.56-1.21, mean 0.79 (1.23 with the robustness switched off), and the mean over any
6 consecutive faces 0.75-0.83 (faces 0-5, tested here: 0.83). Held out (seed 1, 8 faces; seed 2
at 32 spp; seed 3 at 512 px; measured before 5ebe6ce): means 0.83, 0.83, 0.95 (1.02, 1.14, 1.04
before). Threshold: mean < 0.95.
Exact renders, seed 0, faces 0-7: 0.37-0.96, mean 0.69 (0.59 with the robustness off: the
self-shadow weights also drop information the exact renders would have used); faces 0-3: 0.63,
median 0.59; thresholds 0.85 and 0.8.
"""
import subprocess
import sys

import numpy as np
import pytest

import fxlab
from fxlab.data import load_dataset
from fxlab.fitting.dense import fit_dense, residual_image
from fxlab.fitting.sparse import fit_landmarks


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    pytest.importorskip("mitsuba")
    root = tmp_path_factory.mktemp("synth")
    out = {}
    for mode, extra in (("exact", []), ("realistic", ["--spp", "8"])):
        d = root / mode
        n = "4" if mode == "exact" else "6"
        r = subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", n, "--seed", "0", "--size",
                            "256", "--out", str(d), "--mode", mode, "--no-progress", *extra],
                           capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            pytest.skip(f"data_synth could not render ({r.stderr.strip()[-300:]})")
        out[mode] = load_dataset(d)
    return out


def _run(model, sample):
    W = sample.image.shape[1]
    sp = fit_landmarks(model, sample.landmarks, (W, sample.image.shape[0]))
    dense = fit_dense(model, sample.image, sp)
    _, _, _, psnr, _ = residual_image(model, dense, sample.image, mask=sample.skin_mask)
    from fxlab.metrics import geometry_error
    V = model.geometry(sample.alpha_id, sample.beta)
    def err(a, b, region):
        return geometry_error(model, model.geometry(a, b), V, region=region, align="similarity")["rmse"]
    return psnr, {r: (err(sp.alpha, sp.beta, r), err(dense.alpha, dense.beta, r)) for r in ("face", "narrow_face")}


def test_mitsuba_exact_and_realistic(datasets):
    model = fxlab.load_model()
    psnrs, ratios = {}, {}
    for mode, ds in datasets.items():
        for s in ds:
            psnr, g = _run(model, s)
            print(f"{mode:9s} {s.id}: face PSNR {psnr:.1f} dB; aligned geometry sparse / dense: "
                  + ", ".join(f"{r} {a:.2f} / {b:.2f} mm" for r, (a, b) in g.items()))
            psnrs.setdefault(mode, []).append(psnr)
            ratios.setdefault(mode, []).append(g["face"][1] / g["face"][0])
    # Over the exact set the dense fit must clearly improve the geometry. Single faces can get
    # worse (shading cannot always separate shape from albedo and light: face_0000 went
    # 4.6 -> 5.4 mm while faces 1-3 improved by 0.38-0.60x when this threshold was set).
    for mode, r in ratios.items():
        print(f"{mode}: dense / sparse aligned face error ratios", np.round(r, 2), f"mean {np.mean(r):.2f}")
    assert np.mean(ratios["exact"]) < 0.85 and np.median(ratios["exact"]) < 0.8
    # realistic: the dense fit must not be worse than the sparse fit on average (measured 0.83)
    assert np.mean(ratios["realistic"]) < 0.95
    assert min(psnrs["exact"]) > 36.0
    assert min(psnrs["realistic"]) > 25.0
    # what the fit cannot express costs PSNR
    assert np.mean(psnrs["realistic"]) < np.mean(psnrs["exact"]) - 3.0
