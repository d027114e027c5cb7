"""Cold start: each command imports only what it uses (checked in a fresh process)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

#: Heavy optional packages no command below needs.
HEAVY = ("mitsuba", "drjit", "pyvista", "vtk", "matplotlib", "dlib", "face_recognition_models", "moderngl",
         "dask", "skimage")
PROBE = ("import sys, json; from fxlab.cli import main; rc = main(sys.argv[2:]); "
         "print(json.dumps({'rc': rc, 'mods': sorted(m for m in sys.modules if m.split('.')[0] in sys.argv[1].split(',') "
         "or m in sys.argv[1].split(','))}))")


def _modules(argv, cwd, watch=HEAVY, rc=0):
    r = subprocess.run([sys.executable, "-c", PROBE, ",".join(watch)] + [str(a) for a in argv], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["rc"] == rc, r.stderr[-2000:]
    return out["mods"]


@pytest.mark.parametrize("which", ["fit-landmarks", "transfer", "reconstruct"])
def test_commands_import_no_heavy_extras(which, pair_files, tmp_path):
    argv = {
        "fit-landmarks": ["fit-landmarks", "--landmarks", pair_files / "target.json", "--image-size", "256", "256",
                          "--out", tmp_path / "fit.json"],
        "transfer": ["transfer", pair_files / "source.png", pair_files / "target.png", "-o", tmp_path / "o.png",
                     "--landmarks-source", pair_files / "source.json", "--landmarks-target",
                     pair_files / "target.json", "--quiet"],
        "reconstruct": ["reconstruct", pair_files / "target.png", "--landmarks", pair_files / "target.json",
                        "-o", tmp_path / "rec", "--no-refine"],
    }[which]
    assert _modules(argv, tmp_path) == []


def test_a_refused_call_imports_no_fitting_stack(pair_files, tmp_path):
    """Bad options fail before the fitting stack (numba, scipy.linalg) is imported: only the
    invoked command's module is loaded, and its checks come first."""
    watch = ("numpy", "numba", "scipy", "fxlab.fitting", "fxlab.transfer.pipeline", "cv2")
    for argv in (["fit-landmarks", "--landmarks", pair_files / "target.json", "--image-size", "256", "256",
                  "--out", tmp_path / "fit.png"],
                 ["transfer", pair_files / "source.png", pair_files / "target.png", "-o", tmp_path / "o.txt"],
                 ["transfer", pair_files / "source.png", pair_files / "target.png", "-o", tmp_path / "o.png",
                  "--intensity", "-1"],
                 ["transfer-gallery", pair_files / "source.png", pair_files / "target.png", "-o", tmp_path / "g",
                  "--height", "8"]):
        assert _modules(argv, tmp_path, watch=watch, rc=2) == [], argv[0]
    # --help too (argparse exits 0 before main returns)
    probe = ("import sys; from fxlab.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
             "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'numba', 'scipy', 'cv2')))")
    for cmd in ("transfer", "transfer-gallery", "fit-landmarks"):
        r = subprocess.run([sys.executable, "-c", probe, cmd, "--help"], cwd=tmp_path, capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0 and r.stdout.strip().splitlines()[-1] == "[]", (cmd, r.stdout[-500:], r.stderr[-2000:])


def test_the_command_line_sets_one_blas_thread_before_numpy_loads(tmp_path):
    """``import fxlab`` and ``fxlab.cli`` load no NumPy, so the command line's OpenBLAS thread count
    (one, unless the user set one) is in place when NumPy starts OpenBLAS's threads."""
    probe = ("import os, sys, fxlab, fxlab.cli, fxlab.core; print('numpy' in sys.modules, "
             "os.environ.get('OPENBLAS_NUM_THREADS')); import numpy; from threadpoolctl import threadpool_info; "
             "print(sorted({p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas'}))")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["False", "1", "[1]"]
    env["OPENBLAS_NUM_THREADS"] = "2"  # the user's own setting wins
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, env=env)
    assert r.stdout.split()[:2] == ["False", "2"], r.stderr[-2000:]
    # write_json still converts NumPy values once NumPy is loaded
    from fxlab.core.io import read_json, write_json
    write_json(tmp_path / "a.json", {"a": np.arange(2), "b": np.float32(0.5), "c": np.bool_(True)})
    assert read_json(tmp_path / "a.json") == {"a": [0, 1], "b": 0.5, "c": True}


