"""Benchmark: the dense fit's stages at 512 x 512 (printed table; no timing asserts).

Run with ``python3 -m pytest -m slow -s tests/test_bench_dense.py``. Medians over a few
synthetic exact-formation photos (different poses, expressions, albedo, light), after warm-up
(numba kernels compiled, model loaded). Targets from issue 5: colour + lighting solve < 50 ms,
photometric refinement a few hundred ms at most (the seed took 132 s for the colour alone).

The machine is shared: BLAS threads fighting other processes can make small dense solves 10-40x
slower; run with ``OPENBLAS_NUM_THREADS=1`` (the figures printed say which setting was used).
Accuracy figures for the same photos (sparse vs dense vs the seed's variant) are printed too.
"""
import os
import time

import numpy as np
import pytest

import fxlab
from fxlab.fitting import colour as C
from fxlab.data.synthetic import synthetic_photo
from fxlab.fitting.dense import fit_dense
from fxlab.fitting.sparse import fit_landmarks


def _errors(model, ph, alpha, beta):
    """(geometry, similarity-aligned geometry, expression displacement) RMS errors, face region, mm."""
    from fxlab.metrics import expression_displacement_error, geometry_error
    V = model.geometry(alpha, beta)
    return (geometry_error(model, V, ph.vertices, region="face")["rmse"],
            geometry_error(model, V, ph.vertices, region="face", align="similarity")["rmse"],
            expression_displacement_error(model, beta, ph.face.beta, region="face")["rmse"])


@pytest.mark.slow
def test_bench_dense_stages():
    from fxlab.render import warmup
    model = fxlab.load_model()
    warmup()
    seeds = [0, 1, 2, 3, 4]
    size = int(os.environ.get("FXLAB_BENCH_SIZE", "512"))
    rows = {k: [] for k in ("sparse", "visibility", "colour solve (total)", "colour: GN solve only",
                            "seed variant colour", "refine (full normals)", "refine (fixed normals)",
                            "polish", "residual image")}
    acc = []
    ph0 = synthetic_photo(model, 99, size=size, noise_px=1.0)
    fit_dense(model, ph0.image, ph0.face.noisy)  # warm-up
    for seed in seeds:
        ph = synthetic_photo(model, seed, size=size, noise_px=1.0 * size / 256)
        t = time.perf_counter()
        sp = fit_landmarks(model, ph.face.noisy, (size, size))
        rows["sparse"].append(1e3 * (time.perf_counter() - t))
        V = sp.geometry(model)
        t = time.perf_counter()
        C.visibility(model, V, sp.camera)
        rows["visibility"].append(1e3 * (time.perf_counter() - t))
        cf = C.solve_colour(model, ph.image, V, sp.camera)
        rows["colour solve (total)"].append(cf.timings_ms["total"])
        rows["colour: GN solve only"].append(cf.timings_ms["solve"])
        t = time.perf_counter()
        seed_fit = fit_dense(model, ph.image, sp, colour="seed", residual=False)
        rows["seed variant colour"].append(seed_fit.timings_ms["colour"])
        dense = fit_dense(model, ph.image, sp)
        rows["refine (full normals)"].append(dense.timings_ms["refine"])
        rows["polish"].append(dense.timings_ms["polish"])
        rows["residual image"].append(dense.timings_ms["residual"])
        fixed = fit_dense(model, ph.image, sp, normals="fixed", residual=False)
        rows["refine (fixed normals)"].append(fixed.timings_ms["refine"])
        es_, ed_, ef_ = (_errors(model, ph, f.alpha, f.beta) for f in (sp, dense, fixed))
        seed_psnr = fit_dense(model, ph.image, sp, colour="seed").psnr_db
        acc.append((seed, es_[0], ed_[0], ef_[0], es_[1], ed_[1], ef_[1], es_[2], ed_[2], ef_[2], seed_psnr,
                    dense.psnr_db))
    print(f"\n\ndense fit stages at {size}x{size}, medians over {len(seeds)} photos "
          f"(OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, {os.cpu_count()} CPUs)")
    print(f"{'stage':28s} {'median ms':>10s} {'min':>8s} {'max':>8s}")
    for k, v in rows.items():
        print(f"{k:28s} {np.median(v):10.1f} {np.min(v):8.1f} {np.max(v):8.1f}")
    print("targets: colour + lighting < 50 ms; refinement a few hundred ms; seed: 132 000 ms for colour")
    print("\naccuracy (landmark noise 1 px per 256 px), RMS over the face region (fxlab.metrics), mm; "
          "sparse / dense / dense with fixed normals; PSNR of the seed variant and of the dense fit")
    print(f"{'seed':>4s} {'geometry':>20s} {'aligned geometry':>20s} {'expression':>20s} {'PSNR seed':>9s} {'dense':>6s}")
    for r in acc:
        print(f"{r[0]:4d} " + " ".join(f"{r[i]:6.2f}/{r[i + 1]:5.2f}/{r[i + 2]:5.2f}" for i in (1, 4, 7))
              + f" {r[10]:9.1f} {r[11]:6.1f}")
    a = np.array(acc)
    print(f"mean ratio dense/sparse: geometry {np.mean(a[:, 2] / a[:, 1]):.2f}, aligned {np.mean(a[:, 5] / a[:, 4]):.2f}, "
          f"expression {np.mean(a[:, 8] / a[:, 7]):.2f}")
    assert np.all(np.isfinite(a))
    # accuracy must not get worse (deterministic: fixed seeds). Measured on these 5 faces at 512 px:
    # mean ratios dense / sparse 0.46 (geometry), 0.48 (aligned), 0.40 (expression), the dense fit
    # better than the sparse start on every face and every measure; dense PSNR 33-52 dB (mean 44.8)
    # against the seed variant's 31-48 (mean 39.3)
    assert np.all(a[:, 2] < a[:, 1]) and np.all(a[:, 5] < a[:, 4]) and np.all(a[:, 8] < a[:, 7])
    assert np.mean(a[:, 2] / a[:, 1]) < 0.55
    assert np.mean(a[:, 5] / a[:, 4]) < 0.6
    assert np.mean(a[:, 8] / a[:, 7]) < 0.5
    assert np.mean(a[:, 11]) > np.mean(a[:, 10]) + 3.0
    assert np.median(a[:, 11]) > 40.0
