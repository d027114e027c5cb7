"""Matplotlib figures of synthetic faces (used by notebook 02): landmark grids, transfer pairs, old vs new look."""
from __future__ import annotations

import numpy as np
from fxlab.viz import mesh3d


def draw_landmarks(ax, sample, *, fixed=True, contour=True, size=10):
    """Draw a sample's landmarks on a matplotlib axis.

    Visible fixed points are green, hidden (self-occluded) ones red crosses, the jaw contour
    (detector-like points 0-16) cyan.
    """
    f, vis = sample.landmarks_fixed, sample.visible
    if fixed:
        ax.scatter(f[vis, 0], f[vis, 1], s=size, c="lime", linewidths=0)
        ax.scatter(f[~vis, 0], f[~vis, 1], s=size, c="red", marker="x", linewidths=1)
    if contour:
        c = sample.landmarks_contour
        ax.plot(c[:, 0], c[:, 1], "-", c="cyan", lw=1)
        ax.scatter(c[:, 0], c[:, 1], s=size, c="cyan", linewidths=0)


def landmark_grid(samples, cols=3, size=3.0):
    """A figure with each sample's image and its landmarks (title: expression and head pose)."""
    import matplotlib.pyplot as plt
    rows = int(np.ceil(len(samples) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(cols * size, rows * size), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, s in zip(axes.ravel(), samples):
        ax.imshow(s.image)
        draw_landmarks(ax, s)
        yaw, pitch, roll = s.camera.pose_angles()
        ax.set_title(f"{s.expression}\nyaw {yaw:+.0f}  pitch {pitch:+.0f}  roll {roll:+.0f}", fontsize=8)
    fig.tight_layout()
    return fig


def pair_figure(pair, size=3.2):
    """Source, target and the ground-truth transfer of a :class:`fxlab.data.Pair`, plus ``|target - truth|``."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 4, figsize=(4 * size, size))
    diff = np.abs(pair.transfer.image - pair.target.image).mean(-1)
    for a, img, title in zip(ax, [pair.source.image, pair.target.image, pair.transfer.image, diff],
                             [f"source ({pair.source.expression})", f"target ({pair.target.expression})",
                              "truth: target with source expression", "|truth - target|"]):
        a.imshow(img, cmap="magma" if img.ndim == 2 else None)
        a.set_title(title, fontsize=8)
        a.axis("off")
    fig.tight_layout()
    return fig


def mesh_view(model, sample, *, window_size=None, same_view=True):
    """PyVista screenshot (H, W, 3) uint8 of a sample's posed mesh with its albedo colours.

    ``same_view=True`` places the PyVista camera where ``sample.camera`` is (centre ``-R^T t``,
    looking along ``R^T (0, 0, 1)``, up ``R^T (0, -1, 0)``, the same vertical field of view), so the
    image lines up with the render up to the principal-point jitter (a few pixels) and the shading.
    ``same_view=False`` shows a three-quarter view instead.
    """
    cam = sample.camera
    V = sample.geometry(model)
    W, H = (cam.width, cam.height) if window_size is None else window_size
    mesh = mesh3d.model_polydata(model, V, color_by="albedo", gamma=sample.gamma)
    pl = mesh3d.make_plotter((W, H), off_screen=True)
    mesh3d.add_model(pl, mesh, landmarks=V[model.landmark_ids])
    if same_view:
        R, t = cam.R, cam.t
        c = -R.T @ t
        pl.camera_position = [tuple(c), tuple(c + R.T @ np.array([0, 0, 500.0])), tuple(R.T @ np.array([0, -1.0, 0]))]
        pl.camera.view_angle = float(np.degrees(2 * np.arctan(0.5 * cam.height / cam.focal_px)))
        pl.reset_camera_clipping_range()
    else:
        mesh3d.view_camera(pl, V, "three_quarter")
    img = mesh3d.screenshot(pl)
    pl.close()
    return img


def look_figure(faces, size=3.0):
    """Each face in the old (top row) and new (bottom row) look.

    ``faces``: list of ``(face, old_image, new_image)`` with ``face`` a
    :class:`data_synth.sampler.SyntheticFace` (title: expression and yaw; label: its hair).
    """
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, len(faces), figsize=(len(faces) * size, 2.1 * size), squeeze=False)
    for j, (p, old, new) in enumerate(faces):
        for row, img in enumerate((old, new)):
            ax[row, j].imshow(img)
            ax[row, j].set_xticks([])
            ax[row, j].set_yticks([])
        ax[0, j].set_title(f"{p.expression}, yaw {p.camera.pose_angles()[0]:+.0f}", fontsize=8)
        hair = p.appearance["hair"]
        ax[1, j].set_xlabel(f"hair: {hair['style']}, {hair['name']}", fontsize=8)
    ax[0, 0].set_ylabel("old look")
    ax[1, 0].set_ylabel("new look")
    fig.tight_layout()
    return fig


def readme_figure(n=6, seed=0, size=384, *, spp=None, cols=None, model=None):
    """Faces ``0 .. n-1`` of dataset seed ``seed`` in the realistic look, tiled with a caption each.

    Parameters
    ----------
    n, seed : which faces (the first ``n``, as a dataset of that seed draws them: no picking).
    size : render width = height, pixels (each tile is the render, unscaled).
    spp : samples per pixel (default :data:`data_synth.render.DEFAULT_SPP`).
    cols : tiles per row (default ``n``, one row).
    model : a loaded model (default :func:`fxlab.load_model`).

    Returns
    -------
    (H, W, 3) uint8 RGB image.
    """
    import cv2
    import fxlab
    from fxlab.core.images import to_uint8
    from .render import DEFAULT_SPP, FaceRenderer, RenderSettings
    from .sampler import face_rng, sample_face

    model = fxlab.load_model() if model is None else model
    r = FaceRenderer(model, RenderSettings(spp=DEFAULT_SPP if spp is None else int(spp)))
    cols = n if cols is None else int(cols)
    cap = max(18, size // 14)
    tiles = []
    for i in range(n):
        p = sample_face(model, face_rng(seed, i), size)
        img = to_uint8(r.render(p, maps=False).image)
        strip = np.full((cap, size, 3), 255, np.uint8)
        text = f"{p.expression}, yaw {p.camera.pose_angles()[0]:+.0f}"
        cv2.putText(strip, text, (4, int(cap * 0.72)), cv2.FONT_HERSHEY_SIMPLEX, cap / 36.0, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.vstack([img, strip]))
    while len(tiles) % cols:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.hstack(tiles[k:k + cols]) for k in range(0, len(tiles), cols)]
    return np.vstack(rows)


def main(argv=None):
    """``python -m data_synth.figures --out docs/images/synthetic_faces.jpg [--n 6 --seed 0 --size 384 --cols 3]``."""
    import argparse
    from fxlab.core.images import write_image
    ap = argparse.ArgumentParser(prog="python -m data_synth.figures",
                                 description="The README's figure of synthetic faces (the first n faces of a seed)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--n", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=384)
    ap.add_argument("--cols", type=int, default=None)
    ap.add_argument("--spp", type=int, default=None)
    a = ap.parse_args(argv)
    write_image(a.out, readme_figure(a.n, a.seed, a.size, spp=a.spp, cols=a.cols))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
