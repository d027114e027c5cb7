#!/usr/bin/env bash
# Installs everything fxlab needs on a fresh Debian 12 machine (run as root, or with sudo available).
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
# libllvm19: Mitsuba's fast llvm_ad_rgb variant (fxlab points DRJIT_LIBLLVM_PATH at it itself).
# EGL/Mesa: the OpenGL rasteriser backend (moderngl, headless). libxrender1/libgl1: VTK off screen.
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
    libllvm19 libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libosmesa6 libxrender1 libxext6 gcc > /dev/null
python3 -m pip install -q --upgrade pip
python3 -m pip install -q -e ".[dev]"
# the camera, sparse-fit, QP and raster kernels compiled ahead of time (cold `fxlab fit-landmarks` and
# `fxlab transfer` then load no numba; without it they are JIT-compiled as before). Needs a C
# compiler; about a minute. Run it again after changing a kernel file.
python3 -m fxlab.core.numba_cache build || echo "AOT kernel library not built: the kernels use numba's JIT"
python3 -m ipykernel install --user --name python3 > /dev/null
echo "fxlab installed: $(python3 -c 'import fxlab; print(fxlab.__version__)')"
