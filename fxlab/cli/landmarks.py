"""Detect a face and its landmarks in a photo: 68 iBUG points (default) or MediaPipe's 478.

The backend ``auto`` (default) uses MediaPipe's Face Landmarker (ONNX files in --mediapipe-dir,
$FXLAB_MEDIAPIPE or ../shared/models/mediapipe) where its files exist, else dlib. The JSON names
its scheme; with MediaPipe it also holds the depth of each point, the presence score and the 52
blendshape scores.

Examples:
  fxlab landmarks photo.jpg -o photo.json --draw photo_landmarks.png
  fxlab landmarks photo.jpg --scheme mediapipe478 -o photo_478.json
  fxlab landmarks group.jpg --face-index 1 -o second_face.pts
  fxlab landmarks photo.jpg --backend dlib -o photo.json
  fxlab landmarks photo.jpg --backend onnx --onnx-model my_68pt.onnx -o photo.json
  fxlab landmarks photo.jpg --backend file --landmarks-file photo.pts --draw check.png
"""
from __future__ import annotations

from pathlib import Path

from ..core.errors import InvalidInputError, NoFaceError

#: what ``-o`` may be: fxlab's landmark JSON or an iBUG .pts file
OUTPUT_SUFFIXES = (".json", ".pts")
BACKEND_CHOICES = ("auto", "mediapipe", "dlib", "onnx", "file")
SCHEME_CHOICES = ("ibug68", "mediapipe478", "native")
#: what a "no face found" error advises (fxlab.cli)
NO_FACE_ADVICE = (f"{NoFaceError.SIZE_ADVICE}, give the face box (--box X0 Y0 X1 Y1), or read the landmarks "
                  "from a file (--backend file)")


def add_arguments(p):
    p.add_argument("image", help="the photo (PNG, JPEG, ...; gray, RGBA, 16-bit, palette and EXIF-rotated are fine)")
    p.add_argument("-o", "--output", metavar="L.json",
                   help="write the landmarks here: .json -> fxlab's JSON, .pts -> iBUG file (1-based)")
    p.add_argument("--backend", choices=BACKEND_CHOICES, default="auto",
                   help="auto (default: mediapipe where its files exist, else dlib), mediapipe (478 points + "
                        "blendshapes, ONNX), dlib (HOG detector + 68-point predictor), onnx (your 68-point model), "
                        "file (read JSON/.pts)")
    p.add_argument("--scheme", choices=SCHEME_CHOICES, default="ibug68",
                   help="points written: ibug68 (default; from MediaPipe's 478 when that backend runs), "
                        "mediapipe478 (the 478 mesh points), native (the backend's own)")
    p.add_argument("--mediapipe-dir", metavar="DIR",
                   help="folder with MediaPipe's ONNX files (default: $FXLAB_MEDIAPIPE, then ../shared/models/mediapipe)")
    p.add_argument("--onnx-model", metavar="PATH", help="the .onnx 68-point model for --backend onnx")
    p.add_argument("--dlib-model", metavar="PATH", help="another dlib 68-point shape predictor (.dat)")
    p.add_argument("--landmarks-file", metavar="PATH",
                   help="for --backend file: JSON or .pts (default: IMAGE's stem + .json or .pts beside it)")
    p.add_argument("--face-index", type=int, metavar="K",
                   help="which face when there are several (0 = the largest, default)")
    p.add_argument("--box", type=float, nargs=4, metavar=("X0", "Y0", "X1", "Y1"),
                   help="use this face box (pixel edges) instead of the detector")
    p.add_argument("--upsample", type=int, default=1, help="dlib: detector upsampling 0-3 (default 1: faces from ~40 px)")
    p.add_argument("--merge-levels", action="store_true",
                   help="dlib: also search the lower upsampling level and merge (finds more faces, ~25%% slower)")
    p.add_argument("--max-side", type=int, default=1600,
                   help="dlib: search larger images for faces on a copy downscaled to this many pixels (default 1600)")
    p.add_argument("--jaw-weight", type=float, default=0.5,
                   help="fit weight of the silhouette points (jaw contour 0-16, MediaPipe's face oval; default 0.5)")
    p.add_argument("--draw", metavar="OUT.png", help="also write the photo with the landmarks and face boxes drawn")


def run(args):
    from ..core.outputs import check_output_file

    if args.backend == "onnx" and not args.onnx_model:
        raise InvalidInputError("--backend onnx needs --onnx-model PATH (a 68-point landmark model in ONNX format)")
    if args.onnx_model and args.backend != "onnx":
        raise InvalidInputError("--onnx-model is only used with --backend onnx")
    if args.landmarks_file and args.backend != "file":
        raise InvalidInputError("--landmarks-file is only used with --backend file")
    if args.mediapipe_dir and args.backend not in ("auto", "mediapipe"):
        raise InvalidInputError("--mediapipe-dir is only used with --backend auto or mediapipe")
    if args.dlib_model and args.backend not in ("auto", "dlib"):
        raise InvalidInputError("--dlib-model is only used with --backend dlib")
    # every output checked before any work (a landmark file is JSON or .pts, never an image)
    out = check_output_file(args.output, option="-o", suffixes=OUTPUT_SUFFIXES) if args.output else None
    draw = check_output_file(args.draw, "image", option="--draw") if args.draw else None

    from ..landmarks import find_face

    model = args.onnx_model if args.backend == "onnx" else args.dlib_model
    res = find_face(args.image, backend=args.backend, face_index=args.face_index, model_path=model,
                           upsample=args.upsample, max_side=args.max_side, box=args.box,
                           merge_levels=args.merge_levels, landmarks_file=args.landmarks_file,
                           jaw_weight=args.jaw_weight, scheme=args.scheme, mediapipe_dir=args.mediapipe_dir)
    name = Path(args.image).name
    how = f"{res.scheme}, {res.backend}"
    if args.backend == "file":
        print(f"{name}: landmarks read from file ({res.scheme}); face box {_fmt_box(res.box)}")
    elif args.box is not None:
        print(f"{name}: used the given face box {_fmt_box(res.box)} ({how})")
    else:
        which = "the largest" if res.face_index == 0 else "chosen with --face-index"
        print(f"{name}: {res.n_faces} face{'s' if res.n_faces != 1 else ''} found; using face {res.face_index} "
              f"({which}), box {_fmt_box(res.box)}, detector score {res.confidence:.2f} ({how})")
    if res.blendshapes:
        top = sorted(((v, k) for k, v in res.blendshapes.items() if k != "_neutral"), reverse=True)[:4]
        print("  strongest blendshapes: " + ", ".join(f"{k} {v:.2f}" for v, k in top))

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
