"""Drawing the parameters of one synthetic face from an explicit seed.

Everything random about a face (identity, expression, albedo, pose, camera, lighting,
background) comes from one :class:`numpy.random.Generator`; face ``i`` of a dataset with seed
``s`` uses :func:`face_rng` ``(s, i)`` (a :class:`numpy.random.SeedSequence` spawn), so any face can
be regenerated alone and re-running gives identical files.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fxlab.camera import Camera, euler_to_rvec
from fxlab.core.errors import InvalidInputError
from fxlab.render.sh import random_lighting
import cv2

from .appearance import sample_appearance
from .expressions import sample_expression

BACKGROUND_KINDS = ("solid", "gradient", "noise")


@dataclass
class SamplerSettings:
    """Ranges the sampler draws from (angles in degrees, fractions of the image height).

    ``face_fraction`` is the height of the 68-landmark box (brows to chin) over the image height.
    """

    yaw: tuple = (-45.0, 45.0)
    pitch: tuple = (-15.0, 15.0)
    roll: tuple = (-10.0, 10.0)
    fov: tuple = (15.0, 40.0)
    face_fraction: tuple = (0.35, 0.55)
    centre_jitter: float = 0.06       # landmark-box centre offset, fraction of the image size
    principal_jitter_px: float = 3.0  # principal point jitter (pixels at 512 px; scales with size)
    identity_scale: tuple = (0.8, 1.0)
    albedo_scale: float = 1.0         # gamma ~ N(0, albedo_scale^2 I)
    directional_prob: float = 0.0     # chance of an extra directional light (realistic mode only)
    backgrounds: tuple = BACKGROUND_KINDS
    appearance: bool = True           # draw the realistic look (data_synth.appearance); exact mode ignores it
    depth_of_field: float = 0.0       # chance of a thin-lens depth of field (appearance version 3; 0: none drawn)

    def validate(self):
        lo, hi = self.fov
        if not (1.0 < lo <= hi < 120.0):
            raise InvalidInputError(f"field of view range must lie inside (1, 120) degrees, got {self.fov}")
        if not (0.0 <= self.depth_of_field <= 1.0):
            raise InvalidInputError(f"depth_of_field must be a probability in [0, 1], got {self.depth_of_field}")
        if not (0.0 <= self.directional_prob <= 1.0):
            raise InvalidInputError(f"directional_prob must be in [0, 1], got {self.directional_prob}")
        if not (0.05 <= self.face_fraction[0] <= self.face_fraction[1] <= 1.5):
            raise InvalidInputError(f"face_fraction must be a range inside [0.05, 1.5], got {self.face_fraction}")
        if not (0.0 <= self.albedo_scale <= 3.0):
            raise InvalidInputError(f"albedo_scale must be in [0, 3], got {self.albedo_scale}")
        bad = [b for b in self.backgrounds if b not in BACKGROUND_KINDS]
        if bad or not self.backgrounds:
            raise InvalidInputError(f"unknown background kind(s) {bad}; choose from {BACKGROUND_KINDS}")
        return self


@dataclass
class SyntheticFace:
    """Every parameter of one synthetic face.

    Attributes
    ----------
    alpha : (K,) identity coefficients (prior N(0, 1)); beta : (M,) blendshape weights in [0, 1];
    expression : preset name; gamma : (L,) albedo coefficients (prior N(0, 1));
    camera : :class:`fxlab.camera.Camera`; lighting : (9, 3) SH shading coefficients, camera frame;
    directional : None or a dict with ``"direction"`` ((3,) unit, camera frame, light travel
    direction) and ``"irradiance"`` ((3,) linear RGB); background : dict (``kind``, colours, ``seed``);
    seed : int entropy the face was drawn from (for the record); render_seed : int for Mitsuba.
    appearance : None (the old, untextured realistic look) or the dict that
    ``data_synth.appearance.sample_appearance`` returns (skin detail, eyebrows, hair, clothing, key
    light, structured background, camera effects), drawn after every other parameter so that the
    identity, expression, pose, camera and lighting of a seed are those of earlier versions.
    """

    alpha: np.ndarray
    beta: np.ndarray
    expression: str
    gamma: np.ndarray
    camera: Camera
    lighting: np.ndarray
    directional: dict = None
    background: dict = field(default_factory=dict)
    render_seed: int = 0
    appearance: dict = None

    def with_expression(self, beta, expression="transferred"):
        """A copy with another expression (everything else shared): a transfer ground truth."""
        return SyntheticFace(self.alpha, np.asarray(beta, float).copy(), expression, self.gamma,
                          self.camera.copy(), self.lighting, self.directional, dict(self.background),
                          self.render_seed, self.appearance)

    def to_dict(self, model=None):
        """JSON-ready dict (arrays as lists via :func:`fxlab.core.io.write_json`); with ``model`` also
        ``beta_names`` and ``beta_nonzero`` (name -> weight of the non-zero blendshapes)."""
        d = {"alpha": self.alpha, "beta": self.beta, "expression": self.expression, "gamma": self.gamma,
             "camera": self.camera.to_dict(), "lighting": self.lighting, "directional": self.directional,
             "background": self.background, "render_seed": self.render_seed}
        if self.appearance is not None:
            d["appearance"] = self.appearance
        if model is not None:
            d["beta_names"] = list(model.expression_names)
            d["beta_nonzero"] = {n: float(b) for n, b in zip(model.expression_names, self.beta) if b > 0}
        return d

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict` (e.g. ``SyntheticFace.from_dict(gt["params"])``)."""
        return cls(np.asarray(d["alpha"], float), np.asarray(d["beta"], float), d.get("expression", ""),
                   np.asarray(d["gamma"], float), Camera.from_dict(d["camera"]),
                   np.asarray(d["lighting"], float).reshape(9, 3), d.get("directional"),
                   d.get("background", {}), int(d.get("render_seed", 0)), d.get("appearance"))


