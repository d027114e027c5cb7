"""data_synth rendering: SH envmap baking, Mitsuba's camera vs fxlab.camera, exact mode vs analytic shading."""
import numpy as np
import pytest

from fxlab.camera import Camera
from fxlab.render.mitsuba_setup import MitsubaError, init_mitsuba
from fxlab.render.sh import radiance, random_lighting, shade

from data_synth.lighting import envmap_emitter
from data_synth.render import FaceRenderer, RenderSettings
from data_synth.sampler import face_rng, sample_face

VARIANT = init_mitsuba()
import mitsuba as mi  # noqa: E402  (after init_mitsuba, which sets DRJIT_LIBLLVM_PATH)


def _mesh(name, V, F, props):
    m = mi.Mesh(name, vertex_count=len(V), face_count=len(F), has_vertex_normals=False,
                has_vertex_texcoords=False, props=props)
    p = mi.traverse(m)
    p["vertex_positions"] = np.ascontiguousarray(V, np.float32).ravel()
    p["faces"] = np.ascontiguousarray(F, np.uint32).ravel()
    p.update()
    return m


def _sensor(cam, spp):
    return FaceRenderer._sensor(type("R", (), {"mi": mi, "settings": RenderSettings(spp=spp)})(), cam)


def test_variant_reported():
    assert VARIANT in mi.variants() and mi.variant() == VARIANT
    assert init_mitsuba() == VARIANT
    with pytest.raises(MitsubaError, match="not available"):
        init_mitsuba("no_such_variant")


def test_envmap_texels_match_sh_radiance():
    """Mitsuba's own envmap lookup at random directions equals fxlab's SH radiance."""
    L = random_lighting(np.random.default_rng(3))
    em = mi.load_dict(envmap_emitter(L))
    d = np.random.default_rng(0).normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if VARIANT.startswith("scalar"):
        got = []
        for di in d:
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*(-di))
            got.append(np.array(em.eval(si)))
        got = np.array(got)
    else:
        import drjit as dr
        si = dr.zeros(mi.SurfaceInteraction3f, len(d))
        si.wi = mi.Vector3f(*[mi.Float(-d[:, c]) for c in range(3)])
        got = np.array(em.eval(si))
        if got.shape == (3, len(d)):
            got = got.T
    ref = radiance(L, d)
    # bilinear interpolation of a quadratic on 128 x 65 texels: error << 1 %
    assert np.max(np.abs(got - ref)) < 3e-3 * np.max(ref)


