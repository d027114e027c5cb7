"""What the target photo never showed: the mouth interior and newly visible eyeball.

An output pixel whose surface point the target photo does not show -- the inside of a mouth that
opens, a strip of eyeball under a lid that opens -- gets its colour ``I(x)`` here:

* **mouth, from the source photo** (default where the source's mouth is open): the source's
  interior is carried across along the lip contours. A thin-plate spline maps the output's lip
  landmarks (the new mesh's 48-67, projected) onto the source's (detected, or its fit's), so the
  inner-lip contour goes onto the inner-lip contour and the cavity, teeth and tongue follow.
  The carried pixels are matched to the target: brightness by the two fits' SH shadings of the
  same surface points (:func:`fxlab.transfer.shading.light_ratio`; without fitted lights, by the
  ratio of the two photos' median skin luminances and the lights' colours, :func:`interior_gain`),
  and, where the target still shows its own interior in the new opening, its teeth calibrate the
  carried ones (:func:`shown_interior_gain`); the carried layer is the source's mouth opening
  alone, its lips replaced by the interior continued;
  sharpness by a Gaussian blur chosen so that the
  source's skin around the mouth has the target's ratio of fine to coarse detail, and grain by
  adding grey noise up to the target's measured noise level (:func:`noise_sigma`).
* **mouth, from the model** (the source's mouth is closed, or ``mouth_fill="model"``): albedo
  times the SH shading of the target's light times an occlusion factor
  (:data:`MOUTH_OCCLUSION`), scaled per channel to the photo by a gain fitted on the interior
  the photo still shows (the same surface points), else on the visible skin.
* **eyeball** (under a lid that opens): the eyeball the target photo shows, continued smoothly
  beyond its eye opening (:func:`fxlab.transfer.formation.render_transfer`); the model's eyeball
  (albedo, light, :data:`EYE_OCCLUSION`, the skin's gain) where the photo shows too little of it.

A grayscale (or near-grayscale) target gets a grayscale interior, tinted like its skin
(:func:`colour_mode`), so the output keeps the target's colour mode.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .shading import LUMA
from .warp import fill_invalid, fill_polygon, inner_lip, photo_mouth_opening, sample_image
from ..core.images import srgb_to_linear

#: Fraction of the unoccluded SH shading the model's mouth interior gets (light the local SH model
#: ignores: the lips and cheeks shadow the cavity). Not measured: set by eye on open-mouth photos;
#: used only when the source shows no interior.
MOUTH_OCCLUSION = {"teeth": 0.7, "gums_and_tongue": 0.4, "mouth_socket": 0.2}
#: Inner-lip gap (mm) of the wide open mouth :data:`MOUTH_OCCLUSION` is for; narrower openings let
#: in less light (:func:`fxlab.transfer.shading.aperture_light`). 20 mm: a wide open jaw.
WIDE_OPEN_MM = 20.0
#: The same for a newly visible eyeball (the lids and lashes shadow it); set by eye.
EYE_OCCLUSION = {"eyeball_left": 0.65, "eyeball_right": 0.65, "eye_socket_left": 0.3,
                 "eye_socket_right": 0.3}
#: A mouth counts as open when its inner-lip polygon's area exceeds this fraction of the squared
#: mouth width (48-54): 0.02 is a gap of ~3 % of the width, about one tooth row's edge.
OPEN_AREA_FRACTION = 0.02
#: Chroma (mean of (max - min) / max over the skin, sRGB) below which a photo is near-grayscale:
#: skin in colour photos has 0.15-0.5, JPEG chroma noise on a gray photo stays under ~0.02.
GRAY_CHROMA = 0.05
#: Candidate blur sigmas (px) when matching the source's sharpness to the target's.
BLUR_STEPS = np.arange(0.0, 3.01, 0.25)

_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def noise_sigma(gray, mask=None):
    """Standard deviation of a photo's pixel noise (Immerkaer 1996), in the image's units.

    ``sigma = sqrt(pi / 2) / 6 * mean |I * N|`` with ``N`` the 3x3 difference of two Laplacians,
    which cancels smooth image structure (and most texture) and keeps white noise.

    Parameters
    ----------
    gray : (H, W) float; mask : (H, W) bool (where to measure) or None.

    Returns
    -------
    float (>= 0); 0 for fewer than 16 pixels.
    """
    r = np.abs(cv2.filter2D(np.asarray(gray, np.float32), -1, _IMMERKAER, borderType=cv2.BORDER_REFLECT))
    if mask is not None:
        m = cv2.erode(np.asarray(mask, np.uint8), np.ones((3, 3), np.uint8)) > 0
        r = r[m]
    if r.size < 16:
        return 0.0
    return float(math.sqrt(math.pi / 2.0) / 6.0 * r.mean())


def detail_ratio(gray, mask=None):
    """Fine-to-coarse detail ratio ``var(I - G_1 I) / var(I - G_2 I)`` (G_s: Gaussian, sigma s px).

    Falls with blur and hardly depends on the texture's contrast: a measure of sharpness for
    comparing the same material (skin) in two photos.
    """
    g = np.asarray(gray, np.float32)
    d1 = g - cv2.GaussianBlur(g, (0, 0), 1.0)
    d2 = g - cv2.GaussianBlur(g, (0, 0), 2.0)
    if mask is not None:
        m = np.asarray(mask, bool)
        d1, d2 = d1[m], d2[m]
    if d1.size < 16:
        return float("nan")
    return float(np.var(d1) / max(float(np.var(d2)), 1e-12))


def match_blur(gray, mask, target_ratio):
    """Blur sigma (px, from :data:`BLUR_STEPS`) giving ``gray`` the ``target_ratio`` of detail."""
    if not np.isfinite(target_ratio):
        return 0.0
    best, best_err = 0.0, float("inf")
    for s in BLUR_STEPS:
        g = gray if s == 0 else cv2.GaussianBlur(gray, (0, 0), float(s))
        r = detail_ratio(g, mask)
        if not np.isfinite(r):
            return 0.0
        err = abs(math.log(max(r, 1e-9) / max(target_ratio, 1e-9)))
        if err < best_err:
            best, best_err = float(s), err
        if r < target_ratio:  # the ratio falls with blur: further steps only move away
            break
    return best


def is_grayscale(image, mask=None):
    """Is a photo (sRGB, (H, W, 3)) grayscale or nearly so over ``mask``? (see :data:`GRAY_CHROMA`)."""
    a = np.asarray(image, np.float32)
    if mask is not None:
        a = a[np.asarray(mask, bool)]
    a = a.reshape(-1, 3)
    if len(a) == 0:
        return False
    r, g, b = a[:, 0], a[:, 1], a[:, 2]  # (per channel: faster than .max(1) / .min(1), the same values)
    mx = np.maximum(np.maximum(r, g), b)
    c = (mx - np.minimum(np.minimum(r, g), b)) / np.maximum(mx, 1e-3)
    return bool(float(np.mean(c)) < GRAY_CHROMA)


def colour_mode(colours_lin, tint):
    """Grey colours with the photo's tint: ``Y(c) * tint`` (linear RGB, (M, 3))."""
    y = np.asarray(colours_lin, np.float32) @ LUMA.astype(np.float32)
    return y[:, None] * np.asarray(tint, np.float32)[None, :]


