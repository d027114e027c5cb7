"""Fit camera, identity and expression of the face model to 68 landmarks (the sparse fit).

Examples:
  fxlab fit-landmarks --landmarks photo.json --image-size 640 480 --out photo_fit.json
  fxlab fit-landmarks --landmarks photo.json --image-size 640 480 --out fit.json --jaw fixed --init seed
  fxlab fit-landmarks --landmarks photo.json --image-size 640 480 --out fit.json --robust huber

L.json is {"landmarks": [[x, y], ... 68 points]} in pixels (x right, y down, origin at the top-left
pixel's centre), optionally with "weights" (68 numbers) and "visible" (68 booleans; invisible
points get weight 0). FIT.json holds camera (R 3x3 model->camera, t in mm, focal_px,
principal_point, units), alpha, beta, expression_names, landmarks_fit, rmse_px and timings_ms.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import InvalidInputError, LandmarkFileError
from ..core.io import read_json


def add_arguments(p):
    p.add_argument("--landmarks", required=True, metavar="L.json",
                   help="68 landmarks in pixels (fxlab JSON; an iBUG .pts file also works)")
    p.add_argument("--image-size", required=True, type=int, nargs=2, metavar=("W", "H"),
                   help="width and height of the image the landmarks belong to (pixels)")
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


def read_landmark_json(path):
    """``(landmarks (68, 2), weights (68,) or None, image_size or None)`` from fxlab's landmark JSON.

    An iBUG ``.pts`` file (1-based coordinates) is accepted too and converted to 0-based pixels.
    """
    if str(path).lower().endswith(".pts"):
        from ..landmarks import read_pts
        return read_pts(path), None, None
    d = read_json(path, what="landmark file")
    if isinstance(d, list):
        d = {"landmarks": d}
    if not isinstance(d, dict) or "landmarks" not in d:
        raise LandmarkFileError(f"{path}: expected a JSON object with a 'landmarks' list of 68 [x, y] pairs")
    try:
        L = np.asarray(d["landmarks"], dtype=np.float64)
    except (TypeError, ValueError):
        raise LandmarkFileError(f"{path}: 'landmarks' must be 68 numeric [x, y] pairs") from None
    if L.shape != (68, 2):
        raise LandmarkFileError(f"{path}: expected 68 landmarks of 2 coordinates, got an array of shape {L.shape}")
    w = None
    if "weights" in d:
        try:
            w = np.asarray(d["weights"], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise LandmarkFileError(f"{path}: 'weights' must be 68 numbers") from None
        if w.shape != (68,):
            raise LandmarkFileError(f"{path}: 'weights' must hold 68 numbers, got {w.shape[0]}")
    if "visible" in d:
        vis = np.asarray(d["visible"], dtype=bool).reshape(-1)
        if vis.shape != (68,):
            raise LandmarkFileError(f"{path}: 'visible' must hold 68 booleans")
        w = (np.ones(68) if w is None else w) * vis
    return L, w, d.get("image_size")


def run(args):
    from ..fitting import fit_landmarks
    from ..model import load_model

    W, H = args.image_size
    if W < 8 or H < 8:
        raise InvalidInputError(f"--image-size {W} {H}: the image must be at least 8x8 pixels")
    if args.landmark_sigma is not None and not args.landmark_sigma > 0:
        raise InvalidInputError(f"--landmark-sigma must be positive (pixels), got {args.landmark_sigma}")
    L, w, size_in_file = read_landmark_json(args.landmarks)
    if size_in_file is not None and tuple(int(v) for v in size_in_file) != (W, H):
        raise InvalidInputError(f"{args.landmarks} says the image is {size_in_file[0]}x{size_in_file[1]}, "
                                f"but --image-size is {W} {H}")
    model = load_model(args.model)
    kw = {}
    if args.landmark_sigma is not None:
        kw["landmark_sigma"] = args.landmark_sigma
    if args.focal_px is not None:
        kw["focal_px"] = args.focal_px
    fit = fit_landmarks(model, L, (W, H), jaw=args.jaw, init=args.init, robust=args.robust, weights=w, **kw)
    fit.save(args.out)
    print(fit.summary())
    print(f"wrote {args.out}")
    return 0
