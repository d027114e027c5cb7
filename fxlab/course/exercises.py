"""The course's exercises, two or more per notebook (01-07), each checked against fxlab's own code.

Every ``check_<name>(fn)`` runs ``fn`` on seeded random inputs, compares with fxlab's answer and
prints ``[check] <name>: PASSED`` or ``FAILED -- <what is wrong>`` (see :func:`run_check`). The
signature the student's function must have is in :data:`EXERCISES` (``signature``) and in the
notebook's stub cell. Worked solutions are in :mod:`fxlab.course.solutions`.
"""
from __future__ import annotations

import numpy as np

from ..camera.pinhole import Camera, focal_from_fov
from ..landmarks.scheme import MIRROR
from ..metrics.geometry import expression_displacement_error
from ..metrics.image import psnr as _psnr
from ..metrics.landmarks import nme as _nme
from ..model.morphable import MorphableModel
from ..render.sampling import sample_bilinear
from ..render.sh import sh_basis as _sh_basis, shade
from ..fitting.colour import solve_lighting
from ..transfer.composite import laplacian_blend
from .checks import Exercise, ExerciseFailed, Mistake, _Wrong, _as_array, compare_arrays, run_check

SH_NAMES = ["Y00 (constant)", "Y1-1 (y)", "Y10 (z)", "Y11 (x)", "Y2-2 (xy)", "Y2-1 (yz)",
            "Y20 (3z^2-1)", "Y21 (xz)", "Y22 (x^2-y^2)"]


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _tiny_model(mean, E_id, E_exp, names=None):
    return MorphableModel(mean=np.asarray(mean, np.float32), identity_basis=np.asarray(E_id, np.float32),
                          expression_basis=np.asarray(E_exp, np.float32),
                          triangles=np.zeros((1, 3), np.int32),
                          expression_names=list(names) if names is not None else [])


# -- 01: the linear model -------------------------------------------------------------------------
def _geometry_ref(mean, E_id, E_exp, alpha, beta):
    return _tiny_model(mean, E_id, E_exp).geometry(alpha, beta)


def _geometry_cases(rng):
    out = []
    for n, k, m in ((5, 3, 4), (40, 7, 6), (13, 2, 9), (1, 1, 1)):
        out.append((rng.normal(size=(n, 3)) * 50, rng.normal(size=(3 * n, k)), rng.normal(size=(3 * n, m)),
                    rng.normal(size=k), rng.uniform(0, 1, m)))
    return out


def _geom_cmp(got, want, args):
    return compare_arrays(got, want, labels=["x", "y", "z"], rtol=1e-4, atol=1e-3, what="vertex array")


EX_GEOMETRY = Exercise(
    "model_geometry", "01_face_model", "model_geometry(mean (N,3), E_id (3N,K), E_exp (3N,M), alpha (K,), beta (M,)) -> (N,3) mm",
    _geometry_ref, _geometry_cases, _geom_cmp, [
        Mistake("no mean", lambda mu, Ei, Ee, a, b: (Ei @ a + Ee @ b).reshape(-1, 3),
                "the mean face is missing: geometry = mean + E_id alpha + E_exp beta"),
        Mistake("no expression", lambda mu, Ei, Ee, a, b: mu + (Ei @ a).reshape(-1, 3),
                "the expression term E_exp beta is missing"),
        Mistake("coordinate-major reshape", lambda mu, Ei, Ee, a, b: mu + (Ei @ a + Ee @ b).reshape(3, -1).T,
                "the basis rows are vertex-major (x0, y0, z0, x1, ...): use reshape(-1, 3), not reshape(3, -1).T"),
    ])


def _named_ref(names, weights):
    n = len(names)
    return _tiny_model(np.zeros((1, 3)), np.zeros((3, 1)), np.zeros((3, n)), names).expression_vector(**weights)


def _named_cases(rng):
    names = ["browDown_L", "eyeBlink_L", "jawOpen", "mouthSmile_L", "mouthSmile_R", "cheekPuff", "mouthPucker"]
    out = []
    for _ in range(4):
        pick = rng.choice(len(names), size=rng.integers(1, 4), replace=False)
        out.append((list(names), {names[i]: float(np.round(rng.uniform(0.1, 1.0), 2)) for i in pick}))
    return out