def mouth_is_open(landmarks):
    """Does a 68-point face show its mouth interior? (:data:`OPEN_AREA_FRACTION`)."""
    L = np.asarray(landmarks, np.float64)
    p = L[60:68]
    area = 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], 1)) - np.dot(p[:, 1], np.roll(p[:, 0], 1)))
    width = np.linalg.norm(L[54] - L[48])
    return bool(area > OPEN_AREA_FRACTION * width * width)


def lip_map(points_from, points_to):
    """Thin-plate spline mapping the lip landmarks 48-67 of one face onto another's.

    Parameters
    ----------
    points_from, points_to : (68, 2) px.

    Returns
    -------
    callable ``(M, 2) px -> (M, 2) px`` (exact on the 20 lip points, affine far away).
    """
    a = np.asarray(points_from, np.float64)[48:68]
    b = np.asarray(points_to, np.float64)[48:68]
    # f(x) = sum_i w_i U(|x - a_i|) + c_0 + c_1 x + c_2 y, U(r) = r^2 log r, with the side
    # conditions P^T w = 0; in NumPy (20 points: scipy.interpolate's import costs more than the
    # solve). Centred and scaled for conditioning: the same spline (U(r / s) differs from U(r) / s^2 by
    # r^2 log(s) / s^2, whose sum over the w_i is a constant under the side conditions).
    mu, sc = a.mean(0), max(float(np.ptp(a, axis=0).max()), 1e-9)
    an = (a - mu) / sc

    def kernel(p, q):
        dx, dy = p[:, 0, None] - q[None, :, 0], p[:, 1, None] - q[None, :, 1]  # (per axis: no (M, n, 2) temporary)
        r2 = dx * dx
        r2 += dy * dy
        return 0.5 * r2 * np.log(np.where(r2 > 0, r2, 1.0))  # r^2 log r = r^2 log(r^2) / 2

    P = np.column_stack([np.ones(len(an)), an])
    n = len(an)
    A = np.zeros((n + 3, n + 3))
    A[:n, :n], A[:n, n:], A[n:, :n] = kernel(an, an), P, P.T
    coef = np.linalg.solve(A, np.vstack([b, np.zeros((3, b.shape[1]))]))

    def tps(x):
        xn = (np.asarray(x, np.float64).reshape(-1, 2) - mu) / sc
        return kernel(xn, an) @ coef[:n] + np.column_stack([np.ones(len(xn)), xn]) @ coef[n:]

    return tps


