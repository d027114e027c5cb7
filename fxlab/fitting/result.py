"""The result of a sparse (landmark) fit, with JSON save / load (``FIT.json``)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..core.errors import FxlabError
from ..core.io import read_json, write_json
from ..model.morphable import LandmarkCorrespondence, vertex_normals

FORMAT = "fxlab.sparse_fit/1"
#: Landmark correspondences whose model rows :func:`correspondence_rows` keeps per model (~2 MB each
#: for MediaPipe's 478 points on ICT).
CORRESPONDENCE_ROWS_KEPT = 4


def correspondence_rows(model, correspondence):
    """``model.correspondence_basis(correspondence)``: ``(mean (N, 3) mm, E_id (N, 3, K), E_exp
    (N, 3, M) mm per unit coefficient)`` float64, read-only, kept on the model for the last
    :data:`CORRESPONDENCE_ROWS_KEPT` correspondences (by their triangles and barycentric
    coordinates): every fit with one landmark scheme needs the same rows."""
    kept = model.meta.setdefault("_fxlab_cache", {}).setdefault("correspondence_rows", {})
    key = (np.asarray(correspondence.triangles, np.int64).tobytes(),
           np.asarray(correspondence.bary, np.float64).tobytes())
    rows = kept.pop(key, None)
    if rows is None:
        rows = model.correspondence_basis(correspondence)
        for a in rows:
            a.setflags(write=False)
    kept[key] = rows  # the most recently used last
    while len(kept) > CORRESPONDENCE_ROWS_KEPT:
        kept.pop(next(iter(kept)))
    return rows


@dataclass(frozen=True, eq=False)
class FittedMesh:
    """The mesh of one fit's coefficients, as the fit computed it, so that later stages (the
    transfer's render of the fitted photo) take it instead of computing it again.

    Attributes
    ----------
    alpha : (K,) float64 identity and beta : (M,) float64 expression coefficients it belongs to.
    vertices : (N, 3) float64 mm, model frame: ``model.geometry(alpha, beta)``.
    normals : (N, 3) float64, model frame: the unit area-weighted vertex normals of ``vertices`` on
        ``model.triangles`` (:func:`~fxlab.model.morphable.vertex_normals`; zero at a vertex of no
        triangle).

    All four arrays are read-only.
    """

    alpha: np.ndarray
    beta: np.ndarray
    vertices: np.ndarray
    normals: np.ndarray

    @classmethod
    def of(cls, model, alpha, beta):
        """The mesh of ``(alpha, beta)`` (coefficients as :meth:`MorphableModel.check_coefficients`
        takes them): its vertices and normals computed here."""
        a, b = model.check_coefficients(alpha, beta)
        V = model.geometry(a, b)
        out = cls(np.array(a, np.float64), np.array(b, np.float64), V, vertex_normals(V, model.triangles))
        for arr in (out.alpha, out.beta, out.vertices, out.normals):
            arr.setflags(write=False)
        return out

    def matches(self, model, alpha, beta):
        """True when this is the mesh of ``model`` (by its vertex and coefficient counts) for
        exactly these ``alpha`` (K,) and ``beta`` (M,)."""
        return (self.vertices.shape == (model.n_vertices, 3) and np.array_equal(self.alpha, alpha)
                and np.array_equal(self.beta, beta))


@dataclass
class SparseFit:
    """Camera, identity and expression fitted to 68 landmarks.

    Attributes
    ----------
    camera : Camera (pose, translation in mm, focal length in px, principal point).
    alpha : (K,) identity coefficients (prior N(0, 1)).
    beta : (M,) expression coefficients (blendshape weights in [0, 1] for ICT).
    expression_names : list of M str.
    landmarks : (68, 2) the input landmarks (px).
    landmarks_fit : (68, 2) the fitted model's projected landmarks (px).
    residuals : (68, 2) ``landmarks_fit - landmarks`` (px).
    rmse_px : float, RMS of the per-point residual distance (px), over all 68 points.
    correspondence : (68,) model vertex id used for each landmark (differs from the model's
        landmark ids on the jaw when the silhouette contour is matched).
    energy : dict stage -> list of energies (one per accepted iteration, starting value first).
    iterations : dict stage -> int.
    timings_ms : dict stage -> float (``"total"`` included).
    settings : dict of the settings used.
    weights : (68,) per-point weights used (1 = full weight).
    landmark_correspondence : LandmarkCorrespondence or None: where the landmarks lie on the model's
        surface (None: the model's 68 landmark vertices). ``correspondence`` then holds the vertex
        id of each point, -1 for a point at its own surface location that is not a vertex.
    """

    camera: Camera
    alpha: np.ndarray
    beta: np.ndarray
    expression_names: list
    landmarks: np.ndarray
    landmarks_fit: np.ndarray
    correspondence: np.ndarray
    weights: np.ndarray
    energy: dict = field(default_factory=dict)
    iterations: dict = field(default_factory=dict)
    timings_ms: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    landmark_correspondence: LandmarkCorrespondence | None = None

    @property
    def residuals(self):
        """(68, 2) fitted minus given landmarks, px."""
        return self.landmarks_fit - self.landmarks

    @property
    def rmse_px(self):
        """RMS landmark distance (px) over the 68 points."""
        r = self.residuals
        return float(np.sqrt(np.mean(np.sum(r * r, axis=1))))

    @property
    def image_size(self):
        return (self.camera.width, self.camera.height)

    def geometry(self, model):
        """Fitted vertices (N, 3) in mm, model frame."""
        return model.geometry(self.alpha, self.beta)

    def landmark_rows(self, model):
        """The model's rows at the landmark points this fit used: ``(mean (N, 3), E_id (N, 3, K),
        E_exp (N, 3, M))`` (vertex rows where ``correspondence`` names a vertex, the surface point's
        barycentric rows elsewhere)."""
        ids = np.asarray(self.correspondence, np.int64)
        if self.landmark_correspondence is None or np.all(ids >= 0):
            return model.subset(ids)
        mu, Ei, Ee = (a.copy() for a in correspondence_rows(model, self.landmark_correspondence))
        on = ids >= 0
        if on.any():
            mu[on], Ei[on], Ee[on] = model.subset(ids[on])
        return mu, Ei, Ee

    def landmark_geometry(self, model, alpha=None, beta=None):
        """The landmark points (N, 3) mm of this fit's correspondence for ``alpha``, ``beta``
        (default the fit's own)."""
        a, b = model.check_coefficients(self.alpha if alpha is None else alpha, self.beta if beta is None else beta)
        mu, Ei, Ee = self.landmark_rows(model)
        return mu + Ei @ a + Ee @ b

    def copy(self):
        """A copy with its own arrays, of the same class (a DenseFit stays a DenseFit)."""
        return replace(self, camera=self.camera.copy(), alpha=self.alpha.copy(), beta=self.beta.copy(),
                       expression_names=list(self.expression_names), landmarks=self.landmarks.copy(),
                       landmarks_fit=self.landmarks_fit.copy(), correspondence=self.correspondence.copy(),
                       weights=self.weights.copy(), energy={k: list(v) for k, v in self.energy.items()},
                       iterations=dict(self.iterations), timings_ms=dict(self.timings_ms),
                       settings=dict(self.settings))

    # -- JSON -----------------------------------------------------------------------------------
    def to_dict(self):
        """JSON-ready dict: the ``FIT.json`` layout."""
        return {"format": FORMAT, "camera": self.camera.to_dict(), "alpha": self.alpha, "beta": self.beta,
                "expression_names": list(self.expression_names), "landmarks": self.landmarks,
                "landmarks_fit": self.landmarks_fit, "residuals": self.residuals, "rmse_px": self.rmse_px,
                "correspondence": self.correspondence, "weights": self.weights,
                "energy": self.energy, "iterations": self.iterations, "timings_ms": self.timings_ms,
                "settings": self.settings,
                "landmark_correspondence": (None if self.landmark_correspondence is None
                                            else self.landmark_correspondence.to_dict())}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`."""
        try:
            lm = np.asarray(d["landmarks_fit"], dtype=np.float64)
            return cls(camera=Camera.from_dict(d["camera"]), alpha=np.asarray(d["alpha"], np.float64),
                       beta=np.asarray(d["beta"], np.float64), expression_names=list(d["expression_names"]),
                       landmarks=np.asarray(d.get("landmarks", lm), np.float64), landmarks_fit=lm,
                       correspondence=np.asarray(d.get("correspondence", np.zeros(len(lm))), np.int64),
                       weights=np.asarray(d.get("weights", np.ones(len(lm))), np.float64),
                       energy={k: list(v) for k, v in d.get("energy", {}).items()},
                       iterations=dict(d.get("iterations", {})), timings_ms=dict(d.get("timings_ms", {})),
                       settings=dict(d.get("settings", {})),
                       landmark_correspondence=(None if d.get("landmark_correspondence") is None
                                                else LandmarkCorrespondence.from_dict(d["landmark_correspondence"])))
        except (KeyError, TypeError, ValueError) as e:
            raise FxlabError(f"not a sparse-fit file ({e!r}); expected the keys camera, alpha, beta, "
                             f"expression_names, landmarks_fit") from None

    def save(self, path):
        """Write the fit as JSON, atomically (no half-written file on failure)."""
        write_json(path, self.to_dict())
        return Path(path)

    @classmethod
    def load(cls, path):
        """Read a fit written by :meth:`save`."""
        return cls.from_dict(read_json(path, what="sparse-fit file"))

    def summary(self):
        """One line: rmse, pose, fov, stage timings."""
        yaw, pitch, roll = self.camera.pose_angles()
        t = ", ".join(f"{k} {v:.2f} ms" for k, v in self.timings_ms.items())
        return (f"SparseFit: rmse {self.rmse_px:.3f} px, yaw {yaw:.1f} pitch {pitch:.1f} roll {roll:.1f} deg, "
                f"fov {self.camera.fov_deg:.1f} deg, t_z {self.camera.t[2]:.0f} mm; {t}")
