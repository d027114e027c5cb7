"""The ``fxlab`` command line.

Each sub-command lives in its own module ``fxlab/cli/<name>.py`` that defines
``add_arguments(parser)`` and ``run(args) -> int``; :data:`COMMANDS` maps command names to modules
and one-line help. Errors derived from :class:`fxlab.core.FxlabError` (and OpenCV's ``cv2.error``) are printed as
``fxlab COMMAND: error: ...`` with exit status 2, never as a traceback. A module's
``NO_FACE_ADVICE`` replaces the Python API's advice in a "no face found" error, so that each
command advises only options it has.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

#: Set (unless the user set it) before NumPy and OpenCV load in a command: one OpenBLAS thread.
BLAS_THREADS_VAR = "OPENBLAS_NUM_THREADS"
# OpenBLAS starts its worker threads when NumPy (and OpenCV, which bundles its own copy) is
# imported, and after each call they spin before sleeping: CPU time without a shorter wall time.
# fxlab's products are small (the fits limit themselves to one thread anyway, fxlab.fitting.blas),
# so a command runs them on one thread; its --jobs workers inherit the setting.
os.environ.setdefault(BLAS_THREADS_VAR, "1")

from ..core.errors import FxlabError, NoFaceError

#: Largest exit status of a command that counts what it skipped (``fxlab transfer``'s batches,
#: ``transfer-gallery``): the count, capped.
MAX_EXIT = 100
#: How to make a landmark file, for the advice of the commands that read one.
MAKE_LANDMARKS = "fxlab landmarks PHOTO --box X0 Y0 X1 Y1 -o L.json makes them"


def print_error(command, message):
    """Print a command's one-line error, ``fxlab COMMAND: error: MESSAGE``, to stderr."""
    print(f"fxlab {command}: error: {message}", file=sys.stderr)

#: command name -> (module under fxlab.cli, one-line help)
COMMANDS = {
    "convert-ict": ("convert_ict", "build fxlab's HDF5 model file from an ICT-FaceKit checkout"),
    "landmarks": ("landmarks", "detect a face and its 68 landmarks in a photo"),
    "fit-landmarks": ("fit_landmarks", "fit camera, identity and expression to a photo's landmarks"),
    "reconstruct": ("reconstruct", "dense 3D reconstruction of a face photo"),
    "transfer": ("transfer", "put the expression of one photo onto the face in another"),
    "transfer-gallery": ("transfer_gallery", "transfer every ordered pair of photos into a gallery figure"),
    "bench": ("bench", "run the benchmark report (speed and accuracy tables)"),
    "build-correspondence": ("build_correspondence", "rebuild the landmark-to-model-surface correspondences"),
}


def package_version():
    """fxlab's installed version (``importlib.metadata``), else the source tree's ``fxlab.__version__``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fxlab")
    except PackageNotFoundError:  # a source tree on sys.path, not installed: the package's own number
        return sys.modules[__name__.partition(".")[0]].__version__


class _Version(argparse.Action):
    """``--version``: the version is looked up only when asked for (no metadata read on a plain call)."""

    def __init__(self, option_strings, dest, **kw):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"fxlab {package_version()}")
        parser.exit()


def plain(text):
    """Docstring text as plain help text: reStructuredText's inline markup (````x````, :func:`x`) removed."""
    import re

    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


def build_parser(only=None):
    """The ``fxlab`` argument parser.

    Parameters
    ----------
    only : str, optional
        A command name: only its module is imported (the others get a help line from
        :data:`COMMANDS`), so that a call pays for the imports of its own command alone.
        None imports every command's module.
    """
    parser = argparse.ArgumentParser(prog="fxlab", description="fxlab: facial expression transfer with a 3D morphable model")
    parser.add_argument("--version", action=_Version, help="print fxlab's version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (modname, helptext) in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=helptext, add_help=False)
            continue
        try:
            mod = importlib.import_module(f"{__name__}.{modname}")
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{modname}":
                raise
            continue  # command not built yet
        p = sub.add_parser(name, help=helptext, description=plain((mod.__doc__ or helptext).strip().splitlines()[0]))
        mod.add_arguments(p)
        # what a "no face found" error advises: this command's own options
        p.set_defaults(_run=mod.run, _no_face_advice=getattr(mod, "NO_FACE_ADVICE", None))
    return parser


def _command_of(argv):
    """The command named in ``argv`` (its first word that is not an option), or None."""
    for a in argv:
        if not a.startswith("-"):
            return a if a in COMMANDS else None
    return None


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(only=_command_of(argv) or "")
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 1
    try:
        return int(args._run(args) or 0)
    except FxlabError as e:
        if isinstance(e, NoFaceError):
            e = e.with_advice(getattr(args, "_no_face_advice", None))
        print_error(args.command, e)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        # OpenCV's own errors carry a C++ backtrace; an unforeseen one still ends in one line
        cv2 = sys.modules.get("cv2")
        if cv2 is not None and isinstance(e, cv2.error):
            msg = " ".join(str(e).split())
            print_error(args.command, f"OpenCV could not process the input ({msg[-200:]}); check the sizes "
                        "and values given")
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
