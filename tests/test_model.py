"""The morphable model: the real ICT-FaceKit file, tiny BFM 2017 / 2009 files written here in their
published layouts, bad files, model path resolution, evaluation, cropping, normals, generic albedo."""
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

import fxlab
from fxlab.core.errors import InvalidInputError, ModelFileError
from fxlab.core.images import srgb_to_linear
from fxlab.model import loaders
from fxlab.model.albedo import REGION_COLOURS, mesh_laplacian

ICT = loaders.DEFAULT_MODEL
needs_ict = pytest.mark.skipif(not ICT.is_file(), reason=f"ICT-FaceKit file not found at {ICT}")


@pytest.fixture(scope="module")
def ict():
    return fxlab.load_model(ICT)


# ---------------------------------------------------------------------------------------------
# a tiny mesh shared by the BFM fixtures: a 6 x 5 grid (30 vertices, 40 triangles) bulging towards +z
def _grid(nx=6, ny=5, spacing_mm=20.0):
    xs, ys = np.meshgrid(np.arange(nx) * spacing_mm, np.arange(ny) * spacing_mm)
    xs = xs - xs.mean()
    ys = ys - ys.mean()
    z = 30.0 - 0.002 * (xs ** 2 + ys ** 2)
    v = np.stack([xs.ravel(), ys.ravel(), z.ravel()], 1)
    tris = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            b, c, d = a + 1, a + nx + 1, a + nx
            tris += [[a, b, c], [a, c, d]]  # CCW seen from +z
    return v, np.asarray(tris)


def _orthonormal(rows, k, seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((rows, k)))
    return q


@pytest.fixture(scope="module")
def bfm2017(tmp_path_factory):
    v, tris = _grid()
    n = len(v)
    rng = np.random.default_rng(5)
    d = {
        "shape": (v.reshape(-1), _orthonormal(3 * n, 4, 1), np.array([400.0, 100.0, 25.0, 4.0])),  # mm^2
        "expression": (rng.normal(0, 0.1, 3 * n), _orthonormal(3 * n, 3, 2), np.array([9.0, 4.0, 1.0])),
        "color": (rng.uniform(0.3, 0.8, 3 * n), _orthonormal(3 * n, 2, 3), np.array([0.01, 0.0025])),
    }
    p = tmp_path_factory.mktemp("bfm17") / "model2017-tiny.h5"
    with h5py.File(p, "w") as f:
        for block, (mean, basis, var) in d.items():
            f[f"{block}/model/mean"] = mean.astype(np.float32)
            f[f"{block}/model/pcaBasis"] = basis.astype(np.float32)
            f[f"{block}/model/pcaVariance"] = var.astype(np.float32)
        f["shape/representer/points"] = v.T.astype(np.float32)            # (3, N)
        f["shape/representer/cells"] = tris.T.astype(np.int32)            # (3, T)
    return p, d, v, tris


@pytest.fixture(scope="module")
def bfm2009(tmp_path_factory):
    v, tris = _grid()
    n = len(v)
    rng = np.random.default_rng(9)
    mat = {
        "shapeMU": (v.reshape(-1, 1) * 1000.0),                           # micrometres
        "shapePC": _orthonormal(3 * n, 3, 4),
        "shapeEV": np.array([[30000.0], [8000.0], [2000.0]]),             # stddevs, micrometres
        "texMU": rng.uniform(60, 220, (3 * n, 1)),                        # 0..255
        "texPC": _orthonormal(3 * n, 2, 5),
        "texEV": np.array([[40.0], [10.0]]),
        "tl": (tris + 1).astype(np.float64),                              # 1-based, as in the .mat
    }
    p = tmp_path_factory.mktemp("bfm09") / "01_MorphableModel.mat"
    scipy.io.savemat(p, mat)
    return p, mat, v, tris


LMK68 = np.arange(68) % 30  # the tiny mesh has 30 vertices; landmark ids may repeat


