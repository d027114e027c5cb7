"""Transfer every ordered pair of photos and write a gallery: source | target | output | 2x mouth.

One PNG per pair (``pair_SRC__TGT.png``) and an ``index.md`` that shows them all, in OUT_DIR.
Every photo is read (and checked) before the first transfer; the model loads once. A photo in
which no face is found is reported and its pairs are skipped; the exit status is the number of
pairs skipped (at most 100), 0 when all were written. OUT_DIR is created with the first figure.

Examples:
  fxlab transfer-gallery a.jpg b.jpg c.jpg -o gallery/
  fxlab transfer-gallery a.jpg b.jpg --regions mouth --height 320 -o gallery_mouth/
"""
from __future__ import annotations

from pathlib import Path

from ..core.errors import InvalidInputError
from ..core.outputs import check_output_dir
from . import MAX_EXIT, print_error

#: what a "no face found" error advises (this command has no landmark options)
NO_FACE_ADVICE = "crop the photo so that the face fills more of it, or leave the photo out"


def add_arguments(p):
    from ..transfer.options import REGION_CHOICES, REGION_HELP

    p.add_argument("photos", nargs="+", help="two or more face photos; every ordered pair of distinct photos is shown")
    p.add_argument("-o", "--output", required=True, metavar="OUT_DIR", help="folder for the pair PNGs and index.md")
    p.add_argument("--regions", nargs="+", choices=REGION_CHOICES, help=REGION_HELP)
    p.add_argument("--height", type=int, default=256, help="height of each panel in pixels (default 256)")
    p.add_argument("--model", metavar="PATH", help="face model file (default: $FXLAB_MODEL, then ../shared)")


def run(args):
    if len(args.photos) < 2:
        raise InvalidInputError("give at least two photos")
    if not 32 <= args.height <= 4096:
        raise InvalidInputError(f"--height must be between 32 and 4096 pixels, got {args.height}")
    check_output_dir(args.output, option="-o")
    names = [Path(p).stem for p in args.photos]
    if len(set(names)) != len(names):
        raise InvalidInputError("two photos have the same file name; the gallery names pairs by file name")
    from ..viz.gallery import transfer_gallery
    options = {"regions": list(args.regions)} if args.regions else {}
    skipped = []

    def no_face(name, err, n_pairs):
        # n_pairs leaves out the pairs already skipped for an earlier photo
        plural = "s" if n_pairs != 1 else ""
        if not n_pairs:
            what = "its pairs are already skipped"
        else:
            what = f"skipping {n_pairs} more pair{plural}" if skipped else f"skipping its {n_pairs} pair{plural}"
        skipped.append(n_pairs)
        print_error(args.command, f"{err.with_advice(NO_FACE_ADVICE)}; {what}")

    # the photos are read (and refused) before the model loads and before any fit
    written = transfer_gallery(list(args.photos), args.output, model=args.model, height=args.height,
                               on_no_face=no_face, **options)
    n_skipped = sum(skipped)
    if written:
        print(f"wrote {len(written) - 1} pair figures and {written[-1]}"
              + (f"; {n_skipped} pairs skipped" if n_skipped else ""))
    else:
        print(f"no pair figure written ({n_skipped} pairs skipped)")
    return min(n_skipped, MAX_EXIT)
