"""Slow benchmark: seconds per 512 x 512 synthetic render for each Mitsuba variant (prints figures).

Run with ``python3 -m pytest -m slow -s tests/test_synth_benchmark.py``.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _bench(variant, tmp_path, n=3):
    out = tmp_path / f"{variant}.npy"
    r = subprocess.run([sys.executable, "-m", "data_synth.benchmark", "--variant", variant, "--size", "512",
                        "--n", str(n), "--save", str(out)], cwd=REPO, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), np.load(out)


@pytest.mark.slow
def test_render_speed_per_variant(tmp_path):
    from fxlab.render.mitsuba_setup import init_mitsuba, MitsubaError
    results = {}
    for variant in ("llvm_ad_rgb", "scalar_rgb"):
        try:
            init_mitsuba(variant)
        except MitsubaError as e:
            print(f"{variant}: unavailable ({e})")
            continue
        results[variant] = _bench(variant, tmp_path)
    for v, (res, _) in results.items():
        m = res["median_s"]
        print(f"{v}: 512x512 realistic at {res['spp']} spp, median of {res['n']} faces: render {m['render']:.2f} s "
              f"(CPU {m['render_cpu']:.2f} s), scene {m['scene']:.2f} s, maps {m['maps']:.2f} s, "
              f"total per face {m['total']:.2f} s")
    if len(results) == 2:
        a, b = results["llvm_ad_rgb"], results["scalar_rgb"]
        print(f"scalar_rgb / llvm_ad_rgb render time: {b[0]['median_s']['render'] / a[0]['median_s']['render']:.1f}x")
        # both variants render the same face: equal up to Monte-Carlo noise
        mask = (a[1].sum(-1) > 0) & (b[1].sum(-1) > 0)
        diff = np.abs(a[1][mask] - b[1][mask]).mean(0)
        print("mean |llvm - scalar| per channel (linear):", np.round(diff, 4))
        assert np.all(np.abs(a[1][mask].mean(0) - b[1][mask].mean(0)) < 0.01)
    assert "llvm_ad_rgb" in results or "scalar_rgb" in results