# ---------------------------------------------------------------------------------------------
@needs_ict
def test_ict_file_contents(ict):
    assert ict.n_vertices == 26719
    assert ict.n_identity == 100
    assert ict.n_expression == 57
    assert ict.expression_kind == "blendshape"
    assert ict.units == "mm"
    # quads split in two: 26384 polygons of which 25836 quads -> 52220 triangles
    assert ict.n_triangles == 52220
    assert ict.triangles.min() >= 0 and ict.triangles.max() < ict.n_vertices
    assert ict.landmark_ids.shape == (68,)
    for name in ("jawOpen", "mouthSmile_L", "eyeBlink_L", "browInnerUp_L"):
        assert name in ict.expression_names
    assert set(ict.contour_ids) == {"left", "right"} and all(len(c) >= 8 for c in ict.contour_ids.values())
    # contour order follows landmarks 0-16: right side top -> chin (y falls), left side chin -> top
    yr, yl = ict.mean[ict.contour_ids["right"], 1], ict.mean[ict.contour_ids["left"], 1]
    assert np.all(np.diff(yr) < 0) and np.all(np.diff(yl) > 0)
    assert np.all(ict.mean[ict.contour_ids["right"], 0] < 0) and np.all(ict.mean[ict.contour_ids["left"], 0] > 0)
    assert ict.uv is not None and ict.triangle_uv.shape == ict.triangles.shape
    assert ict.triangle_uv.max() < len(ict.uv)
    assert len(ict.triangle_material) == ict.n_triangles and "M_Face" in ict.material_names
    assert len(ict.vertex_regions["face"]) == 9409
    assert set(ict.meta["overlay_regions"]) >= {"eye_occlusion_left", "lacrimal_fluid_right"}


@needs_ict
def test_ict_units_and_landmarks(ict):
    lm = ict.mean[ict.landmark_ids].astype(np.float64)
    # landmark 30 is the nose tip: the most forward landmark, within a few mm of the face's max-z vertex
    assert int(np.argmax(lm[:, 2])) == 30
    face = ict.mean[ict.vertex_regions["face"]]
    tip = face[np.argmax(face[:, 2])]
    assert np.linalg.norm(lm[30] - tip) < 6.0
    # millimetres: jaw-contour width (landmarks 0-16) of an adult face is ~ 120-160 mm
    width = np.linalg.norm(lm[0] - lm[16])
    assert 110.0 < width < 170.0, width
    # inter-ocular distance (outer eye corners 36, 45) ~ 85-105 mm; nose tip to chin ~ 60-80 mm
    assert 80.0 < np.linalg.norm(lm[36] - lm[45]) < 110.0
    assert 50.0 < np.linalg.norm(lm[30] - lm[8]) < 90.0
    # the axes: subject's left landmark 16 at +x, brows above the chin (+y)
    assert lm[16, 0] > 0 > lm[0, 0]
    assert lm[19, 1] > lm[8, 1]
    # and the deltas are millimetres too: a full jawOpen moves the chin by 1-6 cm
    d = ict.expression_displacement(ict.expression_vector(jawOpen=1.0))
    assert 10.0 < np.linalg.norm(d[ict.landmark_ids[8]]) < 60.0
    # identity mode 0 at 1 sigma moves vertices by a few mm, not by cm or um
    assert 1.0 < np.abs(ict.identity_basis[:, 0]).max() < 50.0


@needs_ict
def test_ict_normals_outward(ict):
    n = ict.vertex_normals()
    assert n[ict.landmark_ids[30], 2] > 0.9                   # nose tip looks at the viewer
    face = ict.vertex_regions["face"]
    np.testing.assert_allclose(np.linalg.norm(n[face], axis=1), 1.0, atol=1e-6)
    # outward at unambiguous places: cheeks face sideways, the chin down and forward, the head's
    # extremes (back, top, sides) away from the head. (Not "all face normals have n_z > 0": the
    # inner eyelids and lips of the face region legitimately face backwards.)
    lm = ict.landmark_ids
    assert n[lm[14], 0] > 0.3 and n[lm[2], 0] < -0.3                # subject's left cheek at +x
    assert n[lm[8], 1] < -0.2 and n[lm[8], 2] > 0.2                  # chin
    assert n[lm[27], 2] > 0.7                                         # nose bridge
    head = ict.region_vertices("face", "head_and_neck")
    v = ict.mean[head]
    for axis, sign in ((0, 1), (0, -1), (1, 1), (2, -1)):
        extreme = head[np.argsort(-sign * v[:, axis])[:200]]      # 200 most extreme vertices
        assert sign * n[extreme, axis].mean() > 0.3, (axis, sign)   # ears: both sides count