def _named_cmp(got, want, args):
    names, weights = args
    msg = compare_arrays(got, want, labels=[f"beta[{i}] ({n})" for i, n in enumerate(names)], what="beta vector")
    if msg is not None:
        g = np.asarray(got, np.float64)
        for k, w in weights.items():
            i = names.index(k)
            if not np.isclose(g[i], w):
                at = np.flatnonzero(np.isclose(g, w))
                where = f"; it is at index {at[0]} ({names[at[0]]!r})" if len(at) else ""
                return f"the weight of {k!r} ({w}) belongs at index {i}{where} -- {msg}"
    return msg


def _named_unknown_check(fn):
    """An unknown blendshape name must raise (silently dropping a typo hides a bug)."""
    try:
        fn(["jawOpen", "eyeBlink_L"], {"jawOpn": 1.0})
    except Exception:  # noqa: BLE001 -- any clear error is fine
        return None
    return "an unknown name ('jawOpn') must raise an error, not be ignored"


EX_NAMED = Exercise(
    "named_expression", "01_face_model", "named_expression(names (list of M str), weights (dict name -> float)) -> beta (M,)",
    _named_ref, _named_cases, _named_cmp, [
        Mistake("1-based index", lambda names, w: np.bincount([names.index(k) + 1 for k in w], list(w.values()),
                                                           minlength=len(names) + 1)[:len(names)],
                "each weight sits one index too far (Python indices start at 0)"),
    ])
EX_NAMED.extra = _named_unknown_check


# -- 02: SH basis and intrinsics ------------------------------------------------------------------
def _sh_cases(rng):
    return [(_unit(rng, n),) for n in (1, 7, 50, 200)]


def _sh_cmp(got, want, args):
    return compare_arrays(got, want, labels=SH_NAMES, rtol=1e-6, atol=1e-9, what="SH basis")


def _sh_no_const(n):
    Y = _sh_basis(n).copy()
    Y[:, 0] = 1.0
    return Y


def _sh_y_down(n):
    return _sh_basis(n * np.array([1.0, -1.0, 1.0]))


EX_SH = Exercise(
    "sh_basis", "02_synthetic_faces", "sh_basis(normals (N,3) unit) -> (N,9)", _sh_basis, _sh_cases, _sh_cmp, [
        Mistake("constant 1", _sh_no_const, "Y00 is the constant 1/(2 sqrt(pi)) = 0.2821, not 1"),
        Mistake("y flipped", _sh_y_down, "y points the wrong way: the basis takes the normal in the camera frame as given"),
        Mistake("3z^2 without -1", lambda n: np.concatenate([_sh_basis(n)[:, :6], (0.315391565252520 * 3 * n[:, 2:3] ** 2),
                                                             _sh_basis(n)[:, 7:]], 1),
                "Y20 is 0.3154 (3 z^2 - 1): the -1 is missing"),
    ])


def _focal_cases(rng):
    return [(float(rng.uniform(10, 120)), int(rng.integers(64, 4096))) for _ in range(4)]


def _scalar_cmp(what):
    def cmp(got, want, args):
        try:
            g = float(np.asarray(got, dtype=np.float64).reshape(()))
        except (TypeError, ValueError):
            raise _Wrong(f"the {what} must be one number, got {_describe_any(got)}") from None
        if np.isclose(g, want, rtol=1e-6, atol=1e-9):
            return None
        return f"the {what} is {g:.6g}, expected {want:.6g} (ratio {g / want:.4g})" if want else \
            f"the {what} is {g:.6g}, expected 0"
    return cmp


def _describe_any(x):
    return "None (did you forget to return it?)" if x is None else f"{type(x).__name__} {np.shape(x)}"


EX_FOCAL = Exercise(
    "focal_from_fov", "02_synthetic_faces", "focal_from_fov(fov_deg, width_px) -> focal length (px)",
    focal_from_fov, _focal_cases, _scalar_cmp("focal length"), [
        Mistake("radians", lambda fov, w: 0.5 * w / np.tan(fov / 2.0),
                "the field of view is in degrees: convert it with np.radians before the tangent"),
        Mistake("full angle", lambda fov, w: 0.5 * w / np.tan(np.radians(fov)),
                "tan takes HALF the field of view: f = (W/2) / tan(fov/2)"),
        Mistake("full width", lambda fov, w: w / np.tan(np.radians(fov) / 2.0),
                "use half the width: the optical axis is at the image centre, f = (W/2) / tan(fov/2)"),
    ])


