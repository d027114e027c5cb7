"""The image formation of a transfer: the target photo with a new expression.

One equation gives every output pixel (linear RGB, ``lin``/``srgb``: :mod:`fxlab.core.images`)::

    O(x) = T(x) + c(x) [ srgb( (1 - a(x)) r(x) lin(S(q(x))) + a(x) I(x) ) - T(x) ]

* ``q(x)`` -- **where the pixel comes from** (:mod:`fxlab.transfer.warp`): the backward warp of the
  new mesh's surface point to the target photo through the old mesh; ``S`` is the photo itself for
  the mouth interior it shows, and for skin and eyes the photo with its invalid places (outside
  the face's silhouette, its old mouth opening, the outermost pixel ring) filled smoothly from
  the valid ones (:func:`~fxlab.transfer.warp.fill_invalid`).
* ``r(x)`` -- **the change of lighting** (:mod:`fxlab.transfer.shading`): the SH shading ratio of
  the new and the old normals.
* ``I(x)``, ``a(x)`` -- **what the photo never showed** (:mod:`fxlab.transfer.interior`): the mouth
  interior and newly visible eyeball, with ``a`` its weight (1 inside, feathered over
  :data:`LIP_EDGE_MM` at the lip edge, spread by the target's blur beyond a native photo's,
  :func:`fxlab.transfer.interior.target_excess_blur`), plus grain to the target's noise level.
* ``c(x)`` -- **what changes**: 1 where the pixel moved by more than :data:`CHANGE_EPS_PX`, its
  shading changed or it shows an interior; 0 elsewhere, so the photo's own pixels are kept bit
  for bit. With detected landmarks (``outline``) skin changes only inside the moved face outline
  and where its source lies inside the photo's face; beyond, the photo itself (neck, hair,
  background, the chin's shadow) moves with the face's edge: the displacement ``q(x) - x`` is
  continued smoothly from the face to 0 at the face box's edge (:func:`_extended_flow`), so the
  change ends where it is already below :data:`CHANGE_EPS_PX` and no edge is cut into the photo
  (``extend_flow=False``: the change instead fades in over :data:`OUTLINE_RAMP_MM` inside the
  moved outline). It also fades in from the changed region's edge.
  :func:`fxlab.transfer.composite.composite` then blends the result into the photo.

**Bounded cost**: the fields ``q, r, a, I, c`` are formed on the face's box at most
:data:`WORK_MAX_SIDE` px long (the fits' resolution), brought back to full resolution by bilinear
interpolation, and the photo is sampled at full resolution at ``q`` (so its sharpness is kept):
:func:`_assemble` does this in slabs of :data:`ASSEMBLE_PIXELS` with a few dense OpenCV passes
each (:mod:`fxlab.render.resample`), and the target's grain is measured on at most
:data:`NOISE_PIXELS`. Time and memory beyond the face box grow linearly with the pixel count (a
few copies of the photo). Photos above :data:`MAX_IMAGE_PIXELS` are refused. The target's mesh,
normals and albedo are kept for the last :data:`MESH_CACHE_SIZE` shapes (a batch reuses its target).
"""
from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera
from ..core.errors import InvalidInputError
from ..core.images import as_rgb_float, linear_to_srgb, srgb_to_linear
from ..model.morphable import vertex_normals
from ..render import rasterize
from ..render.resample import REMAP_MAX_SIDE, prefilter_reach, remap_prefiltered, upsample_rect
from ..render.sh import shade
from . import interior as itr
from .mesh import EYE, MOUTH, SKIN, region_support, render_mesh
from .params import FaceParams
from .shading import LIGHT_RATIO_RANGE, LUMA, RATIO_RANGE, aperture_light, frontal_lighting, light_ratio, shading_ratio
from .warp import (antialias_discontinuities, backward_warp, discontinuities, face_outline, face_region, fill_invalid,
                   fill_polygon, inner_lip, beyond_lip_colour, lip_colour, prefilter_covariance, resolve_slivers, PREFILTER_SIGMAS, valid_source_mask)

#: Longest side (px) of the grid the fields are formed on: the fits' resolution
#: (:data:`fxlab.transfer.pipeline.FIT_MAX_SIDE`); the face is not known more finely than that.
WORK_MAX_SIDE = 1024
#: Largest photo accepted (pixels): 120 MP is ~1.4 GB per float32 RGB copy; the transfer keeps
#: about four (photo, render, output, the caller's), i.e. ~6 GB on a 24 GB machine.
MAX_IMAGE_PIXELS = 120_000_000
#: Margin of the face box (fraction of its diagonal, each side): room for the compositing margin
#: (3 % of the diagonal, :func:`fxlab.transfer.composite.face_blend_mask`) and its feather.
BOX_MARGIN = 0.08
#: A pixel whose source moved less than this (px) and whose shading ratio is within
#: :data:`CHANGE_EPS_RATIO` of 1 is unchanged: 1/64 px moves an edge of contrast 1 by 1/64,
#: about 4 of 255 grey levels, and skin (contrast < 0.25) by less than one.
CHANGE_EPS_PX = 1.0 / 64.0
#: See :data:`CHANGE_EPS_PX`: a ratio this close to 1 changes a pixel by < 1/255.
CHANGE_EPS_RATIO = 1.0 / 255.0
#: A skin sample this close (px) to its own pixel reads the photo directly, valid place or not:
#: the bilinear footprint cannot cross a silhouette by more than a pixel, and the head's
#: hardly moving parts (neck, ears, hair line) keep their own colours.
RAW_READ_PX = 1.0
#: Width (mm on the face) of the ramp inside the moved face outline over which the change fades
#: in: the jaw contour of photos is known to a few mm (landmark error 2-4 mm), so the change
#: ends softly there; 4 mm halved the seam score (1.18 -> 1.11) on deca_exp_6 -> d3d_000055.
OUTLINE_RAMP_MM = 4.0
#: Pixels per slab of the full-resolution assembly: bounds its temporaries (a few hundred bytes a
#: pixel) to about half a gigabyte whatever the photo's size.
ASSEMBLE_PIXELS = 2 ** 21
#: Feather (Gaussian sigma, mm on the face) of the interior's edge: about half the radius of the
#: lip's rounded inner edge (~1 mm), so the cavity meets the lips softly, as in photos.
LIP_EDGE_MM = 0.5

@dataclass
class TransferRender:
    """The re-rendered face and the fields of its image formation.

    Full-size images are made on access from the face box (``box``); the fields on the working
    grid (``work_*``) are what the image formation computed.

    Attributes
    ----------
    image : (H, W, 3) float32 sRGB, the photo with the changed pixels replaced; all others are the
        photo's, bit for bit.
    mask : (H, W) bool, the changed pixels ``c > 0`` (what compositing blends in).
    box : (y0, y1, x0, x1) full-resolution face box (exclusive ends); scale : working px per px.
    work_kind : (h, w) int8 kind (:data:`~fxlab.transfer.mesh.SKIN` ...) of the new render, -1 empty.
    work_q : (h, w, 2) float32 full-resolution source point ``q`` (NaN where not covered).
    work_ratio : (h, w) float32 shading ratio ``r``; work_interior : (h, w) float32 weight ``a``.
    work_weight : (h, w) float32, the change's weight ``c`` (0..1: the fade-in from the changed
        region's edge where the mesh ends); :attr:`work_change` is where ``c > 0``.
    work_seen : (h, w) bool, covered and shown by the old view.
    work_valid : (h, w) bool, valid source places of skin (:func:`~fxlab.transfer.warp.valid_source_mask`).
    interior_linear : (h, w, 3) float32 linear RGB interior colour ``I`` (0 where not covered);
        :attr:`interior_rgb` is its sRGB image where ``a > 0``.
    interior_source : ``"source"``, ``"model"`` or None (nothing newly visible in the mouth).
    grayscale : the target was treated as (near-)grayscale.
    vertices_old, vertices_new : (N, 3) camera-frame vertices (mm).
    raster_old, raster_new : the two :class:`fxlab.render.Raster` on the working grid.
    opening_mm : inner-lip gap of the new mesh (mm).
    info : dict of the matching (colour gain, blur, noise).
    timings_ms : dict of step timings.
    """

    image: np.ndarray
    mask: np.ndarray
    box: tuple
    scale: float
    work_kind: np.ndarray
    work_q: np.ndarray
    work_ratio: np.ndarray
    work_interior: np.ndarray
    work_weight: np.ndarray
    work_seen: np.ndarray
    work_valid: np.ndarray
    interior_linear: np.ndarray
    vertices_old: np.ndarray
    vertices_new: np.ndarray
    raster_old: object = None
    raster_new: object = None
    interior_source: str = None
    grayscale: bool = False
    opening_mm: float = 0.0
    lighting: str = "fit"
    info: dict = field(default_factory=dict)
    timings_ms: dict = field(default_factory=dict)

    def full(self, work, fill=0, interpolation=cv2.INTER_NEAREST):
        """A working-grid field at the photo's full size (``fill`` outside the face box)."""
        H, W = self.image.shape[:2]
        y0, y1, x0, x1 = self.box
        a = np.asarray(work)
        dt = np.float32 if a.dtype == np.float64 else a.dtype
        out = np.full((H, W) + a.shape[2:], fill, dt)
        src = a.astype(np.uint8) if a.dtype == bool else a.astype(dt)
        up = src if src.shape[:2] == (y1 - y0, x1 - x0) else cv2.resize(src, (x1 - x0, y1 - y0),
                                                                         interpolation=interpolation)
        out[y0:y1, x0:x1] = up.astype(dt) if a.dtype != bool else up > 0
        return out

    @property
    def work_change(self):
        """(h, w) bool, the changed pixels on the working grid (``c > 0``)."""
        return self.work_weight > 0

    @property
    def interior_rgb(self):
        """(h, w, 3) float32 sRGB interior colour on the working grid (0 where ``a = 0``)."""
        return np.where(self.work_interior[..., None] > 0, linear_to_srgb(self.interior_linear), 0).astype(np.float32)

    @property
    def colour_gain(self):
        """(3,) per-channel gain matching the model's colours to the photo (on the visible skin)."""
        return np.asarray(self.info.get("colour_gain", np.ones(3)))

    @property
    def kind(self):
        """(H, W) int8 kind of the new render (-1: not covered)."""
        return self.full(self.work_kind, -1)

    @property
    def covered(self):
        """(H, W) bool, pixels the new mesh covers."""
        return self.full(self.work_kind >= 0, False)

    @property
    def warped(self):
        """(H, W) bool, covered pixels whose colour comes from the photo (``a < 1``)."""
        return self.full((self.work_kind >= 0) & (self.work_interior < 1), False)

    @property
    def filled(self):
        """(H, W) bool, covered pixels that show an interior (``a > 0``)."""
        return self.full((self.work_kind >= 0) & (self.work_interior > 0), False)

    @property
    def shading_ratio(self):
        """(H, W, 3) float32 shading ratio (grey; 1 where not covered)."""
        r = self.full(self.work_ratio, 1.0, cv2.INTER_LINEAR)
        return np.repeat(r[..., None], 3, axis=2)

    @property
    def flow_px(self):
        """(H, W) float32 length of the backward warp (full-resolution px; 0 where not covered)."""
        h, w = self.work_kind.shape
        y0, y1, x0, x1 = self.box
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        X = (xx + 0.5) / self.scale - 0.5 + x0
        Y = (yy + 0.5) / self.scale - 0.5 + y0
        f = np.hypot(self.work_q[..., 0] - X, self.work_q[..., 1] - Y)
        return self.full(np.nan_to_num(f, nan=0.0), 0.0, cv2.INTER_LINEAR)

    @property
    def source_xy(self):
        """(H, W, 2) float32 full-resolution source point of each pixel (NaN where not covered)."""
        return self.full(self.work_q, np.nan)


