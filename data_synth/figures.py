"""Matplotlib figures of synthetic faces (used by notebook 02): landmark grids, transfer pairs, old vs new look."""
from __future__ import annotations

import numpy as np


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
    from fxlab.viz import mesh3d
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


def render_old_and_new(model, seed=0, indices=(0, 1, 2), size=256, spp=16, settings=None):
    """Render faces ``indices`` of dataset seed ``seed`` in the old untextured look and the realistic one.

    Same identity, expression, albedo, pose, camera and SH lighting (the appearance is drawn after
    everything else); the old look has ``appearance=None``.

    Returns
    -------
    list of (old (H, W, 3) float32 sRGB, new (H, W, 3) float32 sRGB, FaceParams) per face.
    """
    from .render import FaceRenderer, RenderSettings
    from .sampler import face_rng, sample_face
    r = FaceRenderer(model, RenderSettings(spp=spp))
    out = []
    for i in indices:
        p = sample_face(model, face_rng(seed, i), size, settings=settings)
        new = r.render(p, maps=False).image
        app, p.appearance = p.appearance, None
        old = r.render(p, maps=False).image
        p.appearance = app
        out.append((old, new, p))
    return out


def old_new_figure(renders, size=3.0, numbers=None):
    """Old and new looks side by side: one column pair per face of :func:`render_old_and_new`.

    ``numbers`` (optional) maps a row label (``"old"``, ``"new"``) to a text (e.g. detection rate,
    NME, blendshape r) shown as the row's y label.
    """
    import matplotlib.pyplot as plt
    n = len(renders)
    fig, axes = plt.subplots(2, n, figsize=(n * size, 2 * size), squeeze=False)
    for j, (old, new, p) in enumerate(renders):
        for i, (img, label) in enumerate(((old, "old"), (new, "new"))):
            ax = axes[i, j]
            ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            if j == 0:
                ax.set_ylabel(label + ("\n" + numbers[label] if numbers and label in numbers else ""), fontsize=8)
        hair = p.appearance["hair"] if p.appearance else {}
        axes[0, j].set_title(f"{p.expression}, yaw {p.camera.pose_angles()[0]:+.0f}\n"
                             f"{hair.get('style', '')} {hair.get('name', '')}", fontsize=8)
    fig.tight_layout()
    return fig