# -- 03: landmark errors and mappings ---------------------------------------------------------------
def _lmk_pair(rng):
    true = rng.uniform(100, 400, size=(68, 2))
    return true + rng.normal(scale=rng.uniform(1, 8), size=(68, 2)), true


def _nme_cases(rng):
    return [_lmk_pair(rng) for _ in range(4)]


EX_NME = Exercise(
    "nme", "03_landmarks", "nme(pred (68,2) px, true (68,2) px) -> float (fraction, not %)",
    _nme, _nme_cases, _scalar_cmp("NME"), [
        Mistake("percent", lambda p, t: 100 * _nme(p, t), "return a fraction: the notebook multiplies by 100 to print %"),
        Mistake("pred corners", lambda p, t: np.linalg.norm(p - t, axis=1).mean() / np.linalg.norm(p[36] - p[45]),
                "normalise by the TRUE outer-eye-corner distance (points 36 and 45 of `true`), not the predicted one"),
        Mistake("rms", lambda p, t: np.sqrt((np.linalg.norm(p - t, axis=1) ** 2).mean()) / np.linalg.norm(t[36] - t[45]),
                "NME is the MEAN point distance, not the root mean square"),
        Mistake("per-coordinate", lambda p, t: np.abs(p - t).mean() / np.linalg.norm(t[36] - t[45]),
                "take the Euclidean distance per point (np.linalg.norm over x, y), not |dx| and |dy| separately"),
    ])


def _mirror_ref(points, width):
    p = np.asarray(points, np.float64)
    return np.stack([width - 1.0 - p[:, 0], p[:, 1]], axis=1)[MIRROR]


def _mirror_cases(rng):
    return [(rng.uniform(0, w - 1, size=(68, 2)), int(w)) for w in rng.integers(100, 2000, size=4)]


def _mirror_cmp(got, want, args):
    return compare_arrays(got, want, labels=["x", "y"], axis=1, what="mirrored landmarks")


EX_MIRROR = Exercise(
    "mirror_landmarks", "03_landmarks",
    "mirror_landmarks(points (68,2) px of image[:, ::-1], width_px) -> (68,2) px in the original image",
    _mirror_ref, _mirror_cases, _mirror_cmp, [
        Mistake("no reorder", lambda p, w: np.stack([w - 1.0 - p[:, 0], p[:, 1]], 1),
                "the coordinates are right but the points are not renumbered: the subject's left eye of the "
                "mirrored image is the right eye of the original -- index with fxlab.landmarks.MIRROR"),
        Mistake("W not W-1", lambda p, w: np.stack([w - p[:, 0], p[:, 1]], 1)[MIRROR],
                "pixel centres are at 0 ... W-1, so x maps to W - 1 - x (not W - x)"),
        Mistake("flip y", lambda p, w: np.stack([w - 1.0 - p[:, 0], w - 1.0 - p[:, 1]], 1)[MIRROR],
                "a horizontal mirror keeps y"),
    ])


# -- 04: the sparse fit ------------------------------------------------------------------------------
def _random_camera(rng, w=640, h=480):
    return Camera.from_pose(*rng.uniform(-30, 30, 3), distance=float(rng.uniform(300, 900)),
                            fov_deg=float(rng.uniform(15, 70)), width=w, height=h,
                            offset=tuple(rng.uniform(-30, 30, 2)))


def _pjac_ref(camera, points_cam):
    X = np.asarray(points_cam, np.float64)
    P = (X - camera.t) @ camera.R          # model-frame points with those camera-frame positions
    return camera.jacobians(P)["d_t"]      # d(u, v) / d t = d(u, v) / d X_cam


def _pjac_cases(rng):
    out = []
    for n in (1, 5, 68, 20):
        cam = _random_camera(rng)
        X = rng.normal(scale=60, size=(n, 3)) + np.array([0, 0, cam.t[2]])
        out.append((cam, X))
    return out