def face_rng(seed, index, stream=0):
    """The Generator of face ``index`` in a dataset with ``seed`` (``stream`` separates pair roles)."""
    if seed < 0 or index < 0:
        raise InvalidInputError(f"seed and index must be >= 0, got {seed}, {index}")
    return np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=(int(index), int(stream))))


def _background(rng, kinds):
    kind = kinds[int(rng.integers(len(kinds)))]
    c0 = rng.uniform(0.05, 0.95, 3)
    bg = {"kind": kind, "colour": c0.tolist()}
    if kind == "gradient":
        bg["colour2"] = rng.uniform(0.05, 0.95, 3).tolist()
        bg["angle_deg"] = float(rng.uniform(0, 360))
    elif kind == "noise":
        bg["colour2"] = rng.uniform(0.05, 0.95, 3).tolist()
        bg["seed"] = int(rng.integers(2 ** 31))
        bg["scale"] = float(rng.uniform(0.02, 0.15))  # feature size, fraction of the image
    return bg


def background_image(bg, width, height):
    """The background (H, W, 3) float32 sRGB in [0, 1] described by ``bg`` (see :func:`sample_face`)."""
    c0 = np.asarray(bg["colour"], np.float64)
    if bg["kind"] == "solid":
        img = np.broadcast_to(c0, (height, width, 3))
    elif bg["kind"] == "gradient":
        a = np.radians(bg["angle_deg"])
        y, x = np.mgrid[0:height, 0:width].astype(np.float64)
        s = ((x - width / 2) * np.cos(a) + (y - height / 2) * np.sin(a)) / max(width, height) + 0.5
        s = np.clip(s, 0, 1)[..., None]
        img = c0 * (1 - s) + np.asarray(bg["colour2"]) * s
    elif bg["kind"] == "noise":
        r = np.random.default_rng(bg["seed"])
        acc = np.zeros((height, width))
        total = 0.0
        cell = max(2, int(round(bg["scale"] * max(width, height))))
        amp = 1.0
        while cell >= 2:  # octaves of smoothly upsampled random grids
            gh, gw = height // cell + 2, width // cell + 2
            g = r.random((gh, gw))
            acc += amp * cv2.resize(g, (gw * cell, gh * cell), interpolation=cv2.INTER_CUBIC)[:height, :width]
            total += amp
            amp *= 0.5
            cell //= 2
        s = np.clip(acc / total, 0, 1)[..., None]
        img = c0 * (1 - s) + np.asarray(bg["colour2"]) * s
    else:
        raise InvalidInputError(f"unknown background kind {bg['kind']!r}")
    return np.ascontiguousarray(np.clip(img, 0, 1), dtype=np.float32)


