"""Analytic Jacobians of the sparse fit against finite differences (the default path uses none)."""
import numpy as np
import pytest

import fxlab
from fxlab.camera import Camera
from fxlab.fitting import SparseSettings, synthetic_face
from fxlab.fitting.sparse import _Problem, _cam_vector, _camera_from, _data_block, _lazy


@pytest.fixture(scope="module")
def model():
    return fxlab.load_model()


def _fd(fun, x, h):
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x); e[i] = h[i]
        cols.append((fun(x + e) - fun(x - e)) / (2 * h[i]))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("robust", [None, "huber"])
def test_data_jacobian_against_central_differences(model, robust):
    face = synthetic_face(model, 3, noise_px=2.0)
    s = SparseSettings(landmark_sigma=1.5, robust=robust, huber_k=1.0)
    L = face.noisy.copy()
    L[5] += 25.0  # an outlier, so Huber has both branches
    prob = _Problem(model, L, np.linspace(0.5, 1.5, 68), s)
    rng = np.random.default_rng(2)
    alpha, beta = 0.5 * rng.standard_normal(model.n_identity), rng.uniform(0, 1, model.n_expression)
    cam0 = face.camera.copy()
    cam0.rvec += 0.05
    x0 = np.r_[_cam_vector(cam0), alpha, beta]
    K = model.n_identity

    def parts(x):
        return _data_block(prob, _camera_from(cam0, x[:7]), prob.points(x[7:7 + K], x[7 + K:]), True, True)

    r, J, e = parts(x0)
    h = np.r_[1e-6 * np.ones(3), 1e-7, 1e-7, 1e-6, 1e-6, 1e-4 * np.ones(len(x0) - 7)]
    if robust is None:
        J_fd = _fd(lambda x: parts(x)[0], x0, h)
        # central differences are exact to O(h^2): relative to the column scale
        scale = np.max(np.abs(J_fd), axis=0) + 1e-12
        assert np.max(np.abs(J - J_fd) / scale) < 1e-5
        assert e == pytest.approx(r @ r, rel=1e-12)
    else:
        # IRLS: the re-weighted residuals give the exact gradient of the robust energy
        g_fd = _fd(lambda x: np.array([parts(x)[2]]), x0, h)[0]
        g = 2.0 * J.T @ r
        assert np.max(np.abs(g - g_fd)) < 1e-4 * np.max(np.abs(g_fd))


def test_camera_vector_round_trip():
    cam = Camera(rvec=[0.1, 0.2, -0.3], t=[12, -7, 650], focal_px=1400, width=640, height=480, cx=319.5, cy=239.5)
    back = _camera_from(cam, _cam_vector(cam))
    np.testing.assert_allclose(back.t, cam.t, rtol=1e-12)
    np.testing.assert_allclose(back.rvec, cam.rvec)
    assert back.focal_px == pytest.approx(cam.focal_px)