def test_white_sphere_matches_sh_shade():
    """A white Lambertian sphere lit by the baked envmap shows sh.shade(n) (camera-frame normals)."""
    rng = np.random.default_rng(7)
    L = random_lighting(rng)
    W = H = 40
    cam = Camera.from_fov(30.0, W, H, t=(0, 0, 0))
    centre, radius = np.array([6.0, -4.0, 300.0]), 70.0
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 2, "hide_emitters": True},
        "sensor": _sensor(cam, 256), "sky": envmap_emitter(L),
        "ball": {"type": "sphere", "center": centre.tolist(), "radius": radius,
                 "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}}})
    img = np.array(mi.render(scene, seed=1), dtype=np.float64)
    # analytic: ray through each pixel centre, sphere hit, normal
    ys, xs = np.mgrid[0:H, 0:W]
    d = np.stack([(xs - cam.cx) / cam.focal_px, (ys - cam.cy) / cam.focal_px, np.ones_like(xs, float)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ centre
    disc = b ** 2 - (centre @ centre - radius ** 2)
    t = b - np.sqrt(np.maximum(disc, 0))
    n = (d * t[..., None] - centre) / radius
    # interior pixels: the whole pixel square lies on the sphere (a margin of 1.5 px from the rim)
    rim = np.sqrt(np.maximum(disc, 0)) / radius  # ~ sin of the angle to the silhouette
    inner = (disc > 0) & (rim > 0.35)
    ref = shade(n[inner], L)
    got = img[..., :3][inner]
    rel = (got - ref) / ref
    assert inner.sum() > 300
    print("sphere vs sh.shade: mean signed rel", rel.mean(), "median |rel|", np.median(np.abs(rel)))
    # unbiased: the mean signed error is Monte-Carlo noise only (measured -0.07 % at 256 spp)
    assert abs(rel.mean()) < 0.005
    # per pixel at 256 spp the noise is ~1.5 % (median), halving at 1024 spp; a mirrored or rotated
    # envmap gives errors of tens of percent
    assert np.median(np.abs(rel)) < 0.03
    # the error does not depend on where on the sphere we look (a wrong axis would)
    for c in range(3):
        side = n[inner][:, c] > np.median(n[inner][:, c])
        assert abs(rel[side].mean() - rel[~side].mean()) < 0.01
    assert np.all(img[..., 3][inner] > 0.999)


def _marker_quads(points_cam, half_px, focal):
    """Camera-facing squares (2 triangles each) of half-size ``half_px`` pixels around points."""
    V, F = [], []
    for k, p in enumerate(points_cam):
        s = half_px * p[2] / focal
        # counter-clockwise seen from the camera (normal towards -z)
        V += [p + [-s, -s, 0], p + [s, -s, 0], p + [s, s, 0], p + [-s, s, 0]]
        F += [[4 * k, 4 * k + 2, 4 * k + 1], [4 * k, 4 * k + 3, 4 * k + 2]]
    return np.array(V), np.array(F)


@pytest.mark.parametrize("yaw,pitch,roll,fov,size", [(0, 0, 0, 20, 96), (35, -10, 5, 38, 80),
                                                     (-42, 12, -8, 16, 112), (20, 5, 10, 60, 64)])
def test_camera_matches_mitsuba(model, yaw, pitch, roll, fov, size):
    """Tiny emissive markers at projected face vertices land where fxlab.camera projects them."""
    from data_synth.sampler import place_camera
    cam = place_camera(model, None, None, yaw, pitch, roll, fov, size, size + 8, 0.5,
                       centre=(0.03, -0.02), principal_offset=(1.7, -2.3))
    cand = np.random.default_rng(0).choice(model.region_vertices("face"), 400, replace=False)
    P_all = cam.to_camera(model.mean[cand].astype(np.float64))
    uv_all = cam.project_camera(P_all)
    keep = []  # markers at least 8 px apart and 4 px inside the image, so windows never overlap
    for k, q in enumerate(uv_all):
        if (4 <= q[0] <= cam.width - 5 and 4 <= q[1] <= cam.height - 5
                and all(np.hypot(*(q - uv_all[j])) >= 8 for j in keep)):
            keep.append(k)
    P, uv = P_all[keep], uv_all[keep]
    assert len(keep) >= 12
    V, F = _marker_quads(P, 0.9, cam.focal_px)
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}})
    props["emitter"] = mi.load_dict({"type": "area", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}})
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 1},
                          "sensor": _sensor(cam, 64), "markers": _mesh("markers", V, F, props)})
    a = np.array(mi.render(scene, seed=0), dtype=np.float64)[..., 0]
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    err = []
    for u, v in uv:
        win = (np.abs(xs - u) <= 3) & (np.abs(ys - v) <= 3)
        w = a * win
        assert w.sum() > 0.5 * 1.8 ** 2, "marker not found near its projection"
        err.append(np.hypot((w * xs).sum() / w.sum() - u, (w * ys).sum() / w.sum() - v))
    err = np.array(err)
    print(f"camera vs Mitsuba ({yaw},{pitch},{roll}, fov {fov}): mean {err.mean():.3f} px, max {err.max():.3f} px")
    # a half-pixel convention slip gives 0.71 px, a principal-point sign error 2 x 2.9 px
    assert err.mean() < 0.1 and err.max() < 0.25


@pytest.fixture(scope="module")
def exact_render(model):
    r = FaceRenderer(model, RenderSettings(mode="exact", spp=32))
    p = sample_face(model, face_rng(11, 0), 72)
    return r, p, r.render(p)


def test_pixel_maps_match_sensor_coverage(exact_render):
    """Pixel-centre rays (fxlab camera) and Mitsuba's sensor see the same silhouette."""
    r, p, out = exact_render
    hit = out.triangle_id >= 0
    cov = out.alpha > 0.5
    inter, union = (hit & cov).sum(), (hit | cov).sum()
    assert hit.sum() > 500
    # only silhouette pixels may differ (coverage ~ 0.5 there)
    assert inter / union > 0.97
    assert np.all(np.abs(out.alpha[hit != cov] - 0.5) < 0.5)
    assert np.all(out.depth[hit] > 0) and np.all(out.depth[~hit] == 0)


