"""The linear morphable face model: geometry = mean + E_id alpha + E_exp beta.

All geometry is in **millimetres** in the model frame (x to the subject's left, y up, z towards the
viewer); loaders convert from the file's unit. Bases are stored as ``(3 N, K)`` float32 matrices
whose row ``3 i + c`` is coordinate ``c`` of vertex ``i`` and whose columns are pre-scaled by the
mode's standard deviation, so that identity (and PCA expression / albedo) coefficients have the
prior N(0, 1). Blendshape expression models keep their weights in [0, 1].
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from ..core.errors import InvalidInputError


def _coeffs(x, n, what):
    if x is None:
        return np.zeros(n)
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape[0] > n:
        raise InvalidInputError(f"{what} has {a.shape[0]} coefficients, the model has {n}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{what} coefficients must be finite")
    if a.shape[0] < n:  # fewer coefficients than modes: the rest are zero (leading modes)
        a = np.concatenate([a, np.zeros(n - a.shape[0])])
    return a


def _fresh_meta(meta, **extra):
    """A new meta dict without the transient per-model caches (keys starting with "_"), which
    belong to one model and must not leak into a copy or a crop with other arrays."""
    out = {k: v for k, v in meta.items() if not str(k).startswith("_")}
    out.update(extra)
    return out


def vertex_normals(vertices, triangles):
    """Area-weighted unit vertex normals (N, 3) of a triangle mesh (outward for CCW triangles).

    Each triangle adds its cross product ``(V1 - V0) x (V2 - V0)`` (twice its area times its unit
    normal) to its three corners; the sums are normalised (zero-length sums stay zero).
    Accumulated with ``np.bincount``, several times faster than ``np.add.at``.

    Parameters
    ----------
    vertices : (N, 3) float, any unit.
    triangles : (T, 3) int.

    Returns
    -------
    (N, 3) float64 unit normals.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles)
    vt = np.take(v, t.T, axis=0)  # (3, T, 3) corners; one gather instead of four
    a, b = vt[1] - vt[0], vt[2] - vt[0]
    a0, a1, a2, b0, b1, b2 = a[:, 0], a[:, 1], a[:, 2], b[:, 0], b[:, 1], b[:, 2]
    fn = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)  # a x b, the same products as np.cross
    idx = t.reshape(-1)
    n = np.empty_like(v)
    for c in range(3):
        n[:, c] = np.bincount(idx, weights=np.repeat(fn[c], 3), minlength=len(v))
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 0, ln, 1.0)


