"""Rasteriser, visibility and sampling (fxlab.render): exactness against analytic cases and a reference.

Tolerances:
- barycentrics and depth are computed in float64 and stored in float32 (relative rounding
  2^-24 = 6e-8), so two backends that agree mathematically agree to ~1e-7; 1e-5 is the brief's
  margin.
- A 3D point rebuilt from float32 barycentrics, ``P = sum b_k V_k``, is off by at most
  ~3 * 6e-8 * max|V_k|, which moves its projection by < f * 2e-7 * |V| / z ~ 1e-4 px here:
  the 1e-3 px bound proves perspective correctness (screen-space barycentrics would be off by
  a sizeable fraction of a pixel on the tilted surfaces used).
- OpenGL snaps vertices to a sub-pixel grid (8 bits in llvmpipe, 1/256 px), so its coverage can
  differ from the exact edge test at pixels within ~1/256 px of an edge: a few per mille of the
  pixels of a mesh with many pixel-sized triangles, hence IoU > 0.99 and ids equal on > 99%.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from fxlab.camera import Camera
from fxlab.core.errors import FxlabError, InvalidInputError
from fxlab.render import (Raster, image_gradients, rasterize, rasterize_reference,
                          render_attributes, sample_bilinear, vertex_visibility, warmup)
from fxlab.render import raster_gl


# ---------------------------------------------------------------------------------------------
# meshes
# ---------------------------------------------------------------------------------------------
def uv_sphere(radius=50.0, centre=(0.0, 0.0, 300.0), n_lat=40, n_lon=60):
    """Closed UV sphere, triangles counter-clockwise seen from outside. Returns V (N,3), F (T,3)."""
    theta = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(T) * np.cos(P), np.cos(T), np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    d = np.vstack([d, [[0, 1, 0], [0, -1, 0]]])
    nl = n_lat - 1
    idx = np.arange(nl * n_lon).reshape(nl, n_lon)
    a, b = idx[:-1], np.roll(idx[:-1], -1, 1)
    c, e = idx[1:], np.roll(idx[1:], -1, 1)
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([b, e, c], -1).reshape(-1, 3),
                        np.stack([np.full(n_lon, nl * n_lon), np.roll(idx[0], -1), idx[0]], -1),
                        np.stack([np.full(n_lon, nl * n_lon + 1), idx[-1], np.roll(idx[-1], -1)],
                                 -1)])
    V = radius * d + np.asarray(centre)
    return V, _orient_outwards(V, F, np.asarray(centre))


def _orient_outwards(V, F, centre):
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    out = np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), (v0 + v1 + v2) / 3 - centre)
    F = F.copy()
    F[out < 0] = F[out < 0][:, ::-1]
    return F


def grid_plane(x0, x1, y0, y1, z_of_xy, n=2):
    """An (n x n)-cell grid over [x0, x1] x [y0, y1] with z = z_of_xy(x, y), front-facing."""
    xs, ys = np.linspace(x0, x1, n + 1), np.linspace(y0, y1, n + 1)
    X, Y = np.meshgrid(xs, ys)
    V = np.stack([X.ravel(), Y.ravel(), z_of_xy(X, Y).ravel()], -1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    # seen from the camera (x right, y down) counter-clockwise in 3D = facing -z
    F = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                        np.stack([b, c, d], -1).reshape(-1, 3)])
    return V, F


def random_soup(rng, n_tris, *, z_range=(5.0, 15.0), size=2.0):
    """Random overlapping triangles in front of a camera (half of them back-facing)."""
    centres = np.stack([rng.uniform(-4, 4, n_tris), rng.uniform(-3, 3, n_tris),
                        rng.uniform(*z_range, n_tris)], -1)
    V = (centres[:, None, :] + rng.normal(scale=size, size=(n_tris, 3, 3))).reshape(-1, 3)
    return V, np.arange(3 * n_tris).reshape(n_tris, 3)


CAM = dict(focal_px=30.0, cx=19.5, cy=14.5, width=40, height=30)


def _front_facing(V, F):
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), v0) < 0


def _on_edge_or_tie(r_a, r_b, near):
    """Pixels where two rasters may legitimately differ: the centre lies on an edge of either
    triangle (a barycentric ~0, or depth ~near on a near-plane clipping edge), or a depth tie."""
    bad = r_a.triangle_id != r_b.triangle_id
    ok = np.zeros_like(bad)
    for i, j in zip(*np.nonzero(bad)):
        for r in (r_a, r_b):
            if r.triangle_id[i, j] >= 0 and (r.bary[i, j].min() < 1e-6
                                             or abs(r.depth[i, j] - near) < 1e-6 * near):
                ok[i, j] = True
        if np.isclose(r_a.depth[i, j], r_b.depth[i, j], rtol=1e-6):
            ok[i, j] = True
    return bad, ok


# ---------------------------------------------------------------------------------------------
# numba against the reference
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("cull", [True, False])
def test_numba_matches_reference(seed, cull):
    rng = np.random.default_rng(seed)
    V, F = random_soup(rng, 40)
    if seed >= 3:
        # cross the near plane (z = 1): one vertex behind it in half the triangles (clipped to a
        # quad), two in a quarter (clipped to a triangle), some behind the camera
        V[0:60:3, 2] = rng.uniform(-5.0, 0.9, 20)
        V[1:30:3, 2] = rng.uniform(-5.0, 0.9, 10)
    ref = rasterize_reference(V, F, near=1.0, cull_backfaces=cull, **CAM)
    fast = rasterize(V, F, near=1.0, cull_backfaces=cull, **CAM)
    assert ref.mask.sum() > 200  # the test is not vacuous
    bad, explained = _on_edge_or_tie(ref, fast, 1.0)
    assert not (bad & ~explained).any()
    assert bad.sum() <= 2
    same = ~bad
    np.testing.assert_allclose(fast.bary[same], ref.bary[same], atol=1e-5)
    np.testing.assert_allclose(fast.depth[same & ref.mask], ref.depth[same & ref.mask], rtol=1e-6)
    assert np.all(np.isinf(fast.depth[~fast.mask])) and np.all(fast.bary[~fast.mask] == 0)
    if cull:
        assert _front_facing(V, F)[fast.triangle_id[fast.mask]].all()
    if seed >= 3:  # clipped triangles were drawn, and only beyond the near plane
        assert (fast.triangle_id[fast.mask] < 20).sum() > 100
        assert (fast.depth[fast.mask] >= 1.0 * (1 - 1e-6)).all()


def test_reference_backend_name_and_aliases():
    V, F = grid_plane(-1, 1, -1, 1, lambda x, y: 10 + 0 * x)
    for name in ("python", "reference"):
        assert rasterize(V, F, backend=name, **CAM).backend == "python"
    with pytest.raises(InvalidInputError, match="unknown backend"):
        rasterize(V, F, backend="vulkan", **CAM)


# ---------------------------------------------------------------------------------------------
# exactness: analytic square, perspective correctness, near plane, culling
# ---------------------------------------------------------------------------------------------
def _backends():
    return ["numba", "python", pytest.param("opengl", marks=needs_gl)]


needs_gl = pytest.mark.skipif(not raster_gl.gl_available(),
                              reason="no headless OpenGL (EGL) context could be created here")


@pytest.mark.parametrize("backend", _backends())
def test_square_plane_covers_exactly_the_predicted_pixels(backend):
    f, cx, cy, W, H, Z = 500.0, 63.5, 47.5, 128, 96, 400.0
    x0, x1, y0, y1 = -30.3, 41.7, -20.9, 25.37  # no edge through a pixel centre
    V = np.array([[x0, y0, Z], [x1, y0, Z], [x1, y1, Z], [x0, y1, Z]])
    F = np.array([[0, 3, 2], [0, 2, 1]])
    r = rasterize(V, F, focal_px=f, cx=cx, cy=cy, width=W, height=H, backend=backend)
    u0, u1, v0, v1 = f * x0 / Z + cx, f * x1 / Z + cx, f * y0 / Z + cy, f * y1 / Z + cy
    jj, ii = np.meshgrid(np.arange(W), np.arange(H))
    expected = (jj >= u0) & (jj <= u1) & (ii >= v0) & (ii <= v1)
    assert expected.sum() == (math.floor(u1) - math.ceil(u0) + 1) * (math.floor(v1) - math.ceil(v0) + 1)
    np.testing.assert_array_equal(r.mask, expected)
    np.testing.assert_allclose(r.depth[expected], Z, rtol=1e-6)
    # the diagonal from corner 0 to corner 2 splits the square: below-left is triangle 0
    side = (u1 - u0) * (ii - v0) - (v1 - v0) * (jj - u0)  # > 0: the (x0, y1) side
    clear = expected & (np.abs(side) > 1e-3 * (u1 - u0))
    np.testing.assert_array_equal(r.triangle_id[clear], np.where(side[clear] > 0, 0, 1))
    # bary reproduce the pixel's position on the plane: X = (j - cx) Z / f
    P = r.interpolate(V)
    np.testing.assert_allclose(P[expected][:, 0], (jj[expected] - cx) * Z / f, atol=1e-4)
    np.testing.assert_allclose(P[expected][:, 1], (ii[expected] - cy) * Z / f, atol=1e-4)


def _tilted_mesh():
    # strongly tilted, curved surface: depth from 250 to 520 mm across the image
    return grid_plane(-120, 120, -90, 90, lambda x, y: 380 + 1.1 * x + 0.4 * y + 0.002 * x * y,
                      n=12)


def _check_perspective(r, V, f, cx, cy, tol_px):
    # OpenGL decides coverage on vertices snapped to 1/256 px, so a covered centre can lie up to
    # that far outside the exact triangle: slightly negative barycentrics (|b| < 1/(256 h) for a
    # triangle h px high); the numba backend only has rounding.
    P = r.interpolate(V)
    m = r.mask
    H, W = m.shape
    jj, ii = np.meshgrid(np.arange(W), np.arange(H))
    with np.errstate(invalid="ignore", divide="ignore"):  # empty pixels: P = 0
        u = f * P[..., 0] / P[..., 2] + cx
        v = f * P[..., 1] / P[..., 2] + cy
    assert np.abs(u - jj)[m].max() < tol_px
    assert np.abs(v - ii)[m].max() < tol_px
    np.testing.assert_allclose(P[..., 2][m], r.depth[m], rtol=1e-6)
    np.testing.assert_allclose(r.bary[m].sum(-1), 1.0, atol=1e-6)
    assert (r.bary[m] >= (-5e-3 if r.backend == "opengl" else -1e-6)).all()
    return P


@pytest.mark.parametrize("backend", _backends())
def test_barycentrics_are_perspective_correct(backend):
    V, F = _tilted_mesh()
    f, cx, cy, W, H = 300.0, 79.5, 59.5, 160, 120
    r = rasterize(V, F, focal_px=f, cx=cx, cy=cy, width=W, height=H, backend=backend)
    assert r.mask.mean() > 0.5
    _check_perspective(r, V, f, cx, cy, tol_px=1e-3)
    # screen-space (affine) barycentrics would not reproject: measure how far they would be off
    if backend == "numba":
        rows, cols, tids, bary = r.pixels()
        w = 1.0 / V[F[tids], 2]                     # (M, 3) inverse depths
        l = bary / w / (bary / w).sum(1, keepdims=True)  # back to screen-space weights
        P_affine = np.einsum("mk,mkc->mc", l, V[F[tids]])
        u = f * P_affine[:, 0] / P_affine[:, 2] + cx
        assert np.abs(u - cols).max() > 0.01       # the correction matters on this mesh


@pytest.mark.parametrize("backend", _backends())
def test_near_plane_clips(backend):
    # a plane rising from z = -60 (behind the camera) to z = 140 across x; near = 20 mm
    near, f, cx, cy, W, H = 30.0, 60.0, 63.5, 47.5, 128, 96
    V, F = grid_plane(-100, 100, -60, 60, lambda x, y: 40 + x + 0 * y, n=3)
    r = rasterize(V, F, focal_px=f, cx=cx, cy=cy, width=W, height=H, near=near, backend=backend)
    # analytic: the ray (x', y', 1) with x' = (j - cx)/f hits z = 40 + X at t = 40 / (1 - x')
    jj, ii = np.meshgrid(np.arange(W), np.arange(H))
    xr, yr = (jj - cx) / f, (ii - cy) / f
    with np.errstate(divide="ignore"):
        t = np.where(xr < 1, 40.0 / (1 - xr), np.inf)
    X, Y = t * xr, t * yr
    inside = (t >= near) & (X >= -100) & (X <= 100) & (Y >= -60) & (Y <= 60)
    margin = ((np.abs(t - near) > 1e-6 * near) & (np.abs(np.abs(Y) - 60) > 1e-6 * 60)
              & (np.abs(np.abs(X) - 100) > 1e-6 * 100))
    assert inside.sum() > 1000 and (~inside & (t < near)).sum() > 500  # both sides present
    np.testing.assert_array_equal(r.mask[margin], inside[margin])
    np.testing.assert_allclose(r.depth[r.mask], t[r.mask], rtol=1e-5)
    assert r.depth[r.mask].min() >= near * (1 - 1e-6)
    _check_perspective(r, V, f, cx, cy, tol_px=1e-3)


@pytest.mark.parametrize("backend", ["numba", "python"])
def test_triangles_behind_camera_or_degenerate_draw_nothing(backend):
    V = np.array([[0, 0, -10.0], [1, 0, -10], [0, 1, -10],      # behind
                  [0, 0, 0.0], [1, 0, 0], [0, 1, 0],            # at the camera centre
                  [0, 0, 10.0], [1, 1, 10], [2, 2, 10],         # collinear
                  [1, 1, 10.0], [1, 1, 10], [1, 1, 10]])        # a point
    F = np.arange(12).reshape(4, 3)
    for cull in (True, False):
        r = rasterize(V, F, cull_backfaces=cull, backend=backend, **CAM)
        assert not r.mask.any()


def test_huge_and_offscreen_triangles_are_fast_and_correct():
    # one vertex just beyond the near plane projects ~1e10 px away; the box is clipped to the image
    V = np.array([[-1e7, -1e7, 1.0], [1e6, -5.0, 50.0], [-5.0, 1e6, 50.0], [3e9, 3e9, 100.0]])
    F = np.array([[0, 2, 1], [1, 2, 3]])
    t0 = time.perf_counter()
    r = rasterize(V, F, focal_px=800.0, cx=1023.5, cy=1023.5, width=2048, height=2048,
                  cull_backfaces=False)
    assert time.perf_counter() - t0 < 5.0  # generous: bounded by the image, not the triangle
    ref_pts = r.interpolate(V)[r.mask]
    assert r.mask.mean() > 0.5 and np.isfinite(ref_pts).all()
    # everything off-screen: nothing drawn, no time spent
    r2 = rasterize(V + [1e9, 0, 0], F, focal_px=800.0, cx=10, cy=10, width=20, height=20)
    assert not r2.mask.any()


@pytest.mark.parametrize("backend", _backends())
def test_backface_culling(backend):
    V = np.array([[-1.0, -1, 10], [1, -1, 10], [1, 1, 10], [-1, 1, 10]])
    F = np.array([[0, 3, 2], [0, 2, 1]])
    kw = dict(focal_px=20.0, cx=9.5, cy=9.5, width=20, height=20, backend=backend)
    front = rasterize(V, F, **kw)
    assert front.mask.sum() == 16  # u = 2 X + 9.5 in [7.5, 11.5]: 4 x 4 pixels
    back = rasterize(V, F[:, ::-1], **kw)
    assert not back.mask.any()
    both = rasterize(V, F[:, ::-1], cull_backfaces=False, **kw)
    np.testing.assert_array_equal(both.mask, front.mask)
    # a closed sphere: with culling only front faces are seen; without, the same surface
    Vs, Fs = uv_sphere()
    kw = dict(focal_px=400.0, cx=63.5, cy=63.5, width=128, height=128, backend=backend)
    a = rasterize(Vs, Fs, **kw)
    b = rasterize(Vs, Fs, cull_backfaces=False, **kw)
    assert _front_facing(Vs, Fs)[a.triangle_id[a.mask]].all()
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_allclose(a.depth[a.mask], b.depth[a.mask], rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# Raster helpers
# ---------------------------------------------------------------------------------------------
def test_pixels_interpolate_and_render_attributes():
    V, F = _tilted_mesh()
    r = rasterize(V, F, focal_px=300.0, cx=79.5, cy=59.5, width=160, height=120)
    rows, cols, tids, bary = r.pixels()
    assert len(rows) == r.mask.sum() and bary.shape == (len(rows), 3) and tids.dtype == np.int32
    P = np.einsum("mk,mkc->mc", bary.astype(np.float64), V[F[tids]])
    np.testing.assert_allclose(P, r.interpolate(V)[rows, cols], rtol=1e-12, atol=1e-9)
    colours = np.random.default_rng(0).uniform(size=(len(V), 3))
    img = render_attributes(r, colours, background=(0.25, 0.5, 0.75))
    assert img.dtype == np.float32 and img.shape == (120, 160, 3)
    np.testing.assert_allclose(img[~r.mask], np.tile([0.25, 0.5, 0.75], ((~r.mask).sum(), 1)))
    np.testing.assert_allclose(img[rows, cols],
                               np.einsum("mk,mkc->mc", bary, colours[F[tids]]), atol=1e-6)
    z = r.interpolate(V[:, 2])
    assert z.shape == (120, 160)
    np.testing.assert_allclose(z[r.mask], r.depth[r.mask], rtol=1e-6)
    with pytest.raises(InvalidInputError):
        r.interpolate(np.ones((3, 3)))


def test_input_errors():
    V, F = grid_plane(-1, 1, -1, 1, lambda x, y: 10 + 0 * x)
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        rasterize(V[:, :2], F, **CAM)
    with pytest.raises(InvalidInputError, match=r"\(T, 3\)"):
        rasterize(V, F.ravel(), **CAM)
    Vn = V.copy()
    Vn[2, 1] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        rasterize(Vn, F, **CAM)
    with pytest.raises(InvalidInputError, match="only"):
        rasterize(V, F + 100, **CAM)
    with pytest.raises(InvalidInputError, match="focal_px"):
        rasterize(V, F, **{**CAM, "focal_px": -3.0})
    with pytest.raises(InvalidInputError, match="near"):
        rasterize(V, F, near=0.0, **CAM)
    with pytest.raises(InvalidInputError, match="width"):
        rasterize(V, F, **{**CAM, "width": 0})
    with pytest.raises(InvalidInputError, match="needs cy"):
        rasterize(V, F, **{k: v for k, v in CAM.items() if k != "cy"})
    assert issubclass(InvalidInputError, FxlabError)


def test_camera_gives_the_intrinsics():
    """``camera=`` draws exactly what its five keywords draw; a keyword given as well replaces its value."""
    V, F = grid_plane(-2, 2, -1.5, 1.5, lambda x, y: 10 + 0.3 * x)
    cam = Camera(rvec=np.zeros(3), t=np.zeros(3), **CAM)
    ref = rasterize(V, F, **CAM)
    r = rasterize(V, F, camera=cam)
    assert r.mask.sum() > 50
    np.testing.assert_array_equal(r.triangle_id, ref.triangle_id)
    np.testing.assert_array_equal(r.depth, ref.depth)
    shifted = rasterize(V, F, camera=cam, cx=CAM["cx"] + 3.0)
    np.testing.assert_array_equal(shifted.triangle_id, rasterize(V, F, **{**CAM, "cx": CAM["cx"] + 3.0}).triangle_id)
    assert (shifted.triangle_id != ref.triangle_id).any()


def test_gl_missing_egl_gives_clear_error(monkeypatch):
    moderngl = pytest.importorskip("moderngl")

    def fail(*a, **k):
        raise Exception("eglGetDisplay failed")

    monkeypatch.setattr(raster_gl, "_STATE", {})
    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    V, F = grid_plane(-1, 1, -1, 1, lambda x, y: 10 + 0 * x)
    with pytest.raises(raster_gl.RenderBackendError, match="libegl1 libegl-mesa0 libgl1-mesa-dri"):
        rasterize(V, F, backend="opengl", **CAM)
    assert not raster_gl.gl_available()


# ---------------------------------------------------------------------------------------------
# visibility
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("use_normals", [False, True])
@pytest.mark.parametrize("backend", _backends())
def test_vertex_visibility_sphere(use_normals, backend):
    c = np.array([10.0, -5.0, 300.0])
    V, F = uv_sphere(centre=c, n_lat=60, n_lon=90)
    n = (V - c) / 50.0
    r = rasterize(V, F, focal_px=250.0, cx=63.5, cy=63.5, width=128, height=128, backend=backend)
    vis = vertex_visibility(V, F, r, focal_px=250.0, cx=63.5, cy=63.5,
                            normals=n if use_normals else None)
    cos_view = np.einsum("ij,ij->i", n, V / np.linalg.norm(V, axis=1, keepdims=True))
    # facing away (beyond the rim by more than one ring of triangles): never visible
    assert not vis[cos_view > 0.06].any()
    # clearly facing the camera (incidence < 70 degrees): always visible
    assert vis[cos_view < -np.cos(np.radians(70))].all()
    assert 0.3 < vis.mean() < 0.5


@pytest.mark.parametrize("backend", _backends())
def test_vertex_visibility_occlusion(backend):
    f, cx, cy, W, H = 400.0, 63.5, 63.5, 128, 128
    big_V, big_F = grid_plane(-40, 40, -40, 40, lambda x, y: 300 + 0 * x, n=8)
    # small plane 5 mm behind the big one (default tolerance there: 2.64 * 305 / 400 = 2 mm)
    small_V, small_F = grid_plane(-10, 10, -10, 10, lambda x, y: 305 + 0 * x, n=4)
    V = np.vstack([big_V, small_V])
    F = np.vstack([big_F, small_F + len(big_V)])
    r = rasterize(V, F, focal_px=f, cx=cx, cy=cy, width=W, height=H, backend=backend)
    vis = vertex_visibility(V, F, r)
    nb = len(big_V)
    assert vis[:nb].all() and not vis[nb:].any()
    # swap: the small plane in front hides the big plane's central vertices
    front_V, front_F = grid_plane(-11, 11, -11, 11, lambda x, y: 290 + 0 * x, n=4)
    V2 = np.vstack([big_V, front_V])
    F2 = np.vstack([big_F, front_F + nb])
    r2 = rasterize(V2, F2, focal_px=f, cx=cx, cy=cy, width=W, height=H, backend=backend)
    vis2 = vertex_visibility(V2, F2, r2)
    hidden = (np.abs(big_V[:, 0]) < 11 * 300 / 290) & (np.abs(big_V[:, 1]) < 11 * 300 / 290)
    assert hidden.sum() == 9
    assert vis2[nb:].all() and not vis2[:nb][hidden].any() and vis2[:nb][~hidden].all()
    # an explicit absolute tolerance larger than the gap lets the hidden plane through
    assert vertex_visibility(V, F, r, depth_tolerance=6.0)[nb:].all()


def test_vertex_visibility_outside_image_and_near():
    V, F = grid_plane(-40, 40, -40, 40, lambda x, y: 300 + 0 * x, n=8)
    f = 400.0
    r = rasterize(V, F, focal_px=f, cx=20.0, cy=63.5, width=128, height=128)
    vis = vertex_visibility(V, F, r)
    u = f * V[:, 0] / V[:, 2] + 20.0
    np.testing.assert_array_equal(vis, u >= -0.5)
    with pytest.raises(InvalidInputError, match="triangles"):
        vertex_visibility(V, F[:-1], r)
    with pytest.raises(InvalidInputError, match="depth_tolerance"):
        vertex_visibility(V, F, r, depth_tolerance=-1.0)


# ---------------------------------------------------------------------------------------------
# OpenGL against numba on a larger mesh
# ---------------------------------------------------------------------------------------------
@needs_gl
@pytest.mark.parametrize("size", [(256, 192), (640, 480)])
def test_opengl_agrees_with_numba(size):
    W, H = size
    V, F = uv_sphere(radius=90.0, centre=(5.0, -3.0, 400.0), n_lat=120, n_lon=180)
    V = V + np.random.default_rng(1).normal(scale=0.4, size=V.shape)  # bumpy, tiny triangles
    kw = dict(focal_px=1.6 * W, cx=(W - 1) / 2 + 3.3, cy=(H - 1) / 2 - 2.1, width=W, height=H)
    a = rasterize(V, F, **kw)
    b = rasterize(V, F, backend="opengl", **kw)
    common = a.mask & b.mask
    assert common.sum() / (a.mask | b.mask).sum() > 0.99
    same = common & (a.triangle_id == b.triangle_id)
    assert same.sum() / common.sum() > 0.99
    # same triangle: same point; elsewhere (folds of the bumpy surface, where snapping picks the
    # other of two nearly coincident triangles) nearly all the same depth
    np.testing.assert_allclose(b.depth[same], a.depth[same], rtol=1e-3)
    assert np.mean(np.abs(b.depth[common] / a.depth[common] - 1) < 1e-3) > 0.999
    np.testing.assert_allclose(b.bary[same], a.bary[same], atol=1e-2)
    assert np.median(np.abs(b.bary[same] - a.bary[same])) < 1e-5
    np.testing.assert_array_equal(b.triangle_id[~b.mask], -1)
    assert np.isinf(b.depth[~b.mask]).all()


# ---------------------------------------------------------------------------------------------
# sampling
# ---------------------------------------------------------------------------------------------
def test_sample_bilinear_hand_computed():
    img = np.array([[[0.0, 1.0], [10.0, 1.0], [20.0, 1.0]],
                    [[100.0, 3.0], [110.0, 3.0], [120.0, 5.0]]], dtype=np.float32)  # (2, 3, 2)
    vals, ok = sample_bilinear(img, [[0.25, 0.5], [1.5, 1.0], [2.0, 0.75]])
    # (0.25, 0.5): ch0 = 0.5 * (2.5 + 102.5) = 52.5; ch1 = 0.5 * (1 + 3) = 2
    # (1.5, 1.0): bottom row, between cols 1 and 2: ch0 115, ch1 4
    # (2.0, 0.75): last column: ch0 = 0.25 * 20 + 0.75 * 120 = 95; ch1 = 0.25 + 3.75 = 4
    np.testing.assert_allclose(vals, [[52.5, 2.0], [115.0, 4.0], [95.0, 4.0]], rtol=1e-6)
    assert ok.all() and vals.dtype == np.float32


def test_sample_bilinear_integer_points_exact_and_borders():
    rng = np.random.default_rng(3)
    img = rng.uniform(size=(7, 9, 3)).astype(np.float32)
    ii, jj = np.meshgrid(np.arange(7), np.arange(9), indexing="ij")
    pts = np.stack([jj.ravel(), ii.ravel()], -1).astype(np.float64)
    vals, ok = sample_bilinear(img, pts)
    assert ok.all()
    np.testing.assert_array_equal(vals, img.reshape(-1, 3))
    # outside the pixel-centre hull: invalid, clamped values; non-finite: invalid, zero
    out_pts = [[-0.1, 3.0], [8.01, 0.0], [4.0, 6.5], [np.nan, 1.0], [3.0, np.inf]]
    vals, ok = sample_bilinear(img, out_pts)
    assert not ok.any()
    np.testing.assert_allclose(vals[0], img[3, 0])
    np.testing.assert_allclose(vals[1], img[0, 8])
    np.testing.assert_allclose(vals[2], img[6, 4])
    assert (vals[3:] == 0).all()
    # a grey (H, W) image, a 1-pixel-wide image
    v2, ok2 = sample_bilinear(img[..., 0], [[2.5, 3.0]])
    assert v2.shape == (1,) and ok2[0]
    np.testing.assert_allclose(v2[0], 0.5 * (img[3, 2, 0] + img[3, 3, 0]), rtol=1e-6)
    v3, ok3 = sample_bilinear(img[:, :1], [[0.0, 2.5]])
    assert ok3[0]
    np.testing.assert_allclose(v3[0], 0.5 * (img[2, 0] + img[3, 0]), rtol=1e-6)
    with pytest.raises(InvalidInputError):
        sample_bilinear(img, [1.0, 2.0])


def test_sample_bilinear_matches_scipy_map_coordinates():
    # scipy's order-1 spline is exact bilinear interpolation with samples at integer indices
    from scipy.ndimage import map_coordinates
    rng = np.random.default_rng(4)
    img = rng.uniform(size=(40, 50, 3))
    pts = np.stack([rng.uniform(0, 49, 500), rng.uniform(0, 39, 500)], -1)
    vals, ok = sample_bilinear(img, pts)
    ref = np.stack([map_coordinates(img[..., c], [pts[:, 1], pts[:, 0]], order=1)
                    for c in range(3)], -1)
    assert ok.all() and vals.dtype == np.float64
    np.testing.assert_allclose(vals, ref, rtol=1e-12, atol=1e-12)


def test_image_gradients_linear_ramp():
    img = np.add.outer(3.0 * np.arange(6), -2.0 * np.arange(7))[..., None].repeat(2, -1)
    gx, gy = image_gradients(img)
    np.testing.assert_allclose(gx, -2.0)
    np.testing.assert_allclose(gy, 3.0)


def test_sampling_projected_vertices_recovers_rendered_colours():
    # render per-vertex colours, sample the image back at the visible vertices' projections
    V, F = _tilted_mesh()
    f, cx, cy = 300.0, 79.5, 59.5
    r = rasterize(V, F, focal_px=f, cx=cx, cy=cy, width=160, height=120)
    colour = np.stack([V[:, 0] / 240 + 0.5, V[:, 1] / 180 + 0.5, 0.5 + 0 * V[:, 0]], -1)
    img = render_attributes(r, colour)
    vis = vertex_visibility(V, F, r)
    uv = np.stack([f * V[:, 0] / V[:, 2] + cx, f * V[:, 1] / V[:, 2] + cy], -1)
    vals, ok = sample_bilinear(img, uv[vis])
    # only where all four neighbouring pixels show the mesh (not the background)
    cover, _ = sample_bilinear(r.mask.astype(np.float32), uv[vis])
    inner = ok & (cover == 1.0)
    assert inner.sum() > 50
    # colour varies by <= 1/240 * (z/f) * ~1.5 per pixel here: bilinear error well below 0.01
    np.testing.assert_allclose(vals[inner], colour[vis][inner], atol=0.01)


# ---------------------------------------------------------------------------------------------
# numba cache and warm-up
# ---------------------------------------------------------------------------------------------
def test_numba_cache_dir_is_set_and_writable(tmp_path):
    # the JIT's cache folder (the kernels compile with numba's JIT when the AOT library is absent)
    from fxlab.core.numba_cache import configure_numba_cache

    configure_numba_cache()
    import numba
    assert numba.config.CACHE_DIR and os.access(numba.config.CACHE_DIR, os.W_OK)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "FXLAB_CACHE")}
    env["HOME"] = str(tmp_path)
    env["FXLAB_AOT"] = "0"
    out = subprocess.run([sys.executable, "-c",
                          "import fxlab.render.raster, numba; print(numba.config.CACHE_DIR)"],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(tmp_path / ".cache" / "fxlab" / "numba")


def test_warmup_and_import_is_light():
    assert warmup() >= 0.0
    code = ("import sys, fxlab; before = set(sys.modules); import fxlab.render; "
            "new = set(sys.modules) - before; "
            "print(int(any(m.startswith('numba') for m in new)), "
            "int(any(m.startswith('moderngl') for m in new)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["0", "0"]
    assert isinstance(rasterize(*grid_plane(-1, 1, -1, 1, lambda x, y: 10 + 0 * x), **CAM),
                      Raster)


# ---------------------------------------------------------------------------------------------
# ahead-of-time kernel library
# ---------------------------------------------------------------------------------------------
_AOT_SIDE = r"""
import sys
import numpy as np
from fxlab.render import raster