def _work_camera(cam, box, s, w, h):
    y0, y1, x0, x1 = box
    return Camera(cam.rvec, cam.t, cam.focal_px * s, (cam.cx - x0 + 0.5) * s - 0.5,
                  (cam.cy - y0 + 0.5) * s - 0.5, w, h)


def _projected_ends(cam, pts):
    """The projected bounds ``[lo, hi]`` (2,) px of camera-frame points (N, 3) mm in front of the
    camera, or ``[]`` when none is."""
    z = pts[:, 2] > 1e-6
    p = cam.project_camera(pts if z.all() else pts[z])
    return [p.min(0), p.max(0)] if len(p) else []


def _face_box(cam, pts_sets, H, W, ends=()):
    # per set, then combined: the same bounds as one stacked array, without stacking the copies;
    # ``ends``: bounds (:func:`_projected_ends`) of sets already projected
    ends = list(ends)
    for pts in pts_sets:
        ends += _projected_ends(cam, pts)
    if not ends:
        return None
    lo, hi = np.floor(np.min(ends[0::2], axis=0)), np.ceil(np.max(ends[1::2], axis=0))
    pad = BOX_MARGIN * float(np.hypot(*(hi - lo)))
    x0, y0 = int(max(0, lo[0] - pad)), int(max(0, lo[1] - pad))
    x1, y1 = int(min(W, hi[0] + pad + 1)), int(min(H, hi[1] + pad + 1))
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    return (y0, y1, x0, x1)


#: Shapes (and albedos) :func:`_model_mesh` keeps: a batch transfers onto one target, and often
#: from one source, many times; each entry holds ~1 MB (and one entry, the last target's working
#: grid fields, :func:`_target_fields`, ~50 bytes per working-grid pixel: <= 50 MB).
MESH_CACHE_SIZE = 8
_MESH_CACHE = OrderedDict()


def _cached(key, model, compute):
    """The value of ``compute()`` for ``key`` (bytes) and ``model``, kept for the last
    :data:`MESH_CACHE_SIZE` keys (read-only arrays)."""
    hit = _MESH_CACHE.get(key)
    if hit is not None and hit[0] is model:
        _MESH_CACHE.move_to_end(key)
        return hit[1]
    val = compute()
    for a in (val if isinstance(val, tuple) else (val,)):
        a.setflags(write=False)
    _MESH_CACHE[key] = (model, val)
    while len(_MESH_CACHE) > MESH_CACHE_SIZE:
        _MESH_CACHE.popitem(last=False)
    return val


_CAMERA_MESH = []  # [(V_model, used, camera key, Vo, ends)]: the last target's old mesh, camera frame


def _camera_mesh(cam, V_model, used):
    """The model-frame vertices ``V_model`` (N, 3) mm in ``cam``'s frame (N, 3) mm (read-only), and
    the projected bounds of the rendered ones ``used`` (:func:`_projected_ends`). Kept for the last
    target: a batch or a slider transfers onto one target many times. Found by ``V_model`` itself
    (a kept read-only array, :func:`_model_mesh`), ``used`` itself and the camera's values."""
    key = (np.asarray(cam.rvec, np.float64).tobytes(), np.asarray(cam.t, np.float64).tobytes(),
           float(cam.focal_px), float(cam.cx), float(cam.cy))
    if _CAMERA_MESH:
        V0, used0, key0, Vo, ends = _CAMERA_MESH[0]
        if V0 is V_model and used0 is used and key0 == key and not V_model.flags.writeable:
            return Vo, ends
    Vo = cam.to_camera(V_model)
    ends = _projected_ends(cam, np.take(Vo, used, axis=0))
    Vo.setflags(write=False)
    _CAMERA_MESH[:] = [(V_model, used, key, Vo, ends)]
    return Vo, ends


def _rendered_vertices(model, rm):
    """(N,) bool, the vertices of the rendered triangles ``rm.triangles``, when no other triangle
    of the model touches them (ICT: the lashes and overlays are separate shells); else None.
    Cached on the model."""
    cache = model.meta.setdefault("_fxlab_cache", {})
    key = ("transfer_rendered_vertices",)
    if key not in cache:
        used = np.zeros(model.n_vertices, bool)
        used[rm.used] = True
        other = np.ones(model.n_triangles, bool)
        other[rm.triangle_ids] = False
        cache[key] = None if used[model.triangles[other]].any() else used
    return cache[key]


def _fitted_mesh(params, fit):
    """The FittedMesh a fit brought (``params.meta["mesh"]``, or a DenseFit's ``mesh``), or None."""
    return (params.meta or {}).get("mesh", getattr(fit, "mesh", None))


def _model_mesh(model, rm, alpha, beta, fitted=None):
    """Model-frame vertices (N, 3) mm of ``(alpha, beta)`` and their unit normals (N, 3) on the
    rendered triangles ``rm.triangles`` (kept for the last few shapes, :func:`_cached`).

    ``fitted``: a :class:`~fxlab.fitting.result.FittedMesh` the fit computed (or None); when it is
    the mesh of ``(alpha, beta)`` its vertices are taken, and its normals on all the model's
    triangles are those on the rendered ones at the rendered vertices (the same sums, in the same
    order, when no other triangle touches them: :func:`_rendered_vertices`), zero elsewhere."""
    a, b = np.asarray(alpha, np.float64), np.asarray(beta, np.float64)

    def compute():
        used = _rendered_vertices(model, rm) if fitted is not None else None
        if used is not None and fitted.matches(model, a, b):
            return fitted.vertices, np.where(used[:, None], fitted.normals, 0.0)
        V = model.geometry(a, b)
        return V, vertex_normals(V, rm.triangles)

    return _cached(b"mesh" + a.tobytes() + b"|" + b.tobytes(), model, compute)


