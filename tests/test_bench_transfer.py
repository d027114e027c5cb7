"""Speed of the whole transfer of two 512x512 photos, from landmarks to composited output (slow).

Run with ``python3 -m pytest -m slow -s tests/test_bench_transfer.py``. Prints the per-stage table
in the seed's format (Table 1: the seed's seconds beside fxlab's milliseconds, medians of several
runs) for the default path (sparse fit, colour and lighting solve, rendering, compositing) and
with photometric refinement, and the compositing methods on a 512^2 face in a 1024^2 photo.
Targets: < 0.5 s default, < 2 s refined. The machine is shared and noisy: the figures are
reported (with whether the target was met), and the assertion only guards the transfer's own
stages (parameter transfer, rendering, compositing) against gross regressions; the fitting
stages belong to :mod:`fxlab.fitting` and its benchmarks.

Measured (2-core CPU, quiet machine, medians): default path 0.40 s (camera 9 ms, shape +
expression 39 ms, colour 230 ms, rendering and compositing 113 ms: render 106, composite 7);
with photometric refinement 1.58 s (refinement 976 ms). Compositing a 512^2 face into a 1024^2
photo: pyramid 13 ms, alpha 8 ms, Poisson 115 ms. Under heavy load from other jobs the same
runs took 3-4x longer.
"""
import time

import numpy as np
import pytest

import fxlab
from fxlab.transfer.pipeline import STAGE_LABELS, timing_table, transfer_expression
from fxlab.transfer.synthetic import synthetic_pair

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def setup():
    from fxlab.render import warmup
    warmup()
    model = fxlab.load_model()
    p = synthetic_pair(model, 11, width=512, height=512)

    def lmk(par):
        return par.camera.project(model.landmark_geometry(par.alpha, par.beta))

    return model, p, lmk(p.source_params), lmk(p.target_params)


def _median_timings(runs):
    keys = set().union(*runs)
    return {k: float(np.median([r.get(k, 0.0) for r in runs])) for k in keys}


@pytest.mark.parametrize("refine,target_s", [(False, 0.5), (True, 2.0)])
def test_transfer_speed(setup, refine, target_s):
    model, p, ls, lt = setup
    transfer_expression(p.source, p.target, model=model, landmarks_source=ls, landmarks_target=lt,
                        refine=refine)  # warm caches
    runs = []
    for _ in range(5 if not refine else 3):
        r = transfer_expression(p.source, p.target, model=model, landmarks_source=ls, landmarks_target=lt,
                                refine=refine)
        runs.append(r.timings_ms)
    T = _median_timings(runs)
    print(f"\n=== transfer of two 512x512 photos, {'with' if refine else 'without'} photometric refinement "
          f"(median of {len(runs)}; landmarks given) ===")
    print(timing_table(T))
    print("details (ms):", {k: round(v, 1) for k, v in sorted(T.items()) if k not in STAGE_LABELS})
    met = "met" if T["total"] < target_s * 1e3 else "NOT met"
    print(f"target: < {target_s} s; measured {T['total'] / 1e3:.3f} s ({met}); "
          f"transfer stages alone {T['render_composite']:.0f} ms")
    assert T["render_composite"] < 1000.0


def test_composite_speed():
    import cv2
    from fxlab.transfer.composite import composite
    rng = np.random.default_rng(0)
    photo = cv2.GaussianBlur(rng.uniform(0, 1, (1024, 1024, 3)).astype(np.float32), (0, 0), 3)
    yy, xx = np.mgrid[:1024, :1024]
    mask = (yy - 500) ** 2 + (xx - 520) ** 2 < 256 ** 2
    face = photo.copy()
    face[mask] = np.clip(photo[mask] * 0.8 + 0.1, 0, 1)
    print("\n=== compositing a 512^2 face into a 1024^2 photo (median of 7, ms) ===")
    res = {}
    for method in ("pyramid", "alpha", "poisson"):
        ts = []
        for _ in range(7):
            t = time.perf_counter()
            out, dil = composite(photo, face, mask, method=method)
            ts.append((time.perf_counter() - t) * 1e3)
        res[method] = float(np.median(ts))
        assert np.array_equal(out[~dil], photo[~dil])
        print(f"{method:8s} {res[method]:7.1f} ms")
    assert res["pyramid"] < 100
