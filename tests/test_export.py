"""Mesh export: OBJ (UVs, texture, .mtl) and PLY (colours, binary / ASCII) written, read back equal,
readable by pyvista; written atomically; bad input refused."""
import numpy as np
import pytest

import fxlab
from fxlab.core.errors import InvalidInputError
from fxlab.core.images import linear_to_srgb, read_image
from fxlab.model import loaders
from fxlab.model.export import (MeshFileError, export_face, read_mesh, read_obj, read_ply, write_mesh,
                                write_obj, write_ply)


def _mesh():
    """A closed octahedron-like mesh plus a quad strip: 8 vertices, 10 triangles, UV seams."""
    rng = np.random.default_rng(2)
    v = rng.normal(0, 40.0, (8, 3))
    t = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [5, 2, 1], [5, 3, 2], [5, 4, 3], [5, 1, 4],
                  [6, 7, 1], [6, 1, 0]])
    uv = rng.uniform(0, 1, (12, 2))
    tuv = rng.integers(0, 12, t.shape)
    colors = rng.uniform(0, 1, (8, 3))
    return v, t, uv, tuv, colors


def test_obj_round_trip_with_texture(tmp_path):
    v, t, uv, tuv, colors = _mesh()
    tex = np.random.default_rng(0).uniform(0, 1, (16, 24, 3)).astype(np.float32)
    p = write_obj(tmp_path / "face.obj", v, t, uv=uv, triangle_uv=tuv, texture=tex)
    assert (tmp_path / "face.mtl").is_file() and (tmp_path / "face_texture.png").is_file()
    m = read_obj(p)
    # six decimals: |error| <= 5e-7 mm
    np.testing.assert_allclose(m.vertices, v, atol=6e-7)
    np.testing.assert_array_equal(m.triangles, t)
    np.testing.assert_allclose(m.uv, uv, atol=6e-7)
    np.testing.assert_array_equal(m.triangle_uv, tuv)
    assert m.texture == tmp_path / "face_texture.png" and m.material == "face"
    # 8-bit PNG: within half a grey level
    np.testing.assert_allclose(read_image(m.texture), tex, atol=0.5 / 255 + 1e-6)
    # a texture given as a file is copied next to the OBJ
    p2 = write_obj(tmp_path / "sub" / "copy.obj", v, t, uv=uv, triangle_uv=tuv, texture=m.texture)
    assert read_obj(p2).texture.read_bytes() == m.texture.read_bytes()


def test_obj_vertex_colours_and_plain(tmp_path):
    v, t, uv, tuv, colors = _mesh()
    m = read_obj(write_obj(tmp_path / "c.obj", v, t, colors=colors))
    np.testing.assert_array_equal(m.colors, np.round(colors * 255).astype(np.uint8))
    assert m.uv is None and m.triangle_uv is None and m.texture is None
    # per-vertex uv (U == N) without triangle_uv
    m2 = read_obj(write_obj(tmp_path / "pv.obj", v, t, uv=uv[:8]))
    np.testing.assert_array_equal(m2.triangle_uv, t)


def test_obj_reader_polygons_and_negative_indices(tmp_path):
    p = tmp_path / "quad.obj"
    p.write_text("# a quad and a triangle with relative indices\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                 "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1 4/4/1\nf -4//1 -2//1 -1//1\n")
    m = read_obj(p)
    np.testing.assert_array_equal(m.triangles, [[0, 1, 2], [0, 2, 3], [0, 2, 3]])
    assert m.triangle_uv is None   # the last face has no uv
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    with pytest.raises(MeshFileError, match=r"bad\.obj:3"):
        read_obj(bad)
    with pytest.raises(MeshFileError, match="not found"):
        read_obj(tmp_path / "missing.obj")


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path, binary):
    v, t, uv, tuv, colors = _mesh()
    normals = fxlab.model.vertex_normals(v, t)
    p = write_ply(tmp_path / "m.ply", v, t, colors=colors, normals=normals, binary=binary)
    m = read_ply(p)
    # stored as float32: relative error <= 2^-24
    np.testing.assert_allclose(m.vertices, v, rtol=1.2e-7, atol=1e-12)
    np.testing.assert_array_equal(m.triangles, t)
    np.testing.assert_array_equal(m.colors, np.round(colors * 255).astype(np.uint8))
    np.testing.assert_allclose(m.normals, normals, rtol=1.2e-7, atol=1e-7)
    assert (p.read_bytes()[:200].find(b"binary_little_endian") >= 0) == binary


def test_ply_uint8_colours_and_suffix_dispatch(tmp_path):
    v, t, uv, tuv, colors = _mesh()
    c8 = (colors * 255).astype(np.uint8)
    m = read_mesh(write_mesh(tmp_path / "u.ply", v, t, colors=c8))
    np.testing.assert_array_equal(m.colors, c8)
    m = read_mesh(write_mesh(tmp_path / "u.obj", v, t))
    np.testing.assert_array_equal(m.triangles, t)
    with pytest.raises(InvalidInputError, match="stl"):
        write_mesh(tmp_path / "u.stl", v, t)


