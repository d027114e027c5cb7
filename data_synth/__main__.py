"""``python -m data_synth generate --n 200 --seed 0 --size 512 --out DIR [--spp N] [--mode M] [--pairs] [--dof P]``."""
from __future__ import annotations

import argparse
import sys

from fxlab.core.errors import FxlabError
from fxlab.core.outputs import check_output_dir


def _positive_int(s):
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def _count(s):
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def _fov(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees, got {s!r}") from None
    if not 1.0 < v < 120.0:
        raise argparse.ArgumentTypeError(f"field of view must be inside (1, 120) degrees, got {v}")
    return v


def build_parser():
    p = argparse.ArgumentParser(prog="python -m data_synth",
                                description="Synthetic ground-truth faces rendered with Mitsuba 3.")
    sub = p.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="render a dataset of synthetic faces")
    g.add_argument("--n", type=_count, default=200, help="number of faces (default 200)")
    g.add_argument("--seed", type=_count, default=0, help="dataset seed (default 0)")
    g.add_argument("--size", type=_positive_int, default=512, help="image width = height in pixels (default 512; at least 64: fxlab's landmark "
                        "detectors find no face in a smaller render)")
    g.add_argument("--out", required=True, help="output folder")
    g.add_argument("--spp", type=_positive_int, default=None, help="samples per pixel (default 16)")
    g.add_argument("--mode", choices=("realistic", "exact"), default="realistic",
                   help="realistic: path-traced materials; exact: the fit's own image formation")
    g.add_argument("--pairs", action="store_true",
                   help="pair faces 2k, 2k+1 and render the target with the source's expression (--n must be even)")
    g.add_argument("--model", default=None, help="face model file (default: fxlab's ICT-FaceKit file)")
    g.add_argument("--variant", default=None, help="Mitsuba variant (default: llvm_ad_rgb, else scalar_rgb)")
    g.add_argument("--fov-min", type=_fov, default=15.0, help="smallest horizontal field of view, degrees")
    g.add_argument("--fov-max", type=_fov, default=40.0, help="largest horizontal field of view, degrees")
    g.add_argument("--directional", type=float, default=0.0, metavar="P",
                   help="probability of an extra directional light per face (realistic mode)")
    g.add_argument("--dof", type=float, default=0.0, metavar="P",
                   help="probability of a thin-lens depth of field per face (realistic look; default 0: none, "
                        "the images of earlier versions)")
    g.add_argument("--albedo-scale", type=float, default=1.0, metavar="S",
                   help="standard deviation of the albedo coefficients (default 1: the model's prior)")
    g.add_argument("--eyelashes", action="store_true", default=None,
                   help="draw ICT's (opaque) eyelash cards in realistic mode too")
    g.add_argument("--plain", action="store_true",
                   help="realistic mode without the sampled appearance (no textures, hair, key light or camera "
                        "effects): the untextured look of earlier versions")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.fov_min > args.fov_max:
        parser.error(f"--fov-min {args.fov_min} is larger than --fov-max {args.fov_max}")
    if not 0.0 <= args.directional <= 1.0:
        parser.error(f"--directional must be a probability in [0, 1], got {args.directional}")
    if not 0.0 <= args.dof <= 1.0:
        parser.error(f"--dof must be a probability in [0, 1], got {args.dof}")
    if args.pairs and args.n % 2:
        parser.error(f"--pairs pairs faces 2k and 2k+1: --n must be even, got {args.n} (face {args.n - 1} "
                     f"would have no partner)")
    try:
        check_output_dir(args.out, option="--out")  # before any rendering
        from .dataset import generate
        from .sampler import SamplerSettings
        st = SamplerSettings(fov=(args.fov_min, args.fov_max), directional_prob=args.directional,
                             albedo_scale=args.albedo_scale, appearance=not args.plain,
                             depth_of_field=args.dof)
        m = generate(args.out, args.n, args.seed, args.size, spp=args.spp, mode=args.mode, pairs=args.pairs,
                     model_path=args.model, sampler_settings=st, variant=args.variant, eyelashes=args.eyelashes,
                     progress=not args.no_progress)
    except FxlabError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(m['samples'])} renders ({len(m['pairs'])} pairs) to {args.out} "
          f"with Mitsuba {m['variant']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