def skin_colour(image, landmarks, shape=None):
    """Median linear RGB (3,) of a photo's cheeks: between the jaw and the eyes, nose and mouth."""
    L = np.asarray(landmarks, np.float64)
    img = np.asarray(image, np.float32)
    polys = [np.array([L[1], L[2], L[3], L[48], L[31], L[39], L[40], L[41], L[36]]),
             np.array([L[15], L[14], L[13], L[54], L[35], L[42], L[47], L[46], L[45]])]
    m = np.zeros(img.shape[:2], np.uint8)
    cv2.fillPoly(m, [np.round(p).astype(np.int32) for p in polys], 1)
    px = img[m > 0]
    if len(px) < 10:
        px = img.reshape(-1, 3)
    return np.median(srgb_to_linear(px), axis=0)


#: Fewest pixels of the photo's own visible interior that calibrate the model interior's colour (a
#: gain per channel): the mean of 20 pixels with JPEG noise 0.02 is known to 0.005, far below the
#: teeth-to-teeth differences it corrects.
CALIBRATION_PIXELS = 20


#: Bounds of any colour gain taking one photo's (or the model's) colours to a target photo's: beyond
#: a factor 5 either way the albedo model or the material compared, not the light, is off (a factor
#: 5 is more than any camera exposure difference in the development photos).
GAIN_RANGE = (0.2, 5.0)


def model_colour_gain(model_lin, photo_lin, *, min_pixels=50):
    """Per-channel least-squares gain (3,) taking model colours (M, 3) to photo colours (M, 3).

    Clamped to :data:`GAIN_RANGE`. Fewer than ``min_pixels`` pairs: no gain (ones).
    """
    m, p = np.asarray(model_lin, np.float64), np.asarray(photo_lin, np.float64)
    if len(m) < min_pixels:
        return np.ones(3)
    return np.clip((m * p).sum(0) / np.maximum((m * m).sum(0), 1e-12), *GAIN_RANGE)


def unmixed(mask):
    """(H, W) bool, the pixels of ``mask`` whose 3x3 neighbourhood is all ``mask``: away from its
    edge, where a pixel's footprint (the lens and demosaicing spread it over about a pixel,
    :data:`NATIVE_BLUR_PX`) mixes in its neighbours' colour -- the lips', the gap's shadow."""
    return cv2.erode(np.asarray(mask, np.uint8), np.ones((3, 3), np.uint8), borderValue=0) > 0


