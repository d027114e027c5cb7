"""Jaw-contour correspondences: match landmarks 0-16 to the model's silhouette on turned heads.

On a turned head the jaw landmarks on the side turned away from the camera mark the *occluding
contour*, which slides over the cheek as the head turns, so no fixed vertex lies under them. As
in eos and 3DDFA, the sparse fit re-chooses their vertices between solver rounds, 3DDFA style: every jaw
landmark ``j`` owns a *row* of candidate vertices, the dense face-region vertices of the lower
cheek (plus the model's ``contour_ids``) within a thin slab through its vertex, perpendicular to
the jaw line. On the turned-away side the landmark takes the camera-facing row vertex
that projects furthest outwards (along the landmark's outward direction in the face plane,
rotated into the image): where the visible part of that cross-section ends, i.e. on the occluding
contour. One vertex per row, so the correspondence cannot slide along the jaw.

:func:`silhouette_landmarks` makes ground truth for tests: the same rule applied to the true mesh
and camera.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: jaw landmarks by model side: the subject's right (x < 0, image left when frontal) and left
RIGHT_JAW = np.arange(0, 8)
LEFT_JAW = np.arange(9, 17)

#: a row vertex counts as facing the camera when cos(normal, view ray) is below this
FRONT_COS = 0.0
#: below this ``|yaw|`` (degrees) the fixed jaw vertices are kept on both sides
MIN_YAW_DEG = 5.0


@dataclass
class CandidateCache:
    """Model rows at the landmark and jaw-candidate vertices (built once per model).

    Attributes
    ----------
    ids : (C,) vertex ids; mean (C, 3) mm; E_shape (C, 3, K + M) identity and expression bases
    side by side; landmark_index (68,) positions of the model's landmark ids in ``ids``;
    rows : dict landmark j -> positions (into ``ids``) of its candidate row;
    normals : (C, 3) unit vertex normals of the mean face;
    outward : (17, 3) model-frame outward directions of the jaw landmarks (in the frontal plane,
    away from the point between the top jaw landmarks 0 and 16).
    """

    ids: np.ndarray
    mean: np.ndarray
    E_shape: np.ndarray
    normals: np.ndarray
    outward: np.ndarray
    landmark_index: np.ndarray
    rows: dict


def jaw_rows(model, *, slab_mm=2.0, band_mm=6.0, reach_mm=40.0, drop_mm=4.0):
    """Candidate rows for the jaw landmarks 0-7 and 9-16: ``{j: vertex ids}``.

    Row ``j`` holds the face-region vertices on landmark j's side of the lower face (between the
    chin height minus ``band_mm`` and the top jaw landmark plus ``band_mm``) that lie within
    ``slab_mm`` of the plane through the landmark vertex perpendicular to the jaw line there,
    within ``reach_mm`` of the vertex, and neither lower nor further forward than the vertex by
    more than ``drop_mm`` (the row runs back over the cheek, not down the neck), plus the landmark vertex itself and the nearest of the
    model's ``contour_ids`` to that plane.
    """
    mean = model.mean.astype(np.float64)
    lmk = np.asarray(model.landmark_ids)
    face = model.region_vertices("face") if "face" in model.vertex_regions else np.arange(model.n_vertices)
    P = mean[lmk[:17]]
    rows = {}
    for side, jaw, sign in (("right", RIGHT_JAW, -1.0), ("left", LEFT_JAW, 1.0)):
        v = mean[face]
        band = ((sign * v[:, 0] > 2.0) & (v[:, 1] >= mean[lmk[8], 1] - band_mm)
                & (v[:, 1] <= P[jaw, 1].max() + band_mm))
        ids_band, vb = face[band], v[band]
        contour = np.asarray(model.contour_ids.get(side, []), np.int64)
        for j in jaw:
            tan = P[min(j + 1, 16)] - P[max(j - 1, 0)]
            tan /= np.linalg.norm(tan)
            dist = (vb - P[j]) @ tan
            near = ((np.linalg.norm(vb - P[j], axis=1) < reach_mm) & (vb[:, 1] >= P[j, 1] - drop_mm)
                    & (vb[:, 2] <= P[j, 2] + drop_mm))
            row = [ids_band[(np.abs(dist) < slab_mm) & near], [lmk[j]]]
            if len(contour):
                row.append([contour[np.argmin(np.abs((mean[contour] - P[j]) @ tan))]])
            rows[int(j)] = np.unique(np.concatenate(row)).astype(np.int64)
    return rows


def _outward(model):
    P = model.mean[np.asarray(model.landmark_ids)[:17]].astype(np.float64)
    y_c = 0.5 * (P[0, 1] + P[16, 1])
    o = np.stack([P[:, 0], P[:, 1] - y_c, np.zeros(17)], axis=1)
    return o / np.maximum(np.linalg.norm(o, axis=1, keepdims=True), 1e-12)


def candidate_cache(model):
    """The :class:`CandidateCache` of ``model`` (computed on first use, then stored on the model)."""
    cache = getattr(model, "_fxlab_contour_cache", None)
    if cache is not None:
        return cache
    model.landmark_basis()  # raises a clear error for a model without landmark ids
    lmk = np.asarray(model.landmark_ids)
    rows = jaw_rows(model)
    ids = np.unique(np.concatenate([lmk] + list(rows.values())))
    mean, E_id, E_exp = model.subset(ids)
    cache = CandidateCache(ids=ids, mean=mean, E_shape=np.ascontiguousarray(np.concatenate([E_id, E_exp], axis=2)),
                           normals=model.vertex_normals()[ids], outward=_outward(model),
                           landmark_index=np.searchsorted(ids, lmk),
                           rows={j: np.searchsorted(ids, r) for j, r in rows.items()})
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


def _side_rows(cache, jaw):
    """Padded candidate rows of one side, gathered once per cache: ``(pos (J, L), valid (J, L),
    mean (J, L, 3), E (J * L * 3, K + M), normals (J, L, 3))``."""
    store = cache.__dict__.setdefault("_side_rows", {})
    key = int(jaw[0])
    if key not in store:
        rows = [cache.rows[int(j)] for j in jaw]
        Lmax = max(len(r) for r in rows)
        pos = np.empty((len(rows), Lmax), np.int64)
        valid = np.zeros((len(rows), Lmax), bool)
        for i, r in enumerate(rows):
            pos[i, :len(r)] = r
            pos[i, len(r):] = r[0]
            valid[i, :len(r)] = True
        flat = pos.reshape(-1)
        store[key] = (pos, valid, cache.mean[flat].reshape(pos.shape + (3,)),
                      np.ascontiguousarray(cache.E_shape[flat]).reshape(3 * flat.size, -1),
                      cache.normals[flat].reshape(pos.shape + (3,)))
    return store[key]


def _choose(cache, camera, shape, min_yaw_deg):
    """Positions (68,) into cache.ids: landmark vertices, turned-away jaw rows at their outermost.

    All rows of the turned-away side at once (padded to the longest row): per row, the
    camera-facing vertex that projects furthest along the landmark's outward direction, or, if
    the whole row faces away, its most camera-facing vertex.
    """
    idx = cache.landmark_index.copy()
    R = camera.R
    # the yaw of turned_away_side, from R = FLIP @ head rotation without a second Rodrigues
    yaw = np.degrees(np.arctan2(R[0, 2], -R[2, 2]))
    if abs(yaw) <= min_yaw_deg:
        return idx
    jaw = LEFT_JAW if yaw > 0 else RIGHT_JAW
    pos, valid, mean, E, normals = _side_rows(cache, jaw)
    Xc = (mean + (E @ shape).reshape(mean.shape)) @ R.T + camera.t
    cos = np.sum((normals @ R.T) * Xc, axis=2) / np.sqrt(np.sum(Xc * Xc, axis=2))
    front = (cos < FRONT_COS) & valid
    nrm = (cache.outward[jaw] @ R.T)[:, :2]
    uv = camera.focal_px * Xc[:, :, :2] / Xc[:, :, 2:3] + np.array([camera.cx, camera.cy])
    score = np.where(front, np.sum(uv * nrm[:, None, :], axis=2), -np.inf)
    pick = np.where(front.any(axis=1), np.argmax(score, axis=1), np.argmin(np.where(valid, cos, np.inf), axis=1))
    idx[jaw] = pos[np.arange(len(jaw)), pick]
    return idx


def choose_contour(cache, camera, alpha, beta, landmarks=None, *, min_yaw_deg=MIN_YAW_DEG):
    """Correspondences (68,) into ``cache.ids``: fixed vertices, turned-away jaw on the silhouette.

    Parameters
    ----------
    cache : CandidateCache; camera : Camera; alpha (K,), beta (M,) the current shape.
    landmarks : unused (kept for API symmetry; the choice depends on the model and camera only).
    min_yaw_deg : float, below this ``|yaw|`` all jaw points keep their fixed vertices.

    Returns
    -------
    (68,) int positions into ``cache.ids`` (``cache.ids[result]`` are vertex ids).
    """
    return _choose(cache, camera, np.concatenate([alpha, beta]), min_yaw_deg)


def silhouette_landmarks(model, alpha, beta, camera, *, min_yaw_deg=MIN_YAW_DEG):
    """Ground-truth contour landmarks (68, 2) px for a face: the jaw on the silhouette.

    The 68 landmark vertices projected, with the turned-away jaw points (0-7 or 9-16) replaced by
    the outermost projected vertex of their candidate row (:func:`jaw_rows`) on the true shape,
    i.e. the point of the occluding contour where annotators would put them.
    """
    cache = candidate_cache(model)
    a, b = model.check_coefficients(alpha, beta)
    shape = np.concatenate([a, b])
    idx = _choose(cache, camera, shape, min_yaw_deg)
    return camera.project(cache.mean[idx] + cache.E_shape[idx] @ shape)
