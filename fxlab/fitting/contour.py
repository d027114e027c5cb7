"""Jaw-contour correspondences: match landmarks 0-16 to the model's silhouette on turned heads.

On a turned head the jaw landmarks on the side turned away from the camera mark the *occluding
contour*, which slides over the cheek as the head turns, so no fixed vertex lies under them. As
in eos and 3DDFA, the sparse fit re-chooses their vertices between solver rounds: among candidate
vertices on that side of the lower face (the model's ``contour_ids`` plus the face-region vertices
of the jaw band, a denser set), those that lie on the current silhouette (view ray nearly
tangent to the surface) are projected, and each landmark takes the nearest one in the image.

:func:`silhouette_landmarks` makes ground truth for tests: the jaw landmarks replaced by the
nearest point of the true mesh's projected occluding contour.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: jaw landmarks by model side: the subject's right (x < 0, image left when frontal) and left
RIGHT_JAW = np.arange(0, 8)
LEFT_JAW = np.arange(9, 17)

#: silhouette test: |cos(normal, view ray)| below this counts as on the contour
GRAZING_COS = 0.2
#: below this |yaw| (degrees) the fixed jaw vertices are kept on both sides
MIN_YAW_DEG = 5.0


@dataclass
class CandidateCache:
    """Model rows at the landmark and jaw-candidate vertices (built once per model).

    Attributes
    ----------
    ids : (C,) vertex ids; mean (C, 3) mm; E_id (C, 3, K); E_exp (C, 3, M); normals (C, 3) unit
    normals of the mean face; landmark_index (68,) positions of the model's landmark ids in
    ``ids``; side_index dict ``"left"/"right"`` -> positions of that side's jaw candidates.
    """

    ids: np.ndarray
    mean: np.ndarray
    E_id: np.ndarray
    E_exp: np.ndarray
    normals: np.ndarray
    landmark_index: np.ndarray
    side_index: dict


def jaw_candidates(model, *, band_mm=6.0):
    """Candidate vertex ids for the turned-away jaw, per side: ``{"left": ids, "right": ids}``.

    The model's ``contour_ids`` for that side plus the face-region vertices between the chin
    height and the height of the top jaw landmark on that side (within ``band_mm``), i.e. the
    lower cheek and jaw where the occluding contour of a head turned by up to ~45 degrees runs.
    """
    mean = model.mean.astype(np.float64)
    lmk = np.asarray(model.landmark_ids)
    face = model.region_vertices("face") if "face" in model.vertex_regions else np.arange(model.n_vertices)
    out = {}
    for side, jaw, sign in (("right", RIGHT_JAW, -1.0), ("left", LEFT_JAW, 1.0)):
        pj = mean[lmk[jaw]]
        y_lo = mean[lmk[8], 1] - band_mm
        y_hi = pj[:, 1].max() + band_mm
        v = mean[face]
        z_front = mean[lmk[jaw], 2].max()
        sel = (sign * v[:, 0] > 2.0) & (v[:, 1] >= y_lo) & (v[:, 1] <= y_hi) & (v[:, 2] <= z_front + band_mm)
        ids = np.unique(np.concatenate([face[sel], np.asarray(model.contour_ids.get(side, []), np.int64),
                                        lmk[jaw]]))
        out[side] = ids
    return out


def candidate_cache(model):
    """The :class:`CandidateCache` of ``model`` (computed on first use, then stored on the model)."""
    cache = getattr(model, "_fxlab_contour_cache", None)
    if cache is not None:
        return cache
    model.landmark_basis()  # raises a clear error for a model without landmark ids
    lmk = np.asarray(model.landmark_ids)
    sides = jaw_candidates(model)
    ids = np.unique(np.concatenate([lmk, sides["left"], sides["right"]]))
    mean, E_id, E_exp = model.subset(ids)
    normals = model.vertex_normals()[ids]
    pos = np.searchsorted(ids, lmk)
    side_index = {k: np.searchsorted(ids, v) for k, v in sides.items()}
    cache = CandidateCache(ids=ids, mean=mean, E_id=E_id, E_exp=E_exp, normals=normals,
                           landmark_index=pos, side_index=side_index)
    model._fxlab_contour_cache = cache
    return cache


def turned_away_side(camera, *, min_yaw_deg=MIN_YAW_DEG):
    """``"left"`` (yaw > 0: the subject's left cheek turns away), ``"right"``, or None if near frontal."""
    yaw = camera.pose_angles()[0]
    if yaw > min_yaw_deg:
        return "left"
    if yaw < -min_yaw_deg:
        return "right"
    return None


def choose_contour(cache, camera, alpha, beta, landmarks, *, grazing_cos=GRAZING_COS,
                   min_yaw_deg=MIN_YAW_DEG):
    """Correspondences (68,) into ``cache.ids``: fixed vertices, jaw re-chosen on the silhouette.

    Parameters
    ----------
    cache : CandidateCache; camera : Camera; alpha (K,), beta (M,) the current shape.
    landmarks : (68, 2) px.
    grazing_cos : float, silhouette band ``|n . ray| < grazing_cos``.

    Returns
    -------
    (68,) int positions into ``cache.ids`` (``cache.ids[result]`` are vertex ids).
    """
    idx = cache.landmark_index.copy()
    side = turned_away_side(camera, min_yaw_deg=min_yaw_deg)
    if side is None:
        return idx
    cand = cache.side_index[side]
    X = cache.mean[cand] + cache.E_id[cand] @ alpha + cache.E_exp[cand] @ beta
    Xc = camera.to_camera(X)
    n = camera.normals_to_camera(cache.normals[cand])
    cos = np.sum(n * Xc, axis=1) / np.linalg.norm(Xc, axis=1)
    on = np.abs(cos) < grazing_cos
    if not np.any(on):
        return idx
    uv = camera.project_camera(Xc[on])
    pos = cand[on]
    jaw = LEFT_JAW if side == "left" else RIGHT_JAW
    d2 = np.sum((landmarks[jaw][:, None, :] - uv[None]) ** 2, axis=2)
    idx[jaw] = pos[np.argmin(d2, axis=1)]
    return idx


def silhouette_landmarks(model, vertices, camera, landmarks=None, *, min_yaw_deg=MIN_YAW_DEG):
    """Ground-truth contour landmarks: jaw points on the turned-away side moved onto the true silhouette.

    The occluding contour of the face region is the set of mesh edges between a front-facing and
    a back-facing triangle; its projection is sampled along the edges and each jaw landmark on the
    turned-away side (landmarks 0-7 or 9-16) moves to the nearest sample.

    Parameters
    ----------
    model : MorphableModel; vertices : (N, 3) mm the true mesh; camera : Camera.
    landmarks : (68, 2) the fixed-vertex landmarks (default: ``camera.project`` of the landmark vertices).

    Returns
    -------
    (68, 2) px.
    """
    V = np.asarray(vertices, dtype=np.float64)
    L = camera.project(V[model.landmark_ids]) if landmarks is None else np.array(landmarks, dtype=np.float64)
    side = turned_away_side(camera, min_yaw_deg=min_yaw_deg)
    if side is None:
        return L
    tri = model.triangles[model.region_triangles("face")] if "face" in model.triangle_regions else model.triangles
    Vc = camera.to_camera(V)
    a, b, c = Vc[tri[:, 0]], Vc[tri[:, 1]], Vc[tri[:, 2]]
    fn = np.cross(b - a, c - a)
    front = np.sum(fn * (a + b + c), axis=1) < 0  # normal against the view ray
    # edges shared by a front and a back triangle
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    f = np.tile(front, 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks, fs = key[order], f[order]
    same = np.all(ks[1:] == ks[:-1], axis=1)
    pairs = np.nonzero(same)[0]
    sil = ks[pairs][fs[pairs] != fs[pairs + 1]]
    if len(sil) == 0:
        return L
    p0, p1 = camera.project_camera(Vc[sil[:, 0]]), camera.project_camera(Vc[sil[:, 1]])
    jaw = LEFT_JAW if side == "left" else RIGHT_JAW
    sign = 1.0 if side == "left" else -1.0
    # keep the silhouette on that side of the lower face
    Vm = V[sil[:, 0]]
    keep = (sign * Vm[:, 0] > 2.0) & (Vm[:, 1] <= V[model.landmark_ids[jaw], 1].max() + 6.0)
    p0, p1 = p0[keep], p1[keep]
    if len(p0) == 0:
        return L
    for j in jaw:
        d = p1 - p0
        tt = np.clip(np.sum((L[j] - p0) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-12), 0, 1)
        q = p0 + tt[:, None] * d
        L[j] = q[np.argmin(np.sum((q - L[j]) ** 2, axis=1))]
    return L
