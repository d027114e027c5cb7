"""Dense 3D reconstruction of a face photo: camera, shape, expression, albedo and lighting.

Examples:
  fxlab reconstruct photo.jpg --landmarks photo.json -o out/
  fxlab reconstruct photo.jpg --landmarks photo.pts -o out/ --no-refine
  fxlab reconstruct photo.jpg -o out/                 (landmarks from fxlab.landmarks' detector)

Writes to OUTDIR: fit.json (the sparse fit's fields plus gamma, sh_coeffs, energy history and
timings), face.obj (+ face.mtl, face_texture.png: the photo as texture, UVs = the vertices'
projections), face.ply (vertex colours: the photo where the vertex is seen, the fitted
albedo x shading elsewhere), and the overlays of the seed's figure 2: landmarks.png,
blend.png (the rendered face over the photo), geometry.png (shaded grey), colour.png (albedo
alone), figure.png (the four side by side, cropped around the face) and residual.png (rendered - photo on the skin, x4 + 0.5).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError
from . import MAKE_LANDMARKS
from ..core.io import current_umask
from ..core.outputs import check_output_dir

#: Files a complete output folder holds (fit.json is written last).
OUTPUT_FILES = ("landmarks.png", "blend.png", "geometry.png", "colour.png", "figure.png", "residual.png",
                "face.obj", "face.mtl", "face_texture.png", "face.ply", "fit.json")


#: what a "no face found" error advises (fxlab.cli)
NO_FACE_ADVICE = f"give the landmarks with --landmarks L.json ({MAKE_LANDMARKS})"


def add_arguments(p):
    p.add_argument("image", metavar="IMAGE", help="the photo (PNG, JPEG, ...)")
    p.add_argument("--landmarks", metavar="L.json", default=None,
                   help="68 landmarks: fxlab landmark JSON or iBUG .pts (default: detect them)")
    p.add_argument("--face-index", type=int, default=None, metavar="K",
                   help="which detected face (0 = the largest, default)")
    p.add_argument("--model", metavar="PATH", default=None, help="face model file (default: ICT-FaceKit in ../shared)")
    p.add_argument("-o", "--out", required=True, metavar="OUTDIR",
                   help="output folder; written whole or not at all (a temporary folder beside it is renamed into place)")
    p.add_argument("--force", action="store_true",
                   help="replace OUTDIR if it holds an earlier reconstruct output (replaced whole, never mixed)")
    p.add_argument("--no-refine", action="store_true", help="skip the photometric refinement (colour solve only)")
    p.add_argument("--colour", choices=("sh", "seed"), default="sh",
                   help="sh: albedo + SH lighting (default); seed: per-vertex colour without lighting")
    p.add_argument("--max-side", type=int, default=1024, metavar="PX",
                   help="fit on a copy whose longer side is at most this (default 1024); outputs are full size")


def _landmarks(args, image):
    from ..landmarks import find_face, read_landmarks

    H, W = image.shape[:2]
    if args.landmarks is not None:
        res = read_landmarks(args.landmarks, image_size=(W, H), image_name=str(args.image), scheme="ibug68")
    else:
        res = find_face(image, face_index=args.face_index)
        if res.n_faces > 1:
            print(f"{args.image}: {res.n_faces} faces found; using face {res.face_index}; "
                  "choose another with --face-index")
    pts = np.asarray(res.points, np.float64)
    return pts, (None if res.weights is None else np.asarray(res.weights, np.float64))


def write_meshes(out, model, fit, image):
    """face.obj (photo texture) and face.ply (vertex colours) in ``out``; returns their paths."""
    from ..core.images import linear_to_srgb
    from ..fitting import colour as C
    from ..model.export import write_obj, write_ply

    V = fit.geometry(model)
    cam = fit.camera
    tris = model.triangles[C.render_triangles(model)]
    uv = cam.project(V)
    H, W = image.shape[:2]
    uv_obj = np.stack([(uv[:, 0] + 0.5) / W, 1.0 - (uv[:, 1] + 0.5) / H], axis=1)
    colours = np.asarray(fit.colours(model, V), np.float64)
    vis, r, _, _ = C.visibility(model, V, cam)
    ids = np.nonzero(vis)[0]
    s, ok = C.sample_vertices(C.linearize(image), cam, V, ids, r)
    colours[ids[ok]] = s[ok]
    srgb = linear_to_srgb(np.clip(colours, 0, 1))
    obj = write_obj(Path(out) / "face.obj", V, tris, uv=uv_obj, texture=image)
    ply = write_ply(Path(out) / "face.ply", V, tris, colors=srgb)
    return obj, ply


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _clean_stale(out):
    """Remove temporary folders that killed runs left beside ``out``."""
    for d in out.parent.glob(f".{out.name}.partial-*"):
        with contextlib.suppress(ValueError, OSError):
            pid = int(d.name.rsplit("-", 2)[-2])
            if not _pid_alive(pid):
                shutil.rmtree(d, ignore_errors=True)


def _publish(tmp, out):
    """Move the finished folder ``tmp`` onto ``out`` (replacing an old one: moved aside first)."""
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
        os.rename(out, old / "x")
    os.rename(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def run(args):
    from ..core.images import read_image, write_image

    t0 = time.perf_counter()
    if args.max_side < 64:
        raise InvalidInputError(f"--max-side must be at least 64 pixels, got {args.max_side}")
    if args.face_index is not None and args.face_index < 0:
        raise InvalidInputError(f"--face-index must be >= 0, got {args.face_index}")
    image = read_image(args.image)
    out = check_output_dir(args.out, option="-o", must_not_exist=not args.force).resolve()
    if Path(args.image).resolve() == out or out in Path(args.image).resolve().parents:
        raise InvalidInputError(f"-o {args.out} holds the input photo; choose another output folder")
    if out.is_dir() and any(out.iterdir()):
        # --force replaces a previous output folder whole; never a folder of something else
        cwd = Path.cwd().resolve()
        if out == cwd or out in cwd.parents or out == Path.home().resolve() or not (out / "fit.json").is_file():
            raise InvalidInputError(f"-o {args.out} exists and is not an fxlab reconstruct output (no fit.json); "
                                    "--force replaces only those; choose a new folder")
    H, W = image.shape[:2]
    if min(H, W) < 32:
        raise InvalidInputError(f"{args.image} is {W}x{H}; the face fit needs an image of at least 32x32 pixels")
    from ..fitting.dense import fit_dense
    from ..model import load_model
    from ..viz.figures import face_box, render_views

    if args.landmarks is not None:  # a bad landmark file fails before the model is loaded
        pts, w = _landmarks(args, image)
    model = load_model(args.model)
    if args.landmarks is None:
        pts, w = _landmarks(args, image)
    s = min(1.0, args.max_side / max(H, W))
    fit_img = image
    fit_pts = pts
    if s < 1.0:
        import cv2
        fit_img = cv2.resize(image, (int(round(W * s)), int(round(H * s))), interpolation=cv2.INTER_AREA)
        fit_pts = (pts + 0.5) * s - 0.5
    fit = fit_dense(model, fit_img, fit_pts, refine=not args.no_refine, colour=args.colour,
                    landmark_weights=w, residual=True)
    residual = fit.residual_image
    if s < 1.0:  # back to the photo's resolution
        fit.camera = fit.camera.scaled(1.0 / s)
        fit.camera.width, fit.camera.height = W, H
        fit.landmarks = pts
        fit.landmarks_fit = fit.camera.project(model.subset_geometry(fit.correspondence, fit.alpha, fit.beta))
    out.parent.mkdir(parents=True, exist_ok=True)
    _clean_stale(out)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-{os.getpid()}-"))
    try:
        views = render_views(model, fit, image)
        for name, img in views.items():
            write_image(tmp / f"{name}.png", img)
        y0, y1, x0, x1 = face_box(fit.landmarks, image.shape[:2])
        write_image(tmp / "figure.png", np.concatenate([views[k][y0:y1, x0:x1] for k in
                                                        ("landmarks", "blend", "geometry", "colour")], axis=1))
        write_image(tmp / "residual.png", np.clip(0.5 + 4.0 * residual, 0, 1))
        obj, ply = write_meshes(tmp, model, fit, image)
        fit.timings_ms["command_total"] = 1e3 * (time.perf_counter() - t0)
        fit.save(tmp / "fit.json")
        os.chmod(tmp, 0o777 & ~current_umask())
        _publish(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"{fit.summary()}\nwrote {out / 'fit.json'}, {obj.name}, {ply.name}, figure.png, residual.png "
          f"({fit.timings_ms['command_total'] / 1e3:.1f} s)")
    return 0


def __getattr__(name):
    # figure helpers moved to fxlab.viz.figures; old imports keep working
    if name in ("render_views", "face_box"):
        from ..viz import figures
        return getattr(figures, name)
    if name == "draw_landmarks":
        from ..viz.figures import landmark_overlay
        return landmark_overlay
    raise AttributeError(name)
