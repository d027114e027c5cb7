"""Ground-truth 68-point landmarks of a rendered face: fixed-vertex projections and jaw contour.

* **Fixed** landmarks: the projection (``fxlab.camera``) of the model's 68 landmark vertices of the
  posed mesh, with a visibility flag per point: inside the image and not hidden by the surface
  (a ray from the camera centre towards the vertex first hits the surface within ``tol_mm`` of it,
  through Mitsuba's ray tracer on the rendered geometry).
* **Contour** landmarks (points 0-16): on a turned head a detector marks the visible outline of
  the cheek and jaw, not a fixed vertex ("landmark marching", as in 3DDFA). Each jaw point ``j``
  has a fixed line of candidate vertices on the mean shape (:func:`contour_candidates`): the
  vertex itself and the vertices of the model's ``narrow_face`` region that lie, on the face
  unwrapped around the vertical head axis (arc length, height), within ``band`` (1.5 median edge
  lengths) of the segment from the face centre (mean of the 68 landmark vertices) to the jaw
  vertex, outside the hull of the nose landmarks 27-35 (the
  nose can stand out beyond the cheek, but a detector's jaw line runs over it only where the nose
  hides the whole cheek at that height; then the nose's outline is used). The contour point is the *visible* candidate that projects
  farthest along the image direction of the jaw point's outward direction (the head-frame
  direction from the centre to the vertex). Where the jaw vertex is visible and already the
  outermost (a frontal face, the near side of a turned head) the contour point is the fixed
  point, on the jaw line; where the cheek hides it (the far side) it slides inwards onto the
  cheek's silhouette. Where the outline runs up the side of the face (the line's direction is
  more lateral than vertical) the line also continues behind the vertex at its height, towards the
  ear: on the near side of a turned head the jaw's silhouette lies there. On the lower jaw and
  the chin it never continues beyond the vertex, so the point never leaves the jaw line for the
  under-chin or the neck.
* **Detector-like** 68 points = contour points 0-16 + fixed points 17-67. This is the target the
  sparse fits should use when they model jaw points as silhouettes (fxlab's contour-aware fit,
  matching a real detector's output); the fixed version is the right target for a fit that keeps
  fixed jaw vertices, and for measuring 3D error.
"""
from __future__ import annotations

import numpy as np
from matplotlib.path import Path
from scipy.spatial import ConvexHull

from .appearance import _AXIS_Z

#: Ray-test tolerance (mm) for a landmark vertex to count as visible.
VISIBILITY_TOL_MM = 1.0
#: Model region whose vertices may carry the jaw contour points.
CONTOUR_REGION = "narrow_face"
#: The vertical head axis (x = 0, z = HEAD_AXIS_Z mm on the mean shape) the candidate lines unwrap around.
HEAD_AXIS_Z = _AXIS_Z
#: Half-width of a candidate line, in median edge lengths of the region's mean-shape mesh.
BAND_EDGES = 1.5

_CANDIDATES = {}


def contour_candidates(model):
    """The candidate vertex lines of the 17 jaw points (computed once per model, then reused).

    Returns
    -------
    list of 17 tuples ``(vertex_ids, outward, off_nose)``: ``vertex_ids`` (K_j,) int, ``outward``
    (3,) unit direction in the model frame, ``off_nose`` (K_j,) bool; vertex 0 of each line is the
    jaw landmark vertex; ``outward`` is the frontal-plane
    direction from the face centre to that vertex; ``off_nose`` marks the candidates outside the
    nose hull (the others are used only where the nose hides all of them). See the module docstring.
    """
    hit = _CANDIDATES.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    V = model.mean.astype(np.float64)
    ids = np.asarray(model.landmark_ids, np.int64)
    region = CONTOUR_REGION if CONTOUR_REGION in model.vertex_regions else "face"
    fv = np.asarray(model.region_vertices(region), np.int64)
    ft = model.triangles[model.region_triangles(region)]
    band = BAND_EDGES * float(np.median(np.linalg.norm(V[ft[:, 0]] - V[ft[:, 1]], axis=1)))
    # unwrap around the vertical head axis (arc length at the jaw's mean radius, height), so that the
    # sides of the face, which turn backwards, keep their order from the face centre outwards
    ang = np.arctan2(V[:, 0], V[:, 2] - HEAD_AXIS_Z)
    rho = float(np.median(np.hypot(V[ids[:17], 0], V[ids[:17], 2] - HEAD_AXIS_Z)))
    U = np.c_[rho * ang, V[:, 1]]
    nose = U[ids[27:36]]
    hull = Path(nose[ConvexHull(nose).vertices])
    xy = U[fv]
    outside = ~hull.contains_points(xy)
    c = U[ids].mean(0)
    out = []
    for j in range(17):
        d = U[ids[j]] - c
        length = max(float(np.linalg.norm(d)), 1e-9)
        d = d / length
        rel = xy - c
        t = rel @ d / length
        perp = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])
        ok = (perp <= band) & (t > 0.0) & (t <= 1.0) & (fv != ids[j])
        if abs(d[0]) > abs(d[1]):
            # on the sides the jaw's silhouette may also lie behind the vertex, towards the ear
            # (the near side of a turned head); on the lower jaw and chin it may not (under-chin, neck)
            s_j = U[ids[j], 0]
            ok |= (np.abs(xy[:, 1] - U[ids[j], 1]) <= band) & (np.sign(xy[:, 0]) == np.sign(s_j)) & (np.abs(xy[:, 0]) > abs(s_j))
        outward = np.r_[V[ids[j], :2] - V[ids, :2].mean(0), 0.0]
        out.append((np.r_[ids[j], fv[ok]], outward / max(float(np.linalg.norm(outward)), 1e-9),
                    np.r_[True, outside[ok]]))
    _CANDIDATES[id(model)] = (model, out)
    return out


