"""fxlab convert-ict on a tiny ICT-style OBJ set written here: layout, deltas, polygons, UVs,
materials, index tables; refusal of incomplete folders; the command line."""
import json

import h5py
import numpy as np
import pytest

import fxlab
from fxlab.cli import main
from fxlab.core.errors import ModelFileError
from fxlab.model.convert_ict import ICT_IBUG68, ICT_REGIONS, convert_ict, read_obj_polygons

# 6 vertices (cm): a quad 0-1-2-3 and two triangles (2-4-3, 1-5-2); per-corner UVs; two materials
NEUTRAL = np.array([[0, 0, 10], [1, 0, 10], [1, 1, 10.5], [0, 1, 10], [0.5, 2, 9.5], [2, 0.5, 9.0]])
FACES = ("usemtl M_Face\nf 1/1/1 2/2/1 3/3/1 4/4/1\nf 3/3/1 5/5/1 4/4/1\n"
         "usemtl M_BackHead\nf 2/2/1 6/6/1 3/7/1\n")
UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.9], [0.9, 0.1], [0.95, 0.95]])
RNG = np.random.default_rng(11)
ID_DELTAS = RNG.normal(0, 0.3, (2, 6, 3))
EX_DELTAS = {"jawOpen": RNG.normal(0, 0.5, (6, 3)), "mouthSmile_L": RNG.normal(0, 0.2, (6, 3))}


def _write_obj(path, verts, with_faces=True):
    lines = ["# test shape", "mtllib ICTFaceModelMaterial.mtl"]
    lines += ["v %.15f %.15f %.15f" % tuple(v) for v in verts]
    lines += ["vt %.6f %.6f" % tuple(t) for t in UV]
    lines += ["vn 0 0 1"]
    text = "\n".join(lines) + "\n" + (FACES if with_faces else "")
    path.write_text(text)


@pytest.fixture()
def checkout(tmp_path):
    root = tmp_path / "ICT-FaceKit"
    fx = root / "FaceXModel"
    fx.mkdir(parents=True)
    _write_obj(fx / "generic_neutral_mesh.obj", NEUTRAL)
    for k, d in enumerate(ID_DELTAS):
        _write_obj(fx / f"identity{k:03d}.obj", NEUTRAL + d)
    for name, d in EX_DELTAS.items():
        _write_obj(fx / f"{name}.obj", NEUTRAL + d)
    (fx / "vertex_indices.json").write_text(json.dumps({
        "expressions": list(EX_DELTAS), "fitting_expressions": ["jawOpen"],
        "idx_to_landmark_verts": [k % 6 for k in range(68)],
        "idx_to_fitting_verts": [0, 1, 2, 3], "idx_to_rigid_verts": [4, 5]}))
    return root


def test_read_obj_polygons(checkout):
    m = read_obj_polygons(checkout / "FaceXModel" / "generic_neutral_mesh.obj")
    np.testing.assert_array_equal(m["polygons"], [[0, 1, 2, 3], [2, 4, 3, -1], [1, 5, 2, -1]])
    np.testing.assert_array_equal(m["polygon_uv"], [[0, 1, 2, 3], [2, 4, 3, -1], [1, 5, 6, -1]])
    assert m["material_names"] == ["M_BackHead", "M_Face"]          # sorted
    np.testing.assert_array_equal(m["polygon_material"], [1, 1, 0])
    np.testing.assert_allclose(m["vertices"], NEUTRAL)