def shown_interior_gain(source_teeth_lin, target_teeth_lin, *, min_pixels=CALIBRATION_PIXELS):
    """Per-channel gain (3,) taking the source photo's teeth to the target photo's own teeth.

    Where the target photo showed its own teeth and the source's interior now replaces them, the
    target's pixels say how its teeth look in its light: the ratio of the two sets' mean colours
    calibrates the carried interior's brightness and colour -- the target's exposure, white
    balance and teeth -- as the photo's visible interior calibrates the model's
    (:func:`model_colour_gain`). Teeth against teeth only (each photo's pixels in its mouth
    opening not the lips' colour and brighter than them, :func:`~fxlab.transfer.warp.beyond_lip_colour`):
    the rest of an interior -- cavity, tongue, the gap's shadow, a closed mouth's lip line --
    differs between two mouths in amount, not only in colour. Statistics of each, not pairs of
    pixels: the two are registered differently (lip contours vs the mesh). Clamped to
    :data:`GAIN_RANGE`.

    Parameters
    ----------
    source_teeth_lin : (M, 3) linear RGB, the source photo's teeth as carried (un-gained).
    target_teeth_lin : (K, 3) linear RGB, the target photo's teeth in the new opening's light.
    min_pixels : fewest teeth pixels on each side (:data:`CALIBRATION_PIXELS`).

    Returns
    -------
    (3,) float64 gain, or None (no calibration) where either side shows fewer than ``min_pixels``.
    """
    c = np.asarray(source_teeth_lin, np.float64).reshape(-1, 3)
    p = np.asarray(target_teeth_lin, np.float64).reshape(-1, 3)
    if len(p) < min_pixels or len(c) < min_pixels:
        return None
    return np.clip(p.mean(0) / np.maximum(c.mean(0), 1e-6), *GAIN_RANGE)


def interior_gain(target_skin_lin, source_skin_lin, target_light=None, source_light=None):
    """Per-channel gain (3,) taking the source's interior to the target's light.

    Brightness: the ratio of the two photos' skin luminances. Colour: the ratio of the two fitted
    lights' colours (their SH DC terms, normalised to unit luminance) when both are known, else
    none -- the skin's colour ratio would carry the two people's skin tones onto the teeth and
    tongue. Clamped to :data:`GAIN_RANGE`.

    Parameters
    ----------
    target_skin_lin, source_skin_lin : (3,) linear RGB (:func:`skin_colour`).
    target_light, source_light : (9, 3) SH coefficients, or None.
    """
    yt = float(np.asarray(target_skin_lin) @ LUMA)
    ys = float(np.asarray(source_skin_lin) @ LUMA)
    g = np.full(3, yt / max(ys, 1e-4))
    if target_light is not None and source_light is not None:
        ct, cs = np.asarray(target_light)[0], np.asarray(source_light)[0]
        if (ct > 0).all() and (cs > 0).all():
            g *= (ct / float(ct @ LUMA)) / (cs / float(cs @ LUMA))
    return np.clip(g, *GAIN_RANGE)


#: Blur (Gaussian sigma, px) of a photo at its native resolution: the pixel's aperture (a box,
#: sigma 1/sqrt(12) = 0.29 px) with demosaicing and the lens spread a point over about a pixel.
#: A patch magnified by ``f > 1`` has ``f`` times this (in the magnified px): the resampling cannot
#: add the detail its pixels never held.
NATIVE_BLUR_PX = 0.5