@pytest.mark.parametrize("robust", [None, "huber"])
@pytest.mark.parametrize("rvec", [(0.3, -0.5, 0.1), (0.0, 0.0, 0.0), (1e-9, 0.0, 0.0)])
def test_compiled_data_block_matches_camera_jacobians(model, robust, rvec):
    """The solver loop's kernel gives the residuals, energy and shape Jacobian that the camera's
    public projection and Jacobians give, with the Huber weights written out here, to round-off."""
    from fxlab.fitting.sparse import _CamParams

    face = synthetic_face(model, 4, noise_px=2.0)
    L = face.noisy.copy()
    L[40] += 20.0  # an outlier: both Huber branches
    s = SparseSettings(robust=robust, huber_k=1.0)
    w = np.linspace(0.5, 1.5, 68)
    prob = _Problem(model, L, w, s)
    cam = face.camera.copy()
    cam.rvec = np.array(rvec)
    X = prob.points(face.alpha, face.beta)
    jac = cam.jacobians(X)
    d = jac["uv"] - L
    e = np.linalg.norm(d, axis=1)
    k = s.huber_k * s.landmark_sigma
    if robust == "huber":
        h, rho = np.minimum(1.0, k / e), np.where(e <= k, e * e, 2 * k * e - k * k)
    else:
        h, rho = np.ones(68), e * e
    sw = np.sqrt(prob.w * h) / s.landmark_sigma
    r_ref = (d * sw[:, None]).reshape(-1)
    J_shape = (np.einsum("nac,nck->nak", jac["d_points"], prob.Es) * sw[:, None, None]).reshape(136, -1)
    J_rvec = (jac["d_rvec"] * sw[:, None, None]).reshape(136, 3)
    for want_cam, want_shape in ((True, True), (True, False), (False, True)):
        r, J, en = _data_block(prob, _CamParams(cam, _cam_vector(cam)), X, want_cam, want_shape)
        np.testing.assert_allclose(r, r_ref, rtol=1e-9, atol=1e-9)
        assert en == pytest.approx(float(np.sum(prob.w * rho)) / s.landmark_sigma ** 2, rel=1e-10)
        if want_shape:
            np.testing.assert_allclose(J[:, -J_shape.shape[1]:], J_shape, rtol=1e-8, atol=1e-9 * np.abs(J_shape).max())
        if want_cam:
            np.testing.assert_allclose(J[:, :3], J_rvec, rtol=1e-8, atol=1e-9 * np.abs(J_rvec).max())
        # the solver's path: the points formed from the bases inside the kernel, the Jacobian on demand
        rl, Jl, el = _lazy(prob, _CamParams(cam, _cam_vector(cam)), prob.mu, np.r_[face.alpha, face.beta], want_cam,
                           want_shape)
        np.testing.assert_allclose(rl, r, rtol=1e-9, atol=1e-9)
        assert el == pytest.approx(en, rel=1e-10)
        np.testing.assert_allclose(Jl(), J, rtol=1e-8, atol=1e-9 * np.abs(J).max())


# The kernel calls compared, written once: run in this process on the AOT library's functions and
# in a child process (FXLAB_AOT=0) on the JIT's.
_CALLS = """
import numpy as np

def run_kernels(rodrigues, project, box_qp, data, pick, d):
    out = {}
    for i in range(3):
        out[f"rod{i}_0"], out[f"rod{i}_1"] = rodrigues(d[f"rvec{i}"])
    for j, a in enumerate(project(d["prv"], d["t"], 600.0, 255.5, 250.0, d["X"])):
        out[f"proj_{j}"] = a
    out["qp"] = box_qp(d["H"], d["g"], np.zeros(30), np.ones(30), np.full(30, 0.5), 50, 1e-10)
    for h in (0.0, 1.5):
        for x in (np.zeros(0), d["x"]):  # the points given, and formed from the bases in the kernel
            r = data(d["prv"], d["t"], 600.0, 255.5, 250.0, d["X"], d["Es"], d["idx"], x, d["L"], d["w"], 2.0, h, True,
                     True, True)
            k = f"data{h}_{len(x)}"
            out[k + "_0"], out[k + "_1"], out[k + "_2"] = r[0], r[1], np.array(r[2])
            r0 = data(d["prv"], d["t"], 600.0, 255.5, 250.0, d["X"], d["Es"], d["idx"], x, d["L"], d["w"], 2.0, h, True,
                      True, False)
            assert r0[1].shape == (0, 0) and np.array_equal(r0[0], r[0]) and r0[2] == r[2]
    R, _ = rodrigues(d["prv"])
    for front_cos in (0.0, -2.0):  # camera-facing entries, and none facing
        out[f"pick{front_cos}"] = pick(np.ascontiguousarray(R), d["t"], 600.0, 255.5, 250.0, d["X"], d["nrm"],
                                       d["slot"], d["valid"], d["out"], front_cos)
    return out
"""

_JIT_SIDE = _CALLS + """
import sys
from fxlab.camera import kernels as ck
from fxlab.fitting import contour, solver, sparse
assert "numba" in sys.modules
out = run_kernels(ck.rodrigues_with_jacobian, ck.project_with_jacobians, solver._pn_kernel, sparse._data_kernel,
                  contour._pick_kernel, dict(np.load(sys.argv[1])))
np.savez(sys.argv[2], **out)
"""


