"""PyVista helpers and the model explorer (off screen; the update logic without a browser)."""
import numpy as np
import pytest

import fxlab
from fxlab.model import loaders

pytest.importorskip("pyvista")
from fxlab.viz import mesh3d  # noqa: E402

needs_ict = pytest.mark.skipif(not loaders.DEFAULT_MODEL.is_file(), reason="ICT-FaceKit file not available")


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model(loaders.DEFAULT_MODEL)


def _square():
    v = np.array([[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0.0]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_polydata():
    v, t = _square()
    m = mesh3d.polydata(v, t, colors=np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1.0]]), scalars=[0, 1, 2, 3])
    assert m.n_points == 4 and m.n_cells == 2
    np.testing.assert_array_equal(m.regular_faces, t)
    np.testing.assert_array_equal(m.point_data["RGB"][0], [255, 0, 0])
    np.testing.assert_array_equal(m.point_data["scalars"], [0, 1, 2, 3])
    with pytest.raises(fxlab.FxlabError):
        mesh3d.polydata(v, t + 3)


def test_show_mesh_image():
    v, t = _square()
    img = mesh3d.show_mesh(v, t, colors=np.tile([0.0, 0.0, 1.0], (4, 1)), landmarks=v[:1], window_size=(200, 160))
    assert img.shape == (160, 200, 3) and img.dtype == np.uint8
    # the blue square fills the middle of the frontal view; the background is white
    assert img[80, 100, 2] > 100 and img[80, 100, 0] < 80
    assert np.all(img[2, 2] > 240)
    # the landmark sphere (crimson) sits at the lower left corner of the square (-x is image left, -y down)
    red = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 100)
    ys, xs = np.nonzero(red)
    assert len(xs) > 5 and xs.mean() < 100 and ys.mean() > 80


def test_landmark_spheres():
    pts = np.array([[0, 0, 0], [10, 0, 0.0]])
    s = mesh3d.landmark_spheres(pts, radius=2.0)
    c = np.asarray(s.points)
    # two spheres of radius 2 mm
    d = np.linalg.norm(c[:, None, :] - pts[None], axis=2).min(axis=1)
    np.testing.assert_allclose(d, 2.0, atol=1e-5)          # every vertex on one of the spheres
    assert (c[:, 0] < 5).sum() == (c[:, 0] > 5).sum()


@needs_ict
def test_region_colors_and_plot_model(model):
    c, legend = mesh3d.region_colors(model)
    np.testing.assert_array_equal(c[model.vertex_regions["teeth"]][0], mesh3d.REGION_PALETTE["teeth"])
    np.testing.assert_array_equal(c[model.vertex_regions["iris_left"]][0], mesh3d.REGION_PALETTE["iris_left"])
    assert c[model.vertex_regions["eyeball_left"]].tolist().count(list(mesh3d.REGION_PALETTE["iris_left"])) == \
        len(model.vertex_regions["iris_left"])
    names = [n for n, _ in legend]
    assert "iris" in names and "iris_left" not in names
    img = mesh3d.plot_model(model, color_by="regions", window_size=(240, 240))
    assert img.shape == (240, 240, 3)
    fg = np.any(img < 235, axis=2)
    assert 0.15 < fg.mean() < 0.8                  # a head, not an empty or a full frame
    # the face's regions colour the middle of the frontal view: skin tones, red > blue
    mid = img[90:150, 100:140].reshape(-1, 3).astype(float).mean(axis=0)
    assert mid[0] > mid[2] + 30


@needs_ict
def test_model_explorer_updates_without_browser(model):
    from fxlab.viz.model_explorer import ModelExplorer
    ex = ModelExplorer(model, n_identity=3, mode="static", window_size=(200, 200))
    assert set(ex.sliders) >= {"id0", "id1", "id2", "jawOpen", "mouthSmile_L", "eyeBlink_L", "browInnerUp_L"}
    img0 = ex.update()
    np.testing.assert_allclose(ex.mesh.points, model.mean, atol=1e-4)
    png0 = ex.image.value
    # one slider change = one update, the mesh follows the model
    n = ex.n_updates
    ex.sliders["jawOpen"].value = 1.0
    assert ex.n_updates == n + 1
    beta = model.expression_vector(jawOpen=1.0)
    np.testing.assert_allclose(ex.mesh.points, model.geometry(None, beta), atol=1e-3)
    assert ex.image.value != png0
    # set() changes many sliders with a single render
    n = ex.n_updates
    img = ex.set(identity={0: 2.0, 2: -1.0}, mouthSmile_L=0.5)
    assert ex.n_updates == n + 1
    a = np.zeros(model.n_identity)
    a[[0, 2]] = [2.0, -1.0]
    beta = model.expression_vector(jawOpen=1.0, mouthSmile_L=0.5)
    np.testing.assert_allclose(ex.mesh.points, model.geometry(a, beta), atol=1e-3)
    alpha, b = ex.coefficients()
    np.testing.assert_allclose(alpha, a)
    np.testing.assert_allclose(b, beta)
    # the landmark spheres move with the face: their centroid is the landmarks' centroid
    np.testing.assert_allclose(np.asarray(ex.landmark_mesh.points).mean(axis=0),
                               model.geometry(a, beta)[model.landmark_ids].mean(axis=0), atol=1e-3)
    assert np.abs(img.astype(int) - img0.astype(int)).mean() > 0.5    # the picture changed
    ex.reset()
    np.testing.assert_allclose(ex.mesh.points, model.mean, atol=1e-4)
    with pytest.raises(fxlab.FxlabError, match="no slider"):
        ex.set(tongueOut=1.0)
    w = ex.widget()
    assert w.children[1] is ex.image
    ex.close()


def test_gallery_row_and_mouth_crop():
    """A gallery row holds four panels of the given height; the mouth crop is the lips at 2x."""
    from fxlab.viz.gallery import gallery_row, mouth_crop
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 1, (200, 160, 3)).astype(np.float32)
    L = np.zeros((68, 2))
    L[48:68] = np.column_stack([np.linspace(60, 100, 20), np.full(20, 150.0)])
    L[48], L[54] = [60, 150], [100, 150]
    crop = mouth_crop(img, L, zoom=2.0)
    assert crop.shape == (2 * 32, 2 * 64, 3)
    # nearest-neighbour zoom: each source pixel becomes a 2x2 block
    assert np.array_equal(crop[0::2, 0::2], crop[1::2, 1::2])
    row = gallery_row(img, img, img, L, height=100)
    assert row.shape[0] == 100 and row.shape[1] == 3 * 80 + 200 + 3 * 4