def test_convert_layout_and_load(checkout, tmp_path):
    out = convert_ict(checkout, tmp_path / "tiny.h5", log=None)
    with h5py.File(out, "r") as f:
        assert f.attrs["units"] == "cm"
        assert f["mesh/polygons"].shape == (3, 4) and f["mesh/polygons"].dtype == np.int32
        assert f["identity/deltas"].shape == (2, 6, 3) and f["expression/deltas"].shape == (2, 6, 3)
        assert [x.decode() for x in f["expression/names"][()]] == ["jawOpen", "mouthSmile_L"]
        assert [x.decode() for x in f["identity/names"][()]] == ["identity000", "identity001"]
        np.testing.assert_array_equal(f["vertex_sets/fitting_verts"][()], [0, 1, 2, 3])
        np.testing.assert_array_equal(f["vertex_sets/rigid_verts"][()], [4, 5])
        assert [x.decode() for x in f["expression/arkit_fitting_set"][()]] == ["jawOpen"]
        assert "regions" not in f            # the region table belongs to the real ICT mesh only
    m = fxlab.load_model(out, cache=False)
    # centimetres -> millimetres: neutral and every delta x 10 (float32 storage)
    np.testing.assert_allclose(m.mean, NEUTRAL * 10, atol=1e-5)
    np.testing.assert_allclose(m.identity_basis.T.reshape(2, 6, 3), ID_DELTAS * 10, atol=1e-5)
    for j, name in enumerate(["jawOpen", "mouthSmile_L"]):
        np.testing.assert_allclose(m.expression_basis[:, j].reshape(6, 3), EX_DELTAS[name] * 10, atol=1e-5)
    a, b = np.array([0.5, -1.0]), m.expression_vector(jawOpen=0.7, mouthSmile_L=0.2)
    ref = 10 * (NEUTRAL + 0.5 * ID_DELTAS[0] - ID_DELTAS[1] + 0.7 * EX_DELTAS["jawOpen"] + 0.2 * EX_DELTAS["mouthSmile_L"])
    np.testing.assert_allclose(m.geometry(a, b), ref, atol=1e-4)
    # quad split in two triangles, the triangles kept, in polygon order; UVs and materials follow
    np.testing.assert_array_equal(m.triangles, [[0, 1, 2], [0, 2, 3], [2, 4, 3], [1, 5, 2]])
    np.testing.assert_array_equal(m.triangle_uv, [[0, 1, 2], [0, 2, 3], [2, 4, 3], [1, 5, 6]])
    np.testing.assert_allclose(m.uv, UV, atol=1e-6)
    assert [m.material_names[i] for i in m.triangle_material] == ["M_Face"] * 3 + ["M_BackHead"]
    np.testing.assert_array_equal(m.landmark_ids, np.arange(68) % 6)


def test_accepts_facexmodel_folder_and_default_tables(checkout, tmp_path):
    fx = checkout / "FaceXModel"
    (fx / "vertex_indices.json").unlink()
    out = convert_ict(fx, tmp_path / "nojson.h5", log=None, compression=None)
    with h5py.File(out, "r") as f:
        assert "landmarks/ibug68" not in f   # the ICT constants don't fit a 6-vertex mesh
        np.testing.assert_array_equal(f["landmarks/rigid_landmark_points"][()], [0, 36, 39, 42, 45, 16, 28, 31, 35])


def test_refuses_incomplete_folders(tmp_path, checkout):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ModelFileError, match="generic_neutral_mesh.obj"):
        convert_ict(empty, tmp_path / "x.h5", log=None)
    with pytest.raises(ModelFileError, match="does not exist"):
        convert_ict(tmp_path / "nowhere", tmp_path / "x.h5", log=None)
    fx = checkout / "FaceXModel"
    for f in fx.glob("identity*.obj"):
        f.unlink()
    with pytest.raises(ModelFileError, match="identity000.obj"):
        convert_ict(checkout, tmp_path / "x.h5", log=None)
    assert not (tmp_path / "x.h5").exists()


def test_refuses_mismatched_shapes(tmp_path, checkout):
    fx = checkout / "FaceXModel"
    _write_obj(fx / "jawOpen.obj", NEUTRAL[:5], with_faces=False)
    with pytest.raises(ModelFileError, match=r"jawOpen\.obj has 5 vertices"):
        convert_ict(checkout, tmp_path / "x.h5", log=None)
    (fx / "identity001.obj").rename(fx / "identity002.obj")
    with pytest.raises(ModelFileError, match="identity001.obj"):
        convert_ict(checkout, tmp_path / "x.h5", log=None)
    assert not (tmp_path / "x.h5").exists() and not list(tmp_path.glob(".x*"))


def test_cli(checkout, tmp_path, capsys):
    out = tmp_path / "cli.h5"
    assert main(["convert-ict", str(checkout), str(out), "-q"]) == 0
    assert fxlab.load_model(out, cache=False).n_vertices == 6
    assert main(["convert-ict", str(checkout), str(out), "-q"]) == 2       # exists, no --force
    assert "--force" in capsys.readouterr().err
    assert main(["convert-ict", str(tmp_path), str(tmp_path / "y.h5")]) == 2
    err = capsys.readouterr().err
    assert "not an ICT-FaceKit checkout" in err and "Traceback" not in err


