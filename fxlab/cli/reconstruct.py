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

from pathlib import Path

import numpy as np

from ..core.errors import InvalidInputError


def add_arguments(p):
    p.add_argument("image", metavar="IMAGE", help="the photo (PNG, JPEG, ...)")
    p.add_argument("--landmarks", metavar="L.json", default=None,
                   help="68 landmarks: fxlab landmark JSON or iBUG .pts (default: detect them)")
    p.add_argument("--model", metavar="PATH", default=None, help="face model file (default: ICT-FaceKit in ../shared)")
    p.add_argument("-o", "--out", required=True, metavar="OUTDIR", help="output folder (created)")
    p.add_argument("--no-refine", action="store_true", help="skip the photometric refinement (colour solve only)")
    p.add_argument("--colour", choices=("sh", "seed"), default="sh",
                   help="sh: albedo + SH lighting (default); seed: per-vertex colour without lighting")
    p.add_argument("--max-side", type=int, default=1024, metavar="PX",
                   help="fit on a copy whose longer side is at most this (default 1024); outputs are full size")


def _landmarks(args, image):
    if args.landmarks is not None:
        from ..landmarks import read_landmarks
        res = read_landmarks(args.landmarks)
        pts = np.asarray(res.points, np.float64)
        w = None if res.weights is None else np.asarray(res.weights, np.float64)
        return pts, w
    try:
        from ..landmarks import detect_landmarks
    except ImportError as e:
        raise InvalidInputError(f"no landmark detector available ({e}); give --landmarks L.json") from None
    res = detect_landmarks(image)
    return np.asarray(res.points, np.float64), (None if res.weights is None else np.asarray(res.weights))


def draw_landmarks(image, given, fitted=None, radius=2):
    """The photo with given (green) and fitted (red) landmarks drawn on it ((H, W, 3) float32)."""
    import cv2

    img = (np.clip(image, 0, 1) * 255).astype(np.uint8).copy()
    g = np.asarray(given, np.float64)
    r = max(1, int(round(radius * float(np.max(g.max(0) - g.min(0))) / 200.0)))  # ~2 px on a 200 px face
    for pts, col in ((given, (40, 220, 40)), (fitted, (230, 40, 40))):
        if pts is None:
            continue
        for x, y in np.asarray(pts):
            cv2.circle(img, (int(round(x)), int(round(y))), r, col, -1, lineType=cv2.LINE_AA)
    return img.astype(np.float32) / 255.0


def face_box(landmarks, shape, margin=0.6):
    """Rows/cols ``(y0, y1, x0, x1)`` of a square crop around the landmarks, grown by ``margin``
    of their extent on each side and clipped to the image of ``shape`` (H, W)."""
    pts = np.asarray(landmarks, np.float64)
    c = 0.5 * (pts.min(0) + pts.max(0))
    half = 0.5 * float(np.max(pts.max(0) - pts.min(0))) * (1.0 + 2.0 * margin)
    H, W = shape
    x0, x1 = int(max(0, np.floor(c[0] - half))), int(min(W, np.ceil(c[0] + half) + 1))
    y0, y1 = int(max(0, np.floor(c[1] - half))), int(min(H, np.ceil(c[1] + half) + 1))
    return y0, y1, x0, x1


def render_views(model, fit, image):
    """The four columns of the seed's figure 2 as (H, W, 3) float32 sRGB images.

    Returns
    -------
    dict with ``landmarks``, ``blend`` (rendered face over the photo), ``geometry`` (grey
    shaded mesh over black), ``colour`` (albedo alone, unshaded).
    """
    from ..core.images import linear_to_srgb
    from ..fitting import colour as C
    from ..render import sh

    V = fit.geometry(model)
    cam = fit.camera
    nc = C.camera_normals(model, V, cam)
    col = fit.colours(model, V)
    rend, mask = C.render_colours(model, V, cam, col, background=image)
    blend = np.where(mask[..., None], 0.8 * rend + 0.2 * image, image).astype(np.float32)
    L = sh.ambient(0.35)
    L[2] = -0.75 / 0.488602511902920  # light from the camera (towards -z in the camera frame)
    L[1] = -0.25 / 0.488602511902920  # and a little from above
    grey, _ = C.render_colours(model, V, cam, np.full((model.n_vertices, 3), 0.55) * sh.shade(nc, L))
    albedo = np.clip(fit.albedo(model), 0, 1) if fit.colour_variant != "seed" else np.clip(col, 0, 1)
    colour, _ = C.render_colours(model, V, cam, albedo)
    return {"landmarks": draw_landmarks(image, fit.landmarks, fit.landmarks_fit), "blend": blend,
            "geometry": grey, "colour": colour}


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


def run(args):
    import time

    from ..core.images import read_image, write_image
    from ..fitting.dense import fit_dense
    from ..model import load_model

    t0 = time.perf_counter()
    image = read_image(args.image)
    H, W = image.shape[:2]
    if min(H, W) < 32:
        raise InvalidInputError(f"{args.image} is {W}x{H}; the face fit needs an image of at least 32x32 pixels")
    if args.max_side < 64:
        raise InvalidInputError(f"--max-side must be at least 64 pixels, got {args.max_side}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"-o {out}: exists and is not a folder")
    pts, w = _landmarks(args, image)
    if pts.shape != (68, 2):
        raise InvalidInputError(f"expected 68 landmarks, got {pts.shape}")
    model = load_model(args.model)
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
    out.mkdir(parents=True, exist_ok=True)
    views = render_views(model, fit, image)
    for name, img in views.items():
        write_image(out / f"{name}.png", img)
    y0, y1, x0, x1 = face_box(fit.landmarks, image.shape[:2])
    write_image(out / "figure.png", np.concatenate([views[k][y0:y1, x0:x1] for k in
                                                    ("landmarks", "blend", "geometry", "colour")], axis=1))
    write_image(out / "residual.png", np.clip(0.5 + 4.0 * residual, 0, 1))
    obj, ply = write_meshes(out, model, fit, image)
    fit.timings_ms["command_total"] = 1e3 * (time.perf_counter() - t0)
    fit.save(out / "fit.json")
    print(f"{fit.summary()}\nwrote {out / 'fit.json'}, {obj.name}, {ply.name}, figure.png, residual.png "
          f"({fit.timings_ms['command_total'] / 1e3:.1f} s)")
    return 0