def test_aot_library_kernels_equal_the_jit_ones(tmp_path):
    """The ahead-of-time library and numba's JIT (a child process with ``FXLAB_AOT=0``) compile the
    same source: equal results to rounding on random inputs, including Rodrigues' small-angle
    branch, both branches of the Huber weight and both branches of the contour pick."""
    import os
    import subprocess
    import sys

    from fxlab.core.numba_cache import aot_library, ensure_aot

    if ensure_aot() is None:
        pytest.skip("the AOT kernel library cannot be built here (numba.pycc needs a C compiler)")
    lib = aot_library()
    assert lib is not None
    rng = np.random.default_rng(11)
    A = rng.normal(size=(80, 30))
    d = {"rvec0": np.zeros(3), "rvec1": np.array([1e-9, -2e-9, 0.0]), "rvec2": rng.normal(size=3),
         "prv": rng.normal(size=3) * 0.3, "t": np.array([5.0, -3.0, 450.0]), "X": rng.normal(size=(50, 3)) * 60,
         "H": A.T @ A + np.eye(30), "g": rng.normal(size=30) * 10, "L": rng.normal(size=(50, 2)) * 100 + 256,
         "w": rng.uniform(0.5, 1, 50), "Es": rng.normal(size=(70, 3, 20)).astype(np.float32), "x": rng.normal(size=20) * 0.5,
         "idx": rng.integers(0, 70, size=50)}  # each point's rows of the bases, as a contour choice picks them
    d["L"][:5] += 40.0  # outliers: the Huber branch
    d["nrm"] = rng.normal(size=(50, 3))
    d["slot"] = rng.integers(0, 50, size=(8, 12))
    d["valid"] = rng.uniform(size=(8, 12)) < 0.7
    d["out"] = rng.normal(size=(8, 3))
    np.savez(tmp_path / "in.npz", **d)
    r = subprocess.run([sys.executable, "-c", _JIT_SIDE, str(tmp_path / "in.npz"), str(tmp_path / "out.npz")],
                       capture_output=True, text=True, timeout=600, env={**os.environ, "FXLAB_AOT": "0"})
    assert r.returncode == 0, r.stderr[-2000:]
    jit = np.load(tmp_path / "out.npz")
    ns = {}
    exec(_CALLS, ns)
    got = ns["run_kernels"](lib.kernels__rodrigues_with_jacobian, lib.kernels__project_with_jacobians,
                            lib.solver__pn_kernel, lib.sparse__data_kernel, lib.contour__pick_kernel, d)
    assert set(got) == set(jit.files)
    for k, v in got.items():
        np.testing.assert_allclose(v, jit[k], rtol=1e-13, atol=1e-12, err_msg=k)


