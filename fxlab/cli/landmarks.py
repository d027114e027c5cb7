"""Detect a face and its 68 landmarks in a photo (iBUG 300-W order, image pixels).

Examples:
  fxlab landmarks photo.jpg -o photo.json --draw photo_landmarks.png
  fxlab landmarks group.jpg --face-index 1 -o second_face.pts
  fxlab landmarks photo.jpg --backend onnx --onnx-model my_68pt.onnx -o photo.json
  fxlab landmarks photo.jpg --backend file --landmarks-file photo.pts --draw check.png
"""
from __future__ import annotations

from pathlib import Path

from ..core.errors import InvalidInputError


def add_arguments(p):
    p.add_argument("image", help="the photo (PNG, JPEG, ...; gray, RGBA, 16-bit, palette and EXIF-rotated are fine)")
    p.add_argument("-o", "--output", metavar="L.json",
                   help="write the landmarks here: .pts -> iBUG file (1-based), anything else -> fxlab's JSON")
    p.add_argument("--backend", choices=("dlib", "onnx", "file"), default="dlib",
                   help="dlib (default; HOG detector + 68-point predictor), onnx (your model), file (read JSON/.pts)")
    p.add_argument("--onnx-model", metavar="PATH", help="the .onnx 68-point model for --backend onnx")
    p.add_argument("--dlib-model", metavar="PATH", help="another dlib 68-point shape predictor (.dat)")
    p.add_argument("--landmarks-file", metavar="PATH",
                   help="for --backend file: JSON or .pts (default: IMAGE's stem + .json or .pts beside it)")
    p.add_argument("--face-index", type=int, metavar="K",
                   help="which face when there are several (0 = the largest, default)")
    p.add_argument("--box", type=float, nargs=4, metavar=("X0", "Y0", "X1", "Y1"),
                   help="use this face box (pixel edges) instead of the detector")
    p.add_argument("--upsample", type=int, default=1, help="detector upsampling 0-3 (default 1: faces from ~40 px)")
    p.add_argument("--merge-levels", action="store_true",
                   help="also search the lower upsampling level and merge (finds more faces, ~25%% slower)")
    p.add_argument("--max-side", type=int, default=1600,
                   help="search larger images for faces on a copy downscaled to this many pixels (default 1600)")
    p.add_argument("--jaw-weight", type=float, default=0.5, help="fit weight of the jaw contour points 0-16 (default 0.5)")
    p.add_argument("--draw", metavar="OUT.png", help="also write the photo with the landmarks and face boxes drawn")


def _check_output_path(path, what):
    p = Path(path)
    if p.exists() and p.is_dir():
        raise InvalidInputError(f"{what} {p} is a folder; give a file name")
    return p


def run(args):
    from ..landmarks import detect_landmarks

    if args.backend == "onnx" and not args.onnx_model:
        raise InvalidInputError("--backend onnx needs --onnx-model PATH (a 68-point landmark model in ONNX format)")
    if args.onnx_model and args.backend != "onnx":
        raise InvalidInputError("--onnx-model is only used with --backend onnx")
    if args.landmarks_file and args.backend != "file":
        raise InvalidInputError("--landmarks-file is only used with --backend file")
    out = _check_output_path(args.output, "output") if args.output else None
    draw = _check_output_path(args.draw, "--draw") if args.draw else None
    if draw is not None and draw.suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"):
        raise InvalidInputError(f"--draw {draw}: give an image file name (.png or .jpg)")

    model = args.onnx_model if args.backend == "onnx" else args.dlib_model
    res = detect_landmarks(args.image, backend=args.backend, face_index=args.face_index, model_path=model,
                           upsample=args.upsample, max_side=args.max_side, box=args.box,
                           merge_levels=args.merge_levels,
                           landmarks_file=args.landmarks_file, jaw_weight=args.jaw_weight)
    name = Path(args.image).name
    if args.backend == "file":
        print(f"{name}: landmarks read from file; face box {_fmt_box(res.box)}")
    elif args.box is not None:
        print(f"{name}: used the given face box {_fmt_box(res.box)}")
    else:
        which = "the largest" if res.face_index == 0 else "chosen with --face-index"
        print(f"{name}: {res.n_faces} face{'s' if res.n_faces != 1 else ''} found; using face {res.face_index} "
              f"({which}), box {_fmt_box(res.box)}, detector score {res.confidence:.2f}")

    image = None
    if draw is not None:  # render first: nothing is written unless everything worked
        from ..core.images import read_image
        from ..viz import draw_landmarks
        image = draw_landmarks(read_image(args.image), res, boxes=res.faces)
    if out is not None:
        res.save(out)
        print(f"wrote {out}")
    if draw is not None:
        from ..core.images import write_image
        write_image(draw, image)
        print(f"wrote {draw}")
    if out is None and draw is None:
        print("no file written (give -o L.json and/or --draw OUT.png)")
    return 0


def _fmt_box(b):
    return "(" + ", ".join(f"{v:.1f}" for v in b) + ")"
