"""Rebuild the landmark-to-surface correspondences shipped in ``fxlab/model/data/``.

Registers MediaPipe's canonical face mesh to the face model (``mediapipe478``), starts ``ibug68``
from the model's landmark vertices, and calibrates both on ``data_synth`` Mitsuba renders with
known geometry, running each scheme's detector on them (see :mod:`fxlab.model.correspondence`),
then measures the detector's noise around the calibrated places on the same renders (per-point
weights and the fit's noise level, :func:`fxlab.model.correspondence.detector_noise`);
on the same renders it fits the gains from MediaPipe's blendshape scores to the model's
expression weights (``blendshape_gain.json``, :func:`fxlab.fitting.expression_prior.calibrate_gain`).
The same arguments give the same files.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError
from ..fitting import expression_prior as EP
from ..landmarks.mediapipe_backend import resolve_mediapipe_dir

#: The calibration renders of the shipped files: ``python -m data_synth generate`` with these.
RENDER_SEED = 1201
RENDER_COUNT = 96
RENDER_SIZE = 512
RENDER_SPP = 8


def add_arguments(p):
    p.add_argument("--scheme", choices=["mediapipe478", "ibug68", "all"], default="all")
    p.add_argument("--out", default=None, help="output folder (default: fxlab/model/data/, the shipped files)")
    p.add_argument("--renders", default=None,
                   help="a data_synth folder to calibrate on (default: render one with the shipped settings)")
    p.add_argument("--no-calibration", action="store_true", help="registration only")
    p.add_argument("--mediapipe", default=None, help="folder with MediaPipe's files (canonical_face_model.obj)")
    p.add_argument("--model", default=None, help="face model file")


def make_renders(folder, *, n=RENDER_COUNT, seed=RENDER_SEED, size=RENDER_SIZE, spp=RENDER_SPP):
    """Render the calibration set with ``data_synth`` into ``folder`` (deterministic)."""
    r = subprocess.run([sys.executable, "-m", "data_synth", "generate", "--n", str(n), "--seed", str(seed),
                        "--size", str(size), "--spp", str(spp), "--out", str(folder), "--no-progress"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise InvalidInputError(f"data_synth could not render the calibration set: {r.stderr.strip()[-400:]}")
    return Path(folder)


def detector_for(scheme, mediapipe=None):
    """``detect(image) -> (points (n, 2) px, scores (52,) or None) or None`` for a scheme: dlib for
    ``ibug68``, MediaPipe's landmarker (points and blendshape scores) for ``mediapipe478``; the
    largest face in either case."""
    from ..core.errors import NoFaceError
    from ..core.images import to_uint8
    from ..landmarks import detect_landmarks

    if scheme == "ibug68":
        def detect(image):
            try:
                return detect_landmarks(image, backend="dlib").points, None
            except NoFaceError:
                return None
        return detect
    from ..landmarks.mediapipe_backend import get_landmarker
    lm = get_landmarker(mediapipe)

    def detect(image):
        faces = lm(to_uint8(image))
        if not faces:
            return None
        big = max(faces, key=lambda f: (f["box"][2] - f["box"][0]) * (f["box"][3] - f["box"][1]))
        return big["points"][:, :2], big["blendshapes"]
    return detect


def run(args):
    from ..data import load_dataset
    from ..model import load_model
    from ..model import correspondence as C
    model = load_model(args.model)
    schemes = C.SCHEMES if args.scheme == "all" else (args.scheme,)
    out = Path(args.out) if args.out else C.DATA_DIR
    tmp = None
    ds = None
    if not args.no_calibration:
        if args.renders:
            folder = Path(args.renders)
        else:
            tmp = tempfile.TemporaryDirectory(prefix="fxlab_calib_")
            print(f"rendering {RENDER_COUNT} calibration faces (data_synth seed {RENDER_SEED}) ...", flush=True)
            folder = make_renders(tmp.name)
        ds = load_dataset(folder)
    try:
        for scheme in schemes:
            # the model layer takes the folder; finding it is the landmark backend's job
            mp = resolve_mediapipe_dir(args.mediapipe) if scheme == "mediapipe478" else None
            corr = C.registered_correspondence(model, scheme, mediapipe=mp)
            if ds is not None:
                detect = detector_for(scheme, args.mediapipe)
                found = [(s, detect(s.image)) for s in ds]
                found = [(s, d) for s, d in found if d is not None]
                samples = [(s.camera, s.alpha_id, s.beta, d[0], np.all(np.isfinite(d[0]), axis=1)) for s, d in found]
                corr, info = C.calibrated_correspondence(model, corr, samples)
                # the detector's noise around the calibrated places: per-point weights and the
                # fit's noise level (a likelihood measured on the same renders)
                corr = C.with_noise_model(corr, C.detector_noise(model, corr, samples))
                if scheme == "mediapipe478":
                    table = EP.calibrate_gain(model.expression_names, np.array([d[1] for _, d in found]),
                                              np.array([s.beta for s, _ in found]))
                    g = EP.write_gain(table, out / EP.GAIN_PATH.name, renders=str(len(found)),
                                      procedure="data_synth realistic renders, MediaPipe scores vs true beta")
                    print(f"blendshape gains from {len(found)} renders -> {g}")
            path = corr.save(out / f"correspondence_{scheme}.npz")
            print(f"{scheme}: {corr.n_points} points, {corr.meta} -> {path}")
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0
