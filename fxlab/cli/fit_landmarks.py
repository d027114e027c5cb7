"""Fit camera, identity and expression of the face model to a photo's landmarks (the sparse fit).

Examples:
  fxlab fit-landmarks --landmarks photo.json --out photo_fit.json
  fxlab fit-landmarks --landmarks photo.pts --image-size 640 480 --out photo_fit.json
  fxlab fit-landmarks --landmarks photo.json --out fit.json --jaw fixed --init seed
  fxlab fit-landmarks --landmarks photo.json --out fit.json --robust huber

L.json is fxlab's landmark JSON (what ``fxlab landmarks`` writes: 68 iBUG points, or MediaPipe's
478, which are fitted as their 68 iBUG points) or {"landmarks": [[x, y], ... 68 points]} in pixels
(x right, y down, origin at the top-left pixel's centre), optionally with "image_size" [W, H],
"weights" (one number a point) and "visible" (booleans; invisible points get weight 0); an iBUG
.pts file also works. The image size is the file's "image_size" unless --image-size gives it (a
file that stores another size is refused); a file without one (.pts) needs --image-size.
FIT.json holds camera (R 3x3 model->camera, t in mm, focal_px, principal_point, units), alpha,
beta, expression_names, landmarks_fit, rmse_px and timings_ms.
"""
from __future__ import annotations

import math

from ..core.errors import InvalidInputError
from ..core.outputs import check_output_file


def add_arguments(p):
    p.add_argument("--landmarks", required=True, metavar="L.json",
                   help="landmarks in pixels: fxlab JSON (68 or MediaPipe's 478 points) or an iBUG .pts file")
    p.add_argument("--image-size", type=int, nargs=2, default=None, metavar=("W", "H"),
                   help="width and height of the image the landmarks belong to (pixels); default: the "
                        "image_size stored in L.json (needed for files without one, e.g. .pts); a file "
                        "made for another size is refused")
    p.add_argument("--model", metavar="PATH", help="face model file (default: the ICT-FaceKit file in ../shared)")
    p.add_argument("--out", required=True, metavar="FIT.json", help="write the fit here (JSON)")
    p.add_argument("--landmark-sigma", type=float, default=None, metavar="PX",
                   help="assumed landmark noise in pixels; weighs the data against the priors (default 2.0, "
                        "suits detector landmarks on photos)")
    p.add_argument("--jaw", choices=("contour", "fixed"), default="contour",
                   help="jaw points: match the silhouette of a turned head (contour, default) or fixed vertices")
    p.add_argument("--init", choices=("pnp", "seed"), default="pnp",
                   help="initial camera: SQPnP with a field-of-view search (default) or the seed's frontal guess")
    p.add_argument("--robust", choices=("huber",), default=None, help="robust loss for outlying landmarks")
    p.add_argument("--focal-px", type=float, default=None, metavar="F",
                   help="known focal length in pixels (default: estimated)")


#: Largest accepted ``--image-size`` side (pixels) and focal-length range relative to the image.
MAX_SIDE = 100_000
FOCAL_RANGE = (0.05, 100.0)


def _check_size(W, H):
    if W < 8 or H < 8:
        raise InvalidInputError(f"--image-size {W} {H}: the image must be at least 8x8 pixels")
    if max(W, H) > MAX_SIDE:
        raise InvalidInputError(f"--image-size {W} {H}: sides above {MAX_SIDE} pixels are not supported")


def run(args):
    if args.image_size is not None:
        _check_size(*args.image_size)
    if args.landmark_sigma is not None and not (args.landmark_sigma > 0 and math.isfinite(args.landmark_sigma)):
        raise InvalidInputError(f"--landmark-sigma must be a positive number of pixels, got {args.landmark_sigma}")
    out = check_output_file(args.out, "json", option="--out")
    import numpy as np  # after the checks: a refused call loads no NumPy

    from ..fitting import fit_landmarks
    from ..landmarks import read_landmarks
    from ..model import load_model

    if args.image_size is not None:
        W, H = args.image_size
        res = read_landmarks(args.landmarks, image_size=(W, H), image_name=f"--image-size {W} {H}", scheme="ibug68")
    else:
        res = read_landmarks(args.landmarks, scheme="ibug68")
        if res.image_size is None:
            raise InvalidInputError(f"{args.landmarks} does not store the image's size; give it with "
                                    "--image-size W H (pixels)")
        W, H = (int(v) for v in res.image_size)
        _check_size(W, H)
    if args.focal_px is not None:
        lo, hi = (k * max(W, H) for k in FOCAL_RANGE)
        if not (math.isfinite(args.focal_px) and lo <= args.focal_px <= hi):
            raise InvalidInputError(f"--focal-px {args.focal_px:g}: expected a focal length between {lo:g} and "
                                    f"{hi:g} pixels for a {W}x{H} image ({FOCAL_RANGE[0]:g} to {FOCAL_RANGE[1]:g} "
                                    "times its longer side)")
    pts = np.asarray(res.points, np.float64)
    w = None if res.weights is None else np.asarray(res.weights, np.float64)
    if np.any(pts < -0.5 * max(W, H)) or np.any(pts > 1.5 * max(W, H)):
        raise InvalidInputError(f"{args.landmarks}: the landmarks lie far outside a {W}x{H} image; "
                                "is the image size right?")
    model = load_model(args.model)
    kw = {}
    if args.landmark_sigma is not None:
        kw["landmark_sigma"] = args.landmark_sigma
    if args.focal_px is not None:
        kw["focal_px"] = args.focal_px
    fit = fit_landmarks(model, pts, (W, H), jaw=args.jaw, init=args.init, robust=args.robust, weights=w, **kw)
    fit.save(out)
    print(fit.summary())
    print(f"wrote {out}")
    return 0