def _pjac_cmp(got, want, args):
    g, w = (np.asarray(got, np.float64) if got is not None else None), want
    if g is not None and g.shape == (w.shape[0], 3, 2):
        raise _Wrong(f"shape {g.shape}: rows are the image coordinates (u, v), columns the camera "
                     "coordinates (X, Y, Z) -- you have them the other way round")
    g, w = _as_array(got, want, "Jacobian")
    if np.allclose(g, w, rtol=1e-6, atol=1e-9):
        return None
    names = [f"d{a}/d{b}" for a in "uv" for b in "XYZ"]
    bad, flipped = [], []
    for k, nm in enumerate(names):
        i, j = divmod(k, 3)
        if not np.allclose(g[:, i, j], w[:, i, j], rtol=1e-6, atol=1e-9):
            (flipped if np.allclose(g[:, i, j], -w[:, i, j], rtol=1e-6, atol=1e-9) else bad).append(nm)
    parts = ([("sign-flipped: " + ", ".join(flipped))] if flipped else []) + \
            ([("wrong: " + ", ".join(bad))] if bad else [])
    return "the Jacobian's entries " + "; ".join(parts) + " (u = f X/Z + cx, v = f Y/Z + cy)"


def _pjac_z2(camera, X):
    J = _pjac_ref(camera, X)
    J[:, 0, 2] *= X[:, 2]
    J[:, 1, 2] *= X[:, 2]
    return J


EX_PJAC = Exercise(
    "projection_jacobian", "04_sparse_fit",
    "projection_jacobian(camera, points_cam (N,3) mm) -> d(u,v)/d(X,Y,Z) (N,2,3) px/mm",
    _pjac_ref, _pjac_cases, _pjac_cmp, [
        Mistake("Z sign", lambda c, X: _pjac_ref(c, X) * np.array([1.0, 1.0, -1.0]),
                "the depth derivatives -f X/Z^2 and -f Y/Z^2 are negative: moving a point away pulls it to the centre"),
        Mistake("1/Z not 1/Z^2", _pjac_z2, "d(f X/Z)/dZ = -f X / Z^2 (squared)"),
        Mistake("no focal", lambda c, X: _pjac_ref(c, X) / c.focal_px, "every entry carries the focal length f (px)"),
    ])


def _gn_ref(camera, X0, B, landmarks, c, lam):
    """One Gauss-Newton step of E(c) = sum_j |Pi(X0_j + B_j c) - f_j|^2 + lam |c|^2 (model frame, mm)."""
    X = X0 + np.einsum("nap,p->na", B, c)
    jac = camera.jacobians(X)
    r = (jac["uv"] - landmarks).reshape(-1)
    J = np.einsum("nab,nbp->nap", jac["d_points"], B).reshape(len(X) * 2, -1)
    H = J.T @ J + lam * np.eye(len(c))
    return -np.linalg.solve(H, J.T @ r + lam * c)


def _gn_cases(rng):
    out = []
    for n, p in ((68, 5), (68, 12), (20, 3), (68, 8)):
        cam = _random_camera(rng, 512, 512)
        X0 = rng.normal(scale=50, size=(n, 3))
        B = rng.normal(scale=3, size=(n, 3, p))
        c_true = rng.normal(size=p)
        lmk = cam.project(X0 + np.einsum("nap,p->na", B, c_true)) + rng.normal(scale=1.0, size=(n, 2))
        out.append((cam, X0, B, lmk, rng.normal(scale=0.5, size=p), float(rng.uniform(0.5, 20))))
    return out


def _gn_cmp(got, want, args):
    return compare_arrays(got, want, rtol=1e-5, atol=1e-8, what="step")


EX_GN = Exercise(
    "gauss_newton_step", "04_sparse_fit",
    "gauss_newton_step(camera, X0 (N,3) mm, B (N,3,P) mm, landmarks (N,2) px, c (P,), lam) -> delta (P,)",
    _gn_ref, _gn_cases, _gn_cmp, [
        Mistake("ascent", lambda *a: -_gn_ref(*a), "the step goes uphill: delta = -(J^T J + lam I)^-1 (J^T r + lam c)"),
        Mistake("no prior", lambda cam, X0, B, f, c, lam: _gn_ref(cam, X0, B, f, c, 0.0),
                "the prior lam |c|^2 is missing from both the normal matrix and the gradient"),
        Mistake("prior gradient", lambda cam, X0, B, f, c, lam: _gn_ref(cam, X0, B, f, c, lam) + lam * np.linalg.solve(
            _gn_normal(cam, X0, B, c, lam), c),
                "the prior's gradient lam c is missing from the right-hand side (the prior pulls c back to 0)"),
    ])