@needs_ict
def test_ict_linearity_and_landmark_path(ict):
    rng = np.random.default_rng(0)
    a1, a2 = rng.standard_normal(100), rng.standard_normal(100)
    b1, b2 = rng.uniform(0, 1, 57), rng.uniform(0, 1, 57)
    g0 = ict.geometry()
    np.testing.assert_allclose(g0, ict.mean, atol=1e-5)
    g1, g2 = ict.geometry(a1, b1), ict.geometry(a2, b2)
    g12 = ict.geometry(a1 + 0.5 * a2, b1 + 0.5 * b2)
    # float32 products of 157 terms of ~10 mm: ~1e-4 mm round-off
    np.testing.assert_allclose(g12 - g0, (g1 - g0) + 0.5 * (g2 - g0), atol=2e-3)
    # same as the explicit sum
    ref = ict.mean + (ict.identity_basis.astype(np.float64) @ a1 + ict.expression_basis.astype(np.float64) @ b1).reshape(-1, 3)
    np.testing.assert_allclose(g1, ref, atol=2e-3)
    # the landmark-only path equals the full path at the landmark rows
    np.testing.assert_allclose(ict.landmark_geometry(a1, b1), g1[ict.landmark_ids], atol=2e-3)
    ids = np.array([5, 17, 9000, 26718])
    np.testing.assert_allclose(ict.subset_geometry(ids, a1, b1), g1[ids], atol=2e-3)
    # shorter coefficient vectors mean the leading modes
    np.testing.assert_allclose(ict.geometry(a1[:3]), ict.geometry(np.r_[a1[:3], np.zeros(97)]), atol=1e-9)
    np.testing.assert_allclose(ict.expression_displacement(b1), g1 - ict.geometry(a1), atol=2e-3)
    with pytest.raises(InvalidInputError):
        ict.geometry(np.zeros(101))
    with pytest.raises(InvalidInputError):
        ict.geometry(None, np.full(57, np.nan))
    with pytest.raises(InvalidInputError, match="unknown expression"):
        ict.expression_vector(jawopen=1.0)
    b = ict.expression_vector(jawOpen=0.8, mouthSmile_L=0.5)
    assert b[ict.expression_names.index("jawOpen")] == 0.8 and b.sum() == pytest.approx(1.3)


@needs_ict
def test_ict_crop_consistent(ict):
    face = ict.crop("face")
    keep = ict.region_vertices("face")
    assert face.n_vertices == len(keep) == 9409
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(100), rng.uniform(0, 1, 57)
    # same float32 products, summed in another order: ~1e-6 mm
    np.testing.assert_allclose(face.geometry(a, b), ict.geometry(a, b)[keep], atol=1e-4)
    # triangles re-indexed: the same 3D triangles as the parent's triangles inside the crop
    parent_tris = ict.triangles[np.all(np.isin(ict.triangles, keep), axis=1)]
    assert face.n_triangles == len(parent_tris) > 0
    np.testing.assert_array_equal(keep[face.triangles], parent_tris)
    # landmarks re-indexed: the same points
    np.testing.assert_allclose(face.mean[face.landmark_ids], ict.mean[ict.landmark_ids])
    np.testing.assert_allclose(face.landmark_geometry(a, b), ict.landmark_geometry(a, b), atol=1e-9)
    for side in ("left", "right"):
        np.testing.assert_array_equal(keep[face.contour_ids[side]],
                                      ict.contour_ids[side][np.isin(ict.contour_ids[side], keep)])
    np.testing.assert_allclose(face.albedo(), ict.albedo()[keep])
    np.testing.assert_array_equal(face.triangle_uv, ict.triangle_uv[np.all(np.isin(ict.triangles, keep), axis=1)])
    assert face.meta["parent_vertices"] == ict.n_vertices
    # the narrow face is inside the face: its region survives; the teeth don't
    assert "narrow_face" in face.vertex_regions and "teeth" not in face.vertex_regions
    with pytest.raises(InvalidInputError, match="landmark"):
        ict.crop("teeth")
    with pytest.raises(InvalidInputError, match="unknown region"):
        ict.crop("nose_hair")


