"""Put the facial expression of the SOURCE photo onto the face in the TARGET photo.

Example::

    fxlab transfer smile.jpg neutral.jpg -o out.png --regions mouth --intensity 0.8 --figure fig.png

Stages and their times are printed as they finish; the output (and the figure) are written
atomically, so a failed run never leaves a half-written file.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ..core.errors import InvalidInputError

_OUT_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".ppm")


def add_arguments(p):
    p.add_argument("source", help="photo whose expression is transferred")
    p.add_argument("target", help="photo whose face receives the expression")
    p.add_argument("-o", "--output", required=True, help="output image (PNG, JPEG, ...)")
    p.add_argument("--intensity", type=float, default=1.0, help="amount of the source expression (default 1)")
    p.add_argument("--regions", nargs="+", choices=["brows", "eyes", "mouth", "jaw"], default=None,
                   help="transfer only these expression groups (default: all)")
    p.add_argument("--mode", choices=["replace", "relative"], default="replace",
                   help="replace the target's expression (default) or add the source's change")
    p.add_argument("--refine", action="store_true", help="photometric refinement of both fits")
    p.add_argument("--sparse-only", action="store_true", help="skip the colour/lighting fit")
    p.add_argument("--composite", choices=["pyramid", "poisson", "alpha"], default="pyramid",
                   help="blending method (default: Laplacian pyramid)")
    p.add_argument("--mouth-fill", choices=["model", "source"], default="source",
                   help="fill a newly opened mouth from the source photo (default) or the model")
    p.add_argument("--no-outline", action="store_true",
                   help="do not bound the change by the target's landmark face outline")
    p.add_argument("--landmarks-source", metavar="L.json", help="landmarks of the source (JSON or .pts)")
    p.add_argument("--landmarks-target", metavar="L.json", help="landmarks of the target (JSON or .pts)")
    p.add_argument("--model", metavar="PATH", help="face model file (default: ICT-FaceKit light)")
    p.add_argument("--figure", metavar="FIG.png", help="also write a figure: source, target, output, meshes")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _check_output(path):
    path = Path(path)
    if path.suffix.lower() not in _OUT_SUFFIXES:
        raise InvalidInputError(f"output {path} needs an image suffix ({', '.join(_OUT_SUFFIXES)})")
    if path.exists() and path.is_dir():
        raise InvalidInputError(f"output {path} is a folder; give a file name such as out.png")
    return path


def run(args):
    from ..core.images import write_image
    from ..model import load_model
    from ..transfer.pipeline import STAGE_LABELS, transfer_expression

    out = _check_output(args.output)
    if args.figure:
        _check_output(args.figure)
    if not (args.intensity >= 0):
        raise InvalidInputError(f"--intensity must be >= 0, got {args.intensity}")
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    t0 = time.perf_counter()
    model = load_model(args.model) if args.model else load_model()
    log(f"model: {model.name} ({(time.perf_counter() - t0) * 1e3:.0f} ms)")

    def progress(stage, ms):
        key = stage.split(" (")[0]
        label = STAGE_LABELS.get(key, key)
        rest = stage[len(key):]
        log(f"  {label}{rest}: {ms:.0f} ms")

    res = transfer_expression(args.source, args.target, model=model,
                              landmarks_source=args.landmarks_source, landmarks_target=args.landmarks_target,
                              intensity=args.intensity, regions=args.regions, mode=args.mode,
                              refine=args.refine, dense=not args.sparse_only,
                              composite_method=args.composite, mouth_fill=args.mouth_fill,
                              use_outline=not args.no_outline, progress=progress)
    write_image(out, res.image)
    log(f"wrote {out} ({res.image.shape[1]}x{res.image.shape[0]})")
    if args.figure:
        from ..core.images import read_image
        fig = transfer_figure(model, read_image(args.source), read_image(args.target), res)
        write_image(args.figure, fig)
        log(f"wrote {args.figure}")
    log(res.timing_table())
    return 0


def transfer_figure(model, source, target, result, height=384):
    """One row: source with its fit, target with its fit, output, output mesh (sRGB float32)."""
    import cv2
    import numpy as np
    from ..transfer.render import draw_fit as _fit_overlay

    panels = [_fit_overlay(model, source, result.fit_source), _fit_overlay(model, target, result.fit_target),
              result.image, _fit_overlay(model, result.image, result.params, colour=(0.9, 0.6, 0.3))]
    rows = []
    for p in panels:
        h, w = p.shape[:2]
        rows.append(cv2.resize(np.asarray(p, np.float32), (max(1, int(round(w * height / h))), height),
                               interpolation=cv2.INTER_AREA))
    return np.concatenate(rows, axis=1)


if __name__ == "__main__":  # pragma: no cover
    from . import main
    sys.exit(main(["transfer"] + sys.argv[1:]))
