"""The fitted mesh a dense fit keeps (fxlab.fitting.result.FittedMesh) and what reuses it.

The dense fit's colour stage computes the fitted vertices and their normals; the fit keeps them
(``DenseFit.mesh``) and the transfer's render of that photo takes them instead of computing them
again. Taking them must change nothing: the render's output is compared bit for bit with a render
that computes the mesh itself, and a mesh of other coefficients must be ignored.
"""
import numpy as np
import pytest

from fxlab.data.synthetic import synthetic_photo
from fxlab.fitting.dense import fit_dense
from fxlab.fitting.result import CORRESPONDENCE_ROWS_KEPT, FittedMesh, correspondence_rows
from fxlab.model.morphable import LandmarkCorrespondence, vertex_normals
from fxlab.transfer import formation
from fxlab.transfer.params import FaceParams
from fxlab.transfer.pipeline import fit_photo, transfer_fits


@pytest.fixture(scope="module")
def photos(model):
    return synthetic_photo(model, 3, size=192), synthetic_photo(model, 4, size=192)


def test_dense_fit_keeps_the_mesh_of_its_coefficients(model, photos):
    ph = photos[0]
    fit = fit_dense(model, ph.image, ph.face.landmarks, refine=False, residual=False)
    m = fit.mesh
    assert isinstance(m, FittedMesh) and m.matches(model, fit.alpha, fit.beta)
    V = model.geometry(fit.alpha, fit.beta)
    # model.geometry sums the bases in float32 through BLAS, whose rounding can depend on its thread
    # count and on the coefficient vector's alignment: 1e-5 mm is float32's epsilon times the
    # ~100 mm size of the sums; a mesh of other coefficients is off by millimetres
    np.testing.assert_allclose(m.vertices, V, rtol=0, atol=1e-5)
    np.testing.assert_allclose(m.normals, vertex_normals(V, model.triangles), rtol=0, atol=1e-5)
    assert not (m.vertices.flags.writeable or m.normals.flags.writeable)
    assert fit.fitted_mesh(model) is m
    # the residual image from the kept mesh equals the one from a recomputed mesh
    from fxlab.fitting.dense import residual_image
    a = residual_image(model, fit, ph.image)
    other = fit.copy()
    other.mesh = None
    b = residual_image(model, other, ph.image)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2]) and a[3] == b[3]
    # other coefficients: the kept mesh is not theirs
    other.mesh = m
    other.beta = np.clip(fit.beta + 0.1, 0.0, 1.0)
    assert not m.matches(model, other.alpha, other.beta)
    assert np.array_equal(other.fitted_mesh(model).vertices, model.geometry(other.alpha, other.beta))


def _render(model, photos, tgt, src):
    formation._MESH_CACHE.clear()  # each render computes (or takes) its meshes afresh
    return transfer_fits(model, photos[0].image, tgt, src, mouth_fill="source", source_image=photos[1].image)[0]


def test_render_with_the_fits_mesh_equals_the_render_without(model, photos):
    tgt, _, _ = fit_photo(model, photos[0].image, photos[0].face.landmarks)
    src, _, _ = fit_photo(model, photos[1].image, photos[1].face.landmarks)
    assert tgt.meta["mesh"].matches(model, tgt.alpha, tgt.beta)

    def bare(p, mesh=None):
        return FaceParams(p.camera, p.alpha, p.beta, p.gamma, p.sh_coeffs, p.albedo,
                          {} if mesh is None else {"mesh": mesh})

    with_mesh = _render(model, photos, tgt, src)
    without = _render(model, photos, bare(tgt), bare(src))
    assert np.array_equal(with_mesh, without)
    # a mesh of other coefficients (the source's, on the target) is ignored
    swapped = _render(model, photos, bare(tgt, src.meta["mesh"]), bare(src, tgt.meta["mesh"]))
    assert np.array_equal(swapped, without)


def test_correspondence_rows_are_kept_and_exact(model):
    rng = np.random.default_rng(0)
    corrs = []
    for _ in range(CORRESPONDENCE_ROWS_KEPT + 1):
        b = rng.uniform(0.1, 1.0, (20, 3))
        corrs.append(LandmarkCorrespondence(rng.integers(0, model.n_triangles, 20), b / b.sum(1, keepdims=True)))
    first = correspondence_rows(model, corrs[0])
    for got, want in zip(first, model.correspondence_basis(corrs[0])):
        assert np.array_equal(got, want) and not got.flags.writeable
    assert correspondence_rows(model, corrs[0])[0] is first[0]
    for c in corrs[1:]:
        correspondence_rows(model, c)
    # the least recently used was dropped: computed again (equal, another array)
    again = correspondence_rows(model, corrs[0])
    assert again[0] is not first[0] and np.array_equal(again[0], first[0])