@needs_ict
def test_generic_albedo(ict):
    assert ict.albedo_kind == "generic"
    L = ict.n_albedo
    assert L == 90 and ict.albedo_basis.shape == (3 * ict.n_vertices, L)
    skin = ict.region_vertices("face", "head_and_neck")
    lips = set(fxlab.model.albedo.lip_vertices(ict).tolist())
    # prior N(0, 1): sampled albedos stay in [0, 1] for nearly all skin vertices
    rng = np.random.default_rng(7)
    frac = []
    for _ in range(20):
        raw = ict.albedo_mean + (ict.albedo_basis @ rng.standard_normal(L).astype(np.float32)).reshape(-1, 3)
        frac.append(np.mean((raw[skin] >= 0) & (raw[skin] <= 1)))
    assert np.mean(frac) > 0.97 and np.min(frac) > 0.8
    # the first mode per colour direction is constant over the skin (overall skin tone), zero
    # elsewhere, and changes the colour along that direction only
    from fxlab.model.albedo import skin_colour_axes
    U, _ = skin_colour_axes()
    B = ict.albedo_basis.reshape(ict.n_vertices, 3, L)
    for j in range(3):
        m0 = B[skin, :, j] @ U[j]
        assert np.ptp(m0) < 1e-4 * np.abs(m0).max() and abs(m0.min()) > 0
        np.testing.assert_allclose(B[skin, :, j], m0[:, None] * U[j][None], atol=1e-6)
    non_skin = np.setdiff1d(np.arange(ict.n_vertices), skin)
    assert np.abs(B[non_skin]).max() == 0
    # smooth modes: Laplacian energy v^T L v / v^T v increases with the mode index
    idx = -np.ones(ict.n_vertices, np.int64)
    idx[skin] = np.arange(len(skin))
    t = idx[ict.triangles]
    Lap = mesh_laplacian(len(skin), t[np.all(t >= 0, axis=1)])
    modes = (B[skin, :, 0::3].astype(np.float64) * U[0][None, :, None]).sum(1)
    energy = np.array([m @ (Lap @ m) / (m @ m) for m in modes.T])
    assert energy[0] < 1e-6
    assert np.all(np.diff(energy) > -1e-6 * energy.max())
    assert energy[-1] > 10 * energy[1]
    # stddevs decay: later modes vary less
    rms = np.sqrt(np.mean(modes ** 2, axis=0))
    assert np.all(np.diff(rms[1:]) <= 1e-6)
    # regions get their own plausible colours
    np.testing.assert_allclose(ict.albedo()[ict.vertex_regions["teeth"]], np.tile(REGION_COLOURS["teeth"], (len(ict.vertex_regions["teeth"]), 1)), atol=1e-6)
    alb = ict.albedo()
    assert alb[ict.vertex_regions["sclera_left"]].mean() > 3 * alb[ict.vertex_regions["iris_left"]].mean()
    assert len(lips) > 50 and alb[sorted(lips)][:, 0].mean() > alb[sorted(lips)][:, 1].mean() * 1.8
    assert np.all((alb >= 0) & (alb <= 1))


