"""The dense fit: sparse landmark fit, colour + lighting solve, photometric refinement.

:func:`fit_dense` runs the stages in order and returns a :class:`DenseFit`, which has every field
of :class:`~fxlab.fitting.result.SparseFit` (so anything that takes a sparse fit takes a dense one)
plus the albedo coefficients ``gamma``, the SH lighting ``sh_coeffs`` (9 x 3, camera frame), the
per-pixel residual image, the energy history and per-stage timings.

Stages (``timings_ms`` keys): ``sparse`` (skipped when a SparseFit is given), ``colour``
(:func:`fxlab.fitting.colour.solve_colour`, or the seed's per-vertex colours with
``colour="seed"``), ``refine`` (:func:`fxlab.fitting.photometric.refine`, with ``refine=True``),
``polish`` (a last colour solve at full resolution), ``residual`` (re-rendering for the residual
image and the face-mask PSNR).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core.errors import FxlabError, InvalidInputError
from ..core.images import as_rgb_float, linear_to_srgb
from ..core.io import read_json, write_json
from ..metrics.image import mse, psnr
from ..model.morphable import render_triangles
from ..render.raster import rasterize
from ..render.visibility import camera_normals, render_colours, skin_mask  # noqa: F401  (skin_mask re-exported)
from . import colour as _colour
from . import photometric as _photo
from .blas import blas_threads as _blas_threads
from .result import FittedMesh, SparseFit
from .sparse import fit_landmarks


def __getattr__(name):
    """``synthetic_photo`` and ``SyntheticPhoto``, re-exported from :mod:`fxlab.data.synthetic` on first
    use (a cold ``fxlab transfer`` does not import the synthetic-face generator)."""
    if name in ("synthetic_photo", "SyntheticPhoto"):
        from ..data import synthetic

        return getattr(synthetic, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


FORMAT = "fxlab.dense_fit/1"


@dataclass
class DenseFit(SparseFit):
    """A dense fit: the sparse fit's fields plus colour, lighting and the photometric refinement.

    Besides every attribute of :class:`~fxlab.fitting.result.SparseFit`:

    Attributes
    ----------
    gamma : (L,) albedo coefficients (prior N(0, 1)).
    sh_coeffs : (9, 3) SH shading coefficients, camera frame (``fxlab.render.sh.shade``).
    albedo_kind : str, the model's albedo kind (``"generic"`` for ICT, ``"pca"`` for BFM).
    colour_variant : ``"sh"`` (albedo + lighting) or ``"seed"`` (per-vertex colour, no lighting).
    refined : bool, whether the photometric refinement ran.
    energy_history : list of dicts (level, scale, step, E), one per accepted LM step.
    levels : list of dicts, per pyramid level (size, samples, energies, timings).
    psnr_db : float, PSNR (sRGB, peak 1) of the re-rendered face against the photo over the skin
        mask; photo_rmse : float, RMS sRGB residual there.
    residual_image : (H, W, 3) float32 or None, ``rendered - photo`` (sRGB) on the skin mask, 0
        elsewhere (not stored in JSON).
    skin_mask : (H, W) bool or None, the pixels of ``residual_image`` (not stored in JSON).
    rendered : (H, W, 3) float32 or None, the re-rendered face over the photo (not stored in JSON).
    vertex_colours : (N, 3) float or None, linear per-vertex colour (seed variant; not in JSON).
    sparse : dict, the starting sparse fit's summary (rmse_px, alpha, beta, camera).
    mesh : :class:`~fxlab.fitting.result.FittedMesh` or None, the vertices (N, 3) mm and model-frame
        normals (N, 3) of the fitted ``alpha``, ``beta`` that the last colour solve used (not in
        JSON): the transfer's render of this photo takes them instead of computing them again.
    """

    gamma: np.ndarray = None
    sh_coeffs: np.ndarray = None
    albedo_kind: str = ""
    colour_variant: str = "sh"
    refined: bool = False
    energy_history: list = field(default_factory=list)
    levels: list = field(default_factory=list)
    psnr_db: float = float("nan")
    photo_rmse: float = float("nan")
    residual_image: np.ndarray = None
    skin_mask: np.ndarray = None
    rendered: np.ndarray = None
    vertex_colours: np.ndarray = None
    sparse: dict = field(default_factory=dict)
    mesh: FittedMesh = None

    def copy(self):
        """A copy with its own arrays (all fields kept)."""
        out = super().copy()
        for k in ("gamma", "sh_coeffs", "residual_image", "skin_mask", "rendered", "vertex_colours"):
            v = getattr(self, k)
            setattr(out, k, None if v is None else np.array(v, copy=True))
        out.energy_history = [dict(e) for e in self.energy_history]
        out.levels = [dict(lv) for lv in self.levels]
        out.sparse = dict(self.sparse)
        return out

    # -- colour ---------------------------------------------------------------------------------
    def albedo(self, model):
        """Per-vertex linear albedo (N, 3) of ``gamma`` (unclipped)."""
        return _colour.albedo_unclipped(model, self.gamma)

    def fitted_mesh(self, model):
        """The :class:`~fxlab.fitting.result.FittedMesh` of this fit's ``alpha``, ``beta``: the kept
        :attr:`mesh` when it is theirs, else computed."""
        if self.mesh is not None and self.mesh.matches(model, self.alpha, self.beta):
            return self.mesh
        return FittedMesh.of(model, self.alpha, self.beta)

    def colours(self, model, vertices=None):
        """Per-vertex linear colour (N, 3): ``albedo * shading`` with the fitted light and normals
        (the seed variant: its sampled per-vertex colours). ``vertices`` (N, 3) mm: another mesh
        than the fit's own (default: :meth:`fitted_mesh`)."""
        if self.colour_variant == "seed" and self.vertex_colours is not None:
            return self.vertex_colours
        n_cam = (self.camera.normals_to_camera(self.fitted_mesh(model).normals) if vertices is None
                 else camera_normals(model, vertices, self.camera))
        return _colour.shaded_colours(self.albedo(model), n_cam, self.sh_coeffs)

    def render(self, model, background=None):
        """The fitted face rendered (sRGB (H, W, 3) float32) over ``background`` and its (H, W) mask."""
        return render_colours(model, self.fitted_mesh(model).vertices, self.camera, self.colours(model),
                              background=background)

    # -- JSON -----------------------------------------------------------------------------------
    def to_dict(self):
        """JSON-ready dict: the sparse fit's keys plus ``gamma``, ``sh_coeffs`` and the dense record."""
        d = super().to_dict()
        d.update({"format": FORMAT, "gamma": self.gamma, "sh_coeffs": self.sh_coeffs,
                  "sh_convention": "shading = sh_basis(n_camera) @ sh_coeffs (9x3, bands 0-2, camera frame); "
                                   "colour_linear = albedo * shading; image = linear_to_srgb(colour)",
                  "albedo_kind": self.albedo_kind, "colour_variant": self.colour_variant,
                  "refined": self.refined, "energy_history": self.energy_history, "levels": self.levels,
                  "psnr_db": self.psnr_db, "photo_rmse": self.photo_rmse, "sparse": self.sparse})
        return d

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict` (the images are not stored)."""
        base = SparseFit.from_dict(d)
        try:
            return cls(**{k: getattr(base, k) for k in SparseFit.__dataclass_fields__},
                       gamma=np.asarray(d["gamma"], np.float64),
                       sh_coeffs=np.asarray(d["sh_coeffs"], np.float64).reshape(9, 3),
                       albedo_kind=str(d.get("albedo_kind", "")), colour_variant=str(d.get("colour_variant", "sh")),
                       refined=bool(d.get("refined", False)), energy_history=list(d.get("energy_history", [])),
                       levels=list(d.get("levels", [])), psnr_db=float(d.get("psnr_db", float("nan"))),
                       photo_rmse=float(d.get("photo_rmse", float("nan"))), sparse=dict(d.get("sparse", {})))
        except (KeyError, TypeError, ValueError) as e:
            raise FxlabError(f"not a dense-fit file ({e!r}); expected the sparse-fit keys plus gamma and "
                             f"sh_coeffs") from None

    def save(self, path):
        """Write the fit as JSON, atomically (no half-written file on failure)."""
        write_json(path, self.to_dict())
        return Path(path)

    @classmethod
    def load(cls, path):
        """Read a fit written by :meth:`save`."""
        return cls.from_dict(read_json(path, what="dense-fit file"))

    def summary(self):
        """One line: landmark rmse, PSNR, timings."""
        t = ", ".join(f"{k} {v:.0f} ms" for k, v in self.timings_ms.items())
        return (f"DenseFit ({self.colour_variant}{', refined' if self.refined else ''}): landmark rmse "
                f"{self.rmse_px:.2f} px, face PSNR {self.psnr_db:.1f} dB; {t}")


def residual_image(model, fit, image, *, mask=None, erode_px=1):
    """Re-render a fit and compare with the photo over the skin.

    Parameters
    ----------
    model, fit (DenseFit), image (H, W, 3) sRGB.
    mask : (H, W) bool, optional extra mask intersected with the fit's skin mask (e.g. the true
        skin mask of a synthetic image).
    erode_px : int, the skin mask is eroded by this many pixels (its border pixels mix skin with
        whatever lies beyond the skin's edge).

    Returns
    -------
    residual : (H, W, 3) float32 sRGB ``rendered - image`` on the skin mask (0 elsewhere);
    mask : (H, W) bool skin mask; rendered : (H, W, 3) the face drawn over the photo;
    psnr_db : float dB (peak 1, :func:`fxlab.metrics.psnr`); rmse : float sRGB; both NaN when the
        mask is empty.
    """
    img = as_rgb_float(image)
    cam = fit.camera
    Vc = cam.to_camera(fit.fitted_mesh(model).vertices)
    r = rasterize(Vc, model.triangles[render_triangles(model)], camera=cam)
    rend = linear_to_srgb(r.interpolate(fit.colours(model))).astype(np.float32)
    m = skin_mask(model, r)
    if erode_px > 0:
        m = cv2.erode(m.astype(np.uint8), np.ones((2 * erode_px + 1,) * 2, np.uint8)) > 0
    mask = m if mask is None else (m & np.asarray(mask, bool))
    res = np.where(mask[..., None], rend - img, 0.0).astype(np.float32)
    # an empty mask (the face left the image) gives NaN here, where the metrics raise
    psnr_db, rmse = ((psnr(rend, img, mask), float(np.sqrt(mse(rend, img, mask)))) if mask.any()
                     else (float("nan"), float("nan")))
    over = np.where(r.mask[..., None], rend, img)
    return res, mask, over, psnr_db, rmse


def fit_dense(model, image, landmarks, *, blas_threads=1, **kwargs):
    """Dense fit of a face photo: camera, identity, expression, albedo and SH lighting.

    Parameters are those of :func:`_fit_dense` (documented there: ``landmarks`` (68, 2) px or a
    SparseFit, ``refine``, ``colour``, ``settings``, ``sparse_settings``, ``colour_settings``,
    ``landmark_weights``, ``residual``, photometric setting overrides) plus ``blas_threads``.

    Returns
    -------
    DenseFit

    ``blas_threads`` (default 1) limits BLAS threads during the fit: its linear systems are small,
    and on a busy machine multi-threaded BLAS made them 10-40x slower; None leaves BLAS alone.
    """
    with _blas_threads(blas_threads):
        return _fit_dense(model, image, landmarks, **kwargs)


def _fit_dense(model, image, landmarks, *, refine=True, colour="sh", settings=None, sparse_settings=None,
               colour_settings=None, landmark_weights=None, residual=True, **overrides):
    """The dense fit (called by :func:`fit_dense`, which limits the BLAS threads).

    Parameters
    ----------
    model : MorphableModel with landmarks and an albedo model (``fxlab.load_model()``).
    image : (H, W, 3) float in [0, 1], sRGB-encoded (:func:`fxlab.core.images.read_image`).
    landmarks : (68, 2) px (iBUG order, 0-based) -- the sparse fit runs first -- or a
        :class:`~fxlab.fitting.result.SparseFit` to start from (its landmarks feed the refinement's
        landmark term).
    refine : bool (default True), run the photometric refinement; False gives the linear colour
        stage only on the sparse geometry.
    colour : ``"sh"`` (default: albedo + SH lighting) or ``"seed"`` (the seed's per-vertex colour
        without lighting; implies ``refine=False``).
    settings : :class:`~fxlab.fitting.photometric.PhotometricSettings` (or dict); ``**overrides``
        change single fields (``w_photo=..., levels=...``).
    sparse_settings : :class:`~fxlab.fitting.sparse.SparseSettings` (or dict of its fields).
    colour_settings : :class:`~fxlab.fitting.colour.ColourSettings` (or dict of its fields).
    landmark_weights : (68,) per-point weights (detector confidences) or None.
    residual : bool, compute the residual image and PSNR (default True).

    blas_threads : int or None (default 1), see :func:`fit_dense`.

    Returns
    -------
    DenseFit

    Examples
    --------
    >>> fit = fit_dense(model, image, landmarks)          # doctest: +SKIP
    >>> fit.psnr_db, fit.timings_ms                       # doctest: +SKIP
    (27.3, {...})
    """
    t0 = time.perf_counter()
    if colour not in ("sh", "seed"):
        raise InvalidInputError(f"colour must be 'sh' or 'seed', got {colour!r}")
    img = as_rgb_float(image)
    H, W = img.shape[:2]
    timings = {}
    if isinstance(landmarks, SparseFit):
        sp = landmarks.copy()
        if (sp.camera.width, sp.camera.height) != (W, H):
            raise InvalidInputError(f"the sparse fit is for {sp.camera.width}x{sp.camera.height} images, "
                                    f"the image is {W}x{H}")
    else:
        ts = time.perf_counter()
        sp = fit_landmarks(model, landmarks, (W, H), weights=landmark_weights, settings=sparse_settings)
        timings["sparse"] = 1e3 * (time.perf_counter() - ts)
    lin = _colour.linearize(img)
    tc = time.perf_counter()
    mesh = FittedMesh.of(model, sp.alpha, sp.beta)  # (the render of a transfer onto this photo reuses it)
    cs = _colour.colour_settings(colour_settings)
    if colour == "seed":
        cf = _colour.fit_vertex_colours(model, lin, mesh.vertices, sp.camera, linear=True, normals=mesh.normals)
        refine = False
    else:
        cf = _colour.solve_colour(model, lin, mesh.vertices, sp.camera, linear=True, settings=cs,
                                  normals=mesh.normals)
    timings["colour"] = 1e3 * (time.perf_counter() - tc)
    cam, alpha, beta, gamma, L = sp.camera, sp.alpha, sp.beta, cf.gamma, cf.sh_coeffs
    history, levels, st = [], [], {}
    if refine:
        tr = time.perf_counter()
        res = _photo.refine(model, lin, cam, alpha, beta, gamma, L, landmarks=sp.landmarks,
                            landmark_rows=sp.landmark_rows(model), landmark_weights=sp.weights, settings=settings,
                            linear=True, **overrides)
        cam, alpha, beta, gamma, L = res.camera, res.alpha, res.beta, res.gamma, res.sh_coeffs
        history, levels, st = res.energy_history, res.levels, res.settings
        timings["refine"] = 1e3 * (time.perf_counter() - tr)
        tp = time.perf_counter()
        mesh = FittedMesh.of(model, alpha, beta)
        cf = _colour.solve_colour(model, lin, mesh.vertices, cam, linear=True, light_init=L, settings=cs,
                                  normals=mesh.normals)
        gamma, L = cf.gamma, cf.sh_coeffs
        timings["polish"] = 1e3 * (time.perf_counter() - tp)
    lm_fit = cam.project(sp.landmark_geometry(model, alpha, beta))
    fit = DenseFit(camera=cam, alpha=alpha, beta=beta, expression_names=list(model.expression_names),
                   landmarks=sp.landmarks, landmarks_fit=lm_fit, correspondence=sp.correspondence,
                   landmark_correspondence=sp.landmark_correspondence,
                   weights=sp.weights, energy=dict(sp.energy), iterations=dict(sp.iterations),
                   timings_ms={}, settings={"sparse": sp.settings, "photometric": st, "colour": asdict(cs)},
                   gamma=gamma, sh_coeffs=L, albedo_kind=model.albedo_kind or "", colour_variant=colour,
                   refined=bool(refine), energy_history=history, levels=levels,
                   vertex_colours=cf.vertex_colours if colour == "seed" else None,
                   sparse={"rmse_px": sp.rmse_px, "alpha": sp.alpha, "beta": sp.beta,
                           "camera": sp.camera.to_dict(), "timings_ms": dict(sp.timings_ms)},
                   mesh=mesh)
    if residual:
        tq = time.perf_counter()
        fit.residual_image, fit.skin_mask, fit.rendered, fit.psnr_db, fit.photo_rmse = residual_image(model, fit, img)
        timings["residual"] = 1e3 * (time.perf_counter() - tq)
    timings["total"] = 1e3 * (time.perf_counter() - t0)
    fit.timings_ms = timings
    return fit