def contour_landmarks(model, camera, vertices_cam, visible):
    """Jaw contour points 0-16 of a posed face (landmark marching, see the module docstring).

    Parameters
    ----------
    model : MorphableModel. camera : :class:`fxlab.camera.Camera` of the image.
    vertices_cam : (N, 3) posed vertices in the camera frame, mm.
    visible : callable, (P, 3) camera-frame points -> (P,) bool (not hidden by the surface).

    Returns
    -------
    contour : (17, 2) px; vertex_ids : (17,) int, the model vertex of each point.
    """
    ids = np.asarray(model.landmark_ids, np.int64)
    lines = contour_candidates(model)
    every = np.unique(np.concatenate([line[0] for line in lines]))
    seen = np.zeros(model.n_vertices, bool)
    seen[every] = np.asarray(visible(vertices_cam[every]), bool)  # one batch of rays for all lines
    contour = np.zeros((17, 2))
    cids = np.zeros(17, np.int64)
    for j, (cand, outward, off_nose) in enumerate(lines):
        p = vertices_cam[ids[j]]
        q0 = camera.project_camera(p[None])[0]
        u = camera.project_camera((p + camera.R @ outward)[None])[0] - q0  # 1 mm outwards, in the image
        u = u / max(float(np.linalg.norm(u)), 1e-12)
        uv = camera.project_camera(vertices_cam[cand])
        vis = seen[cand] & off_nose
        if not vis.any():  # the nose hides the whole cheek at that height: its outline is the contour
            vis = seen[cand]
        if not vis.any():  # nothing of the line visible (the face leaves the image): keep the fixed point
            contour[j], cids[j] = q0, ids[j]
            continue
        k = int(np.argmax(np.where(vis, (uv - q0) @ u, -np.inf)))
        contour[j], cids[j] = uv[k], cand[k]
    return contour, cids


def landmark_ground_truth(renderer, scene, params, vertices_cam, *, tol_mm=VISIBILITY_TOL_MM):
    """The landmark block of a face's ground truth.

    Parameters
    ----------
    renderer : :class:`data_synth.render.FaceRenderer` (its ray caster is used).
    scene : the face's Mitsuba scene.
    params : SyntheticFace.
    vertices_cam : (N, 3) posed vertices in the camera frame, mm.

    Returns
    -------
    dict with ``fixed`` (68, 2) px, ``visible`` (68,) bool, ``depth_mm`` (68,) camera Z,
    ``contour`` (17, 2) px, ``contour_vertex_ids`` (17,) int, ``detector_like`` (68, 2) px,
    ``contour_rule`` (str), ``visibility_tol_mm``.
    """
    model = renderer.model
    cam = params.camera
    ids = np.asarray(model.landmark_ids, np.int64)
    P = vertices_cam[ids]
    uv = cam.project_camera(P)
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height - 0.5)
    visible = inside & renderer.point_visibility(scene, P, tol_mm)
    contour, cids = contour_landmarks(model, cam, vertices_cam,
                                      lambda Q: renderer.point_visibility(scene, Q, tol_mm))
    det = uv.copy()
    det[:17] = contour
    return {"fixed": uv, "visible": visible, "depth_mm": P[:, 2], "contour": contour,
            "contour_vertex_ids": cids, "detector_like": det, "contour_rule": "marching-v2",
            "visibility_tol_mm": tol_mm}