def _gn_normal(camera, X0, B, c, lam):
    X = X0 + np.einsum("nap,p->na", B, c)
    J = np.einsum("nab,nbp->nap", camera.jacobians(X)["d_points"], B).reshape(len(X) * 2, -1)
    return J.T @ J + lam * np.eye(len(c))


# -- 05: the dense fit ---------------------------------------------------------------------------------
def _light_ref(albedo, normals, colours, w_light):
    return solve_lighting(albedo, _sh_basis(normals), colours, w_light=w_light)


def _light_cases(rng):
    out = []
    for k in (30, 200, 500, 60):
        n = _unit(rng, k)
        n[:, 2] = -np.abs(n[:, 2])                    # facing the camera (camera frame: z forward)
        L = np.zeros((9, 3))
        L[0] = rng.uniform(2.5, 3.5, 3)
        L[1:4] = rng.normal(scale=0.6, size=(3, 3))
        a = rng.uniform(0.2, 0.8, (k, 3))
        c = a * (_sh_basis(n) @ L) + rng.normal(scale=0.01, size=(k, 3))
        out.append((a, n, c, float(rng.uniform(1e-3, 5e-2))))
    return out


def _light_cmp(got, want, args):
    if got is not None and np.shape(got) == (3, 9):
        raise _Wrong("shape (3, 9): fxlab stores lighting as (9 coefficients, 3 channels) -- transpose it")
    return compare_arrays(got, want, labels=["red", "green", "blue"], axis=1, rtol=1e-5, atol=1e-7,
                          what="lighting")


EX_LIGHT = Exercise(
    "sh_lighting", "05_dense_fit",
    "sh_lighting(albedo (k,3), normals (k,3), colours (k,3), w_light) -> L (9,3); "
    "minimises sum_i |a_i * (Y(n_i) L) - c_i|^2 + w_light k |L|^2",
    _light_ref, _light_cases, _light_cmp, [
        Mistake("no albedo", lambda a, n, c, w: _light_ref(np.ones_like(a), n, c, w),
                "the model colour is albedo x shading: multiply each row of the SH basis by the albedo"),
        Mistake("no prior", lambda a, n, c, w: _light_ref(a, n, c, 0.0),
                "the regulariser w_light k |L|^2 is missing (add w_light k I to the normal matrix)"),
        Mistake("prior not scaled", lambda a, n, c, w: _light_ref(a, n, c, w / len(a)),
                "the regulariser is w_light times the number of samples k (so it does not fade with more samples)"),
    ])


def _bil_cases(rng):
    out = []
    for h, w, c in ((5, 7, 3), (32, 20, 1), (9, 9, 3), (64, 48, 2)):
        img = rng.uniform(0, 1, (h, w, c))
        pts = np.stack([rng.uniform(0, w - 1, 40), rng.uniform(0, h - 1, 40)], 1)
        pts[:3] = [[0, 0], [w - 1, h - 1], [2.0, 1.0]]
        out.append((img, pts))
    return out


def _bil_ref(image, points_xy):
    return sample_bilinear(image, points_xy)[0]


def _bil_cmp(got, want, args):
    return compare_arrays(got, want, rtol=1e-5, atol=1e-6, what="sampled values", axis=0,
                          labels=[f"point {i} (x={x:.2f}, y={y:.2f})" for i, (x, y) in enumerate(args[1])])


def _bil_shift(image, pts):
    return _bil_ref(image, np.clip(pts - 0.5, 0, None))


EX_BILINEAR = Exercise(
    "bilinear_sample", "05_dense_fit",
    "bilinear_sample(image (H,W,C), points_xy (N,2) px, inside the pixel-centre hull) -> (N,C)",
    _bil_ref, _bil_cases, _bil_cmp, [
        Mistake("x/y swapped", lambda img, p: _bil_ref(img.transpose(1, 0, 2), p),
                "x is the column and y the row: image[y, x], not image[x, y]"),
        Mistake("nearest", lambda img, p: img[np.rint(p[:, 1]).astype(int), np.rint(p[:, 0]).astype(int)],
                "that is nearest-neighbour: interpolate between the four pixels around the point"),
        Mistake("half-pixel", _bil_shift, "pixel centres are at integer coordinates in fxlab (no 0.5 offset)"),
    ])