def _inside_polygon(p, poly):
    """(k,) bool: points p (k, 2) strictly inside the closed polygon (m, 2) (even-odd rule)."""
    inside = np.zeros(len(p), bool)
    x, y = p[:, 0], p[:, 1]
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        crosses = (a[1] > y) != (b[1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= crosses & (x < xc)
    return inside


def _dist_to_polyline(p, poly):
    """Distance (k,) from points p (k, 2) to a polyline (m, 2)."""
    d = np.full(len(p), np.inf)
    for a, b in zip(poly[:-1], poly[1:]):
        ab = b - a
        t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(p - (a + t[:, None] * ab), axis=1))
    return d


def _nearest_distance(p, q, chunk=2048):
    """Distance (k,) from each point p (k, 2) to the nearest of the points q (m, 2)."""
    out = np.empty(len(p))
    for i in range(0, len(p), chunk):
        dx = p[i:i + chunk, 0, None] - q[None, :, 0]
        dy = p[i:i + chunk, 1, None] - q[None, :, 1]
        out[i:i + chunk] = np.sqrt(np.min(dx * dx + dy * dy, axis=1))
    return out


def render_triangles(model):
    """Triangle ids (T',) drawn when rendering ``model``: all but the transparent overlay regions
    (``model.meta['overlay_regions']``, e.g. ICT's eye blend / occlusion / lacrimal shells).
    Cached on the model."""
    key = ("render_triangles",)
    cache = model.meta.setdefault("_fxlab_cache", {})
    if key not in cache:
        over = [r for r in model.meta.get("overlay_regions", []) if r in model.triangle_regions]
        keep = np.ones(model.n_triangles, bool)
        if over:
            keep[model.region_triangles(*over)] = False
        cache[key] = np.nonzero(keep)[0]
    return cache[key]


def skin_vertex_ids(model, *, eye_margin_mm=4.0, brow_margin_mm=6.0, mouth_margin_mm=1.0,
                    regions=("narrow_face", "face")):
    """Vertex ids (k,) of skin that the colour and photometric terms use (cached on the model).

    The first of ``regions`` present in the model (the whole mesh if none), restricted to vertices
    that the albedo basis covers, minus, on the model's mean shape seen from the front (x, y in mm):

    * the eyes: inside the eye contours (landmarks 36-41, 42-47) grown by ``eye_margin_mm``;
    * the eyebrows: within ``brow_margin_mm`` of the brow polylines (landmarks 17-21, 22-26);
    * the mouth interior: inside the inner lip contour (landmarks 60-67) grown by ``mouth_margin_mm``
      (the lips themselves stay in);
    * skin that the eyelashes hang over (within ``eye_margin_mm`` of an eyelash vertex).

    Hair, beards and glasses are not modelled; the photometric term's robust weight handles them.

    Returns
    -------
    (k,) int64 sorted vertex ids.
    """
    key = ("skin", eye_margin_mm, brow_margin_mm, mouth_margin_mm, tuple(regions))
    cache = model.meta.setdefault("_fxlab_cache", {})
    if key in cache:
        return cache[key]
    reg = next((r for r in regions if r in model.vertex_regions), None)
    ids = model.region_vertices(reg) if reg else np.arange(model.n_vertices)
    if model.albedo_basis is not None and model.n_albedo:
        B = model.albedo_basis.reshape(model.n_vertices, 3, -1)
        covered = np.abs(B).reshape(model.n_vertices, -1).max(axis=1) > 0
        if covered[ids].any():
            ids = ids[covered[ids]]
    if model.landmark_ids is not None and len(model.landmark_ids) == 68:
        lm = model.mean[model.landmark_ids].astype(np.float64)[:, :2]
        xy = model.mean[ids].astype(np.float64)[:, :2]
        drop = np.zeros(len(ids), bool)
        for poly, margin in ((lm[36:42], eye_margin_mm), (lm[42:48], eye_margin_mm),
                             (lm[60:68], mouth_margin_mm)):
            drop |= _inside_polygon(xy, poly)
            drop |= _dist_to_polyline(xy, np.vstack([poly, poly[:1]])) < margin
        for seg in (lm[17:22], lm[22:27]):
            drop |= _dist_to_polyline(xy, seg) < brow_margin_mm
        ids = ids[~drop]
    lash = [r for r in ("eyelashes_left", "eyelashes_right") if r in model.vertex_regions]
    if lash:  # skin that eyelashes hang over (seen from the front) gets their colour mixed in
        L = model.mean[model.region_vertices(*lash)].astype(np.float64)[:, :2]
        xy = model.mean[ids].astype(np.float64)[:, :2]
        # only points in the lashes' bounding box grown by the margin can be near one
        near = np.all((xy >= L.min(axis=0) - eye_margin_mm) & (xy <= L.max(axis=0) + eye_margin_mm), axis=1)
        keep = np.ones(len(ids), bool)
        keep[near] = _nearest_distance(xy[near], L) > eye_margin_mm
        ids = ids[keep]
    cache[key] = np.asarray(ids, np.int64)
    return cache[key]


@dataclass(frozen=True, eq=False)
class LandmarkCorrespondence:
    """Where each landmark of a scheme lies on the model's surface: a triangle and barycentric
    coordinates per point.

    A vertex landmark is the special case of a barycentric coordinate 1 at one corner
    (:meth:`from_vertices`). Contour (silhouette) points, such as the jaw points 0-16 of the iBUG
    68 scheme or MediaPipe's face oval, are those that the sparse fit may slide onto the occluding
    contour on a turned head (:mod:`fxlab.fitting.contour`).

    Attributes
    ----------
    triangles : (N,) int64 triangle ids into the model's ``triangles``.
    bary : (N, 3) float64 barycentric coordinates (rows sum to 1) of the triangle's corners.
    contour : (N,) bool, silhouette points.
    contour_order : (C,) int64 indices of the contour points in order along the outline (default:
        the contour points in index order); neighbours in this order give the outline's direction.
    contour_closed : bool, the outline is a closed loop (a face oval) rather than an open chain (a jaw).
    name : str, the landmark scheme (e.g. ``"ibug68"``, ``"mediapipe478"``).
    """

    triangles: np.ndarray
    bary: np.ndarray
    contour: np.ndarray = None
    contour_order: np.ndarray = None
    contour_closed: bool = False
    name: str = ""

    def __post_init__(self):
        tri = np.asarray(self.triangles, dtype=np.int64).reshape(-1)
        n = tri.shape[0]
        try:
            b = np.asarray(self.bary, dtype=np.float64).reshape(n, 3)
        except ValueError:
            raise InvalidInputError(f"bary must have shape (N, 3) = ({n}, 3), got {np.shape(self.bary)}") from None
        if n == 0:
            raise InvalidInputError("a landmark correspondence needs at least one point")
        if not np.all(np.isfinite(b)) or np.any(np.abs(b.sum(axis=1) - 1.0) > 1e-6) or np.any(b < -1e-6):
            raise InvalidInputError("barycentric coordinates must be finite, non-negative and sum to 1 per point")
        c = np.zeros(n, bool) if self.contour is None else np.asarray(self.contour, dtype=bool).reshape(-1)
        if c.shape != (n,):
            raise InvalidInputError(f"contour must be {n} booleans, got shape {c.shape}")
        order = np.nonzero(c)[0] if self.contour_order is None else np.asarray(self.contour_order, np.int64)
        if sorted(order.tolist()) != np.nonzero(c)[0].tolist():
            raise InvalidInputError("contour_order must list every contour point exactly once")
        for k, v in (("triangles", tri), ("bary", b), ("contour", c), ("contour_order", order)):
            v.setflags(write=False)
            object.__setattr__(self, k, v)
        object.__setattr__(self, "contour_closed", bool(self.contour_closed))

    def __len__(self):
        return self.triangles.shape[0]

    @classmethod
    def from_vertices(cls, triangles, vertex_ids, *, contour=None, name=""):
        """The correspondence of vertex landmarks: each point at a corner of a triangle that uses it.

        Parameters
        ----------
        triangles : (T, 3) int, the model's triangles (or a MorphableModel).
        vertex_ids : (N,) int vertex ids.
        contour : (N,) bool or index array of the contour points, or None.
        name : str.
        """
        if isinstance(triangles, MorphableModel):
            triangles = triangles.triangles
        tri = np.asarray(triangles, dtype=np.int64)
        ids = np.asarray(vertex_ids, dtype=np.int64).reshape(-1)
        flat = tri.reshape(-1)
        first = np.full(int(max(flat.max(), ids.max())) + 1, -1, np.int64)
        # the first (triangle, corner) slot of every vertex: reverse order so the first one wins
        pos = np.arange(flat.size - 1, -1, -1)
        first[flat[pos]] = pos
        slot = first[ids]
        if np.any(slot < 0):
            raise InvalidInputError(f"vertices {ids[slot < 0].tolist()} belong to no triangle")
        bary = np.zeros((len(ids), 3))
        bary[np.arange(len(ids)), slot % 3] = 1.0
        mask = None
        if contour is not None:
            cc = np.asarray(contour)
            mask = cc.astype(bool) if cc.dtype == bool else np.isin(np.arange(len(ids)), cc)
        return cls(triangles=slot // 3, bary=bary, contour=mask, name=name)

    @classmethod
    def ibug68(cls, model):
        """The model's own 68 landmark vertices, jaw points 0-16 as an open contour (cached on the model)."""
        if model.landmark_ids is None:
            raise InvalidInputError(f"model {model.name!r} has no 68-landmark vertex ids; give them to the "
                                    "loader (landmarks=...) to fit landmarks")
        hit = model.__dict__.get("_ibug68")
        if hit is None or hit[0] is not model.landmark_ids:
            hit = (model.landmark_ids,
                   cls.from_vertices(model.triangles, model.landmark_ids, contour=np.arange(17), name="ibug68"))
            model.__dict__["_ibug68"] = hit
        return hit[1]

    def corners(self, triangles):
        """(N, 3) int64 vertex ids of each point's triangle corners (``triangles``: the model's (T, 3))."""
        return np.asarray(triangles, np.int64)[self.triangles]

    def interpolate(self, corner_values):
        """Barycentric interpolation at the points: ``sum_k bary[:, k] * corner_values[:, k]``.

        Parameters
        ----------
        corner_values : (N, 3, ...) array, any quantity at each point's triangle corners (in the
            order of :meth:`corners`), e.g. ``vertex_values[corr.corners(model.triangles)]``.

        Returns
        -------
        (N, ...) array, in the quantity's units.
        """
        a = np.asarray(corner_values)
        if a.shape[:2] != (len(self), 3):
            raise InvalidInputError(f"corner values must have shape ({len(self)}, 3, ...), got {a.shape}")
        b = self.bary.reshape((len(self), 3) + (1,) * (a.ndim - 2))
        return b[:, 0] * a[:, 0] + b[:, 1] * a[:, 1] + b[:, 2] * a[:, 2]

    def vertex_ids(self, triangles):
        """(N,) vertex id of each point that sits on a vertex (one barycentric coordinate 1), -1 elsewhere."""
        tri = np.asarray(triangles)[self.triangles]
        k = np.argmax(self.bary, axis=1)
        on = self.bary[np.arange(len(self)), k] == 1.0
        return np.where(on, tri[np.arange(len(self)), k], -1)

    def to_dict(self):
        """JSON-ready dict."""
        return {"name": self.name, "triangles": self.triangles.tolist(), "bary": self.bary.tolist(),
                "contour": self.contour.tolist(), "contour_order": self.contour_order.tolist(),
                "contour_closed": self.contour_closed}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(triangles=d["triangles"], bary=d["bary"], contour=d.get("contour"),
                       contour_order=d.get("contour_order"), contour_closed=d.get("contour_closed", False),
                       name=d.get("name", ""))
        except (KeyError, TypeError) as e:
            raise InvalidInputError(f"not a landmark correspondence ({e!r}); expected the keys triangles, bary") from None


@dataclass
class MorphableModel:
    """A linear 3D morphable face model.

    Attributes
    ----------
    mean : (N, 3) float32, mm.
    identity_basis : (3N, K) float32, mm per unit coefficient (prior N(0, 1)).
    expression_basis : (3N, M) float32, mm per unit coefficient.
    expression_kind : ``"blendshape"`` (weights in [0, 1]) or ``"pca"`` (prior N(0, 1)).
    expression_names : list of M str.
    triangles : (T, 3) int32, counter-clockwise seen from outside.
    landmark_ids : (68,) int64 vertex ids of the iBUG 68 points, or None.
    contour_ids : dict ``{"left": ids, "right": ids}`` jaw-contour candidate vertices, possibly
        empty. Ordered like the landmarks 0-16: ``"right"`` (the subject's right, -x, landmarks 0-8)
        from the top of the jaw down to the chin, ``"left"`` (+x, landmarks 8-16) from the chin up.
    vertex_regions : dict name -> vertex ids; triangle_regions : dict name -> triangle ids.
    uv : (U, 2) float32 texture coordinates or None; triangle_uv : (T, 3) int32 or None.
    triangle_material : (T,) int16 or None, indices into ``material_names``.
    albedo_mean : (N, 3) float32 linear RGB or None; albedo_basis : (3N, L) float32 or None;
    albedo_kind : ``"pca"`` (the model's own), ``"generic"`` (see :mod:`fxlab.model.albedo`) or None.
    name, source : str; meta : dict of extra information (e.g. ``overlay_regions``).
    """

    mean: np.ndarray
    identity_basis: np.ndarray
    expression_basis: np.ndarray
    triangles: np.ndarray
    expression_kind: str = "blendshape"
    expression_names: list = field(default_factory=list)
    landmark_ids: Optional[np.ndarray] = None
    contour_ids: dict = field(default_factory=dict)
    vertex_regions: dict = field(default_factory=dict)
    triangle_regions: dict = field(default_factory=dict)
    uv: Optional[np.ndarray] = None
    triangle_uv: Optional[np.ndarray] = None
    triangle_material: Optional[np.ndarray] = None
    material_names: list = field(default_factory=list)
    albedo_mean: Optional[np.ndarray] = None
    albedo_basis: Optional[np.ndarray] = None
    albedo_kind: Optional[str] = None
    name: str = "model"
    source: str = ""
    meta: dict = field(default_factory=dict)
    units: str = "mm"

    def __post_init__(self):
        n = self.mean.shape[0]
        for nm in ("identity_basis", "expression_basis"):
            b = getattr(self, nm)
            if b.ndim != 2 or b.shape[0] != 3 * n:
                raise InvalidInputError(f"{nm} must have shape (3N, K) = ({3 * n}, K), got {b.shape}")
        if self.expression_kind not in ("blendshape", "pca"):
            raise InvalidInputError(f"expression_kind must be 'blendshape' or 'pca', got {self.expression_kind!r}")
        if not self.expression_names:
            self.expression_names = [f"exp{k:03d}" for k in range(self.n_expression)]
        self._lmk_cache = None

    # -- sizes --------------------------------------------------------------------------------
    @property
    def n_vertices(self):
        return self.mean.shape[0]

    @property
    def n_identity(self):
        return self.identity_basis.shape[1]

    @property
    def n_expression(self):
        return self.expression_basis.shape[1]

    @property
    def n_albedo(self):
        return 0 if self.albedo_basis is None else self.albedo_basis.shape[1]

    @property
    def n_triangles(self):
        return self.triangles.shape[0]

    def __repr__(self):
        return (f"MorphableModel({self.name!r}: {self.n_vertices} vertices, {self.n_triangles} triangles, "
                f"{self.n_identity} identity modes, {self.n_expression} {self.expression_kind} expressions, "
                f"albedo={self.albedo_kind}, units={self.units})")

    # -- evaluation ---------------------------------------------------------------------------
    def check_coefficients(self, alpha=None, beta=None):
        """Validated full-length coefficient vectors ``(alpha (K,), beta (M,))`` (zeros where None)."""
        return (_coeffs(alpha, self.n_identity, "identity (alpha)"),
                _coeffs(beta, self.n_expression, "expression (beta)"))

    def geometry(self, alpha=None, beta=None):
        """Vertices (N, 3) in mm: ``mean + E_id alpha + E_exp beta``.

        Examples
        --------
        >>> import fxlab
        >>> m = fxlab.load_model()                     # doctest: +SKIP
        >>> m.geometry(beta=m.expression_vector(jawOpen=1.0)).shape   # doctest: +SKIP
        (26719, 3)
        """
        a, b = self.check_coefficients(alpha, beta)
        d = self.identity_basis @ a.astype(np.float32) + self.expression_basis @ b.astype(np.float32)
        return self.mean.astype(np.float64) + d.reshape(-1, 3)

    def identity_geometry(self, alpha=None):
        """Neutral-expression vertices (N, 3) mm of identity ``alpha``."""
        return self.geometry(alpha, None)

    def expression_displacement(self, beta):
        """The expression part ``E_exp beta`` as (N, 3) mm (what a transfer carries over)."""
        _, b = self.check_coefficients(None, beta)
        return (self.expression_basis @ b.astype(np.float32)).reshape(-1, 3).astype(np.float64)

    def subset(self, vertex_ids):
        """Rows of the model at some vertices: ``(mean (k, 3), E_id (k, 3, K), E_exp (k, 3, M))``, float64."""
        ids = np.asarray(vertex_ids, dtype=np.int64)
        rows = (3 * ids[:, None] + np.arange(3)).reshape(-1)
        return (self.mean[ids].astype(np.float64),
                self.identity_basis[rows].astype(np.float64).reshape(len(ids), 3, self.n_identity),
                self.expression_basis[rows].astype(np.float64).reshape(len(ids), 3, self.n_expression))

    def subset_geometry(self, vertex_ids, alpha=None, beta=None):
        """Vertices (k, 3) mm at ``vertex_ids`` only, without forming the full mesh."""
        a, b = self.check_coefficients(alpha, beta)
        mu, Ei, Ee = self.subset(vertex_ids)
        return mu + Ei @ a + Ee @ b

    def landmark_basis(self):
        """Cached ``(mean (68, 3), E_id (68, 3, K), E_exp (68, 3, M))`` at the landmark vertices."""
        if self.landmark_ids is None:
            raise InvalidInputError(f"model {self.name!r} has no 68-landmark vertex ids; give them to the "
                                    "loader (landmarks=...) to fit landmarks")
        if self._lmk_cache is None:
            self._lmk_cache = self.subset(self.landmark_ids)
        return self._lmk_cache

    def correspondence_basis(self, correspondence):
        """Rows of the model at surface points, by barycentric interpolation of the triangle corners.

        Parameters
        ----------
        correspondence : LandmarkCorrespondence with N points.

        Returns
        -------
        mean (N, 3) mm, E_id (N, 3, K), E_exp (N, 3, M) mm per unit coefficient, float64. A point with
        barycentric coordinate 1 at a corner gets exactly that vertex's rows (:meth:`subset`).
        """
        c = correspondence
        if np.any(c.triangles < 0) or np.any(c.triangles >= self.n_triangles):
            raise InvalidInputError(f"correspondence {c.name!r} refers to triangles outside 0..{self.n_triangles - 1}")
        rows = self.subset(c.corners(self.triangles).reshape(-1))
        return tuple(c.interpolate(a.reshape((len(c), 3) + a.shape[1:])) for a in rows)

    def landmark_geometry(self, alpha=None, beta=None):
        """The 68 landmark vertices (68, 3) in mm, computed from the 68 rows only."""
        a, b = self.check_coefficients(alpha, beta)
        mu, Ei, Ee = self.landmark_basis()
        return mu + Ei @ a + Ee @ b

    def vertex_normals(self, vertices=None):
        """Unit vertex normals (N, 3) of ``vertices`` (default: the mean) with this model's triangles."""
        return vertex_normals(self.mean if vertices is None else vertices, self.triangles)

    def expression_vector(self, **weights):
        """A beta vector (M,) from named weights, e.g. ``expression_vector(jawOpen=0.8, mouthSmile_L=0.5)``."""
        b = np.zeros(self.n_expression)
        index = {n: i for i, n in enumerate(self.expression_names)}
        for k, w in weights.items():
            if k not in index:
                raise InvalidInputError(f"unknown expression {k!r}; the model has: {', '.join(self.expression_names)}")
            b[index[k]] = w
        return b

    # -- colour -------------------------------------------------------------------------------
    def albedo(self, gamma=None, *, clip=True):
        """Per-vertex linear-RGB albedo (N, 3): ``albedo_mean + E_alb gamma``, clipped to [0, 1]
        unless ``clip=False`` (what the colour fit models)."""
        if self.albedo_mean is None:
            raise InvalidInputError(f"model {self.name!r} has no albedo model; use "
                                    "fxlab.model.with_generic_albedo(model)")
        g = _coeffs(gamma, self.n_albedo, "albedo (gamma)")
        a = self.albedo_mean.astype(np.float64)
        if self.n_albedo:
            a = a + (self.albedo_basis @ g.astype(np.float32)).reshape(-1, 3)
        return np.clip(a, 0.0, 1.0) if clip else a

    # -- regions ------------------------------------------------------------------------------
    def region_vertices(self, *names):
        """Sorted unique vertex ids of the union of named regions."""
        missing = [n for n in names if n not in self.vertex_regions]
        if missing:
            raise InvalidInputError(f"unknown region(s) {missing}; the model has: {sorted(self.vertex_regions)}")
        return np.unique(np.concatenate([self.vertex_regions[n] for n in names]))

    def region_triangles(self, *names):
        """Sorted unique triangle ids of the union of named regions."""
        missing = [n for n in names if n not in self.triangle_regions]
        if missing:
            raise InvalidInputError(f"unknown region(s) {missing}; the model has: {sorted(self.triangle_regions)}")
        return np.unique(np.concatenate([self.triangle_regions[n] for n in names]))

    def render_triangles(self):
        """Triangle ids drawn when rendering (all but the overlay regions); see :func:`render_triangles`."""
        return render_triangles(self)

    def skin_vertex_ids(self, **margins):
        """Skin vertex ids of the colour and photometric terms; see :func:`skin_vertex_ids`."""
        return skin_vertex_ids(self, **margins)

    def vertex_mask(self, *names):
        """(N,) bool mask of the named regions' vertices."""
        m = np.zeros(self.n_vertices, bool)
        m[self.region_vertices(*names)] = True
        return m

    def crop(self, *regions, vertex_ids=None):
        """A new model restricted to some regions (or explicit vertex ids), consistently re-indexed.

        Triangles are kept when all three corners are kept; landmark and contour ids are re-indexed
        (a landmark outside the crop raises, since the sparse fit needs all 68); regions are
        intersected; bases, albedo and UVs follow.

        Examples
        --------
        >>> face = model.crop("face")                  # doctest: +SKIP
        """
        if vertex_ids is None:
            if not regions:
                raise InvalidInputError("crop() needs region names or vertex_ids")
            keep = self.region_vertices(*regions)
        else:
            keep = np.unique(np.asarray(vertex_ids, dtype=np.int64))
        new_index = -np.ones(self.n_vertices, np.int64)
        new_index[keep] = np.arange(len(keep))
        tri_keep = np.all(new_index[self.triangles] >= 0, axis=1)
        tri_ids = np.nonzero(tri_keep)[0]
        tri_new = -np.ones(self.n_triangles, np.int64)
        tri_new[tri_ids] = np.arange(len(tri_ids))
        rows = (3 * keep[:, None] + np.arange(3)).reshape(-1)
        lmk = None
        if self.landmark_ids is not None:
            lmk = new_index[self.landmark_ids]
            if np.any(lmk < 0):
                raise InvalidInputError(f"crop {regions or 'vertex_ids'} drops landmark(s) "
                                        f"{np.nonzero(lmk < 0)[0].tolist()}; include their vertices")
        def _remap(d, index):
            out = {}
            for k, ids in d.items():
                r = index[np.asarray(ids, np.int64)]
                r = r[r >= 0]
                if len(r):
                    out[k] = r
            return out
        contour = {k: new_index[np.asarray(v, np.int64)] for k, v in self.contour_ids.items()}
        contour = {k: v[v >= 0] for k, v in contour.items()}
        m = MorphableModel(
            mean=np.ascontiguousarray(self.mean[keep]),
            identity_basis=np.ascontiguousarray(self.identity_basis[rows]),
            expression_basis=np.ascontiguousarray(self.expression_basis[rows]),
            triangles=new_index[self.triangles[tri_ids]].astype(np.int32),
            expression_kind=self.expression_kind, expression_names=list(self.expression_names),
            landmark_ids=lmk, contour_ids=contour,
            vertex_regions=_remap(self.vertex_regions, new_index),
            triangle_regions=_remap(self.triangle_regions, tri_new),
            uv=self.uv, triangle_uv=None if self.triangle_uv is None else self.triangle_uv[tri_ids],
            triangle_material=None if self.triangle_material is None else self.triangle_material[tri_ids],
            material_names=list(self.material_names),
            albedo_mean=None if self.albedo_mean is None else np.ascontiguousarray(self.albedo_mean[keep]),
            albedo_basis=None if self.albedo_basis is None else np.ascontiguousarray(self.albedo_basis[rows]),
            albedo_kind=self.albedo_kind, name=f"{self.name}[{'+'.join(regions) or 'subset'}]",
            source=self.source, meta=_fresh_meta(self.meta, crop_vertex_ids=keep, parent_vertices=self.n_vertices),
            units=self.units)
        return m

    def copy_with(self, **changes):
        """A shallow copy with some attributes replaced (arrays are shared, not copied).

        ``meta`` is a new dict (without the ``"_"``-prefixed caches that other modules keep there),
        so caches computed for one model never apply to the copy."""
        changes.setdefault("meta", _fresh_meta(self.meta))
        return replace(self, **changes)