@pytest.mark.parametrize("sigma, f32", [(2.0, True), (0.05, False)])
def test_normal_matrix_precision(model, sigma, f32):
    """The normal matrix: camera rows and columns in float64; the shape block in float32 at the
    default noise (rounding within eps32 * sqrt(rows) of the block's largest entry), and formed in
    float64, exactly, when a small sigma lets the data term swamp the priors."""
    from fxlab.fitting.sparse import F32_STEP_ERROR, _normal_matrix
    face = synthetic_face(model, 1, noise_px=1.0)
    s = SparseSettings(landmark_sigma=sigma)
    prob = _Problem(model, face.noisy, np.ones(68), s)
    cam = face.camera
    r, J, _ = _data_block(prob, cam, prob.points(face.alpha, face.beta), True, True)
    p = prob.shape_priors()[0]
    H = _normal_matrix(J, 7, float(p.min()))
    ref = J.T @ J
    assert np.array_equal(H, H.T)
    np.testing.assert_allclose(H[:7], ref[:7], rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    Hs, Rs = H[7:, 7:], ref[7:, 7:]
    trace_bound = np.finfo(np.float32).eps * np.trace(Rs) / p.min()
    assert (trace_bound <= F32_STEP_ERROR) == f32
    err = np.abs(Hs - Rs).max()
    if f32:
        assert 0 < err <= np.finfo(np.float32).eps * np.sqrt(J.shape[0]) * np.abs(Rs).max()
    else:
        assert err <= 1e-12 * np.abs(Rs).max()


_CPUINFO = """processor\t: 0
vendor_id\t: GenuineIntel
cpu family\t: 6
model\t\t: 85
flags\t\t: fpu sse sse2 avx avx2 fma {extra}

processor\t: 1
"""


def test_aot_library_names_the_cpu(monkeypatch, tmp_path):
    """The AOT library is compiled for the CPU it is built on: its file name's CPU part changes
    with the instruction-set flags and numba's CPU variables, not with microcode or virtual-machine
    flags, and a build removes only its own CPU's older libraries."""
    from fxlab.core import numba_cache as nc
    ident = nc._cpu_identity
    assert ident(_CPUINFO.format(extra="")) == ident(_CPUINFO.format(extra="md_clear flush_l1d arch_capabilities"))
    assert ident(_CPUINFO.format(extra="avx512f")) != ident(_CPUINFO.format(extra=""))
    keys = set()
    for cpu in ("GenuineIntel|6|85|sse2 avx2 fma", "GenuineIntel|6|85|sse2", None):
        monkeypatch.setattr(nc, "host_cpu_id", lambda cpu=cpu: cpu)
        keys.add(nc.cpu_key())
    monkeypatch.setattr(nc, "host_cpu_id", lambda: "GenuineIntel|6|85|sse2")
    monkeypatch.setenv("NUMBA_CPU_NAME", "generic")
    keys.add(nc.cpu_key())
    assert len(keys) == 4 and "generic" in keys
    monkeypatch.delenv("NUMBA_CPU_NAME")

    monkeypatch.setattr(nc, "cache_dir", lambda sub: tmp_path)
    monkeypatch.setattr(nc, "host_cpu_id", lambda: "cpu B")
    final = nc.aot_path("1" * 16)
    assert final.name.startswith(f"fxlab_kernels_{'1' * 16}_{nc.cpu_key()}.")
    suffix = final.name[final.name.index("."):]
    files = {n: tmp_path / n for n in (final.name, f"fxlab_kernels_{'1' * 16}_{nc.cpu_key()}.cpu",
                                       f"fxlab_kernels_{'0' * 16}_{nc.cpu_key()}{suffix}",
                                       f"fxlab_kernels_{'0' * 16}_{nc.cpu_key()}.cpu",
                                       f"fxlab_kernels_{'0' * 16}_0badc0de{suffix}")}
    for f in files.values():
        f.write_text("")
    nc._remove_stale(final)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [final.name, f"fxlab_kernels_{'1' * 16}_{nc.cpu_key()}.cpu", f"fxlab_kernels_{'0' * 16}_0badc0de{suffix}"])


def test_kernels_read_the_chosen_contour_rows(model):
    """After a contour choice the kernels read each landmark's bases through its cache row
    (``corr``), without copying them: the same residuals, Jacobian and points as the bases gathered
    into one array per landmark."""
    from fxlab.fitting import contour
    from fxlab.fitting.sparse import _CamParams, _data_kernel

    face = synthetic_face(model, 3, noise_px=1.0)
    cam = face.camera.copy()
    cam.rvec = np.array([0.1, 0.6, 0.0])  # turned: the far side's jaw points move to the silhouette
    prob = _Problem(model, face.noisy, np.ones(68), SparseSettings())
    new = contour.choose_contour(prob.cache, cam, face.alpha, face.beta)
    assert np.count_nonzero(new != prob.corr) >= 3
    prob.set_correspondence(new)
    x = np.r_[face.alpha, face.beta]
    Es = prob.Es  # gathered: row n is landmark n's
    np.testing.assert_allclose(prob.points(face.alpha, face.beta),
                               prob.cache.mean[new] + np.einsum("nak,k->na", Es, x), rtol=1e-12, atol=1e-9)
    cp = _CamParams(cam, _cam_vector(cam))
    r, Jf, e = _lazy(prob, cp, prob.mu, x, True, True)
    ref = _data_kernel(cp.rvec, cp.t, cp.focal_px, cp.cx, cp.cy, prob.mu, np.ascontiguousarray(Es),
                       np.arange(68, dtype=np.int64), x, prob.L, prob.w, 2.0, 0.0, True, True, True)
    np.testing.assert_allclose(r, ref[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Jf(), ref[1], rtol=1e-12, atol=1e-12 * np.abs(ref[1]).max())
    assert e == pytest.approx(ref[2], rel=1e-12)