def place_camera(model, alpha, beta, yaw, pitch, roll, fov_deg, width, height, face_fraction,
                 centre=(0.0, 0.0), principal_offset=(0.0, 0.0)):
    """Camera looking at a face so its 68-landmark box is ``face_fraction`` of the image height.

    Parameters
    ----------
    yaw, pitch, roll, fov_deg : degrees. width, height : pixels.
    centre : offset (fractions of W, H) of the landmark-box centre from the image centre.
    principal_offset : principal-point offset from the image centre, pixels.
    """
    rvec = euler_to_rvec(yaw, pitch, roll)
    cam = Camera.from_fov(fov_deg, width, height, rvec=rvec)
    cam.cx += principal_offset[0]
    cam.cy += principal_offset[1]
    lm = model.landmark_geometry(alpha, beta) @ cam.R.T  # rotated, camera axes, not yet translated
    extent = lm[:, 1].max() - lm[:, 1].min()
    dist = cam.focal_px * extent / (face_fraction * height)
    mid = 0.5 * (lm.min(0) + lm.max(0))
    # pixel target of the box centre -> camera-frame ray, scaled to depth dist
    u = (width - 1) / 2 + centre[0] * width
    v = (height - 1) / 2 + centre[1] * height
    target = np.array([(u - cam.cx) / cam.focal_px * dist, (v - cam.cy) / cam.focal_px * dist, dist])
    cam.t = target - mid
    return cam


def sample_face(model, rng, width=512, height=None, settings=None):
    """Draw one face's parameters.

    Parameters
    ----------
    model : MorphableModel (ICT-FaceKit, with albedo).
    rng : numpy.random.Generator (e.g. :func:`face_rng`).
    width, height : image size in pixels (height defaults to width).
    settings : :class:`SamplerSettings` (default ranges: yaw +-45, pitch +-15, roll +-10 degrees,
        fov 15-40 degrees, identity N(0, s^2) with s in [0.8, 1], albedo N(0, 1)).

    Returns
    -------
    SyntheticFace
    """
    st = (settings or SamplerSettings()).validate()
    height = width if height is None else height
    if width <= 0 or height <= 0:
        raise InvalidInputError(f"image size must be positive, got {width}x{height}")
    alpha = rng.standard_normal(model.n_identity) * rng.uniform(*st.identity_scale)
    beta, name = sample_expression(model, rng)
    gamma = rng.standard_normal(model.n_albedo) * st.albedo_scale
    yaw, pitch, roll = (rng.uniform(*st.yaw), rng.uniform(*st.pitch), rng.uniform(*st.roll))
    fov = rng.uniform(*st.fov)
    frac = rng.uniform(*st.face_fraction)
    centre = rng.uniform(-st.centre_jitter, st.centre_jitter, 2)
    pp = rng.uniform(-1, 1, 2) * st.principal_jitter_px * width / 512.0
    cam = place_camera(model, alpha, beta, yaw, pitch, roll, fov, width, height, frac, centre, pp)
    lighting = random_lighting(rng)
    directional = None
    if rng.random() < st.directional_prob:
        d = rng.normal(size=3)
        d[2] = abs(d[2])  # travelling away from the camera side, into the scene
        d /= np.linalg.norm(d)
        directional = {"direction": d.tolist(), "irradiance": (rng.uniform(0.3, 1.0) * np.ones(3)).tolist()}
    bg = _background(rng, list(st.backgrounds))
    render_seed = int(rng.integers(2 ** 31))
    appearance = None
    if st.appearance:  # last, from its own child generator: the draws above stay those of older versions
        appearance = sample_appearance(np.random.default_rng(int(rng.integers(2 ** 63))), st.depth_of_field)
    return SyntheticFace(alpha, beta, name, gamma, cam, lighting, directional, bg, render_seed, appearance)
