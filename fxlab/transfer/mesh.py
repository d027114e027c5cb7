"""What the transfer renders: the model's triangles grouped by the material they show.

The mesh rendered is the face, head and neck (*skin*), the mouth interior (teeth, gums and tongue,
mouth socket) and the eyes (eyeballs, eye sockets); eyelashes and ICT's transparent overlays are
left out. A model without these region names renders all its triangles as skin.
"""
from __future__ import annotations

import numpy as np

#: Region groups of the rendered mesh (ICT-FaceKit names).
SKIN_REGIONS = ("face", "head_and_neck")
MOUTH_REGIONS = ("teeth", "gums_and_tongue", "mouth_socket")
EYE_REGIONS = ("eyeball_left", "eyeball_right", "eye_socket_left", "eye_socket_right")
#: Kind codes of :func:`render_mesh` (``-1``: no triangle).
SKIN, MOUTH, EYE = 0, 1, 2
#: Inner-lip landmarks (68-point iBUG order): 60-67, the contour of the mouth opening.
INNER_LIP = np.arange(60, 68)

_CACHE = {}


class RenderMesh:
    """The rendered triangles of a model and the vertex groups the image formation needs.

    Attributes
    ----------
    triangles : (T', 3) int64, a subset of ``model.triangles``.
    triangle_ids : (T',) int64, the row of ``model.triangles`` of each (for per-triangle data such
        as ``model.triangle_uv``).
    kind : (T',) int8, :data:`SKIN`, :data:`MOUTH` or :data:`EYE` per triangle.
    used : (K,) int64, the vertices of ``triangles``.
    vertex_kind : (N,) int8, the kind of each vertex (-1: not rendered; skin wins on shared ones).
    """

    def __init__(self, model):
        regions = model.triangle_regions or {}
        kind_t = np.zeros(model.n_triangles, np.int8)
        if all(r in regions for r in SKIN_REGIONS):
            kind_t[:] = -1
            for code, names in ((SKIN, SKIN_REGIONS), (MOUTH, MOUTH_REGIONS), (EYE, EYE_REGIONS)):
                for nm in names:
                    if nm in regions:
                        kind_t[np.asarray(regions[nm], np.int64)] = code
        keep = np.nonzero(kind_t >= 0)[0]
        self.triangle_ids = keep.astype(np.int64)
        self.triangles = np.ascontiguousarray(model.triangles[keep], np.int64)
        self.kind = kind_t[keep].copy()
        self.used = np.unique(self.triangles)
        vk = np.full(model.n_vertices, -1, np.int8)
        for code in (EYE, MOUTH, SKIN):  # the last write wins: skin on shared vertices
            vk[np.unique(self.triangles[self.kind == code])] = code
        self.vertex_kind = vk
        self.vertex_regions = {nm: np.asarray(model.vertex_regions[nm], np.int64)
                               for nm in MOUTH_REGIONS + EYE_REGIONS if nm in (model.vertex_regions or {})}


def render_mesh(model):
    """The :class:`RenderMesh` of ``model`` (cached per model object)."""
    hit = _CACHE.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    m = RenderMesh(model)
    _CACHE[id(model)] = (model, m)
    return m


#: Landmarks (68-point) that anchor each expression group of :data:`fxlab.transfer.params.REGION_PREFIXES`
#: (the mouth group holds jaw, cheek and nose blendshapes too: lips, lower jaw contour, nostrils).
REGION_LANDMARKS = {"brows": np.arange(17, 27), "eyes": np.arange(36, 48),
                    "mouth": np.concatenate([np.arange(48, 68), np.arange(4, 13), np.arange(31, 36)])}
#: Distance (mm on the face) from a group's landmarks within which its change is kept in full,
#: and over which it then fades out: 15 mm holds the cheeks around the lips, the lids around the
#: eyes and the forehead above the brows, and keeps the other groups' features (~40 mm away) still.
REGION_REACH_MM = 15.0
REGION_FADE_MM = 15.0


def region_support(model, vertices, regions):
    """Per-vertex weight (N,) in [0, 1] of a change limited to some expression groups.

    1 within :data:`REGION_REACH_MM` of the groups' landmarks (:data:`REGION_LANDMARKS`), fading
    (smoothstep) to 0 over :data:`REGION_FADE_MM`; all ones when ``regions`` covers every group
    or the model has no landmarks.

    Parameters
    ----------
    model : MorphableModel; vertices : (N, 3) mm (any frame); regions : iterable of group names.
    """
    names = [r for r in (regions or ()) if r in REGION_LANDMARKS]
    if model.landmark_ids is None or not names or set(names) >= set(REGION_LANDMARKS):
        return np.ones(model.n_vertices)
    from scipy.spatial import cKDTree
    ids = np.asarray(model.landmark_ids)[np.unique(np.concatenate([REGION_LANDMARKS[n] for n in names]))]
    V = np.asarray(vertices, np.float64)
    d, _ = cKDTree(V[ids]).query(V)
    x = np.clip((d - REGION_REACH_MM) / REGION_FADE_MM, 0.0, 1.0)
    return 1.0 - x * x * (3.0 - 2.0 * x)
