"""Figures of a fit and of a transfer: the overlays the command line writes, usable from notebooks.

- :func:`landmark_overlay`: a photo with given (green) and fitted (red) landmarks.
- :func:`render_views`: the four columns of the seed's figure 2 (landmarks, blend, geometry, colour).
- :func:`face_box`: a square crop around the landmarks.
- :func:`transfer_figure`: one row, source and target with their fits, the output and its mesh.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..core.images import as_rgb_float
from ..render.sh import shade
from ..transfer.shading import frontal_lighting
from .landmarks import draw_landmarks

#: RGB (0-255) of given and fitted landmarks in :func:`landmark_overlay`.
GIVEN_COLOUR = (40, 220, 40)
FITTED_COLOUR = (230, 40, 40)


def landmark_overlay(image, given, fitted=None):
    """The photo with given (green) and fitted (red) landmarks drawn as dots.

    Parameters
    ----------
    image : (H, W[, C]) image, float in [0, 1] or uint8.
    given : (68, 2) px; fitted : (68, 2) px or None.

    Returns
    -------
    (H, W, 3) float32 sRGB in [0, 1].
    """
    out = draw_landmarks(image, given, color=GIVEN_COLOUR, lines=False)
    if fitted is not None:
        out = draw_landmarks(out, fitted, color=FITTED_COLOUR, lines=False)
    return out.astype(np.float32) / 255.0


def face_box(landmarks, shape, margin=0.6):
    """Rows/cols ``(y0, y1, x0, x1)`` of a square crop around the landmarks.

    Parameters
    ----------
    landmarks : (n, 2) px.
    shape : (H, W) of the image.
    margin : the crop grows by this fraction of the landmarks' extent on each side, clipped to
        the image.

    Returns
    -------
    tuple of 4 int (half-open ranges).
    """
    pts = np.asarray(landmarks, np.float64)
    c = 0.5 * (pts.min(0) + pts.max(0))
    half = 0.5 * float(np.max(pts.max(0) - pts.min(0))) * (1.0 + 2.0 * margin)
    H, W = shape
    x0, x1 = int(max(0, np.floor(c[0] - half))), int(min(W, np.ceil(c[0] + half) + 1))
    y0, y1 = int(max(0, np.floor(c[1] - half))), int(min(H, np.ceil(c[1] + half) + 1))
    return y0, y1, x0, x1


def render_views(model, fit, image):
    """The four columns of the seed's figure 2 as (H, W, 3) float32 sRGB images.

    Parameters
    ----------
    model : MorphableModel; fit : a dense fit of ``image`` (DenseFit); image : (H, W, 3) sRGB float.

    Returns
    -------
    dict with ``landmarks`` (given and fitted points), ``blend`` (rendered face over the photo),
    ``geometry`` (grey shaded mesh over black), ``colour`` (albedo alone, unshaded).
    """
    from ..fitting import colour as C  # the fitting stack: only for these figures

    image = as_rgb_float(image)
    V = fit.geometry(model)
    cam = fit.camera
    nc = C.camera_normals(model, V, cam)
    col = fit.colours(model, V)
    rend, mask = C.render_colours(model, V, cam, col, background=image)
    blend = np.where(mask[..., None], 0.8 * rend + 0.2 * image, image).astype(np.float32)
    L = frontal_lighting(0.35, 0.75, above=0.25)
    grey, _ = C.render_colours(model, V, cam, np.full((model.n_vertices, 3), 0.55) * shade(nc, L))
    albedo = np.clip(fit.albedo(model), 0, 1) if fit.colour_variant != "seed" else np.clip(col, 0, 1)
    colour, _ = C.render_colours(model, V, cam, albedo)
    return {"landmarks": landmark_overlay(image, fit.landmarks, fit.landmarks_fit), "blend": blend,
            "geometry": grey, "colour": colour}


def transfer_figure(model, source, target, result, height=384):
    """One row: source with its fit, target with its fit, output, output mesh.

    Parameters
    ----------
    model : MorphableModel; source, target : (H, W, 3) sRGB float photos.
    result : TransferResult of :func:`fxlab.transfer.transfer_expression`.
    height : int, pixel height of the row.

    Returns
    -------
    (height, W, 3) float32 sRGB.
    """
    from .fits import draw_fit

    panels = [draw_fit(model, source, result.fit_source), draw_fit(model, target, result.fit_target),
              result.image, draw_fit(model, result.image, result.params, colour=(0.9, 0.6, 0.3))]
    rows = []
    for p in panels:
        h, w = p.shape[:2]
        rows.append(cv2.resize(np.asarray(p, np.float32), (max(1, int(round(w * height / h))), height),
                               interpolation=cv2.INTER_AREA))
    return np.concatenate(rows, axis=1)
