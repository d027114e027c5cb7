"""Render-speed benchmark: seconds per face for a Mitsuba variant (``python -m data_synth.benchmark``).

Prints and returns medians over ``n`` different faces of: the Mitsuba render alone, the scene
construction, the ground-truth maps, the landmark ground truth, and the whole per-face cost. The
first face is rendered once untimed, so JIT compilation (``llvm_*``) is not counted.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

import fxlab

from .landmarks import landmark_ground_truth
from .render import DEFAULT_SPP, FaceRenderer, RenderSettings
from .sampler import SamplerSettings, face_rng, sample_face


def benchmark(variant=None, size=512, spp=None, n=3, mode="realistic", seed=0, plain=False):
    """Time ``n`` renders of ``size`` x ``size`` faces; returns a dict of medians (seconds) and the variant.

    ``plain=True`` times the untextured realistic look of earlier versions (no appearance); the
    textured look's ``scene`` time includes making its textures.
    """
    spp = DEFAULT_SPP if spp is None else spp
    model = fxlab.load_model()
    r = FaceRenderer(model, RenderSettings(mode=mode, spp=spp, variant=variant))
    st = SamplerSettings(appearance=not plain)
    r.render(sample_face(model, face_rng(seed, 10_000), size, settings=st))  # warm-up (JIT kernels, caches)
    rows, first = [], None
    for i in range(n):
        p = sample_face(model, face_rng(seed, i), size, settings=st)
        t0 = time.perf_counter()
        out = r.render(p)
        landmark_ground_truth(r, r._last_scene, p, out.vertices_cam)
        total = time.perf_counter() - t0
        rows.append(dict(out.seconds, total=total))
        if first is None:
            first = out.linear
    med = {k: float(np.median([row[k] for row in rows])) for k in rows[0]}
    return {"variant": r.variant, "size": size, "spp": spp, "mode": mode, "plain": plain, "n": n, "median_s": med,
            "first_linear": first}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m data_synth.benchmark", description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default=None)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--spp", type=int, default=None)
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--mode", default="realistic", choices=("realistic", "exact"))
    ap.add_argument("--save", default=None, help="save the first face's linear image (.npy)")
    ap.add_argument("--plain", action="store_true", help="the untextured look of earlier versions")
    a = ap.parse_args(argv)
    res = benchmark(a.variant, a.size, a.spp, a.n, a.mode, plain=a.plain)
    if a.save:
        np.save(a.save, res["first_linear"])
    res.pop("first_linear")
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
