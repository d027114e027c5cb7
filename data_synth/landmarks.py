"""Ground-truth 68-point landmarks of a rendered face: fixed-vertex projections and jaw contour.

* **Fixed** landmarks: the projection (``fxlab.camera``) of the model's 68 landmark vertices of the
  posed mesh, with a visibility flag per point: inside the image and not hidden by the surface
  (a ray from the camera centre towards the vertex first hits the surface within ``tol_mm`` of it,
  through Mitsuba's ray tracer on the rendered geometry).
* **Contour** landmarks (points 0-16): on a turned head a detector marks the visible silhouette of
  the cheek and jaw, not a fixed vertex. For jaw point ``j`` we take the ray in the image from the
  face centre ``c`` (mean projection of the 68 fixed points) through its fixed projection ``p_j``;
  the contour point is the projection of the *visible* vertex of the model's ``narrow_face`` region
  (the ICT face without the under-chin, neck and ears; it ends at the jaw line) that lies within
  ``band_px`` (1.5 x the median projected edge length) of that ray and farthest from ``c`` along it,
  i.e. the outermost visible point of the face proper in that direction. On a frontal face it lies on the face outline at the same angle,
  on a turned head it slides onto the silhouette of the near cheek; it is visible by construction.
* **Detector-like** 68 points = contour points 0-16 + fixed points 17-67. This is the target the
  sparse fits should use when they model jaw points as silhouettes (fxlab's contour-aware fit,
  matching a real detector's output); the fixed version is the right target for a fit that keeps
  fixed jaw vertices, and for measuring 3D error.
"""
from __future__ import annotations

import numpy as np

#: Ray-test tolerance (mm) for a landmark vertex to count as visible.
VISIBILITY_TOL_MM = 1.0
#: Model region whose visible outline gives the jaw contour points.
CONTOUR_REGION = "narrow_face"


def _band_px(uv, triangles):
    e = np.linalg.norm(uv[triangles[:, 0]] - uv[triangles[:, 1]], axis=1)
    return float(max(1.0, 1.5 * np.median(e)))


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
    ``band_px`` float.
    """
    model = renderer.model
    cam = params.camera
    ids = np.asarray(model.landmark_ids, np.int64)
    P = vertices_cam[ids]
    uv = cam.project_camera(P)
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height - 0.5)
    visible = inside & renderer.point_visibility(scene, P, tol_mm)

    region = CONTOUR_REGION if CONTOUR_REGION in model.vertex_regions else "face"
    face_v = model.region_vertices(region)
    face_t = model.triangles[model.region_triangles(region)]
    uv_all = cam.project_camera(vertices_cam[face_v])
    vis_face = renderer.point_visibility(scene, vertices_cam[face_v], tol_mm)
    idx = -np.ones(model.n_vertices, np.int64)
    idx[face_v] = np.arange(len(face_v))
    band = _band_px(uv_all, idx[face_t])
    cand_uv, cand_ids = uv_all[vis_face], face_v[vis_face]
    c = uv.mean(0)
    contour = np.zeros((17, 2))
    cids = np.zeros(17, np.int64)
    for j in range(17):
        d = uv[j] - c
        d /= max(np.linalg.norm(d), 1e-9)
        rel = cand_uv - c
        along = rel @ d
        perp = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])
        ok = (perp <= band) & (along > 0)
        if not np.any(ok):  # no visible face vertex that way: keep the fixed point
            contour[j], cids[j] = uv[j], ids[j]
            continue
        k = np.nonzero(ok)[0][np.argmax(along[ok])]
        contour[j], cids[j] = cand_uv[k], cand_ids[k]
    det = uv.copy()
    det[:17] = contour
    return {"fixed": uv, "visible": visible, "depth_mm": P[:, 2], "contour": contour,
            "contour_vertex_ids": cids, "detector_like": det, "band_px": band,
            "visibility_tol_mm": tol_mm}