def target_excess_blur(source_blur_px, added_blur_px, target_gray, target_mask, source_ratio):
    """The target's blur beyond a native photo's, ``sqrt(b_t^2 - NATIVE_BLUR_PX^2)`` (working px).

    The target's blur ``b_t`` is known relative to the carried source's ``b_s`` (its
    :data:`NATIVE_BLUR_PX` times its magnification): ``b_t^2 = b_s^2 + b^2`` where the source
    needed the blur ``b`` to match the target's detail (:func:`match_blur`); where it needed none,
    the target is the sharper one and ``b_t^2 = b_s^2 - b'^2`` with ``b'`` the blur the target
    needs to match the source's detail ``source_ratio``. An upscaled (blurry) photo has a large
    excess: its lip edges are that much softer than :data:`~fxlab.transfer.formation.LIP_EDGE_MM`.

    Parameters
    ----------
    source_blur_px, added_blur_px : float, ``b_s`` and ``b`` (working px).
    target_gray : (h, w) float32 luma near the target's mouth; target_mask : (h, w) bool, its skin.
    source_ratio : the carried source's :func:`detail_ratio` at the working scale.

    Returns
    -------
    float >= 0, working px.
    """
    if added_blur_px > 0:
        b2 = source_blur_px ** 2 + added_blur_px ** 2
    else:
        b2 = source_blur_px ** 2 - match_blur(target_gray, target_mask, source_ratio) ** 2
    return float(math.sqrt(max(0.0, b2 - NATIVE_BLUR_PX ** 2)))


