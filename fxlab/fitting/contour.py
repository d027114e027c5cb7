"""Contour correspondences: match silhouette landmarks to the model's occluding contour on turned heads.

On a turned head the contour landmarks (the jaw points 0-16 of the iBUG scheme, MediaPipe's face
oval) on the side turned away from the camera mark the *occluding contour*, which slides over the
cheek as the head turns, so no fixed surface point lies under them. As in eos and 3DDFA, the sparse
fit re-chooses their vertices at every point its solver accepts, 3DDFA style: every contour
landmark ``j`` owns a *row* of candidate vertices, the dense face-region vertices on its side of
the face (plus the model's ``contour_ids``) within a thin slab through its surface point,
perpendicular to the outline there. On the turned-away side the landmark takes the camera-facing row vertex that
projects furthest outwards (along the landmark's outward direction in the face plane, rotated
into the image): where the visible part of that cross-section ends, i.e. on the occluding contour.
One vertex per row, so the correspondence cannot slide along the outline. The landmark's own
surface point is one of its row's candidates, and the only one on the side facing the camera.

The points and their contour flags come from a
:class:`~fxlab.model.morphable.LandmarkCorrespondence` (default: the model's 68 landmark vertices,
jaw points 0-16 as an open contour). :func:`silhouette_landmarks` makes ground truth for tests:
the same rule applied to the true mesh and camera.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import cache as _disk
from ..core.numba_cache import compile_kernels
from ..model.morphable import LandmarkCorrespondence

#: a row vertex counts as facing the camera when cos(normal, view ray) is below this
FRONT_COS = 0.0
#: below this ``|yaw|`` (degrees) the contour points keep their own surface points on both sides
MIN_YAW_DEG = 5.0
#: contour points within this distance (mm) of the model's mid-plane x = 0 (the chin) never move
MID_PLANE_MM = 2.0


@dataclass
class CandidateCache:
    """Model rows at the landmark points and their contour candidates (built once per model and
    correspondence).

    Attributes
    ----------
    ids : (N + C,) vertex id of every row: the N landmark points first (their vertex id where the
        point sits on a vertex, -1 elsewhere), then the C candidate vertices.
    mean : (N + C, 3) mm; E_shape (N + C, 3, K + M) float32, identity and expression bases side by
        side, in the model's own precision (its bases are stored in float32; the landmarks' rows,
        interpolated on their triangles, are rounded to it). The sparse fit's data and points kernels
        read them in float32 (half the memory traffic of the fit's largest array) and compute in
        float64; the contour choice reads a float64 copy of its candidates' rows (:func:`_side_rows`).
    normals : (N + C, 3) unit normals of the mean face (interpolated at the landmark points).
    outward : (N, 3) model-frame outward directions of the contour points (in the frontal plane,
        away from the outline's centre; zero for the other points).
    landmark_index : (N,) positions of the landmark points' own rows (``arange(N)``).
    rows : dict landmark j -> positions (into ``ids``) of its candidate row (contour points only).
    sides : dict ``{"left": points, "right": points}``, the contour points on the subject's left
        (x > 0) and right (x < 0) of the mid-plane.
    correspondence : the LandmarkCorrespondence.
    """

    ids: np.ndarray
    mean: np.ndarray
    E_shape: np.ndarray
    normals: np.ndarray
    outward: np.ndarray
    landmark_index: np.ndarray
    rows: dict
    sides: dict
    correspondence: LandmarkCorrespondence = None


def _outline(corr, P):
    """Tangents (N, 3) along the contour (from the neighbours in ``contour_order``) and the
    outline's centre height (mm): the mean height of an open chain's two ends, or of a closed
    loop's points."""
    order = corr.contour_order
    n = len(order)
    tan = np.zeros((len(corr), 3))
    for i, j in enumerate(order):
        if corr.contour_closed:
            a, b = order[(i + 1) % n], order[(i - 1) % n]
        else:
            a, b = order[min(i + 1, n - 1)], order[max(i - 1, 0)]
        t = P[a] - P[b]
        tan[j] = t / max(np.linalg.norm(t), 1e-12)
    if n == 0:
        y_c = 0.0
    elif corr.contour_closed:
        y_c = float(np.mean(P[order, 1]))
    else:
        y_c = 0.5 * (P[order[0], 1] + P[order[-1], 1])
    return tan, y_c


def _sides(corr, P):
    c = corr.contour_order
    return {"right": c[P[c, 0] < -MID_PLANE_MM], "left": c[P[c, 0] > MID_PLANE_MM]}


def contour_rows(model, correspondence=None, *, slab_mm=2.0, band_mm=6.0, reach_mm=40.0, drop_mm=4.0):
    """Candidate rows of the contour points off the mid-plane: ``{j: vertex ids}``.

    Row ``j`` holds the face-region vertices on landmark j's side of the face (between the lowest
    contour point's height minus ``band_mm`` and the side's highest contour point plus
    ``band_mm``) that lie within ``slab_mm`` of the plane through the landmark's surface point
    perpendicular to the outline there, within ``reach_mm`` of that point, and neither lower nor
    further forward than it by more than ``drop_mm`` (the row runs back over the cheek, not down
    the neck), plus the nearest of the model's ``contour_ids`` to that plane. The landmark's own
    surface point is added by :func:`candidate_cache`.

    Parameters
    ----------
    model : MorphableModel.
    correspondence : LandmarkCorrespondence or None (the model's 68 landmark vertices).
    slab_mm, band_mm, reach_mm, drop_mm : float, mm.
    """
    corr = LandmarkCorrespondence.ibug68(model) if correspondence is None else correspondence
    mean = model.mean.astype(np.float64)
    face = model.region_vertices("face") if "face" in model.vertex_regions else np.arange(model.n_vertices)
    P = corr.interpolate(mean[corr.corners(model.triangles)])
    tan, _ = _outline(corr, P)
    sides = _sides(corr, P)
    y_low = P[corr.contour_order, 1].min() if len(corr.contour_order) else 0.0
    rows = {}
    for side, sign in (("right", -1.0), ("left", 1.0)):
        pts = sides[side]
        if not len(pts):
            continue
        v = mean[face]
        band = ((sign * v[:, 0] > MID_PLANE_MM) & (v[:, 1] >= y_low - band_mm)
                & (v[:, 1] <= P[pts, 1].max() + band_mm))
        ids_band, vb = face[band], v[band]
        contour = np.asarray(model.contour_ids.get(side, []), np.int64)
        for j in pts:
            dist = (vb - P[j]) @ tan[j]
            near = ((np.linalg.norm(vb - P[j], axis=1) < reach_mm) & (vb[:, 1] >= P[j, 1] - drop_mm)
                    & (vb[:, 2] <= P[j, 2] + drop_mm))
            row = [ids_band[(np.abs(dist) < slab_mm) & near]]
            if len(contour):
                row.append([contour[np.argmin(np.abs((mean[contour] - P[j]) @ tan[j]))]])
            rows[int(j)] = np.unique(np.concatenate(row)).astype(np.int64)
    return rows


def _outward(corr, P):
    _, y_c = _outline(corr, P)
    o = np.zeros((len(corr), 3))
    c = corr.contour_order
    o[c, 0] = P[c, 0]
    o[c, 1] = P[c, 1] - y_c
    return o / np.maximum(np.linalg.norm(o, axis=1, keepdims=True), 1e-12)


def _key(corr):
    return (corr.name, corr.triangles.tobytes(), corr.bary.tobytes(), corr.contour_order.tobytes(),
            corr.contour_closed)


def candidate_cache(model, correspondence=None):
    """The :class:`CandidateCache` of ``model`` and ``correspondence`` (default: the model's 68
    landmark vertices), computed on first use, then stored on the model."""
    corr = LandmarkCorrespondence.ibug68(model) if correspondence is None else correspondence
    store = model.__dict__.setdefault("_fxlab_contour_caches", {})
    cache = store.get(id(corr))  # the same correspondence object: no need to compare its arrays
    if cache is not None and cache.correspondence is corr:
        return cache
    key = _key(corr)
    cache = store.get(key)
    if cache is not None:
        return cache
    n = len(corr)
    topo, _, _ = _disk.cached_arrays("contour", _topology_key(model, corr), lambda: (_topology(model, corr), {}),
                                     mmap=False)
    cand = topo["cand"]
    mu_p, Ei_p, Ee_p = model.correspondence_basis(corr)
    mu_c, Ei_c, Ee_c = model.subset(cand)
    own = corr.vertex_ids(model.triangles)
    ids = np.concatenate([own, cand])
    mean = np.concatenate([mu_p, mu_c])
    E = np.concatenate([np.concatenate([Ei_p, Ee_p], axis=2), np.concatenate([Ei_c, Ee_c], axis=2)])
    ptr, keys = topo["row_ptr"], topo["row_keys"]
    rows = {int(j): topo["row_pos"][ptr[i]:ptr[i + 1]] for i, j in enumerate(keys)}
    cache = CandidateCache(ids=ids, mean=mean, E_shape=np.ascontiguousarray(E, dtype=np.float32), normals=topo["normals"],
                           outward=_outward(corr, mu_p), landmark_index=np.arange(n), rows=rows,
                           sides={"left": topo["side_left"], "right": topo["side_right"]}, correspondence=corr)
    store[key] = store[id(corr)] = cache
    return cache


def _topology_key(model, corr):
    """Digest of everything :func:`_topology` reads: the mean face, the triangles, the face region,
    the contour vertices, the correspondence and this module's code."""
    h = hashlib.sha256(Path(__file__).read_bytes())
    for a in (model.mean, model.triangles, model.vertex_regions.get("face", np.zeros(0, np.int64)),
              *(np.asarray(model.contour_ids.get(k, []), np.int64) for k in ("left", "right"))):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    for part in _key(corr):
        h.update(part if isinstance(part, bytes) else repr(part).encode())
    return h.hexdigest()[:32]


def _topology(model, corr):
    """The geometry-derived part of the candidate cache, stored on disk (a cold command-line fit
    spent 40-70 ms on it): the candidate vertices ``cand``, each contour point's row as positions
    into ``[own points, cand]`` (``row_keys``, CSR ``row_ptr`` / ``row_pos``), the contour points on
    each side of the mid-plane that have rows, and the unit normals (N + C, 3) of the mean face."""
    n = len(corr)
    own = corr.vertex_ids(model.triangles)
    rows_v = contour_rows(model, corr)
    # candidate vertices other than the points' own vertices
    cand = np.unique(np.concatenate([np.zeros(0, np.int64)] + list(rows_v.values())))
    cand = cand[~np.isin(cand, own[own >= 0])]
    nv = model.vertex_normals()
    n_p = corr.interpolate(nv[corr.corners(model.triangles)])
    at_vertex = own >= 0
    n_p[at_vertex] = nv[own[at_vertex]]  # exactly the vertex normal
    n_p[~at_vertex] /= np.maximum(np.linalg.norm(n_p[~at_vertex], axis=1, keepdims=True), 1e-12)
    normals = np.concatenate([n_p, nv[cand]])
    cand_pos = {int(v): n + i for i, v in enumerate(cand)}
    for j in range(n - 1, -1, -1):  # a point's own vertex in another point's row: that point's row
        if own[j] >= 0:
            cand_pos[int(own[j])] = j
    keys, pos_all, ptr = [], [], [0]
    for j, r in rows_v.items():
        vs = np.unique(np.r_[r, own[j]]) if own[j] >= 0 else r
        pos = [j if v == own[j] else cand_pos[int(v)] for v in vs]
        if own[j] < 0:
            pos = [j] + pos
        keys.append(j)
        pos_all.extend(pos)
        ptr.append(len(pos_all))
    P = model.correspondence_basis(corr)[0]
    sides = {k: v[np.isin(v, keys)].astype(np.int64) for k, v in _sides(corr, P).items()}
    return {"cand": cand.astype(np.int64), "row_keys": np.asarray(keys, np.int64), "row_ptr": np.asarray(ptr, np.int64),
            "row_pos": np.asarray(pos_all, np.int64), "side_left": sides["left"], "side_right": sides["right"],
            "normals": normals.astype(np.float64)}


def _side_rows(cache, side):
    """Candidate rows of one side, gathered once per cache: ``(points (J,), pos (J, L), valid (J, L),
    slot (J, L), mean (U, 3), E (U * 3, K + M), normals (U, 3), outward (J, 3))``; ``outward`` holds
    the rows' model-frame outward directions.

    ``pos`` pads every row to the longest one (``valid`` marks the real entries). The rows share
    vertices and are mostly padding (17 rows of up to 65 entries hold 195 on MediaPipe's face
    oval), so the geometry is kept once per distinct position ``pos[valid]``: ``slot`` indexes
    those U positions (a padding slot repeats its row's first entry)."""
    store = cache.__dict__.setdefault("_side_rows", {})
    if side not in store:
        pts = cache.sides[side]
        rows = [cache.rows[int(j)] for j in pts]
        Lmax = max(len(r) for r in rows)
        pos = np.empty((len(rows), Lmax), np.int64)
        valid = np.zeros((len(rows), Lmax), bool)
        for i, r in enumerate(rows):
            pos[i, :len(r)] = r
            pos[i, len(r):] = r[0]
            valid[i, :len(r)] = True
        uniq, slot = np.unique(pos, return_inverse=True)
        slot = slot.reshape(pos.shape)
        store[side] = (pts, pos, valid, np.ascontiguousarray(slot, dtype=np.int64),
                       np.ascontiguousarray(cache.mean[uniq], dtype=np.float64),
                       np.ascontiguousarray(cache.E_shape[uniq], dtype=np.float64).reshape(3 * uniq.size, -1),
                       np.ascontiguousarray(cache.normals[uniq], dtype=np.float64),
                       np.ascontiguousarray(cache.outward[pts], dtype=np.float64))
    return store[side]


def _side_points(cache, side, shape):
    """Model-frame points (U, 3) mm of one side's distinct candidates for ``shape`` (K + M,); the
    last result per side is kept (the camera stage asks again with the same shape every round)."""
    _, _, _, _, mean, E, _, _ = _side_rows(cache, side)
    memo = cache.__dict__.setdefault("_side_points", {})
    key = shape.tobytes()
    hit = memo.get(side)
    if hit is not None and hit[0] == key:
        return hit[1]
    X = mean + (E @ shape).reshape(mean.shape) if np.any(shape) else mean
    memo[side] = (key, X)
    return X


def _pick_python(R, t, f, cx, cy, X, normals, slot, valid, outward, front_cos):
    """Per row ``j`` of a side's candidates, the entry (column of ``slot``) :func:`_choose` takes.

    ``X`` (U, 3) model-frame candidate points (mm) and ``normals`` (U, 3); ``slot`` (J, L) indexes
    them per row, ``valid`` (J, L) marks real entries; ``outward`` (J, 3) the rows' model-frame
    outward directions. Camera: ``X_cam = R X + t``, ``uv = f X_cam[:2] / X_cam[2] + (cx, cy)``.
    An entry faces the camera when ``cos(R n, X_cam) < front_cos``; the row takes its camera-facing
    entry of largest ``uv . (R o)[:2]`` (the first of equal ones), or, with none facing, its entry
    of smallest cosine. Written as loops, compiled (:func:`~fxlab.core.numba_cache.compile_kernels`):
    the arrays are small, so NumPy's per-call overhead would dominate.

    Returns
    -------
    (J,) int64 array, per row the chosen column of ``slot``.
    """
    U = X.shape[0]
    cos = np.empty(U)
    u = np.empty(U)
    v = np.empty(U)
    for i in range(U):
        x0 = R[0, 0] * X[i, 0] + R[0, 1] * X[i, 1] + R[0, 2] * X[i, 2] + t[0]
        x1 = R[1, 0] * X[i, 0] + R[1, 1] * X[i, 1] + R[1, 2] * X[i, 2] + t[1]
        x2 = R[2, 0] * X[i, 0] + R[2, 1] * X[i, 1] + R[2, 2] * X[i, 2] + t[2]
        n0 = R[0, 0] * normals[i, 0] + R[0, 1] * normals[i, 1] + R[0, 2] * normals[i, 2]
        n1 = R[1, 0] * normals[i, 0] + R[1, 1] * normals[i, 1] + R[1, 2] * normals[i, 2]
        n2 = R[2, 0] * normals[i, 0] + R[2, 1] * normals[i, 1] + R[2, 2] * normals[i, 2]
        cos[i] = (n0 * x0 + n1 * x1 + n2 * x2) / np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        u[i] = f * x0 / x2 + cx
        v[i] = f * x1 / x2 + cy
    J, L = slot.shape
    pick = np.empty(J, np.int64)
    for j in range(J):
        o0 = R[0, 0] * outward[j, 0] + R[0, 1] * outward[j, 1] + R[0, 2] * outward[j, 2]
        o1 = R[1, 0] * outward[j, 0] + R[1, 1] * outward[j, 1] + R[1, 2] * outward[j, 2]
        best, best_score = -1, -np.inf
        low, low_cos = 0, np.inf
        for k in range(L):
            if not valid[j, k]:
                continue
            i = slot[j, k]
            if cos[i] < low_cos:
                low, low_cos = k, cos[i]
            if cos[i] < front_cos:
                sc = u[i] * o0 + v[i] * o1
                if best < 0 or sc > best_score:
                    best, best_score = k, sc
        pick[j] = best if best >= 0 else low
    return pick


_k = compile_kernels(__name__, {"_pick_kernel": (
    _pick_python, "i8[::1](f8[:, ::1], f8[::1], f8, f8, f8, f8[:, ::1], f8[:, ::1], i8[:, ::1], b1[:, ::1], f8[:, ::1], f8)",
    {})})
_pick_kernel = _k._pick_kernel


def _choose(cache, camera, shape, min_yaw_deg):
    """Positions (N,) into cache.ids: the points' own rows, turned-away contour rows at their outermost.

    All rows of the turned-away side at once: per row, the camera-facing vertex that projects
    furthest along the landmark's outward direction, or, if the whole row faces away, its most
    camera-facing vertex (:func:`_pick_python`).
    """
    idx = cache.landmark_index.copy()
    R = camera.R
    # the head's yaw from R = FLIP @ head rotation, without a second Rodrigues
    yaw = np.degrees(np.arctan2(R[0, 2], -R[2, 2]))
    if abs(yaw) <= min_yaw_deg:
        return idx
    side = "left" if yaw > 0 else "right"
    if not len(cache.sides[side]):
        return idx
    pts, pos, valid, slot, _, _, normals, outward = _side_rows(cache, side)
    X = _side_points(cache, side, np.ascontiguousarray(shape, dtype=np.float64))
    pick = _pick_kernel(np.ascontiguousarray(R, dtype=np.float64), np.ascontiguousarray(camera.t, dtype=np.float64),
                        float(camera.focal_px), float(camera.cx), float(camera.cy),
                        np.ascontiguousarray(X, dtype=np.float64),
                        normals, slot, valid, outward, float(FRONT_COS))
    idx[pts] = pos[np.arange(len(pts)), pick]
    return idx


def choose_contour(cache, camera, alpha, beta, *, min_yaw_deg=MIN_YAW_DEG):
    """Correspondences (N,) into ``cache.ids``: own surface points, turned-away contour on the silhouette.

    Parameters
    ----------
    cache : CandidateCache; camera : Camera; alpha (K,), beta (M,) the current shape.
    min_yaw_deg : float, below this ``|yaw|`` all contour points keep their own surface points.

    Returns
    -------
    (N,) int positions into the cache's rows (``cache.ids[result]`` are vertex ids, -1 for a
    landmark's own surface point that is not a vertex).
    """
    return _choose(cache, camera, np.concatenate([alpha, beta]), min_yaw_deg)


def silhouette_landmarks(model, alpha, beta, camera, *, correspondence=None, min_yaw_deg=MIN_YAW_DEG):
    """Ground-truth contour landmarks (N, 2) px for a face: the contour points on the silhouette.

    The landmark points projected, with the turned-away contour points replaced by the outermost
    projected vertex of their candidate row (:func:`contour_rows`) on the true shape, i.e. the
    point of the occluding contour where annotators would put them.

    Parameters
    ----------
    model : MorphableModel; alpha (K,), beta (M,); camera : Camera.
    correspondence : LandmarkCorrespondence or None (the model's 68 landmark vertices).
    """
    cache = candidate_cache(model, correspondence)
    a, b = model.check_coefficients(alpha, beta)
    shape = np.concatenate([a, b])
    idx = _choose(cache, camera, shape, min_yaw_deg)
    return camera.project(cache.mean[idx] + cache.E_shape[idx] @ shape)
