"""Benchmark: rasterising a face-sized mesh (~56k vertices, ~112k triangles) with both backends.

Run with ``python3 -m pytest -m slow -s tests/test_bench_raster.py``. Prints median times per
image (after warm-up), the first call in a fresh process (cold numba cache, warm cache, OpenGL
context creation), and the visibility / attribute-rendering steps. No timing asserts: the machine
is shared and noisy; compare the ratios printed in one run.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

from fxlab.render import raster_gl, rasterize, render_attributes, vertex_visibility, warmup


def face_like_mesh(n_lat=205, n_lon=276, distance=450.0):
    """A closed head-sized ellipsoid (150 x 200 x 180 mm) with a nose, brows and eye sockets.

    56,030 vertices and 112,056 triangles (counter-clockwise seen from outside), camera frame,
    facing the camera at ``distance`` mm. Returns V (N, 3) float64, F (T, 3) int64.
    """
    theta = np.linspace(0, np.pi, n_lat)[1:-1]
    phi = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(T) * np.sin(P), -np.cos(T), -np.sin(T) * np.cos(P)], -1).reshape(-1, 3)
    d = np.vstack([d, [[0, -1, 0], [0, 1, 0]]])
    X = d * [75.0, 100.0, 90.0]
    front = np.clip(-d[:, 2], 0, None)

    def bump(cx, cy, s, h):
        return h * np.exp(-((d[:, 0] - cx) ** 2 + (d[:, 1] - cy) ** 2) / (2 * s * s)) * front

    X[:, 2] -= bump(0, 0.05, 0.08, 25) + bump(-0.35, -0.3, 0.12, 6) + bump(0.35, -0.3, 0.12, 6)
    X[:, 2] += bump(-0.33, -0.15, 0.09, 10) + bump(0.33, -0.15, 0.09, 10)
    X[:, 2] += distance
    nl = n_lat - 2
    idx = np.arange(nl * n_lon).reshape(nl, n_lon)
    a, b = idx[:-1], np.roll(idx[:-1], -1, 1)
    c, e = idx[1:], np.roll(idx[1:], -1, 1)
    top, bot = nl * n_lon, nl * n_lon + 1
    F = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                        np.stack([b, c, e], -1).reshape(-1, 3),
                        np.stack([np.full(n_lon, top), idx[0], np.roll(idx[0], -1)], -1),
                        np.stack([np.full(n_lon, bot), np.roll(idx[-1], -1), idx[-1]], -1)])
    v0, v1, v2 = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    out = np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), (v0 + v1 + v2) / 3 - [0, 0, distance])
    F[out < 0] = F[out < 0][:, ::-1]
    return X, F.astype(np.int64)


def _camera(size):
    # the face fills ~80% of the image height, as in a face crop
    return dict(focal_px=2.15 * size, cx=(size - 1) / 2, cy=(size - 1) / 2, width=size,
                height=size)


def _median_ms(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), 1e3 * float(np.min(times))


_FIRST_CALL = """
import time, sys
t0 = time.perf_counter()
import numpy as np
sys.path.insert(0, {tests!r})
from test_bench_raster import face_like_mesh, _camera
from fxlab.render import rasterize
V, F = face_like_mesh()
t1 = time.perf_counter()
rasterize(V, F, backend={backend!r}, **_camera(512))
t2 = time.perf_counter()
rasterize(V, F, backend={backend!r}, **_camera(512))
t3 = time.perf_counter()
print(t2 - t1, t3 - t2, t1 - t0)
"""


def _first_call(backend, cache_dir=None):
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    code = _FIRST_CALL.format(tests=os.path.dirname(__file__), backend=backend)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    return [float(x) for x in out]


@pytest.mark.slow
def test_bench_raster():
    V, F = face_like_mesh()
    warmup()
    have_gl = raster_gl.gl_available()
    backends = ["numba"] + (["opengl"] if have_gl else [])
    print(f"\nrasteriser benchmark: {len(V)} vertices, {len(F)} triangles, "
          f"{os.cpu_count()} CPU cores"
          + (f", OpenGL: {raster_gl.gl_info()['GL_RENDERER']}" if have_gl else ", no OpenGL"))
    rows = []
    for size, repeats in ((512, 30), (2048, 10)):
        cam = _camera(size)
        ref = None
        for backend in backends:
            rasterize(V, F, backend=backend, **cam)  # first use of this size: buffers
            med, best = _median_ms(lambda: rasterize(V, F, backend=backend, **cam), repeats)
            r = rasterize(V, F, backend=backend, **cam)
            if ref is None:
                ref = r
            else:  # the backends must agree for the timing to mean anything
                common = ref.mask & r.mask
                iou = common.sum() / (ref.mask | r.mask).sum()
                same = (ref.triangle_id[common] == r.triangle_id[common]).mean()
                assert iou > 0.99 and same > 0.99, (iou, same)
            rows.append((backend, size, med, best, r.mask.mean()))
        colours = np.random.default_rng(0).uniform(size=(len(V), 3))
        t_vis, _ = _median_ms(lambda: vertex_visibility(V, F, ref), repeats)
        t_img, _ = _median_ms(lambda: render_attributes(ref, colours), repeats)
        t_pix, _ = _median_ms(lambda: ref.pixels(), repeats)
        rows.append(("  vertex_visibility", size, t_vis, None, None))
        rows.append(("  render_attributes (C=3)", size, t_img, None, None))
        rows.append(("  Raster.pixels()", size, t_pix, None, None))

    print(f"{'step':<28}{'size':>6}{'median ms':>12}{'min ms':>10}{'coverage':>10}")
    for name, size, med, best, cov in rows:
        print(f"{name:<28}{size:>5}²{med:>12.1f}" + (f"{best:>10.1f}{cov:>10.2f}" if best else ""))
    if have_gl:
        t = {(n, s): m for n, s, m, _, _ in rows}
        print("opengl / numba median time: " + ", ".join(
            f"{t[('opengl', s)] / t[('numba', s)]:.1f}x at {s}²" for s in (512, 2048)))
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")

    with tempfile.TemporaryDirectory() as cold:
        first, second, setup = _first_call("numba", cache_dir=cold)
        print(f"first call, numba, cold JIT cache : {first:.2f} s (then {1e3 * second:.1f} ms)")
        first, second, _ = _first_call("numba", cache_dir=cold)
        print(f"first call, numba, warm JIT cache : {first:.2f} s (then {1e3 * second:.1f} ms)")
    if have_gl:
        first, second, _ = _first_call("opengl")
        print(f"first call, opengl (context+shaders): {first:.2f} s (then {1e3 * second:.1f} ms)")
    print(f"(import + building the mesh: {setup:.2f} s, not counted)")