def _target_fields(model, img, box, s, shape, camw, Vo, F, kind_t, Lw, bound_by_outline, backend):
    """What the render needs of the target alone on the working grid: the old mesh's raster, the
    photo there (``T``), its valid places and their fill, the mouth opening, the face region,
    grayscale and skin colour. Kept (read-only) for the last target (:data:`_MESH_CACHE`): a
    batch or a slider transfers onto one target many times, and only the new mesh changes.
    Found by ``T``, the old mesh, the grid and the landmarks."""
    y0, y1, x0, x1 = box
    h, w = shape
    crop = img[y0:y1, x0:x1]
    # everything kept is a function of T (not of the full-resolution photo): T is the key
    T_work = cv2.resize(crop, (w, h), interpolation=cv2.INTER_AREA) if s < 1 else \
        np.array(crop, np.float32, order="C", copy=True)
    # the key: the small inputs exactly, then the arrays compared with the kept ones (cheaper
    # than hashing them)
    key = (tuple(int(v) for v in box), int(w), int(h), float(s), float(camw.focal_px), float(camw.cx),
           float(camw.cy), bool(bound_by_outline), str(backend), np.asarray(Lw, np.float64).tobytes())
    hit = _MESH_CACHE.get(b"target")
    if hit is not None and hit[0] is model and hit[1]["key"] == key and np.array_equal(hit[1]["Vo"], Vo) \
            and np.array_equal(hit[1]["T_work"], T_work):
        _MESH_CACHE.move_to_end(b"target")
        return hit[1]
    r_old = rasterize(Vo, F, camera=camw, backend=backend)
    mouth_open = itr.mouth_is_open(Lw)
    face = face_region(Lw, (h, w)) if bound_by_outline else None  # (the valid places' bound, kept)
    valid = valid_source_mask(r_old, kind_t, Lw, bound_by_outline=bound_by_outline, mouth_open=mouth_open, face=face,
                              photo=T_work)
    eye_margin_px = LID_MARGIN_MM * camw.focal_px / max(float(np.median(Vo[:, 2])), 1e-6)
    val = dict(r_old=r_old, T_work=T_work, valid=valid, Tfill=fill_invalid(T_work, valid),
               old_mouth=fill_polygon(inner_lip(Lw), (h, w)),  # the photo's mouth opening
               # where the photo shows eyeball (its openings less the lid margin at their rim)
               old_eye=_photo_eyeball(r_old, kind_t, Lw, (h, w), eye_margin_px),
               face=face,
               gray=itr.is_grayscale(T_work, valid), skin_lin=itr.skin_colour(T_work, Lw),
               lip_fit=_lip_fit(T_work, Lw))
    for a in list(val.values()) + [getattr(r_old, k, None) for k in ("triangle_id", "bary", "depth")]:
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    val.update(key=key, Vo=np.array(Vo, np.float64))
    _MESH_CACHE[b"target"] = (model, val)  # one target at a time
    _MESH_CACHE.move_to_end(b"target")
    while len(_MESH_CACHE) > MESH_CACHE_SIZE:
        _MESH_CACHE.popitem(last=False)
    return val


def _blur_reach(sigma):
    """Radius (px) of ``cv2.GaussianBlur(float image, (0, 0), sigma)``'s kernel: OpenCV sizes it
    ``round(2 * 4 sigma + 1) | 1`` for floating-point images (4 sigma each side)."""
    return (int(round(8.0 * sigma + 1.0)) | 1) // 2


def _lip_fit(photo, landmarks):
    """The photo's lip colour (:func:`~fxlab.transfer.warp.lip_colour` of its lip band, the outer
    less the inner lip polygon; on the outer polygon's box), or None."""
    L = np.asarray(landmarks, np.float64)
    H, W = photo.shape[:2]
    c0, r0 = np.clip(np.floor(L[48:60].min(0)).astype(int) - 1, 0, [W, H])
    c1, r1 = np.clip(np.ceil(L[48:60].max(0)).astype(int) + 2, 0, [W, H])
    if c1 <= c0 or r1 <= r0:
        return None
    box = (r1 - r0, c1 - c0)
    band = fill_polygon(L[48:60] - [c0, r0], box) & ~fill_polygon(inner_lip(L) - [c0, r0], box)
    return lip_colour(photo[r0:r1, c0:c1][band])


def _photo_eyeball(raster_old, kind, landmarks, shape, margin_px):
    """(h, w) bool, where the photo shows eyeball: inside its eye openings (the lid polygons
    36-41, 42-47 of its landmarks) less their rim of ``margin_px`` (the lid margin with its lash
    line, :data:`LID_MARGIN_MM`: it belongs to the lid and moves with it), or where the old mesh
    shows its eye (the polygon's chords cut the lids' arcs)."""
    eye = fill_polygon(landmarks[36:42], shape) | fill_polygon(landmarks[42:48], shape)
    b = int(round(margin_px))
    if b > 0:
        eye = cv2.erode(eye.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * b + 1,) * 2)) > 0
    tid = raster_old.triangle_id
    on = tid >= 0
    eye[on] |= kind[tid[on]] == EYE
    return eye


#: Width (mm) of the lid margin with its lash line, the dark rim along the photo's eye opening:
#: about 1 mm seen from the front (the margin itself is ~2 mm deep, seen edge on). The eyeball's
#: continuation is read inside it, so a lid that opens does not drag the lash line's shadow
#: over the uncovered strip.
LID_MARGIN_MM = 1.0


def _eyeball_continuation(T_work, eyeball):
    """(h, w, 3) float32 sRGB: the photo's visible eyeball (``eyeball``, from
    :func:`_photo_eyeball`: the openings already less the lid margin) continued smoothly beyond it
    (:func:`~fxlab.transfer.warp.fill_invalid` on the eyes' box: a weighted mean of the visible
    eyeball nearby, so a catch light is not dragged along; the photo elsewhere), or None when the
    photo shows fewer than :data:`~fxlab.transfer.interior.CALIBRATION_PIXELS` of it."""
    if int(eyeball.sum()) < itr.CALIBRATION_PIXELS:
        return None
    r, c = np.flatnonzero(eyeball.any(1)), np.flatnonzero(eyeball.any(0))
    m = int(c[-1] - c[0] + 1)  # room around the eyes for a lid that opens: about an eye's width
    h, w = eyeball.shape
    r0, r1 = max(0, int(r[0]) - m), min(h, int(r[-1]) + 1 + m)
    c0, c1 = max(0, int(c[0]) - m), min(w, int(c[-1]) + 1 + m)
    out = np.array(T_work, np.float32, copy=True)
    out[r0:r1, c0:c1] = fill_invalid(T_work[r0:r1, c0:c1], eyeball[r0:r1, c0:c1])
    return out


def _albedo(model, p):
    if p.albedo is not None and np.shape(p.albedo) == (model.n_vertices, 3):
        return np.clip(np.asarray(p.albedo, np.float64), 0, 1)
    if model.albedo_mean is not None:
        g = np.zeros(0) if p.gamma is None else np.asarray(p.gamma, np.float64)
        return _cached(b"albedo" + g.tobytes(), model, lambda: model.albedo(p.gamma))
    return np.full((model.n_vertices, 3), 0.5)


def _occlusion(model, rm):
    """Per-vertex occlusion of the model interior (:data:`~fxlab.transfer.interior.MOUTH_OCCLUSION`)."""
    occ = np.ones(model.n_vertices)
    for nm, f in {**itr.MOUTH_OCCLUSION, **itr.EYE_OCCLUSION}.items():
        if nm in rm.vertex_regions:
            occ[rm.vertex_regions[nm]] = f
    return occ


def mouth_opening_mm(model, vertices):
    """Mean inner-lip gap (mm) of a mesh: landmark pairs 61-67, 62-66, 63-65."""
    if model.landmark_ids is None:
        return 0.0
    ids = model.landmark_ids
    v = np.asarray(vertices)
    return float(np.mean([np.linalg.norm(v[ids[a]] - v[ids[b]]) for a, b in ((61, 67), (62, 66), (63, 65))]))


#: Pixels whose noise :func:`_target_noise` measures at most: the mean of |Immerkaer response| over
#: 2 MP has a relative sampling error of about 1e-3, far below what the added grain shows.
NOISE_PIXELS = 2 ** 21
#: Rows per band of :func:`_target_noise`'s sample (the 3x3 operator needs a band, not single rows).
NOISE_BAND = 32