EX_BILINEAR.n_cases = 4


# -- 06: the transfer's image formation -----------------------------------------------------------------
def _warp_ref(image, map_xy):
    h, w = map_xy.shape[:2]
    v, _ = sample_bilinear(image, map_xy.reshape(-1, 2))
    return v.reshape(h, w, -1)


def _warp_cases(rng):
    out = []
    for h, w in ((12, 16), (20, 20), (8, 30), (16, 9)):
        img = rng.uniform(0, 1, (h, w, 3))
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        map_xy = np.stack([xx + 1.5 * np.sin(yy / 3.0), yy + 1.2 * np.cos(xx / 4.0)], -1)
        map_xy[..., 0] = np.clip(map_xy[..., 0], 0, w - 1)
        map_xy[..., 1] = np.clip(map_xy[..., 1], 0, h - 1)
        out.append((img, map_xy))
    return out


def _warp_cmp(got, want, args):
    return compare_arrays(got, want, labels=["red", "green", "blue"], rtol=1e-5, atol=1e-6, what="warped image")


def _forward_warp(image, map_xy):
    out = np.zeros_like(image)
    h, w = map_xy.shape[:2]
    xi = np.clip(np.rint(map_xy[..., 0]).astype(int), 0, w - 1)
    yi = np.clip(np.rint(map_xy[..., 1]).astype(int), 0, h - 1)
    out[yi, xi] = image
    return out


EX_WARP = Exercise(
    "backward_warp", "06_transfer",
    "backward_warp(image (H,W,3), map_xy (h,w,2) px: where each output pixel reads the image) -> (h,w,3)",
    _warp_ref, _warp_cases, _warp_cmp, [
        Mistake("forward", _forward_warp, "that pushes pixels forward (and leaves holes): a backward warp READS "
                "out[i, j] = image(map_xy[i, j]) by bilinear sampling"),
        Mistake("map swapped", lambda img, m: _warp_ref(img, m[..., ::-1]),
                "map_xy[..., 0] is x (the column) and map_xy[..., 1] is y (the row)"),
        Mistake("nearest", lambda img, m: img[np.rint(m[..., 1]).astype(int), np.rint(m[..., 0]).astype(int)],
                "sample bilinearly, not at the nearest pixel"),
    ])


def _ratio_ref(colour_lin, normals_old, normals_new, sh_coeffs, lo, hi):
    ratio = shade(normals_new, sh_coeffs) / shade(normals_old, sh_coeffs)
    return colour_lin * np.clip(ratio, lo, hi)


def _ratio_cases(rng):
    out = []
    for k in (20, 100, 7, 50):
        L = np.zeros((9, 3))
        L[0] = rng.uniform(2.5, 3.5, 3)
        L[1:4] = rng.normal(scale=1.0, size=(3, 3))
        n0 = _unit(rng, k)
        n0[:, 2] = -np.abs(n0[:, 2])
        n1 = n0 + rng.normal(scale=0.6, size=(k, 3))
        n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
        n1[:, 2] = -np.abs(n1[:, 2])
        out.append((rng.uniform(0.05, 0.9, (k, 3)), n0, n1, L, 0.67, 1.5))
    return out


def _ratio_cmp(got, want, args):
    return compare_arrays(got, want, labels=["red", "green", "blue"], rtol=1e-6, atol=1e-9, what="re-shaded colour")


EX_RATIO = Exercise(
    "shading_ratio", "06_transfer",
    "shading_ratio(colour_lin (k,3), normals_old (k,3), normals_new (k,3), sh_coeffs (9,3), lo, hi) -> (k,3)",
    _ratio_ref, _ratio_cases, _ratio_cmp, [
        Mistake("inverted", lambda c, n0, n1, L, lo, hi: c * np.clip(shade(n0, L) / shade(n1, L), lo, hi),
                "the ratio is upside down: new shading / old shading (the photo already holds the old shading)"),
        Mistake("no clamp", lambda c, n0, n1, L, lo, hi: c * shade(n1, L) / shade(n0, L),
                "clamp the ratio to [lo, hi]: the fitted light is only a low-order guess"),
        Mistake("difference", lambda c, n0, n1, L, lo, hi: c + shade(n1, L) - shade(n0, L),
                "shading multiplies the albedo, so the change is a ratio, not a difference"),
    ])