def test_readable_by_pyvista(tmp_path):
    pv = pytest.importorskip("pyvista")
    v, t, uv, tuv, colors = _mesh()
    ply = pv.read(write_ply(tmp_path / "a.ply", v, t, colors=colors))
    assert ply.n_points == len(v) and ply.n_cells == len(t)
    np.testing.assert_allclose(ply.points, v, rtol=1.2e-7, atol=1e-5)
    np.testing.assert_array_equal(ply.regular_faces, t)
    np.testing.assert_array_equal(ply.point_data["RGB"], np.round(colors * 255))
    obj = pv.read(write_obj(tmp_path / "a.obj", v, t, uv=uv, triangle_uv=tuv))
    assert obj.n_cells == len(t)
    # VTK splits vertices at UV seams; the set of positions and the per-corner UVs are the same
    faces = obj.regular_faces
    np.testing.assert_allclose(obj.points[faces], v[t], atol=1e-5)
    tc = obj.active_texture_coordinates
    np.testing.assert_allclose(tc[faces], uv[tuv], atol=1e-5)


def test_atomic_and_bad_input(tmp_path):
    v, t, uv, tuv, colors = _mesh()
    with pytest.raises(InvalidInputError, match="triangle vertex ids"):
        write_ply(tmp_path / "x.ply", v, t + 100)
    with pytest.raises(InvalidInputError, match="texture"):
        write_obj(tmp_path / "x.obj", v, t, texture=np.zeros((4, 4, 3)))
    with pytest.raises(InvalidInputError, match="colors"):
        write_ply(tmp_path / "x.ply", v, t, colors=np.zeros((3, 3)))
    with pytest.raises(InvalidInputError):
        write_obj(tmp_path / "x.obj", v, t, uv=uv)  # 12 uvs, 8 vertices, no triangle_uv
    assert list(tmp_path.iterdir()) == []  # nothing half-written, no temporaries left
    # an interrupted write keeps the old file intact
    p = write_ply(tmp_path / "keep.ply", v, t)
    before = p.read_bytes()
    with pytest.raises(InvalidInputError):
        write_ply(p, v, t, normals=np.zeros((2, 3)))
    assert p.read_bytes() == before
    # truncated binary PLY: clear error
    cut = tmp_path / "cut.ply"
    cut.write_bytes(before[: len(before) // 2])
    with pytest.raises(MeshFileError, match="truncated"):
        read_ply(cut)
    nonply = tmp_path / "n.ply"
    nonply.write_text("hello\n")
    with pytest.raises(MeshFileError, match="not a PLY"):
        read_ply(nonply)


@pytest.mark.skipif(not loaders.DEFAULT_MODEL.is_file(), reason="ICT-FaceKit file not available")
def test_export_face_ict(tmp_path):
    m = fxlab.load_model()
    beta = m.expression_vector(jawOpen=0.5)
    p = export_face(tmp_path / "face.ply", m, beta=beta)
    r = read_ply(p)
    overlay = m.region_triangles(*m.meta["overlay_regions"])
    assert len(r.triangles) == m.n_triangles - len(overlay)
    np.testing.assert_allclose(r.vertices, m.geometry(None, beta), rtol=2e-7, atol=1e-4)
    np.testing.assert_array_equal(r.colors, np.round(np.clip(linear_to_srgb(m.albedo()), 0, 1) * 255).astype(np.uint8))
    po = export_face(tmp_path / "face.obj", m, beta=beta)
    o = read_obj(po)
    assert o.uv.shape == m.uv.shape and len(o.triangle_uv) == len(r.triangles)
    np.testing.assert_allclose(o.vertices, m.geometry(None, beta), atol=6e-7)


@pytest.mark.slow
def test_bench_mesh_io_against_libraries(tmp_path):
    """Why fxlab keeps its own OBJ/PLY writers: a mesh library's import alone costs most of what
    ``fxlab reconstruct`` may spend cold. Prints import and write/read times for the model's mesh."""
    import importlib.util
    import subprocess
    import sys
    import time

    import fxlab
    m = fxlab.load_model()
    V, F = m.geometry(), m.triangles.astype(np.int64)
    rng = np.random.default_rng(0)
    uv, col = rng.random((len(V), 2)), (rng.random((len(V), 3)) * 255).astype(np.uint8)

    def med(f, n=3):
        ts = []
        for _ in range(n):
            t = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t)
        return float(np.median(ts))

    rows = [("fxlab.model.export", 0.0, med(lambda: write_obj(tmp_path / "a.obj", V, F, uv=uv)),
             med(lambda: write_ply(tmp_path / "a.ply", V, F, colors=col)), med(lambda: read_obj(tmp_path / "a.obj")))]
    for mod in ("pyvista", "trimesh", "meshio"):
        if importlib.util.find_spec(mod) is None:
            print(f"\n{mod}: not installed")
            continue
        r = subprocess.run([sys.executable, "-c", f"import time; t = time.perf_counter(); import {mod}; "
                            "print(time.perf_counter() - t)"], capture_output=True, text=True)
        rows.append((mod, float(r.stdout.strip()), float("nan"), float("nan"), float("nan")))
    print(f"\n{'library':22s} {'import (s)':>10s} {'OBJ+uv write':>13s} {'PLY write':>10s} {'OBJ read':>9s}")
    for name, imp, wo, wp, ro in rows:
        print(f"{name:22s} {imp:10.3f} {wo:13.3f} {wp:10.3f} {ro:9.3f}")
    assert rows[0][2] > 0