d = np.load(sys.argv[1])
V, F, W = d["V"], d["F"], int(d["W"])
out = {"jit": np.array(type(raster._raster_kernel).__name__ == "CPUDispatcher")}
for name, VV in (("whole", V), ("clipped", V - [0.0, 0.0, 295.0])):  # the second crosses the near plane
    for cull in (True, False):
        r = raster.rasterize(VV, F, focal_px=700.0, cx=W / 2 - 0.3, cy=W / 2 + 0.2, width=W, height=W,
                             cull_backfaces=cull)
        k = f"{name}{int(cull)}"
        out[k + "ids"], out[k + "bary"], out[k + "depth"] = r.triangle_id, r.bary, r.depth
        out[k + "f8"], out[k + "f4"] = r.interpolate(VV, background=-1.0), r.interpolate(VV.astype(np.float32))
        for j, a in enumerate(r.pixels()):
            out[k + f"px{j}"] = a
        out[k + "vis"] = raster.vertex_visibility(VV, F, r)
        out[k + "visn"] = raster.vertex_visibility(VV, F, r, depth_tolerance=0.5, normals=VV - VV.mean(axis=0))
np.savez(sys.argv[2], **out)
"""


def test_aot_raster_kernels_equal_the_jit_ones(tmp_path):
    """The raster kernels from the ahead-of-time library and from numba's JIT (``FXLAB_AOT=0``)
    are one source compiled twice, without fast-math: bit-identical rasters, interpolations (float32
    and float64), pixel lists and visibilities, near-plane clipping and both culling modes included."""
    from fxlab.core.numba_cache import ensure_aot

    if ensure_aot() is None:
        pytest.skip("the AOT kernel library cannot be built here (numba.pycc needs a C compiler)")
    rng = np.random.default_rng(5)
    V, F = uv_sphere(n_lat=60, n_lon=90)
    V = V + rng.normal(0.0, 0.3, V.shape)  # no symmetric ties
    np.savez(tmp_path / "in.npz", V=V, F=F, W=160)
    res = {}
    for aot in ("1", "0"):
        r = subprocess.run([sys.executable, "-c", _AOT_SIDE, str(tmp_path / "in.npz"), str(tmp_path / f"{aot}.npz")],
                           capture_output=True, text=True, timeout=600, env={**os.environ, "FXLAB_AOT": aot})
        assert r.returncode == 0, r.stderr[-2000:]
        res[aot] = np.load(tmp_path / f"{aot}.npz")
    assert not res["1"]["jit"] and res["0"]["jit"]
    assert set(res["1"].files) == set(res["0"].files)
    assert res["1"]["whole1ids"].max() >= 0 and (res["1"]["clipped0ids"] >= 0).mean() > 0.3
    for k in set(res["1"].files) - {"jit"}:
        a, b = res["1"][k], res["0"][k]
        assert a.dtype == b.dtype and np.array_equal(a, b), k