def prepare_source(source_image, source_landmarks, target_landmarks_new, *, target_detail_ratio, scale):
    """The source photo's mouth patch at the working scale, blurred to the target's sharpness.

    Parameters
    ----------
    source_image : (Hs, Ws, 3) sRGB float32; source_landmarks : (68, 2) px in the source.
    target_landmarks_new : (68, 2) px, the output face's landmarks (target photo px).
    target_detail_ratio : the target skin's :func:`detail_ratio` at the working resolution.
    scale : working px per target px (<= 1).

    Returns
    -------
    dict: ``patch`` (ph, pw, 3) sRGB float32 at the working scale, ``landmarks`` (68, 2) in it,
    ``blur_px`` (the blur added, working px), ``source_blur_px`` (the patch's own blur before it,
    :data:`NATIVE_BLUR_PX` times its magnification), ``detail_ratio`` (of its skin before the blur),
    ``noise`` (its noise after it), ``opening`` (ph, pw) bool (its mouth opening,
    :func:`~fxlab.transfer.warp.photo_mouth_opening`) and ``teeth_linear`` (K, 3) linear RGB (the
    opening's pixels brighter than its lips, :func:`shown_interior_gain`).
    """
    Ls = np.asarray(source_landmarks, np.float64)
    Lt = np.asarray(target_landmarks_new, np.float64)
    # source px per working px, from the mouth widths
    k = np.linalg.norm(Ls[54] - Ls[48]) / max(np.linalg.norm(Lt[54] - Lt[48]) * scale, 1e-6)
    Hs, Ws = source_image.shape[:2]
    lo, hi = Ls[48:68].min(0), Ls[48:68].max(0)
    pad = 0.6 * (hi - lo).max()
    x0, y0 = int(max(0, math.floor(lo[0] - pad))), int(max(0, math.floor(lo[1] - pad)))
    x1, y1 = int(min(Ws, math.ceil(hi[0] + pad) + 1)), int(min(Hs, math.ceil(hi[1] + pad) + 1))
    patch = np.asarray(source_image[y0:y1, x0:x1], np.float32)
    # the result is a function of the patch, the landmarks, k and the target's ratio: kept for the
    # last of these (a re-render of one pair with other options), found by comparing the patch
    key = (x0, y0, x1, y1, Ls.tobytes(), float(k), float(target_detail_ratio))
    if _PREPARED and _PREPARED[0][0] == key and np.array_equal(_PREPARED[0][1], patch):
        return dict(_PREPARED[0][2])
    f = 1.0 / k  # resample the patch to the working scale (area filter: no aliasing)
    pw, ph = max(2, int(round(patch.shape[1] * f))), max(2, int(round(patch.shape[0] * f)))
    small = cv2.resize(patch, (pw, ph), interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
    fx, fy = pw / patch.shape[1], ph / patch.shape[0]
    Lp = np.column_stack([(Ls[:, 0] - x0 + 0.5) * fx - 0.5, (Ls[:, 1] - y0 + 0.5) * fy - 0.5])
    # sharpness: the source's skin around the mouth (outside the outer lip) vs the target's skin
    ring = np.zeros((ph, pw), np.uint8)
    cv2.fillPoly(ring, [np.round(Lp[48:60] + 0.6 * (Lp[48:60] - Lp[48:60].mean(0))).astype(np.int32)], 1)
    cv2.fillPoly(ring, [np.round(Lp[48:60]).astype(np.int32)], 0)
    gray = small @ LUMA.astype(np.float32)
    ratio = detail_ratio(gray, ring > 0)
    blur = match_blur(gray, ring > 0, target_detail_ratio)
    if blur > 0:
        small = cv2.GaussianBlur(small, (0, 0), blur)
    noise = noise_sigma(small @ LUMA.astype(np.float32), ring > 0)
    opening, teeth = photo_mouth_opening(small, Lp, fill_polygon(inner_lip(Lp), (ph, pw)), teeth=True)
    out = {"patch": small, "landmarks": Lp, "blur_px": blur, "source_blur_px": NATIVE_BLUR_PX * max(1.0, f),
           "detail_ratio": ratio, "noise": noise, "opening": opening, "teeth_linear": srgb_to_linear(small[unmixed(teeth)])}
    for a in out.values():
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    _PREPARED[:] = [(key, patch.copy(), out)]  # (a copy: the caller's photo may change)
    return dict(out)


_PREPARED = []  # [(key, patch, result)]: :func:`prepare_source`'s last result


def source_interior(source_image, source_landmarks, target_landmarks_new, target_points, *,
                    target_skin_lin, target_detail_ratio, scale, target_light=None, source_light=None,
                    light_ratio=None, prepared=None):
    """The source photo's mouth interior carried onto target pixels (linear RGB, matched).

    Parameters
    ----------
    source_image : (Hs, Ws, 3) sRGB float32.
    source_landmarks : (68, 2) px in the source.
    target_landmarks_new : (68, 2) px, the output face's landmarks (new mesh, target photo px).
    target_points : (M, 2) target px to colour.
    target_skin_lin : (3,) the target's median skin colour (:func:`skin_colour`).
    target_light, source_light : (9, 3) the fits' SH lights, or None (:func:`interior_gain`).
    light_ratio : (M, 3) or None, the target's over the source's shading at each point's surface
        (:func:`fxlab.transfer.shading.light_ratio`); None: the photos' skin-brightness ratio and
        the lights' colours (:func:`interior_gain`).
    target_detail_ratio : the target skin's :func:`detail_ratio` at the working resolution.
    scale : working px per target px (<= 1).
    prepared : :func:`prepare_source`'s result for these arguments, or None (computed here).

    Returns
    -------
    colours (M, 3) float32 linear RGB; info dict (``gain``, ``blur_px``, ``noise``).
    """
    Ls = np.asarray(source_landmarks, np.float64)
    Lt = np.asarray(target_landmarks_new, np.float64)
    if prepared is None:
        prepared = prepare_source(source_image, Ls, Lt, target_detail_ratio=target_detail_ratio, scale=scale)
    small, Lp = prepared["patch"], prepared["landmarks"]
    blur, noise = prepared["blur_px"], prepared["noise"]
    # the carried layer is the source's interior alone: beyond its mouth opening (the inner-lip
    # polygon grown over the teeth, :func:`~fxlab.transfer.warp.photo_mouth_opening`) are its lips,
    # which the target's own lips replace; there the interior is continued (pull-push), so neither
    # a point mapped just past the inner lip nor the interior's feathered edge shows the source's lips
    opening = prepared["opening"]
    if opening.any():
        small = fill_invalid(small, opening)
    # map the target points to the source patch
    tps = lip_map(Lt, Lp)
    pts = np.asarray(target_points, np.float64)
    q = tps(pts).astype(np.float32)
    vals = sample_image(small, q)
    if light_ratio is not None:
        gain = np.asarray(light_ratio, np.float32)
        lin = srgb_to_linear(vals) * gain
        gain = np.median(gain, 0)
    else:
        gain = interior_gain(target_skin_lin, skin_colour(source_image, Ls), target_light, source_light)
        lin = srgb_to_linear(vals) * gain
    return lin.astype(np.float32), {"gain": gain, "blur_px": blur, "noise": noise}
