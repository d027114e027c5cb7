"""fxlab.render.mitsuba_setup: LLVM path, variant choice and fallback (each case in a fresh process)."""
import os
import subprocess
import sys
from pathlib import Path

from fxlab.render import mitsuba_setup

REPO = Path(__file__).resolve().parents[1]
CODE = ("import os, warnings; warnings.simplefilter('always')\n"
        "from fxlab.render.mitsuba_setup import init_mitsuba\n"
        "v = init_mitsuba(); import mitsuba as mi\n"
        "print('VARIANT', v, mi.variant(), os.environ.get('DRJIT_LIBLLVM_PATH'))\n")


def _run(env_changes):
    env = dict(os.environ)
    env.pop("DRJIT_LIBLLVM_PATH", None)
    env.pop(mitsuba_setup.ENV_VARIANT, None)
    env.update(env_changes)
    r = subprocess.run([sys.executable, "-c", CODE], cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    line = [x for x in r.stdout.splitlines() if x.startswith("VARIANT")][-1].split()
    return line[1], line[2], line[3], r.stderr


def test_llvm_path_set_and_llvm_preferred():
    v, active, path, _ = _run({})
    assert v == active
    if os.path.exists(mitsuba_setup.DEBIAN_LIBLLVM):
        assert path == mitsuba_setup.DEBIAN_LIBLLVM
        assert v == "llvm_ad_rgb"
    else:
        assert v in ("llvm_ad_rgb", "scalar_rgb")


def test_falls_back_to_scalar_with_a_warning():
    v, active, path, err = _run({"DRJIT_LIBLLVM_PATH": "/nonexistent/libLLVM.so"})
    assert path == "/nonexistent/libLLVM.so"  # a user's setting is never overwritten
    assert v == active == "scalar_rgb"
    assert "using scalar_rgb" in err


def test_variant_forced_by_environment():
    v, active, _, _ = _run({mitsuba_setup.ENV_VARIANT: "scalar_rgb"})
    assert v == active == "scalar_rgb"