@pytest.fixture(scope="module")
def aot_library():
    """The ahead-of-time kernel library for the current sources (built once per machine and source
    version, about 30 s, as ``scripts/install.sh`` does)."""
    from fxlab.core.numba_cache import ensure_aot

    path = ensure_aot()
    if path is None:
        pytest.skip("the AOT kernel library cannot be built here (numba.pycc needs a C compiler)")
    return path


def test_fit_landmarks_loads_no_jit_no_scipy(aot_library, pair_files, tmp_path):
    """With the AOT kernel library built, a fit from the command line imports neither numba nor
    SciPy (0.6 s and 0.25 s of a cold call), nor any detector or network library, and the fit it
    writes is the JIT's to rounding."""
    argv = ["fit-landmarks", "--landmarks", pair_files / "target.json", "--image-size", "256", "256",
            "--out", tmp_path / "fit.json"]
    watch = ("numba", "llvmlite", "scipy", "onnxruntime", "dlib", "requests", "charset_normalizer",
             "fxlab.render", "mediapipe")
    assert _modules(argv, tmp_path, watch=watch) == []
    aot = json.loads((tmp_path / "fit.json").read_text())
    argv[-1] = tmp_path / "fit_jit.json"
    r = subprocess.run([sys.executable, "-c", PROBE, "numba"] + [str(a) for a in argv], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600, env={**os.environ, "FXLAB_AOT": "0"})
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["mods"], "FXLAB_AOT=0 should use numba's JIT"
    jit = json.loads((tmp_path / "fit_jit.json").read_text())
    for key in ("alpha", "beta"):
        # the same compiled source; rounding differences only (the solver's stopping rule can carry
        # 1e-13 to 1e-10 relative differences into the last iterate)
        np.testing.assert_allclose(aot[key], jit[key], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(aot["camera"]["t"], jit["camera"]["t"], rtol=1e-9)


#: What a default transfer must not load once the AOT library is built: numba's JIT and SciPy
#: (0.6 s and 0.3 s of a cold call) and the optional landmark backends.
TRANSFER_UNUSED = ("numba", "llvmlite", "scipy", "dlib", "face_recognition_models", "mediapipe", "fxlab.data.synthetic")


def _transfer_image(argv, cwd, env=None):
    from fxlab.core.images import read_image

    r = subprocess.run([sys.executable, "-c", PROBE, ",".join(TRANSFER_UNUSED)] + [str(a) for a in argv], cwd=cwd,
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])["mods"], read_image(argv[argv.index("-o") + 1])


def _same_image(a, b):
    # the same compiled source both ways: parameters equal to ~1e-9 relative (the fit test above)
    # move the rendered face by far less than 1e-3 px, below half a level of the 8-bit output except
    # where a value sits at a rounding tie
    assert a.shape == b.shape
    d = np.abs(a.astype(np.float64) - b.astype(np.float64))
    assert np.mean(d > 0.5 / 255) <= 1e-3, (float(d.max()), int(np.count_nonzero(d)))


def test_transfer_loads_no_jit_no_scipy(aot_library, pair_files, tmp_path):
    """With the AOT kernel library built, a default transfer (given landmark files) renders with the
    library's raster kernels: no numba, no SciPy, no synthetic-face generator, and the same output
    image as numba's JIT (``FXLAB_AOT=0``)."""
    argv = ["transfer", pair_files / "source.png", pair_files / "target.png", "-o", tmp_path / "o.png",
            "--landmarks-source", pair_files / "source.json", "--landmarks-target", pair_files / "target.json",
            "--quiet"]
    mods, aot = _transfer_image(argv, tmp_path)
    assert mods == []
    argv[argv.index("-o") + 1] = tmp_path / "o_jit.png"
    mods, jit = _transfer_image(argv, tmp_path, env={**os.environ, "FXLAB_AOT": "0"})
    assert "numba" in mods, "FXLAB_AOT=0 should use numba's JIT"
    _same_image(aot, jit)


def test_transfer_with_detection_loads_no_jit_no_scipy(aot_library, tmp_path):
    """The fully default transfer (landmarks detected on two 512 x 512 photos, as ``fxlab bench``'s
    cold run) loads neither numba nor SciPy either."""
    from fxlab.bench.cold import prepare_photos
    from fxlab.core.errors import InvalidInputError

    try:
        a, b = prepare_photos(tmp_path)
    except InvalidInputError as e:  # the shared photos are not there
        pytest.skip(str(e))
    mods, _ = _transfer_image(["transfer", a, b, "-o", tmp_path / "o.png", "--quiet"], tmp_path)
    assert mods == []