def _blend_ref(photo, face, weight):
    return laplacian_blend(np.asarray(face, np.float32), np.asarray(photo, np.float32), weight, levels=1)


def _blend_cases(rng):
    out = []
    for h, w in ((16, 16), (9, 13), (32, 8), (20, 24)):
        wt = np.clip(rng.uniform(-0.5, 1.5, (h, w)), 0, 1).astype(np.float32)
        out.append((rng.uniform(0, 1, (h, w, 3)).astype(np.float32), rng.uniform(0, 1, (h, w, 3)).astype(np.float32), wt))
    return out


def _blend_cmp(got, want, args):
    return compare_arrays(got, want, labels=["red", "green", "blue"], rtol=1e-5, atol=1e-5, what="blended image")


EX_BLEND = Exercise(
    "alpha_blend", "06_transfer",
    "alpha_blend(photo (H,W,3), face (H,W,3), weight (H,W) in [0,1]: 1 = face) -> (H,W,3)",
    _blend_ref, _blend_cases, _blend_cmp, [
        Mistake("inverted", lambda p, f, w: w[..., None] * p + (1 - w[..., None]) * f,
                "the weight is inverted: weight 1 takes the face, 0 keeps the photo"),
        Mistake("additive", lambda p, f, w: p + w[..., None] * f, "a blend is a convex combination: w face + (1 - w) photo"),
    ])


# -- 07: evaluation ----------------------------------------------------------------------------------
def _psnr_cases(rng):
    out = []
    for h, w in ((16, 16), (20, 12), (8, 40), (30, 30)):
        a = rng.uniform(0, 1, (h, w, 3))
        b = np.clip(a + rng.normal(scale=rng.uniform(0.01, 0.2), size=a.shape), 0, 1)
        m = rng.uniform(size=(h, w)) < 0.4
        b[~m] = np.clip(b[~m] + 0.3, 0, 1)            # big errors outside the mask must not count
        m[0, 0] = True
        out.append((a, b, m))
    return out


def _psnr_whole(a, b, m):
    return 10 * np.log10(1.0 / np.mean((a - b) ** 2))


EX_PSNR = Exercise(
    "masked_psnr", "07_evaluation", "masked_psnr(a (H,W,3), b (H,W,3) in [0,1], mask (H,W) bool) -> dB",
    lambda a, b, m: _psnr(a, b, m), _psnr_cases, _scalar_cmp("PSNR"), [
        Mistake("whole image", _psnr_whole, "average only over the pixels inside the mask"),
        Mistake("20 log10", lambda a, b, m: 20 * np.log10(1.0 / np.mean((a - b)[m] ** 2)),
                "PSNR = 10 log10(peak^2 / MSE): 10, not 20, with the MSE (20 goes with the RMSE)"),
        Mistake("rmse", lambda a, b, m: 10 * np.log10(1.0 / np.sqrt(np.mean((a - b)[m] ** 2))),
                "use the mean squared error, not its square root, inside 10 log10"),
    ])


def _rel_ref(E_exp, beta_pred, beta_true):
    n = E_exp.shape[0] // 3
    model = _tiny_model(np.zeros((n, 3)), np.zeros((3 * n, 1)), E_exp)
    return expression_displacement_error(model, beta_pred, beta_true, region=None)["relative"]


def _rel_cases(rng):
    out = []
    for n, m in ((30, 6), (100, 10), (12, 4), (60, 20)):
        bt = rng.uniform(0, 1, m) * (rng.uniform(size=m) < 0.5)
        bt[0] = 0.7
        out.append((rng.normal(size=(3 * n, m)).astype(np.float32), np.clip(bt + rng.normal(scale=0.2, size=m), 0, 1), bt))
    return out


def _rel_disp(E, b):
    return (E.astype(np.float64) @ b).reshape(-1, 3)