def _barycentric_hits(V, tri, d):
    """Ray (origin 0, directions d (P, 3)) / triangle (P, 3, 3) hit points' barycentrics (P, 3)."""
    A, B, C = V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]]
    e1, e2 = B - A, C - A
    pv = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    tv = -A
    u = np.einsum("ij,ij->i", tv, pv) / det
    qv = np.cross(tv, e1)
    v = np.einsum("ij,ij->i", d, qv) / det
    return np.stack([1 - u - v, u, v], 1)


def test_exact_mode_matches_analytic_shading(model, exact_render):
    """Exact mode = albedo * sh shade(vertex normals), Gouraud-interpolated, at pixel centres."""
    r, p, out = exact_render
    cam = p.camera
    V = out.vertices_cam
    N = cam.normals_to_camera(model.vertex_normals(model.geometry(p.alpha, p.beta)))
    albedo = model.albedo_mean + (model.albedo_basis @ p.gamma.astype(np.float32)).reshape(-1, 3)
    colour = np.clip(albedo * shade(N, p.lighting), 0, None)
    tid = out.triangle_id
    # interior pixels: the 3x3 neighbourhood is covered and on the same region (no edges)
    reg = np.where(tid >= 0, r.region_of_triangle[np.maximum(tid, 0)], -1)
    ok = np.ones_like(tid, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            ok &= np.roll(np.roll(reg, dy, 0), dx, 1) == reg
    ok &= reg >= 0
    ys, xs = np.nonzero(ok)
    d = np.stack([(xs - cam.cx) / cam.focal_px, (ys - cam.cy) / cam.focal_px, np.ones(len(xs))], 1)
    tri = model.triangles[tid[ys, xs]]
    bary = _barycentric_hits(V, tri, d)
    assert np.all(bary > -1e-3)  # the ray-cast triangle really contains the pixel centre
    ref = np.einsum("pk,pkc->pc", bary, colour[tri])
    got = out.linear[ys, xs]
    diff = np.abs(got - ref)
    print(f"exact mode vs analytic: {len(xs)} px, median {np.median(diff):.4f}, p95 {np.percentile(diff, 95):.4f}")
    assert len(xs) > 800
    # box-filtered pixel mean vs centre value of a smooth function: differences ~ 1e-3
    assert np.median(diff) < 0.004
    assert np.percentile(diff, 95) < 0.02
    # and the realistic renderer would not pass: shading is not what exact mode draws
    assert np.mean(np.abs(model.albedo(p.gamma)[tri].mean(1) - ref)) > 0.02


def test_iris_shows_in_realistic_mode_only(model):
    """ICT's transparent cornea cap is left out in realistic mode (the iris shows), kept in exact mode."""
    from data_synth.sampler import place_camera
    from data_synth.sampler import SyntheticFace
    cam = place_camera(model, None, None, 0, 0, 0, 20, 128, 128, 0.8)
    p = SyntheticFace(np.zeros(model.n_identity), np.zeros(model.n_expression), "neutral", np.zeros(model.n_albedo),
                   cam, random_lighting(np.random.default_rng(0)), None, {"kind": "solid", "colour": [0.5] * 3}, 1)
    counts = {}
    for mode in ("realistic", "exact"):
        r = FaceRenderer(model, RenderSettings(mode=mode, spp=1))
        out = r.render(p)
        names = np.array([reg["name"] for reg in r.regions])
        hit = out.triangle_id >= 0
        reg = names[r.region_of_triangle[out.triangle_id[hit]]]
        counts[mode] = {n: int((reg == n).sum()) for n in ("iris_left", "iris_right", "eyelashes_left")}
        assert ("eyelashes_left" in names) == (mode == "exact")
    assert counts["realistic"]["iris_left"] > 10 and counts["realistic"]["iris_right"] > 10
    assert counts["exact"]["iris_left"] == 0 and counts["exact"]["iris_right"] == 0
