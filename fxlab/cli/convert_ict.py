"""Build fxlab's HDF5 face-model file from an ICT-FaceKit checkout's OBJ files.

Usage: ``fxlab convert-ict PATH_TO_ICT_FACEKIT_CHECKOUT OUT.h5``. The checkout is the public
repository https://github.com/ICT-VGL/ICT-FaceKit (MIT); its ``FaceXModel/`` folder holds
``generic_neutral_mesh.obj``, ``identityNNN.obj`` and one OBJ per expression. Point fxlab at the
result with ``FXLAB_MODEL=OUT.h5`` or ``--model OUT.h5``.
"""
from __future__ import annotations

from pathlib import Path

from ..core.errors import InvalidInputError
from ..core.outputs import check_output_file


def add_arguments(parser):
    parser.add_argument("checkout", type=Path,
                        help="ICT-FaceKit checkout (or its FaceXModel/ folder)")
    parser.add_argument("out", type=Path, help="HDF5 file to write, e.g. ict_facekit_light.h5")
    parser.add_argument("--compression", choices=("gzip", "lzf", "none"), default="gzip",
                        help="compression of the delta arrays (default gzip)")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress messages")


def run(args):
    from ..model.convert_ict import convert_ict

    check_output_file(args.out, option="OUT", suffixes=(".h5", ".hdf5"))
    if args.out.exists() and not args.force:
        raise InvalidInputError(f"{args.out} exists; pass --force to overwrite it")
    convert_ict(args.checkout, args.out, compression=None if args.compression == "none" else args.compression,
                log=None if args.quiet else print)
    return 0