EX_RELEXP = Exercise(
    "relative_expression_error", "07_evaluation",
    "relative_expression_error(E_exp (3N,M) mm, beta_pred (M,), beta_true (M,)) -> |D_pred - D_true|_F / |D_true|_F",
    _rel_ref, _rel_cases, lambda g, w, a: _scalar_cmp("relative error")(g, w, a), [
        Mistake("by pred", lambda E, bp, bt: np.linalg.norm(_rel_disp(E, bp) - _rel_disp(E, bt)) / np.linalg.norm(_rel_disp(E, bp)),
                "divide by the TRUE displacement's norm, not the predicted one"),
        Mistake("coefficients", lambda E, bp, bt: np.linalg.norm(bp - bt) / np.linalg.norm(bt),
                "compare the displacements E_exp beta (mm), not the coefficients: blendshapes differ in size"),
        Mistake("norm difference", lambda E, bp, bt: abs(np.linalg.norm(_rel_disp(E, bp)) - np.linalg.norm(_rel_disp(E, bt)))
                / np.linalg.norm(_rel_disp(E, bt)),
                "take the norm of the difference, not the difference of the norms"),
    ])


#: every exercise by name
EXERCISES = {ex.name: ex for ex in (EX_GEOMETRY, EX_NAMED, EX_SH, EX_FOCAL, EX_NME, EX_MIRROR, EX_PJAC, EX_GN,
                                    EX_LIGHT, EX_BILINEAR, EX_WARP, EX_RATIO, EX_BLEND, EX_PSNR, EX_RELEXP)}


def exercises_of(notebook):
    """Names of the exercises of a notebook (``"04_sparse_fit"`` or ``"04_sparse_fit.ipynb"``)."""
    stem = notebook.split("/")[-1].removesuffix(".ipynb")
    return [n for n, ex in EXERCISES.items() if ex.notebook == stem]


def check(name, fn, **kw):
    """Check ``fn`` against exercise ``name`` (see :func:`fxlab.course.checks.run_check`)."""
    ex = EXERCISES[name]
    extra = getattr(ex, "extra", None)
    res = run_check(ex, fn, quiet=True, **{k: v for k, v in kw.items() if k == "seed"})
    if res.ok and extra is not None:
        msg = extra(fn)
        if msg is not None:
            res.ok, res.message = False, msg
    if not kw.get("quiet", False):
        print(res.line())
    if kw.get("raise_on_fail") and not res.ok:
        raise ExerciseFailed(res.line())
    return res


def _make_check(name):
    ex = EXERCISES[name]

    def fn(student_fn, *, seed=0, quiet=False, raise_on_fail=False):
        return check(name, student_fn, seed=seed, quiet=quiet, raise_on_fail=raise_on_fail)

    fn.__name__ = f"check_{name}"
    fn.__qualname__ = fn.__name__
    fn.__doc__ = (f"Check your ``{ex.signature}`` (notebook {ex.notebook}) against fxlab on seeded random "
                  "inputs.\n\nParameters\n----------\nstudent_fn : callable with that signature.\n"
                  "seed : int, the random inputs' seed.\nquiet : bool, do not print the one-line report.\n"
                  "raise_on_fail : bool, raise :class:`ExerciseFailed` instead of returning a failed result.\n\n"
                  "Returns\n-------\nCheckResult (truthy when right; its message says what is wrong).\n")
    return fn


check_model_geometry = _make_check("model_geometry")
check_named_expression = _make_check("named_expression")
check_sh_basis = _make_check("sh_basis")
check_focal_from_fov = _make_check("focal_from_fov")
check_nme = _make_check("nme")
check_mirror_landmarks = _make_check("mirror_landmarks")
check_projection_jacobian = _make_check("projection_jacobian")
check_gauss_newton_step = _make_check("gauss_newton_step")
check_sh_lighting = _make_check("sh_lighting")
check_bilinear_sample = _make_check("bilinear_sample")
check_backward_warp = _make_check("backward_warp")
check_shading_ratio = _make_check("shading_ratio")
check_alpha_blend = _make_check("alpha_blend")
check_masked_psnr = _make_check("masked_psnr")
check_relative_expression_error = _make_check("relative_expression_error")