def _target_noise(Tb, C, a_img, s):
    """The target's noise (:func:`fxlab.transfer.interior.noise_sigma`) on its changed pixels that
    show no interior, at full resolution; on evenly spaced bands of rows of the box (at most
    :data:`NOISE_PIXELS`), so that its cost is bounded for any photo size."""
    bh, bw = Tb.shape[:2]
    n_bands = max(1, min(-(-bh // NOISE_BAND), NOISE_PIXELS // (NOISE_BAND * max(bw, 1))))
    if n_bands * NOISE_BAND >= bh:
        starts, band = [0], bh
    else:
        starts, band = np.linspace(0, bh - NOISE_BAND, n_bands).astype(int), NOISE_BAND
    luma = LUMA.astype(np.float32)
    grey, where = [], []
    cu = C.astype(np.uint8)
    for r0 in starts:
        r1 = min(bh, r0 + band)
        grey.append(Tb[r0:r1] @ luma)
        m = (upsample_rect(cu, s, (r0, r1), (0, bw), cv2.INTER_NEAREST) > 0) & \
            ~(upsample_rect(a_img, s, (r0, r1), (0, bw)) > 0)
        # the bands are stacked: their first and last rows hold no measurement (the 3x3 operator
        # would reach into the next band)
        if len(starts) > 1:
            m[0] = m[-1] = False
        where.append(m)
    return itr.noise_sigma(np.concatenate(grey), np.concatenate(where))


class _SourceBuffer:
    """One reused buffer for the images a slab reads: ``[S | reflection | reflection | T]``, each
    continued by its own mirror image (``BORDER_REFLECT_101``, what a separate blur of each would
    see) over ``gap`` columns, so that one remap and one blur serve both (the prefilter's kernel
    reaches less than ``gap``). Reusing it spares a fresh allocation per slab."""

    def __init__(self, gap):
        self.gap, self.buf = gap, None

    def get(self, n, m, both):
        width = 2 * (m + self.gap) if both else m
        if self.buf is None or self.buf.shape[0] < n or self.buf.shape[1] < width:
            shape = (n, width, 3) if self.buf is None else \
                (max(n, self.buf.shape[0]), max(width, self.buf.shape[1]), 3)
            self.buf = np.empty(shape, np.float32)
        return self.buf[:n, :width]

    def mirror(self, src, m):
        """Fill the gaps of ``src`` (``get(.., both=True)``) from its two halves of width ``m``."""
        g = self.gap
        S, T = src[:, :m], src[:, m + 2 * g:]
        if m >= g + 2:
            src[:, m:m + g] = S[:, m - 2:m - 2 - g:-1]
            src[:, m + g:m + 2 * g] = T[:, g:0:-1]
        else:  # narrower than the gap: reflected more than once
            src[:, m:m + g] = cv2.copyMakeBorder(S, 0, 0, 0, g, cv2.BORDER_REFLECT_101)[:, m:]
            src[:, m + g:m + 2 * g] = cv2.copyMakeBorder(T, 0, 0, g, 0, cv2.BORDER_REFLECT_101)[:, :g]


def _assemble(img, box, s, qimg, cw, a_img, rimg, Iimg, rawimg, valid, Tfill, grain, rng):
    """The output at full resolution from the fields on the working grid (the module's equation).

    Works in slabs of rows (:data:`ASSEMBLE_PIXELS`), each cut to the columns its change reaches,
    with dense OpenCV passes: the fields upsampled together (:func:`~fxlab.render.resample.upsample_rect`;
    the source point as the displacement ``q - x``, smooth, so the pixel's own position stays exact;
    the interior's fields only on the interior's box), the photo read at ``q`` with the warp's
    prefilter (:func:`~fxlab.render.resample.remap_prefiltered`,
    :data:`~fxlab.transfer.warp.PREFILTER_SIGMAS`) -- from ``S`` (the photo, its invalid places
    filled) or, for raw reads, from the photo itself, both in one image (:class:`_SourceBuffer`) --
    then shading, interior, grain and the change weight.

    Parameters
    ----------
    img : (H, W, 3) float32 photo; box : (y0, y1, x0, x1); s : working px per px.
    qimg : (h, w, 2) full-resolution source points (NaN: none); cw : (h, w) change weight;
    a_img, rimg : (h, w) interior weight and shading ratio; Iimg : (h, w, 3) linear interior colour;
    rawimg : (h, w) bool, read the photo unfilled; valid : (h, w) bool valid places;
    Tfill : (h, w, 3) working-grid photo filled from its valid places; grain : (h, w) float32
    sigma (sRGB) of the interior's added noise, or None (none); rng : its generator.

    Returns
    -------
    out : (H, W, 3) float32; mask : (H, W) bool, the changed pixels.
    """
    H, W = img.shape[:2]
    y0, y1, x0, x1 = box
    bh, bw = y1 - y0, x1 - x0
    h, w = cw.shape
    out = img.copy()
    mask = np.zeros((H, W), bool)
    changed = cw > 0
    if not changed.any():
        return out, mask
    Tb = img[y0:y1, x0:x1]
    # the fields on the changed cells' box with a margin (the slabs below read cells at most 3
    # beyond it: the span's cell, the bilinear neighbour; the margin keeps the one-sided
    # differences of the warp's Jacobian exact there); zero beyond, never read
    on_r, on_c = np.flatnonzero(changed.any(1)), np.flatnonzero(changed.any(0))
    g = 7
    fr0, fr1 = max(0, int(on_r[0]) - g), min(h, int(on_r[-1]) + 1 + g)
    fc0, fc1 = max(0, int(on_c[0]) - g), min(w, int(on_c[-1]) + 1 + g)
    fields = np.zeros((h, w, 3), np.float32)
    covs = np.zeros((h, w, 3), np.float32)
    fv, qv = fields[fr0:fr1, fc0:fc1], qimg[fr0:fr1, fc0:fc1]
    # displacement (box px) of the source point; 0 (the pixel itself) where there is none
    for c, n, o, (i0, i1) in ((0, w, x0, (fc0, fc1)), (1, h, y0, (fr0, fr1))):
        at = (o + (np.arange(n, dtype=np.float32) + 0.5) / s - 0.5)[i0:i1]
        d = qv[..., c] - (at[None, :] if c == 0 else at[:, None])
        fv[..., c] = np.where(np.isnan(d), np.float32(0.0), d)
    # the prefilter's covariance (full-resolution px^2; bilinear interpolation keeps it positive
    # semi-definite: a convex combination)
    prefilter_covariance(qv, 1.0 / s, out=covs[fr0:fr1, fc0:fc1])
    fv[..., 2] = cw[fr0:fr1, fc0:fc1]
    ratio = np.ascontiguousarray(rimg, np.float32)
    a_f, I_f = np.ascontiguousarray(a_img, np.float32), np.ascontiguousarray(Iimg, np.float32)
    raw_u8, valid_u8 = rawimg.astype(np.uint8), valid.astype(np.uint8)
    levels = PREFILTER_SIGMAS
    gap = prefilter_reach(levels)  # beyond the widest prefilter footprint
    srcbuf = _SourceBuffer(gap)

    def span(on, n):
        # the full-resolution px a working-grid mask reaches along an axis (+- one cell)
        i = np.flatnonzero(on)
        return (int(max(0, math.floor((i[0] - 0.5) / s - 0.5))), int(min(n, math.ceil((i[-1] + 1.5) / s - 0.5) + 1)))

    r_lo, r_hi = span(changed.any(1), bh)
    c_lo, c_hi = span(changed.any(0), bw)
    has_int = a_img > 0
    ir = (span(has_int.any(1), bh), span(has_int.any(0), bw)) if has_int.any() else None
    slab = max(16, ASSEMBLE_PIXELS // max(c_hi - c_lo, 1))
    for a0 in range(r_lo, r_hi, slab):
        a1 = min(r_hi, a0 + slab)
        for b0 in range(c_lo, c_hi, REMAP_MAX_SIDE):
            b1 = min(c_hi, b0 + REMAP_MAX_SIDE)
            Fs = upsample_rect(fields, s, (a0, a1), (b0, b1))
            cws = np.clip(Fs[..., 2], 0.0, 1.0)
            ch = cws > 0
            if not ch.any():
                continue
            mx = Fs[..., 0] + np.arange(b0, b1, dtype=np.float32)[None, :]
            my = Fs[..., 1] + np.arange(a0, a1, dtype=np.float32)[:, None]
            # the window of the photo these samples read (room for the bilinear and blur footprints)
            qy, qx = my[ch], mx[ch]
            lo = int(min(bh - 1, max(0, math.floor(float(qy.min())) - gap)))
            hi = int(max(lo + 1, min(bh, math.ceil(float(qy.max())) + gap + 1)))
            le = int(min(bw - 1, max(0, math.floor(float(qx.min())) - gap)))
            ri = int(max(le + 1, min(bw, math.ceil(float(qx.max())) + gap + 1)))
            mx -= le
            my -= lo
            Ts = Tb[lo:hi, le:ri]
            raw = upsample_rect(raw_u8, s, (a0, a1), (b0, b1), cv2.INTER_NEAREST) > 0
            read_s, read_t = (ch & ~raw).any(), (ch & raw).any()
            m = ri - le
            if read_s:
                src = srcbuf.get(hi - lo, m, read_t)
                Ss = upsample_rect(Tfill, s, (lo, hi), (le, ri), out=src[:, :m])
                if s < 1:
                    vs = upsample_rect(valid_u8, s, (lo, hi), (le, ri), cv2.INTER_NEAREST) > 0
                    np.copyto(Ss, Ts, where=vs[..., None])
                if read_t:
                    src[:, m + 2 * gap:] = Ts
                    srcbuf.mirror(src, m)
                    np.add(mx, np.float32(m + 2 * gap), out=mx, where=raw)
            else:
                src = Ts
            samp = remap_prefiltered(src, mx, my, upsample_rect(covs, s, (a0, a1), (b0, b1)), ch, levels)
            lin = srgb_to_linear(samp, out=samp)
            lin *= upsample_rect(ratio, s, (a0, a1), (b0, b1))[..., None]
            if ir is not None:
                # the interior's box in this rectangle: (1 - a) r lin + a I, and its grain
                i0, i1 = max(a0, ir[0][0]), min(a1, ir[0][1])
                j0, j1 = max(b0, ir[1][0]), min(b1, ir[1][1])
                if i0 < i1 and j0 < j1:
                    av = upsample_rect(a_f, s, (i0, i1), (j0, j1))
                    sub = lin[i0 - a0:i1 - a0, j0 - b0:j1 - b0]
                    sub *= (1.0 - av)[..., None]
                    sub += av[..., None] * upsample_rect(I_f, s, (i0, i1), (j0, j1))
            vals = linear_to_srgb(lin, out=lin)
            if ir is not None and grain is not None and i0 < i1 and j0 < j1:
                g = ch[i0 - a0:i1 - a0, j0 - b0:j1 - b0] & (av > 0)
                if g.any():
                    n = (rng.standard_normal(int(g.sum())) * upsample_rect(grain, s, (i0, i1), (j0, j1))[g]
                         ).astype(np.float32)
                    vsub = vals[i0 - a0:i1 - a0, j0 - b0:j1 - b0]
                    vsub[g] = np.clip(vsub[g] + (av[g] * n)[:, None], 0.0, 1.0)
            t_px = Tb[a0:a1, b0:b1]
            vals -= t_px
            vals *= cws[..., None]
            vals += t_px
            np.copyto(out[y0 + a0:y0 + a1, x0 + b0:x0 + b1], vals, where=ch[..., None])
            mask[y0 + a0:y0 + a1, x0 + b0:x0 + b1] |= ch
    return out, mask


def _is_rgb32(a):
    """An (H, W, 3) float32 array is used as given (the pipeline has checked it)."""
    return isinstance(a, np.ndarray) and a.dtype == np.float32 and a.ndim == 3 and a.shape[2] == 3


#: Gradient bound (px per px) of the displacement continued beyond the face: it decays to 0
#: over ``max |u| / EXTEND_SLOPE`` from the face's edge, so the continued warp compresses or
#: stretches the photo there by at most ``1 +- EXTEND_SLOPE`` (1/2: at most 2x, well inside the
#: prefilter's range, :data:`~fxlab.transfer.warp.PREFILTER_SIGMAS`, and far from a fold, slope 1).
EXTEND_SLOPE = 0.5


def _extended_flow(rows, cols, q_work, ratio, shape):
    """The displacement ``u = q - x`` and the shading ratio ``r`` of the mesh's pixels continued
    beyond them (``log r`` like ``u``: the change of light fades with the motion, no step).

    Known: the pixels the mesh defines (``rows, cols`` with source ``q_work``, working px), where
    ``u`` is the mesh's; ``u = 0`` on the grid's outer ring and farther than
    ``reach = max |u| / EXTEND_SLOPE`` (the largest displacement on the known region's edge)
    from the known pixels. In between, ``u`` is the pull-push continuation of the known values
    (:func:`~fxlab.transfer.warp.fill_invalid`: the nearby face's displacement, smoothly) times a
    linear decay ``1 - d / reach`` with the distance ``d`` to the known pixels, so what lies
    beyond the moved face outline is stretched or compressed with it (by about
    :data:`EXTEND_SLOPE`) instead of being covered or uncovered.

    Parameters
    ----------
    rows, cols : (M,) int working-grid pixels of the mesh; q_work : (M, 2) their source points
        (working px); ratio : (M,) shading ratio; shape : (h, w) of the grid.

    Returns
    -------
    u : (h, w, 2) float32 working px; r : (h, w) float32 ratio; known : (h, w) bool.
    """
    h, w = shape
    u = np.zeros((h, w, 3), np.float32)
    known = np.zeros((h, w), bool)
    vals = np.column_stack([q_work[:, 0] - cols, q_work[:, 1] - rows, np.log(np.maximum(ratio, 1e-6))])
    ok = np.isfinite(vals[:, 0]) & np.isfinite(vals[:, 1]) & np.isfinite(vals[:, 2])  # (faster than .all(1))
    at = (rows.astype(np.int64) * w + cols)[ok]  # flat indices (put as [rows, cols], faster)
    u.reshape(-1, 3)[at] = vals[ok]
    known.reshape(-1)[at] = True
    if not known.any():
        return np.zeros((h, w, 2), np.float32), np.ones((h, w), np.float32), known
    edge = known & ~cv2.erode(known.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    reach = max(2.0, float(np.hypot(u[edge, 0], u[edge, 1]).max()) / EXTEND_SLOPE)
    d = cv2.distanceTransform((~known).astype(np.uint8), cv2.DIST_L2, 3)
    taper = np.clip(1.0 - d / reach, 0.0, 1.0)
    taper[0, :] = taper[-1, :] = taper[:, 0] = taper[:, -1] = 0.0
    out = fill_invalid(u, known)  # (the known pixels keep u exactly)
    out *= taper[..., None]  # 1 on the known pixels (d = 0) but on the grid's outer ring: restore them there
    for o, v, k in ((out[0], u[0], known[0]), (out[-1], u[-1], known[-1]),
                    (out[:, 0], u[:, 0], known[:, 0]), (out[:, -1], u[:, -1], known[:, -1])):
        np.copyto(o, v, where=k[:, None])
    return out[..., :2], np.exp(out[..., 2]), known


def _enclosed(mask, border, flat, shape):
    """(M,) bool: the pixels of ``mask`` (M,) whose 8-connected region on the grid touches no pixel
    of ``border`` (M,) (within one pixel); ``flat`` (M,) their grid indices, ``shape`` (h, w)."""
    g = np.zeros(shape, np.uint8)
    g.reshape(-1)[flat] = mask
    n, lab = cv2.connectedComponents(g, connectivity=8)
    b = np.zeros(shape, np.uint8)
    b.reshape(-1)[flat] = border
    near = cv2.dilate(b, np.ones((3, 3), np.uint8)) > 0
    keep = np.zeros(n, bool)
    keep[np.unique(lab[near & (g > 0)])] = True
    keep[0] = True
    return ~np.take(keep[lab].reshape(-1), flat)


def _median3(mask):
    return cv2.medianBlur(mask.astype(np.uint8), 3) > 0


def check_target_size(width, height):
    """Refuse a target photo above :data:`MAX_IMAGE_PIXELS` (called before its fit, and by the render).

    Raises
    ------
    InvalidInputError
    """
    if width * height > MAX_IMAGE_PIXELS:
        raise InvalidInputError(f"the target photo has {width * height / 1e6:.0f} MP, more than the "
                                f"{MAX_IMAGE_PIXELS / 1e6:.0f} MP fxlab renders; downscale it first")


def render_transfer(model, image, target_fit, new_params, *, shading=True, ratio_range=RATIO_RANGE,
                    mouth_fill="source", source_image=None, source_fit=None, source_landmarks=None,
                    outline=None, work_max_side=WORK_MAX_SIDE, seed=0, extend_flow=True, backend="numba"):
    """Render the target photo's face with a new expression (see the module docstring).

    Parameters
    ----------
    model : MorphableModel
    image : (H, W, 3) float32 sRGB [0, 1], the target photo (any size up to
        :data:`MAX_IMAGE_PIXELS`).
    target_fit : fit of ``image`` (camera at the photo's resolution, alpha, beta, optional gamma,
        sh_coeffs). A DenseFit's ``mesh``, or the :class:`~fxlab.fitting.result.FittedMesh` in a
        FaceParams' ``meta["mesh"]`` (:func:`fxlab.transfer.pipeline.fit_photo` puts it there),
        lends its vertices and normals (used when it is the mesh of the fit's alpha and beta); a
        source fit's likewise.
    new_params : fit-like with the new ``beta`` (:func:`fxlab.transfer.transfer_parameters`).
    shading : apply the shading ratio ``r`` (default True).
    ratio_range : (lo, hi) clamp of ``r`` (see :data:`fxlab.transfer.shading.RATIO_RANGE`).
    mouth_fill : ``"source"`` (default: the source photo's interior where its mouth is open, the
        model's otherwise) or ``"model"``.
    source_image, source_fit : the source photo and its fit (for ``mouth_fill="source"``).
    source_landmarks : (68, 2) px in the source photo (default: its fit's projected landmarks).
    outline : (68, 2) px, the target's detected landmarks: its mouth opening, and its face outline,
        which then bounds both where skin is read (inset by
        :data:`~fxlab.transfer.warp.OUTLINE_INSET`) and what changes (the outline moved with the
        mesh, with a ramp of :data:`OUTLINE_RAMP_MM`): a fitted head is not the photo's head.
        Default None: the fit's projected landmarks give the mouth opening and the mesh is
        trusted as the face (synthetic data, true fits).
    work_max_side : longest side (px) of the working grid.
    seed : seed of the grain added to the interior.
    extend_flow : with ``outline``, continue the face's displacement beyond the moved outline
        (default True: the photo around the face moves with its edge, no seam); False: skin
        beyond the outline keeps the photo and the change fades in over
        :data:`OUTLINE_RAMP_MM` inside it.
    backend : rasteriser backend.

    Returns
    -------
    TransferRender

    Raises
    ------
    InvalidInputError
        A photo larger than :data:`MAX_IMAGE_PIXELS`, a fit for another image size, bad options.

    Examples
    --------
    >>> new = transfer_parameters(model, fit_t, fit_s)                  # doctest: +SKIP
    >>> r = render_transfer(model, photo_t, fit_t, new)                 # doctest: +SKIP
    >>> r.image.shape == photo_t.shape                                  # doctest: +SKIP
    True
    """
    t0 = time.perf_counter()
    timings = {}
    img = image if _is_rgb32(image) else as_rgb_float(image)
    H, W = img.shape[:2]
    check_target_size(W, H)
    old = FaceParams.from_fit(target_fit, model)
    new = FaceParams.from_fit(new_params, model)
    cam = old.camera
    if (cam.width, cam.height) != (W, H):
        raise InvalidInputError(f"the target fit's camera is for a {cam.width}x{cam.height} image but the "
                                f"photo is {W}x{H}; fit the photo at this resolution (or use camera.scaled)")
    if mouth_fill not in ("model", "source"):
        raise InvalidInputError(f"mouth_fill must be 'model' or 'source', got {mouth_fill!r}")
    lo, hi = float(ratio_range[0]), float(ratio_range[1])
    if not (0 < lo <= 1 <= hi):
        raise InvalidInputError(f"ratio_range must satisfy 0 < lo <= 1 <= hi, got {ratio_range}")
    if int(work_max_side) < 16:
        raise InvalidInputError(f"work_max_side must be at least 16 px, got {work_max_side}")
    rm = render_mesh(model)
    F, kind_t = rm.triangles, rm.kind
    V_model, n_model = _model_mesh(model, rm, old.alpha, old.beta, _fitted_mesh(old, target_fit))
    Vo, ends_o = _camera_mesh(cam, V_model, rm.used)
    same_shape = np.array_equal(new.beta, old.beta) and np.array_equal(new.alpha, old.alpha)
    regions = (new.meta or {}).get("regions")
    wv = region_support(model, Vo, regions) if (regions and not same_shape) else None
    if same_shape:
        Vn = Vo
    elif wv is not None and not np.all(wv == 1):
        # a per-group transfer changes only around its features: the displacement is limited to
        # the groups' neighbourhood on the face (the mouth group's jaw and cheek blendshapes reach
        # the brows)
        Vn = Vo + wv[:, None] * (cam.to_camera(model.geometry(new.alpha, new.beta)) - Vo)
    elif np.array_equal(new.alpha, old.alpha):  # only the expression changed: one product, not two
        Vn = Vo + model.expression_displacement(np.asarray(new.beta) - np.asarray(old.beta)) @ cam.R.T
    else:
        Vn = cam.to_camera(model.geometry(new.alpha, new.beta))
    gap_old = mouth_opening_mm(model, Vo)  # distances: the camera frame does as well as the model's
    gap_new = gap_old if Vn is Vo else mouth_opening_mm(model, Vn)
    # the light the new lip gap lets into the cavity relative to the old (aperture_light); the
    # photo's own interior read in the new opening takes it, its teeth (lit directly) at most 1
    ap_gap = aperture_light(gap_new) / max(aperture_light(gap_old), 1e-3) if gap_old > 0 else 1.0
    r_raw = min(1.0, ap_gap) if shading else 1.0
    lighting = "fit" if old.sh_coeffs is not None else "frontal"
    L = old.sh_coeffs if old.sh_coeffs is not None else frontal_lighting()

    box = _face_box(cam, [] if Vn is Vo else [np.take(Vn, rm.used, axis=0)], H, W, ends=ends_o)
    if box is None:
        box = (0, min(H, 2), 0, min(W, 2))
    y0, y1, x0, x1 = box
    bh, bw = y1 - y0, x1 - x0
    s = min(1.0, float(work_max_side) / max(bh, bw))
    w, h = max(2, int(round(bw * s))), max(2, int(round(bh * s)))
    camw = _work_camera(cam, box, s, w, h)
    off = np.array([x0, y0], np.float64)

    def to_work(q):
        w = q - off  # ((q - off + 0.5) * s - 0.5, in place)
        w += 0.5
        w *= s
        w -= 0.5
        return w

    def to_full(q):
        return (q + 0.5) / s - 0.5 + off

    Lt = np.asarray(outline, np.float64) if outline is not None else \
        cam.project(model.landmark_geometry(old.alpha, old.beta))
    if Lt.shape != (68, 2) or not np.all(np.isfinite(Lt)):
        raise InvalidInputError(f"outline must be 68 finite landmarks (x, y), got shape {Lt.shape}")
    Lw = to_work(Lt)
    tf = _target_fields(model, img, box, s, (h, w), camw, Vo, F, kind_t, Lw, outline is not None, backend)
    r_old = tf["r_old"]
    r_new = r_old if Vn is Vo else rasterize(Vn, F, camera=camw, backend=backend)
    timings["rasterise"] = (time.perf_counter() - t0) * 1e3

    # --- warp: where each pixel comes from ---------------------------------------------------
    t1 = time.perf_counter()
    wp = backward_warp(r_new, r_old, Vo, F, cam, to_work)
    rows, cols, tri = wp["rows"], wp["cols"], wp["tri"]
    kind_px = kind_t[tri]
    if Vn is not Vo:  # (an unchanged mesh keeps the photo, slivers included)
        wp, kind_px = resolve_slivers(wp, kind_px, (h, w))
        tri = wp["tri"]
    T_work, valid = tf["T_work"], tf["valid"]
    # the photo's mouth opening (where it shows its interior); a closed mouth's is the line where
    # the lips meet, part of their look, which skin may read
    old_mouth_w = tf["old_mouth"]
    qw = wp["q_work"]
    # flat indices of the pixels and of their nearest source pixels on the grid (np.take/put on
    # them: the same reads and writes as [rows, cols], without the 2-d fancy-index overhead;
    # per column: clip against a scalar, not a broadcast pair)
    qx, qy = (np.clip(np.rint(np.nan_to_num(qw[:, c], nan=-1)).astype(np.int64), 0, n - 1) for c, n in ((0, w), (1, h)))
    flat = rows.astype(np.int64) * w + cols
    qflat = qy * w + qx
    in_old_mouth = np.take(old_mouth_w, qflat) & wp["inside"]
    # the eyeball does not move with the expression, and the photo shows it where it shows it,
    # whatever the fitted lids say (their margin is not the photo's): skin whose source the photo
    # shows as eyeball is the eyeball behind the lid, at the pixel itself (a lid that moves
    # uncovers or covers the eyeball in place; it never drags the eyeball's strip with it)
    old_eye_w = tf["old_eye"]
    eye_px = kind_px == EYE
    if Vn is not Vo:
        behind = (kind_px == SKIN) & np.take(old_eye_w, qflat) & wp["inside"]
        if behind.any():
            wp = dict(wp, q=wp["q"].copy(), q_work=wp["q_work"].copy())
            wp["q_work"][behind, 0], wp["q_work"][behind, 1] = cols[behind], rows[behind]
            wp["q"][behind] = to_full(wp["q_work"][behind])
            qflat = np.where(behind, flat, qflat)
            eye_px = eye_px | behind
    else:
        behind = None
    # does the source photo give the mouth interior? (its mouth is open)
    src_lmk = None
    if mouth_fill == "source" and source_image is not None and source_fit is not None:
        sp = FaceParams.from_fit(source_fit, model)
        src_lmk = np.asarray(source_landmarks, np.float64) if source_landmarks is not None else \
            sp.camera.project(model.landmark_geometry(sp.alpha, sp.beta))
    carry_source = src_lmk is not None and itr.mouth_is_open(src_lmk)
    # interior: a mouth point the photo does not show in its own mouth opening, an eyeball point
    # the photo does not show (in its eye opening or where its fit shows the eye); everything
    # else reads the photo
    interior = np.where(kind_px == MOUTH, ~(wp["seen"] & in_old_mouth), eye_px & ~np.take(old_eye_w, qflat))
    # the photo's own mouth interior, read in the new opening; its shadow; its teeth ((K, 3) sRGB)
    shown, shadow, shown_teeth = None, None, None
    if Vn is not Vo and (interior & (kind_px == MOUTH)).any():
        shown = (kind_px == MOUTH) & ~interior
        # a piece of the photo's opening read inside the new interior, touching none of the lips
        # around it, is the old gap's sliver carried by the fit's interior (a dark squiggle in the
        # new cavity): the photo does not show that point; the new interior does
        island = shown & _enclosed(shown, kind_px != MOUTH, flat, (h, w))
        interior = interior | island
        shown = shown & ~island
        # the cavity's shadow -- the photo's interior darker than its lips' mean (Rec. 709 luma) --
        # is lit through the lip gap; the teeth in front (not the lips' colour and brighter than
        # them, warp.beyond_lip_colour) are lit directly and calibrate a carried interior
        lipfit = tf["lip_fit"]
        if lipfit is not None and shown.any():
            sh_i = shown.nonzero()[0]
            c_shown = np.take(T_work.reshape(-1, 3), qflat[sh_i], axis=0)
            shadow = np.zeros_like(shown)
            shadow[sh_i] = c_shown @ LUMA.astype(np.float32) <= float(lipfit[0] @ LUMA)
            tee = np.zeros((h, w), np.uint8)
            tee.reshape(-1)[flat[sh_i]] = beyond_lip_colour(c_shown, lipfit)
            tee = np.take(itr.unmixed(tee), flat[sh_i])
            shown_teeth = c_shown[tee]
    raw = ((kind_px == MOUTH) | eye_px) & ~interior  # the photo's own interior, read unfilled
    a_bin = np.zeros((h, w), np.uint8)
    a_bin.reshape(-1)[flat] = interior
    a_bin = _median3(a_bin).astype(np.float32)
    px_per_mm = camw.focal_px / max(float(np.median(Vn[rm.used, 2])), 1e-6)
    # the lip edge as the target's camera sees it: the lip's rounded edge (LIP_EDGE_MM, face units)
    # spread by the target's blur beyond a native photo's (an upscaled photo: several working px);
    # the carried source tells that blur (itr.target_excess_blur), so it is measured first
    prepared, excess = None, 0.0
    if carry_source and (interior & (kind_px == MOUTH)).any():
        src = source_image if _is_rgb32(source_image) else as_rgb_float(source_image)
        Ln = cam.project(model.landmark_geometry(new.alpha, new.beta))
        if "detail_ratio" not in tf:  # the target's alone: kept with its fields
            tf["detail_ratio"] = itr.detail_ratio(T_work @ LUMA.astype(np.float32), valid)
        prepared = itr.prepare_source(src, src_lmk, Ln, target_detail_ratio=tf["detail_ratio"], scale=s)
        # (the target's skin around its mouth, as the source's: a crop bounds the cost)
        m_lo, m_hi = Lw[48:60].min(0), Lw[48:60].max(0)
        m_pad = 0.6 * float((m_hi - m_lo).max())
        cy0, cx0 = int(max(0, m_lo[1] - m_pad)), int(max(0, m_lo[0] - m_pad))
        cy1, cx1 = int(min(h, m_hi[1] + m_pad + 1)), int(min(w, m_hi[0] + m_pad + 1))
        m_skin = valid[cy0:cy1, cx0:cx1] & ~fill_polygon(Lw[48:60] - [cx0, cy0], (cy1 - cy0, cx1 - cx0))
        excess = itr.target_excess_blur(prepared["source_blur_px"], prepared["blur_px"],
                                        T_work[cy0:cy1, cx0:cx1] @ LUMA.astype(np.float32), m_skin,
                                        prepared["detail_ratio"])
    sig = math.hypot(max(0.5, LIP_EDGE_MM * px_per_mm), excess)
    a_img = np.clip(cv2.GaussianBlur(a_bin, (0, 0), sig), 0, 1) if a_bin.any() else a_bin
    cov = r_new.mask
    a_img[~cov] = 0.0
    a_px = np.take(a_img, flat)

    # --- shading: the change of lighting ----------------------------------------------------
    n_old = n_model @ cam.R.T  # normals turn with the mesh
    n_new = n_old if Vn is Vo else vertex_normals(Vn, F)
    sh_new = None  # shade(n_new, L): the ratio, the model's colours and the interior's light use it
    if shading and Vn is not Vo:
        sh_new = shade(n_new, L)
        r_v = shading_ratio(n_old, n_new, L, apply=rm.vertex_kind == SKIN, ratio_range=(lo, hi), shaded_new=sh_new)
    else:
        r_v = np.ones(model.n_vertices)
    b32 = wp["bary"].astype(np.float32)  # per-pixel mixes of vertex values in float32 (images)
    F_px = np.take(F, tri, axis=0)  # (np.take: fancy indexing's gather, faster)
    r_px = np.einsum("mk,mk->m", b32, np.take(r_v.astype(np.float32), F_px))
    if behind is not None:
        r_px[behind] = 1.0  # the eyeball behind the lid: its light does not change
    if shading and Vn is not Vo:
        # the photo's own interior, read where it still shows, gets the light of the new opening
        r_px[raw & (kind_px == MOUTH)] = r_raw
        if shadow is not None:
            # the cavity's shadow takes the new opening's light, brighter too (aperture_light)
            r_px[shadow & raw] = min(LIGHT_RATIO_RANGE[1], ap_gap)
    timings["warp_shade"] = (time.perf_counter() - t1) * 1e3

    # --- interior: what the photo never showed --------------------------------------------
    t2 = time.perf_counter()
    skin_seen = wp["seen"] & (kind_px == SKIN) & ~eye_px & np.take(valid, qflat)
    gray, skin_lin = tf["gray"], tf["skin_lin"]
    info = {}
    need = a_px > 0
    I_px = np.zeros((len(rows), 3), np.float32)
    interior_source = None
    mouth_from_source = None  # (M,) bool, the pixels whose interior the source photo gave
    if need.any():
        # the model's colours (fallback and eyes): albedo x target light x occlusion, gain on the skin
        occ = _occlusion(model, rm)
        if sh_new is None:
            sh_new = shade(n_new, L)
        col_v = _albedo(model, old) * np.maximum(sh_new, 0) * occ[:, None]
        # the light the lip gap lets in, relative to the wide open mouth MOUTH_OCCLUSION is for
        mouth_v = rm.vertex_kind == MOUTH
        col_v[mouth_v] *= min(1.0, aperture_light(gap_new) / aperture_light(itr.WIDE_OPEN_MM))
        model_px = np.einsum("mk,mkc->mc", b32, np.take(col_v.astype(np.float32), F_px, axis=0))
        photo_skin = srgb_to_linear(np.take(T_work.reshape(-1, 3), qflat[skin_seen], axis=0))
        gain = itr.model_colour_gain(model_px[skin_seen], photo_skin)
        I_px[need] = model_px[need] * gain.astype(np.float32)
        info["model_gain"] = gain
        mouth_need = need & (kind_px == MOUTH)
        # the interior the photo still shows calibrates the model's: a gain per channel fitted on
        # the same surface points where the photo shows them (same person, same light; the
        # model's teeth are brighter and whiter than this photo's)
        if mouth_need.any() and raw.sum() >= itr.CALIBRATION_PIXELS:
            ap = min(1.0, aperture_light(gap_old) / aperture_light(itr.WIDE_OPEN_MM)) / \
                min(1.0, aperture_light(gap_new) / aperture_light(itr.WIDE_OPEN_MM))
            photo_raw = srgb_to_linear(np.take(T_work.reshape(-1, 3), qflat[raw], axis=0))
            g = itr.model_colour_gain(model_px[raw] * np.float32(ap), photo_raw, min_pixels=itr.CALIBRATION_PIXELS)
            I_px[mouth_need] = model_px[mouth_need] * g.astype(np.float32)
            info["model_interior_gain"] = g
        interior_source = "model" if mouth_need.any() else None
        if mouth_need.any() and carry_source and prepared is not None:
            # the interior's feathered edge over the lips around it (within the feather's reach of
            # the mouth's interior) shows the carried interior too, not the model's lips
            mi = mouth_need.nonzero()[0]
            reach = _blur_reach(sig)
            mouth_need = need & ~eye_px & (rows >= rows[mi].min() - reach) & (rows <= rows[mi].max() + reach) & \
                (cols >= cols[mi].min() - reach) & (cols <= cols[mi].max() + reach)
            pts = to_full(np.column_stack([cols[mouth_need], rows[mouth_need]]).astype(np.float64))
            # the target's own teeth, where they still show (lit directly: r_raw), calibrate the
            # carried interior: the source's teeth to the target's, in the target's exposure and
            # white balance (a gain per channel, as for the model's); it replaces the light ratio
            # and the aperture's, which it holds
            g = None if shown_teeth is None else \
                itr.shown_interior_gain(prepared["teeth_linear"], srgb_to_linear(shown_teeth) * np.float32(r_raw))
            if g is not None:
                lr = np.broadcast_to(g.astype(np.float32), (len(pts), 3))
            else:
                lr = None
                Vs_model, ns_model = _model_mesh(model, rm, sp.alpha, sp.beta, _fitted_mesh(sp, source_fit))
                if old.sh_coeffs is not None and sp.sh_coeffs is not None:
                    # the interior takes the target's light: the two fits' shadings of the same vertices,
                    # one gain (their median over the interior: the carried pixels keep the source's own
                    # shading detail, so a per-pixel ratio would only add the mesh's noise)
                    lr_v = light_ratio(n_new, L, ns_model @ sp.camera.R.T, sp.sh_coeffs, shaded_target=sh_new)
                    lr_c = np.median(np.einsum("mk,mk->m", wp["bary"][mouth_need], lr_v[F[tri[mouth_need]]]))
                    lr = np.full((len(pts), 3), lr_c, np.float32)
            vals, inf = itr.source_interior(src, src_lmk, Ln, pts, target_skin_lin=skin_lin,
                                            target_light=old.sh_coeffs, source_light=sp.sh_coeffs,
                                            target_detail_ratio=tf["detail_ratio"], scale=s, light_ratio=lr,
                                            prepared=prepared)
            inf["excess_blur_px"] = excess
            if g is None:
                # the lip gap's light, the source's opening to the new one
                gap_src = mouth_opening_mm(model, Vs_model)
                vals = vals * np.float32(min(1.0, aperture_light(gap_new) / max(aperture_light(gap_src), 1e-3)))
            else:
                inf["shown_gain"] = g
            I_px[mouth_need] = vals
            mouth_from_source = mouth_need
            info.update(source=inf)
            interior_source = "source"
        eye_need = need & eye_px
        if eye_need.any():
            # the eyeball under a lid that opens: the photo's visible eyeball continued (the
            # iris and sclera beside it, in their light and shadow); the model's eyeball where
            # the photo shows too little of it (a closed eye)
            if "eye_fill" not in tf:  # the target's alone: kept with its fields
                tf["eye_fill"] = _eyeball_continuation(T_work, old_eye_w)
            if tf["eye_fill"] is not None:
                I_px[eye_need] = srgb_to_linear(np.take(tf["eye_fill"].reshape(-1, 3), qflat[eye_need], axis=0))
        if gray:
            tint = skin_lin / max(float(skin_lin @ LUMA), 1e-6)
            I_px[need] = itr.colour_mode(I_px[need], tint)
    timings["interior"] = (time.perf_counter() - t2) * 1e3

    # --- what changes -----------------------------------------------------------------------
    t3 = time.perf_counter()
    # motion of the surface point in the photo (full-resolution px): the new mesh's point seen at
    # a pixel projects to the pixel's centre (perspective-correct barycentrics), the old to q
    flow = np.hypot(wp["q"][:, 0] - ((cols + 0.5) / s - 0.5 + off[0]),  # (to_full, per axis)
                    wp["q"][:, 1] - ((rows + 0.5) / s - 0.5 + off[1]))
    raw = raw | (flow <= RAW_READ_PX)
    change_px = (flow > CHANGE_EPS_PX) | (np.abs(r_px - 1) > CHANGE_EPS_RATIO) | (a_px > 0)
    # skin outside the *moved* face outline (the landmarks displaced with the mesh) keeps the
    # photo: the fitted head is not the photo's head, and only the face is known to move
    ids = model.landmark_ids
    ext = None
    mesh_px = None  # (M,) bool, the covered pixels whose change the mesh decides (with an outline)
    if ids is not None and outline is not None:
        moved = camw.project_camera(Vn[ids]) - camw.project_camera(Vo[ids])
        inside_new = fill_polygon(face_outline(Lw + moved), (h, w))
        mesh_px = (kind_px != SKIN) | np.take(inside_new, flat)
        change_px &= mesh_px
        if extend_flow:
            # skin whose source lies beyond the photo's face outline is not the photo's face (the
            # fitted head is larger there): it shows what the photo shows there, moved with the face
            face_q = np.take(tf["face"], qflat) & wp["inside"]
            mesh_px &= (kind_px != SKIN) | face_q
            change_px &= mesh_px
            # beyond the moved outline the photo (neck, hair, background, the chin's shadow) moves
            # with the face's edge: the displacement continued smoothly from the face to 0 at the
            # box's edge, so the change ends where it is already small (no cut, no ramp)
            ext = _extended_flow(rows[mesh_px], cols[mesh_px], wp["q_work"][mesh_px], r_px[mesh_px], (h, w))
            ramp = np.ones((h, w), np.float32)
        else:
            # the change fades in over OUTLINE_RAMP_MM inside the moved outline: no step at its edge
            d_in = cv2.distanceTransform(inside_new.astype(np.uint8), cv2.DIST_L2, 3)
            x = np.clip(d_in / max(1.0, OUTLINE_RAMP_MM * px_per_mm), 0.0, 1.0)
            ramp = x * x * (3 - 2 * x)
    else:
        ramp = np.ones((h, w), np.float32)
    C = np.zeros((h, w), bool)
    C.reshape(-1)[flat] = change_px
    cw = np.zeros((h, w), np.float32)
    cw.reshape(-1)[flat] = np.where(kind_px == SKIN, np.take(ramp, flat), 1.0) * change_px
    if ext is not None:
        u, r_ext, known = ext
        # changed where the continued displacement moves the photo by more than CHANGE_EPS_PX
        eu = ~known & (np.hypot(u[..., 0], u[..., 1]) / s > CHANGE_EPS_PX)
        C |= eu
        cw[eu] = 1.0
    if outline is not None and C.any():
        # on a photo the change also fades in from the edge of the changed region where the mesh
        # ends (a moved silhouette is known only to the fit's accuracy): no edge where the change
        # ends. A hole that the mesh itself keeps unchanged (the eyeball behind the lids, a part
        # that does not move) is no such edge: a lid moves right up to the eyeball it slides over
        decided = C
        if mesh_px is not None:
            decided = C.copy()
            decided.reshape(-1)[flat[mesh_px]] = True
        d_c = cv2.distanceTransform(np.pad(decided, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
        x = np.clip(d_c / max(1.0, OUTLINE_RAMP_MM * px_per_mm), 0.0, 1.0)
        cw *= x * x * (3 - 2 * x)
    qimg = np.full((h, w, 2), np.nan, np.float32)
    qimg.reshape(-1, 2)[flat] = wp["q"]
    rimg = np.ones((h, w), np.float32)
    rimg.reshape(-1)[flat] = r_px
    Iimg = np.zeros((h, w, 3), np.float32)
    Iimg.reshape(-1, 3)[flat] = I_px
    rawimg = np.zeros((h, w), bool)
    rawimg.reshape(-1)[flat] = raw
    if ext is not None:
        # the extended region reads the photo itself (no interior), with the continued light change
        # (through the flat indices, in the order of boolean indexing: np.take / put, faster)
        e = np.flatnonzero(eu)
        eu_r, eu_c = np.divmod(e, w)
        ux, uy = np.take(u[..., 0], e), np.take(u[..., 1], e)
        qimg.reshape(-1, 2)[e] = to_full(np.stack([eu_c.astype(np.float32) + ux, eu_r.astype(np.float32) + uy],
                                                  -1)).astype(np.float32)
        np.put(rimg, e, np.take(r_ext, e))
        Iimg.reshape(-1, 3)[e] = 0.0
        np.put(rawimg, e, True)
        np.put(a_img, e, 0.0)

    # --- assemble at full resolution, in slabs of rows (memory bounded by the slab) ----------
    Tfill = tf["Tfill"]
    grain = None
    if (a_img > 0).any():
        # grain: grey noise up to the target's level on the interior, less the interior's own
        # (the source photo's carried pixels have theirs; the model's and the eyeball's
        # continuation are smooth)
        sig_t = _target_noise(img[y0:y1, x0:x1], C, a_img, s)
        grain = np.full((h, w), sig_t, np.float32)
        add = sig_t
        if interior_source == "source":
            sig_i = info.get("source", {}).get("noise", 0.0)
            add = math.sqrt(max(0.0, sig_t ** 2 - sig_i ** 2))
            grain.reshape(-1)[flat[mouth_from_source]] = add
        info["noise_target"], info["noise_added"] = sig_t, add
    out, mask = _assemble(img, box, s, qimg, cw, a_img, rimg, Iimg, rawimg, valid, Tfill, grain,
                          np.random.default_rng(seed))
    # where neighbouring pixels come from far-apart places (occlusion boundaries, folds, the
    # change's edge), each pixel shows the surfaces its footprint covers, not a lone slice of one
    keep = ~(cw > 0) | np.isnan(qimg[..., 0])  # these show the photo's own pixel
    at_x = (np.arange(w, dtype=np.float32) + 0.5) / s - 0.5 + x0
    at_y = (np.arange(h, dtype=np.float32) + 0.5) / s - 0.5 + y0
    disc = np.zeros((h, w), bool)
    if not keep.all():
        # two neighbours that both keep their pixel lie 1 / s apart, never a discontinuity: the
        # test runs on the box of the others with a margin of 2
        kr, kc = np.flatnonzero(~keep.all(1)), np.flatnonzero(~keep.all(0))
        i0, i1 = max(0, int(kr[0]) - 2), min(h, int(kr[-1]) + 3)
        j0, j1 = max(0, int(kc[0]) - 2), min(w, int(kc[-1]) + 3)
        kv = keep[i0:i1, j0:j1]
        q_eff = np.empty((i1 - i0, j1 - j0, 2), np.float32)
        q_eff[..., 0] = np.where(kv, at_x[None, j0:j1], qimg[i0:i1, j0:j1, 0])
        q_eff[..., 1] = np.where(kv, at_y[i0:i1, None], qimg[i0:i1, j0:j1, 1])
        disc[i0:i1, j0:j1] = discontinuities(q_eff, 1.0 / s)
    if s < 1:
        # the cells' mask at full resolution by bilinear interpolation and a cell's footprint
        disc = np.clip(cv2.resize(disc.astype(np.float32), (bw, bh), interpolation=cv2.INTER_LINEAR), 0.0, 1.0)
    antialias_discontinuities(out[y0:y1, x0:x1], disc, radius=max(1.0, 1.0 / s))
    mask[y0:y1, x0:x1] |= disc > 0
    info["colour_gain"] = info.get("model_gain", np.ones(3))
    timings["assemble"] = (time.perf_counter() - t3) * 1e3
    timings["total"] = (time.perf_counter() - t0) * 1e3
    seen_img = np.zeros((h, w), bool)
    seen_img.reshape(-1)[flat] = wp["seen"]
    kind_img = np.full((h, w), -1, np.int8)
    kind_img.reshape(-1)[flat] = kind_px
    return TransferRender(image=out, mask=mask, box=box, scale=s, work_kind=kind_img, work_q=qimg,
                          work_ratio=rimg, work_interior=a_img, work_weight=cw, work_seen=seen_img,
                          work_valid=valid, interior_linear=Iimg, vertices_old=Vo, vertices_new=Vn,
                          raster_old=r_old, raster_new=r_new, interior_source=interior_source,
                          grayscale=gray, opening_mm=gap_new,
                          lighting=lighting, info=info, timings_ms=timings)
