"""A fitted face mesh drawn over its photo (figures of the fits and the transfer)."""
from __future__ import annotations

import numpy as np

from ..core.images import as_rgb_float
from ..model.morphable import vertex_normals
from ..render import rasterize
from ..render.sh import shade
from ..transfer.mesh import SKIN, render_mesh
from ..transfer.params import FaceParams
from ..transfer.shading import frontal_lighting


def draw_fit(model, image, params, colour=(0.3, 0.9, 0.4), opacity=0.65):
    """The photo with a fitted face mesh drawn over it, shaded by a head light.

    Parameters
    ----------
    model : MorphableModel
    image : (H, W, 3) sRGB float in [0, 1].
    params : a fit of ``image`` (FaceParams or any fit result with camera, alpha, beta).
    colour : RGB in [0, 1] of the mesh; opacity : in [0, 1].

    Returns
    -------
    (H, W, 3) float32 sRGB.
    """
    p = FaceParams.from_fit(params, model)
    cam = p.camera
    img = as_rgb_float(image)
    rm = render_mesh(model)
    F = rm.triangles[rm.kind == SKIN]
    V = cam.to_camera(model.geometry(p.alpha, p.beta))
    r = rasterize(V, F, camera=cam)
    s = np.clip(shade(vertex_normals(V, F), frontal_lighting(0.7, 0.35)), 0, 1).astype(np.float32)
    g = r.interpolate(s)
    out = img.copy()
    m = r.mask
    out[m] = (1 - opacity) * img[m] + opacity * g[m] * np.asarray(colour, np.float32)
    return out