def test_constants_match_reference_file():
    """The index constants are the reference file's (when it is there)."""
    from fxlab.model import loaders
    if not loaders.DEFAULT_MODEL.is_file():
        pytest.skip("reference ICT file not available")
    with h5py.File(loaders.DEFAULT_MODEL, "r") as f:
        np.testing.assert_array_equal(f["landmarks/ibug68"][()], ICT_IBUG68)
        for k, v in ICT_REGIONS.items():
            np.testing.assert_array_equal(f[f"regions/{k}"][()], v)
        assert set(f["regions"]) == set(ICT_REGIONS)


def test_reproduces_reference_file_from_its_own_objs(tmp_path):
    """Write the reference file's mesh (and 2 identity + 2 expression shapes) as ICT OBJs, convert
    them, and get the reference layout back: the converter and the loader agree with the asset."""
    from fxlab.model import loaders
    if not loaders.DEFAULT_MODEL.is_file():
        pytest.skip("reference ICT file not available")
    fx = tmp_path / "FaceXModel"
    fx.mkdir()
    with h5py.File(loaders.DEFAULT_MODEL, "r") as f:
        v = f["mesh/vertices"][()].astype(np.float64)
        P, PU = f["mesh/polygons"][()], f["mesh/polygon_uv"][()]
        uv, pm = f["mesh/uv"][()], f["mesh/polygon_material"][()]
        mats = [x.decode() for x in f["mesh/material_names"][()]]
        idd = f["identity/deltas"][:2].astype(np.float64)
        names = [x.decode() for x in f["expression/names"][()]]
        sel = [names.index("jawOpen"), names.index("eyeBlink_L")]
        exd = f["expression/deltas"][sorted(sel)].astype(np.float64)
        exn = [names[i] for i in sorted(sel)]
    faces = []
    last = None
    for p, pu, m in zip(P.tolist(), PU.tolist(), pm.tolist()):
        if m != last:
            faces.append(f"usemtl {mats[m]}")
            last = m
        faces.append("f " + " ".join(f"{a + 1}/{b + 1}" for a, b in zip(p, pu) if a >= 0))
    tail = "\n".join("vt %.7f %.7f" % tuple(t) for t in uv.tolist()) + "\n" + "\n".join(faces) + "\n"

    def write(name, verts):
        (fx / name).write_text("\n".join("v %.9f %.9f %.9f" % tuple(r) for r in verts.tolist()) + "\n" + tail)

    write("generic_neutral_mesh.obj", v)
    for k in range(2):
        write(f"identity{k:03d}.obj", v + idd[k])
    for name, d in zip(exn, exd):
        write(f"{name}.obj", v + d)
    out = convert_ict(tmp_path, tmp_path / "ict.h5", log=None, compression=None)
    with h5py.File(out, "r") as f, h5py.File(loaders.DEFAULT_MODEL, "r") as ref:
        for k in ("mesh/polygons", "mesh/polygon_uv", "mesh/polygon_material", "landmarks/ibug68",
                  "landmarks/extended_jawline_left"):
            np.testing.assert_array_equal(f[k][()], ref[k][()], err_msg=k)
        np.testing.assert_allclose(f["mesh/uv"][()], ref["mesh/uv"][()], atol=1e-7)
        np.testing.assert_allclose(f["mesh/vertices"][()], ref["mesh/vertices"][()], atol=1e-6)
        # 9 decimals in the OBJ, float32 in the file: deltas agree to ~1e-6 cm
        np.testing.assert_allclose(f["identity/deltas"][()], ref["identity/deltas"][:2], atol=5e-6)
        np.testing.assert_allclose(f["expression/deltas"][()], ref["expression/deltas"][sorted(sel)], atol=5e-6)
        assert [x.decode() for x in f["mesh/material_names"][()]] == mats
        assert set(f["regions"]) == set(ref["regions"])
    m = fxlab.load_model(out, cache=False, albedo=None)
    r = fxlab.load_model(loaders.DEFAULT_MODEL)
    np.testing.assert_array_equal(m.triangles, r.triangles)
    np.testing.assert_array_equal(m.landmark_ids, r.landmark_ids)
