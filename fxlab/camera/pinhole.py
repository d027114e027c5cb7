"""The pinhole camera: model-to-camera transform, projection, and analytic Jacobians.

Conventions (also in ``docs/conventions.md``):

* model frame: x to the subject's left, y up, z towards the viewer; millimetres;
* camera frame (OpenCV): x right, y down, z forward; ``X_cam = R X_model + t``;
* ``R = FLIP @ rodrigues(rvec)`` with ``FLIP = diag(1, -1, -1)``: ``rvec`` is the head rotation in
  the model frame, ``rvec = 0`` a frontal face;
* image: ``u = f X/Z + cx``, ``v = f Y/Z + cy`` in pixels, pixel centres at integer coordinates;
  horizontal field of view ``fov = 2 atan(W / (2 f))``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InvalidInputError
from .rotation import _kernels, euler_to_rvec, matrix_to_euler, rodrigues, rotation_to_rvec

#: The axis flip from the model frame (y up, z to the viewer) to the camera frame (y down, z forward).
FLIP = np.diag([1.0, -1.0, -1.0])


def focal_from_fov(fov_deg, width):
    """Focal length in pixels for a horizontal field of view ``fov_deg`` (degrees) and image width (px)."""
    fov_deg = float(fov_deg)
    if not 0.0 < fov_deg < 180.0:
        raise InvalidInputError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
    return 0.5 * float(width) / np.tan(np.radians(fov_deg) / 2.0)


def fov_from_focal(focal_px, width):
    """Horizontal field of view in degrees for a focal length in pixels and image width (px)."""
    return float(np.degrees(2.0 * np.arctan(0.5 * float(width) / float(focal_px))))


def _points(points):
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 3:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"expected points of shape (N, 3), got {np.shape(points)}")
    return p


@dataclass
class Camera:
    """A pinhole camera looking at a face.

    Attributes
    ----------
    rvec : ndarray (3,)
        Head rotation in the model frame, axis-angle, radians (0 = frontal).
    t : ndarray (3,)
        Translation in millimetres, camera frame (``t[2]`` is the distance to the model origin).
    focal_px : float
        Focal length in pixels (square pixels).
    cx, cy : float
        Principal point in pixels (image centre is ``((W-1)/2, (H-1)/2)``).
    width, height : int
        Image size in pixels.

    Examples
    --------
    >>> cam = Camera.from_fov(60.0, 512, 512, t=(0, 0, 400))
    >>> cam.project([[0.0, 0.0, 0.0]])
    array([[255.5, 255.5]])
    """

    rvec: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 400.0]))
    focal_px: float = 500.0
    cx: float = 255.5
    cy: float = 255.5
    width: int = 512
    height: int = 512

    def __post_init__(self):
        self.rvec = np.asarray(self.rvec, dtype=np.float64).reshape(3).copy()
        self.t = np.asarray(self.t, dtype=np.float64).reshape(3).copy()
        self.focal_px = float(self.focal_px)
        self.cx, self.cy = float(self.cx), float(self.cy)
        self.width, self.height = int(self.width), int(self.height)
        if not np.all(np.isfinite(self.rvec)) or not np.all(np.isfinite(self.t)):
            raise InvalidInputError("camera rotation and translation must be finite")
        if not (np.isfinite(self.focal_px) and self.focal_px > 0):
            raise InvalidInputError(f"focal length must be positive, got {self.focal_px}")
        if self.width <= 0 or self.height <= 0:
            raise InvalidInputError(f"image size must be positive, got {self.width}x{self.height}")

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_fov(cls, fov_deg, width, height, *, rvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 400.0),
                 principal_point=None):
        """Camera with a horizontal field of view in degrees; principal point defaults to the centre."""
        cx, cy = ((width - 1) / 2.0, (height - 1) / 2.0) if principal_point is None else principal_point
        return cls(rvec=rvec, t=t, focal_px=focal_from_fov(fov_deg, width), cx=cx, cy=cy,
                   width=width, height=height)

    @classmethod
    def from_pose(cls, yaw=0.0, pitch=0.0, roll=0.0, *, distance=400.0, fov_deg=30.0, width=512,
                  height=512, offset=(0.0, 0.0)):
        """Camera from head-pose angles (degrees), distance (mm) and field of view (degrees)."""
        return cls.from_fov(fov_deg, width, height, rvec=euler_to_rvec(yaw, pitch, roll),
                            t=(offset[0], offset[1], distance))

    def copy(self):
        return Camera(self.rvec.copy(), self.t.copy(), self.focal_px, self.cx, self.cy,
                      self.width, self.height)

    # -- derived quantities ---------------------------------------------------------------------
    @property
    def R(self):
        """(3, 3) rotation mapping model to camera coordinates (includes :data:`FLIP`)."""
        return FLIP @ rodrigues(self.rvec)

    @property
    def head_rotation(self):
        """(3, 3) head rotation in the model frame (``rodrigues(rvec)``)."""
        return rodrigues(self.rvec)

    @property
    def fov_deg(self):
        """Horizontal field of view in degrees."""
        return fov_from_focal(self.focal_px, self.width)

    @property
    def K(self):
        """(3, 3) intrinsic matrix."""
        return np.array([[self.focal_px, 0, self.cx], [0, self.focal_px, self.cy], [0, 0, 1.0]])

    @property
    def image_size(self):
        return (self.width, self.height)

    def pose_angles(self):
        """(yaw, pitch, roll) of the head in degrees (see :func:`fxlab.camera.euler_to_matrix`)."""
        return matrix_to_euler(self.head_rotation)

    # -- transforms -----------------------------------------------------------------------------
    def to_camera(self, points):
        """Model points (N, 3) mm -> camera-frame points (N, 3) mm."""
        return _points(points) @ self.R.T + self.t

    def project_camera(self, points_cam):
        """Camera-frame points (N, 3) -> pixels (N, 2). Points must have z > 0."""
        p = _points(points_cam)
        z = p[:, 2:3]
        return self.focal_px * p[:, :2] / z + np.array([self.cx, self.cy])

    def project(self, points):
        """Model points (N, 3) in mm -> image points (N, 2) in pixels."""
        return self.project_camera(self.to_camera(points))

    def normals_to_camera(self, normals):
        """Model-frame directions (N, 3) -> camera-frame directions (rotation only)."""
        return np.asarray(normals, dtype=np.float64) @ self.R.T

    # -- Jacobians ------------------------------------------------------------------------------
    def jacobians(self, points):
        """Projection and its analytic Jacobians at model points
        (:func:`fxlab.camera.kernels.project_with_jacobians`).

        Parameters
        ----------
        points : array (N, 3), mm, model frame.

        Returns
        -------
        dict with
            ``uv`` (N, 2) pixels;
            ``d_rvec`` (N, 2, 3) px/rad; ``d_t`` (N, 2, 3) px/mm;
            ``d_focal`` (N, 2) px/px; ``d_principal`` (N, 2, 2) (identity);
            ``d_points`` (N, 2, 3) px/mm, with respect to the model-frame points;
            ``points_cam`` (N, 3) mm.
        """
        P = np.ascontiguousarray(_points(points))
        uv, d_rvec, d_t, d_focal, d_points, Xc = _kernels().project_with_jacobians(
            self.rvec, self.t, self.focal_px, self.cx, self.cy, P)
        d_pp = np.broadcast_to(np.eye(2), (P.shape[0], 2, 2))
        return {"uv": uv, "d_rvec": d_rvec, "d_t": d_t, "d_focal": d_focal,
                "d_principal": d_pp, "d_points": d_points, "points_cam": Xc}

    # -- interchange ----------------------------------------------------------------------------
    def to_opencv(self):
        """``(rvec_full (3,), tvec (3,), K (3, 3), dist (5,))`` for ``cv2.projectPoints``."""
        return rotation_to_rvec(self.R), self.t.copy(), self.K, np.zeros(5)

    def to_dict(self):
        """JSON-ready dict (the ``camera`` block of fit files)."""
        return {"R": self.R.tolist(), "rvec": self.rvec.tolist(), "t": self.t.tolist(),
                "focal_px": self.focal_px, "principal_point": [self.cx, self.cy],
                "image_size": [self.width, self.height], "fov_deg": self.fov_deg,
                "pose_deg": dict(zip(("yaw", "pitch", "roll"), self.pose_angles())),
                "units": "mm", "convention": "X_cam = R @ X_model + t; R = diag(1,-1,-1) @ rodrigues(rvec); "
                                             "u = f X/Z + cx, v = f Y/Z + cy; pixel centres at integers"}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict` (``rvec`` is taken from ``R`` when absent)."""
        try:
            if "rvec" in d:
                rvec = d["rvec"]
            else:
                rvec = rotation_to_rvec(FLIP @ np.asarray(d["R"], dtype=np.float64))
            w, h = d.get("image_size", (2 * d["principal_point"][0] + 1, 2 * d["principal_point"][1] + 1))
            scale = {"mm": 1.0, "cm": 10.0, "m": 1000.0}[d.get("units", "mm")]
            return cls(rvec=rvec, t=np.asarray(d["t"], dtype=np.float64) * scale, focal_px=d["focal_px"],
                       cx=d["principal_point"][0], cy=d["principal_point"][1], width=int(round(w)),
                       height=int(round(h)))
        except (KeyError, TypeError, ValueError) as e:
            raise InvalidInputError(f"not a valid camera description ({e!r}); expected keys "
                                    f"R or rvec, t, focal_px, principal_point, image_size") from None

    def scaled(self, s):
        """The same camera for an image resized by factor ``s`` (pixel-centre convention kept)."""
        return Camera(self.rvec, self.t, self.focal_px * s, (self.cx + 0.5) * s - 0.5,
                      (self.cy + 0.5) * s - 0.5, int(round(self.width * s)), int(round(self.height * s)))
