"""The dense fit on Mitsuba renders from ``data_synth`` (exact and realistic modes).

``exact`` mode renders the fit's own image formation through Mitsuba, so the re-rendered face
must match (PSNR over the true skin mask: measured 41-46 dB on these two faces, threshold 36);
``realistic`` mode adds what the fit cannot express (self-shadowing, interreflection, specular
skin), which caps the PSNR (measured 29-32 dB, threshold 25) -- and the dense fit must still
improve the geometry over the sparse fit (measured dense/sparse 0.47-0.87; threshold 0.95).
"""
import subprocess
import sys

import numpy as np
import pytest

import fxlab
from fxlab.fitting.dense import fit_dense, residual_image
from fxlab.fitting.sparse import fit_landmarks


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    pytest.importorskip("mitsuba")
    root = tmp_path_factory.mktemp("synth")
    out = {}
    for mode, extra in (("exact", []), ("realistic", ["--spp", "8"])):
        d = root / mode
        r = subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", "2", "--seed", "0", "--size",
                            "256", "--out", str(d), "--mode", mode, "--no-progress", *extra],
                           capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            pytest.skip(f"data_synth could not render ({r.stderr.strip()[-300:]})")
        from fxlab.data.synthetic import load_dataset
        out[mode] = load_dataset(d)
    return out


def _run(model, sample):
    W = sample.image.shape[1]
    sp = fit_landmarks(model, sample.landmarks, (W, sample.image.shape[0]))
    dense = fit_dense(model, sample.image, sp)
    _, _, _, psnr, _ = residual_image(model, dense, sample.image, mask=sample.skin_mask)
    V = model.geometry(sample.alpha_id, sample.beta)
    ids = model.vertex_regions["narrow_face"]
    err = lambda a, b: float(np.sqrt(np.mean(np.sum((model.geometry(a, b)[ids] - V[ids]) ** 2, axis=1))))  # noqa: E731
    return psnr, err(sp.alpha, sp.beta), err(dense.alpha, dense.beta)


def test_mitsuba_exact_and_realistic(datasets):
    model = fxlab.load_model()
    psnrs = {}
    for mode, ds in datasets.items():
        for s in ds:
            psnr, g_sparse, g_dense = _run(model, s)
            print(f"{mode:9s} {s.id}: face PSNR {psnr:.1f} dB, geometry sparse {g_sparse:.2f} mm, dense {g_dense:.2f} mm")
            psnrs.setdefault(mode, []).append(psnr)
            assert g_dense < 0.95 * g_sparse
    assert min(psnrs["exact"]) > 36.0
    assert min(psnrs["realistic"]) > 25.0
    # what the fit cannot express costs PSNR
    assert np.mean(psnrs["realistic"]) < np.mean(psnrs["exact"]) - 3.0