# ---------------------------------------------------------------------------------------------
def test_bfm2017(bfm2017):
    p, d, v, tris = bfm2017
    m = fxlab.load_model(p, landmarks=LMK68, cache=False)
    n = len(v)
    assert (m.n_vertices, m.n_identity, m.n_expression, m.n_triangles) == (n, 4, 3, len(tris))
    assert m.expression_kind == "pca" and m.albedo_kind == "pca"
    np.testing.assert_array_equal(m.triangles, tris)
    np.testing.assert_array_equal(m.landmark_ids, LMK68)
    # sample = mean + basis * sqrt(variance) * coeffs (shape and expression), millimetres
    smean, sbasis, svar = d["shape"]
    emean, ebasis, evar = d["expression"]
    a = np.array([1.0, -0.5, 2.0, 0.3])
    b = np.array([-1.0, 0.7, 0.2])
    ref = smean + sbasis @ (np.sqrt(svar) * a) + emean + ebasis @ (np.sqrt(evar) * b)
    np.testing.assert_allclose(m.geometry(a, b), ref.reshape(-1, 3), atol=1e-3)
    # basis columns keep their stddev as norm (orthonormal columns * sqrt(variance))
    np.testing.assert_allclose(np.linalg.norm(m.identity_basis, axis=0), np.sqrt(svar), rtol=1e-5)
    # colour: the mean is sRGB in [0, 1]; fxlab's albedo is linear
    cmean, cbasis, cvar = d["color"]
    np.testing.assert_allclose(m.albedo(), srgb_to_linear(cmean).reshape(-1, 3), atol=1e-5)
    g = np.array([0.5, -1.0])
    lin_ref = srgb_to_linear(cmean + cbasis @ (np.sqrt(cvar) * g)).reshape(-1, 3)
    # the loader linearises the sRGB basis at the mean: first-order exact, error ~ |delta|^2
    np.testing.assert_allclose(m.albedo(g), lin_ref, atol=3e-3)
    np.testing.assert_allclose(m.landmark_geometry(a, b), m.geometry(a, b)[LMK68], atol=1e-6)
    assert m.vertex_normals()[n // 2, 2] > 0.99                 # grid triangles CCW from +z


def test_bfm2009(bfm2009):
    p, mat, v, tris = bfm2009
    m = fxlab.load_model(p, cache=False)
    n = len(v)
    assert (m.n_vertices, m.n_identity, m.n_expression) == (n, 3, 0)
    np.testing.assert_array_equal(m.triangles, tris)                 # 1-based -> 0-based
    a = np.array([0.5, -1.5, 1.0])
    # BFM's coef2object: shapeMU + shapePC * (coef .* shapeEV), micrometres -> mm
    ref_um = mat["shapeMU"][:, 0] + mat["shapePC"] @ (a * mat["shapeEV"][:, 0])
    np.testing.assert_allclose(m.geometry(a), (ref_um / 1000.0).reshape(-1, 3), atol=1e-3)
    np.testing.assert_allclose(m.mean, v, atol=1e-3)                  # the grid was made in mm
    # colours 0..255 sRGB -> linear [0, 1]
    np.testing.assert_allclose(m.albedo(), srgb_to_linear(mat["texMU"][:, 0] / 255.0).reshape(-1, 3), atol=1e-5)
    g = np.array([1.0, -1.0])
    ref_c = srgb_to_linear((mat["texMU"][:, 0] + mat["texPC"] @ (g * mat["texEV"][:, 0])) / 255.0).reshape(-1, 3)
    np.testing.assert_allclose(m.albedo(g), ref_c, atol=3e-3)
    assert m.landmark_ids is None
    with pytest.raises(InvalidInputError, match="landmark"):
        m.landmark_geometry()
    m2 = fxlab.load_model(p, landmarks=LMK68, cache=False)
    np.testing.assert_allclose(m2.landmark_geometry(a), m2.geometry(a)[LMK68], atol=1e-6)


def test_landmark_ids_from_file(bfm2009, tmp_path):
    p = bfm2009[0]
    f = tmp_path / "lmk.json"
    f.write_text('{"ibug68": %s}' % LMK68.tolist())
    m = fxlab.load_model(p, landmarks=f, cache=False)
    np.testing.assert_array_equal(m.landmark_ids, LMK68)
    with pytest.raises(ModelFileError, match="68"):
        fxlab.load_model(p, landmarks=np.arange(10), cache=False)


# ---------------------------------------------------------------------------------------------
def _truncate(src, dst, frac=0.5):
    data = Path(src).read_bytes()
    Path(dst).write_bytes(data[: int(len(data) * frac)])
    return dst


def test_bad_files(tmp_path, bfm2017, bfm2009):
    missing = tmp_path / "nope.h5"
    with pytest.raises(ModelFileError, match="nope.h5") as e:
        fxlab.load_model(missing)
    assert "ICT-FaceKit" in str(e.value) and "BFM 2017" in str(e.value)
    txt = tmp_path / "notes.h5"
    txt.write_text("this is not a model\n")
    with pytest.raises(ModelFileError, match="notes.h5"):
        fxlab.load_model(txt)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["images/data"] = np.zeros(3)
    with pytest.raises(ModelFileError, match=r"other\.h5.*images"):
        fxlab.load_model(other)
    # truncated HDF5 model
    with pytest.raises(ModelFileError, match="cut.h5"):
        fxlab.load_model(_truncate(bfm2017[0], tmp_path / "cut.h5"), landmarks=LMK68)
    # a BFM 2017 file that lacks a dataset: the message names it
    part = tmp_path / "partial.h5"
    with h5py.File(bfm2017[0], "r") as src, h5py.File(part, "w") as f:
        for k in ("shape/model/mean", "shape/model/pcaBasis", "shape/representer/points", "shape/representer/cells"):
            f[k] = src[k][()]
    with pytest.raises(ModelFileError, match=r"partial\.h5.*shape/model/pcaVariance"):
        fxlab.load_model(part)
    # an ICT-layout file without the expressions
    ict_part = tmp_path / "ict_partial.h5"
    with h5py.File(ict_part, "w") as f:
        f["mesh/vertices"] = np.zeros((4, 3), np.float32)
        f["identity/deltas"] = np.zeros((1, 4, 3), np.float32)
    with pytest.raises(ModelFileError, match=r"ict_partial\.h5.*expression/deltas"):
        fxlab.load_model(ict_part)
    # MATLAB files: unrelated, truncated
    unrelated = tmp_path / "unrelated.mat"
    scipy.io.savemat(unrelated, {"x": np.ones(3)})
    with pytest.raises(ModelFileError, match=r"unrelated\.mat.*shapeMU"):
        fxlab.load_model(unrelated)
    with pytest.raises(ModelFileError, match="cut.mat"):
        fxlab.load_model(_truncate(bfm2009[0], tmp_path / "cut.mat"))
    with pytest.raises(ModelFileError):
        fxlab.load_model(bfm2017[0], albedo="rainbow", cache=False)


def test_model_path_resolution(monkeypatch, tmp_path, bfm2009, bfm2017):
    monkeypatch.setenv(loaders.ENV_VAR, str(bfm2009[0]))
    assert loaders.resolve_model_path() == bfm2009[0]
    assert fxlab.load_model(cache=False).name == "BFM 2009"
    # an explicit path wins over the environment
    assert loaders.resolve_model_path(bfm2017[0]) == bfm2017[0]
    monkeypatch.setenv(loaders.ENV_VAR, str(tmp_path / "gone.h5"))
    with pytest.raises(ModelFileError, match="FXLAB_MODEL.*gone.h5"):
        loaders.resolve_model_path()
    # without the variable: the default file beside the repository, else a clear error
    monkeypatch.delenv(loaders.ENV_VAR)
    monkeypatch.setattr(loaders, "DEFAULT_MODEL", bfm2017[0])
    assert loaders.resolve_model_path() == bfm2017[0]
    monkeypatch.setattr(loaders, "DEFAULT_MODEL", tmp_path / "shared" / "missing.h5")
    with pytest.raises(ModelFileError, match="ICT-VGL/ICT-FaceKit") as e:
        loaders.resolve_model_path()
    assert "FXLAB_MODEL" in str(e.value) and "missing.h5" in str(e.value)


def test_cache_returns_same_object(bfm2009):
    a = fxlab.load_model(bfm2009[0])
    assert fxlab.load_model(bfm2009[0]) is a
    assert fxlab.load_model(bfm2009[0], cache=False) is not a


def test_vertex_normals_simple():
    # a unit cube with CCW-outward triangles: every corner normal points into its own octant
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    n = fxlab.model.vertex_normals(v, tris)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert np.all(np.sign(n) == np.sign(v - 0.5))
    # a flat CCW square: exactly +z; reversed winding: exactly -z
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    t = np.array([[0, 1, 2], [0, 2, 3]])
    np.testing.assert_allclose(fxlab.model.vertex_normals(sq, t), np.tile([0, 0, 1.0], (4, 1)), atol=1e-12)
    np.testing.assert_allclose(fxlab.model.vertex_normals(sq, t[:, ::-1]), np.tile([0, 0, -1.0], (4, 1)), atol=1e-12)


@needs_ict
def test_generic_albedo_skin_colours(ict):
    from fxlab.model import with_generic_albedo
    from fxlab.model.albedo import skin_colour_axes
    ms = with_generic_albedo(ict, colour="skin")
    mc = with_generic_albedo(ict, colour="channels")
    U, scale = skin_colour_axes()
    np.testing.assert_allclose(U @ U.T, np.eye(3), atol=1e-12)
    skin = ict.region_vertices("face", "head_and_neck")
    B = ms.albedo_basis.reshape(ict.n_vertices, 3, -1)
    Bc = mc.albedo_basis.reshape(ict.n_vertices, 3, -1)
    # mode k, direction j = (channel-separable mode k, channel 0) magnitude along U[j] * scale[j]
    for k in (0, 3, 17):
        for j in range(3):
            np.testing.assert_allclose(B[skin, :, 3 * k + j],
                                       Bc[skin, 0, 3 * k][:, None] * (scale[j] * U[j])[None], atol=1e-6)
    # samples keep skin hues: red > green > blue on nearly all skin vertices
    # (the per-channel default gets this right far less often: its hues wander)
    rng = np.random.default_rng(5)
    ok, ok_channels = [], []
    for _ in range(10):
        g = rng.standard_normal(ms.n_albedo).astype(np.float32)
        for m, out in ((ms, ok), (mc, ok_channels)):
            s = (m.albedo_mean + (m.albedo_basis @ g).reshape(-1, 3))[skin]
            out.append(np.mean((s[:, 0] > s[:, 1]) & (s[:, 1] > s[:, 2])))
    assert np.mean(ok) > 0.9 and np.mean(ok) > np.mean(ok_channels) + 0.1, (np.mean(ok), np.mean(ok_channels))
    with pytest.raises(InvalidInputError):
        with_generic_albedo(ict, colour="rainbow")


def test_copies_and_crops_do_not_share_caches(bfm2009):
    m = fxlab.load_model(bfm2009[0], cache=False)
    m.meta["_fxlab_cache"] = {"albedo_separable": True}
    m.meta["note"] = "kept"
    c = m.copy_with(albedo_basis=m.albedo_basis * 2)
    assert "_fxlab_cache" not in c.meta and c.meta["note"] == "kept"
    c.meta["x"] = 1
    assert "x" not in m.meta
    k = m.crop(vertex_ids=np.arange(10))
    assert "_fxlab_cache" not in k.meta and k.meta["parent_vertices"] == m.n_vertices


@pytest.mark.slow
@needs_ict
def test_bench_model_evaluation(ict, tmp_path):
    """Prints median timings of the model's hot paths (run with -m slow -s)."""
    import time
    from fxlab.model.export import export_face
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(100), rng.uniform(0, 1, 57)
    ict.landmark_geometry()

    def med(f, n=15):
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts))

    t_full = med(lambda: ict.geometry(a, b))
    t_lmk = med(lambda: ict.landmark_geometry(a, b))
    t_norm = med(lambda: ict.vertex_normals(), 5)
    t_crop = med(lambda: ict.crop("face"), 3)
    t_ply = med(lambda: export_face(tmp_path / "f.ply", ict, a, b), 3)
    t_obj = med(lambda: export_face(tmp_path / "f.obj", ict, a, b), 3)
    print(f"\nmodel evaluation (median): full geometry {t_full * 1e3:.1f} ms, 68 landmarks {t_lmk * 1e3:.3f} ms "
          f"(ratio {t_full / t_lmk:.0f}x), normals {t_norm * 1e3:.1f} ms, crop('face') {t_crop * 1e3:.0f} ms, "
          f"export PLY {t_ply * 1e3:.0f} ms, OBJ {t_obj * 1e3:.0f} ms")
    assert t_lmk * 10 < t_full
