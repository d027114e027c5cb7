"""The sparse fit against eos on 68 and on 478 landmarks: same faces, same model, one process.

eos (``eos-py``, Huber et al. 2016) fits a scaled-orthographic camera, identity and expression to
landmarks with fixed landmark-to-vertex correspondences (``eos.fitting.fit_shape_and_pose``
without contour fitting: its alternating linear solver). :func:`run_peer_benchmark` draws
synthetic faces with ground truth (:func:`fxlab.fitting.synthetic_face`: identity from the prior,
a few blendshapes, a perspective camera, 512 x 512 px, Gaussian landmark noise), fits each with
fxlab's sparse fit and with eos, and measures per fit:

* time: wall-clock and CPU milliseconds of the fit call alone (eos's inputs converted before
  the clock starts; fxlab warm, its compiled kernels loaded before timing: the ahead-of-time
  library when built, numba's JIT otherwise, :mod:`fxlab.core.numba_cache`). The whole run holds
  NumPy's BLAS to one thread (eos computes in one thread, fxlab's fit sets one BLAS thread
  itself): the scoring between fits otherwise ran multi-threaded BLAS whose idle workers kept
  spinning into the next timed fit, and the process CPU time of either method counted them (up to
  twice its own);
* ``rms_input_px`` / ``rms_true_px``: RMS distance of the fitted model's projected landmarks
  (each method through its own camera) to the noisy input points and to the noise-free ones;
* ``face_mm``: RMS vertex error over the model's ``face`` region after a similarity alignment
  (:func:`fxlab.metrics.geometry_error`; the two camera models differ, so the mesh is compared
  up to pose and scale);
* ``expression_rel``: relative error of the expression displacement ``E_exp beta``
  (:func:`fxlab.metrics.expression_displacement_error`), what a transfer carries over.

The eos model is built from fxlab's (:func:`eos_model`: the same mean, identity prior (the identity
basis orthonormalised by an SVD, its singular values squared as the eigenvalues, so the Gaussian
prior is the same one) and blendshapes, which eos fits by non-negative least squares without a
prior), and, as a
second eos variant, with the blendshapes as an eos PCA expression model whose rescaled basis is
exactly the blendshape matrix, so that eos fits them by ridge regression with its
``lambda_expressions`` (:func:`eos_pca_expression_model`). eos names landmarks by vertex id
(its direct mapping; a model with landmark definitions fitted wrongly in eos-py 1.5.0). eos
takes vertex ids only, so the 478 MediaPipe points, which fxlab places on triangles with
barycentric coordinates (:func:`fxlab.model.correspondence.load_correspondence`), go to eos as
the triangle corner nearest to each point on the mean face.

eos is optional (``pip install eos-py``, in fxlab's dev extras); without it every function that
needs it raises :class:`PeerUnavailableError`. ``fxlab bench --eos`` runs :func:`run_peer_benchmark`
and prints :func:`peer_table`.
"""
from __future__ import annotations

import time

import numpy as np

from ..core.errors import FxlabError
from ..fitting import fit_landmarks, synthetic_face
from ..fitting.blas import blas_threads
from ..fitting.sparse import warmup
from ..metrics import expression_displacement_error, geometry_error
from ..model import load_model
from ..model.correspondence import load_correspondence

#: eos-py's own defaults of ``fit_shape_and_pose``
EOS_DEFAULTS = {"num_iterations": 5, "lambda_identity": 30.0, "lambda_expressions": 30.0}
#: synthetic image size (px), as in the sparse-fit benchmark
IMAGE_SIZE = (512, 512)
#: landmark schemes compared
SCHEMES = ("ibug68", "mediapipe478")


class PeerUnavailableError(FxlabError):
    """The peer library is not installed."""


def require_eos():
    """The ``eos`` module (eos-py), or :class:`PeerUnavailableError` saying how to install it."""
    try:
        import eos  # optional peer: not a dependency of fxlab
    except ImportError:
        raise PeerUnavailableError("the eos comparison needs eos-py: pip install eos-py "
                                   "(or fxlab's dev extras, pip install -e .[dev])") from None
    return eos


def _pca_model(eos, model, mean, basis, eigenvalues):
    """An eos PcaModel on ``model``'s triangles: mean (3N,) mm, orthonormal basis (3N, k), eigenvalues (k,)."""
    return eos.morphablemodel.PcaModel(np.asarray(mean, np.float32).reshape(-1),
                                       np.ascontiguousarray(basis, np.float32), np.asarray(eigenvalues, np.float32),
                                       np.asarray(model.triangles).tolist())


def eos_model(model):
    """An eos model with ``model``'s mean, identity prior and blendshapes.

    The identity basis ``B`` is orthonormalised by an SVD, ``B = U S V^T``, and eos gets ``U`` with
    the eigenvalues ``S**2``: ``B a`` with ``a ~ N(0, I)`` is ``N(0, U S^2 U^T)``, the same prior.
    The expressions become eos blendshapes (fitted by non-negative least squares, no prior).

    Parameters
    ----------
    model : MorphableModel, mm.

    Returns
    -------
    eos MorphableModel, mm.
    """
    eos = require_eos()
    U, S, _ = np.linalg.svd(np.asarray(model.identity_basis, np.float64), full_matrices=False)
    shape = _pca_model(eos, model, model.mean, U, S ** 2)
    E = np.asarray(model.expression_basis, np.float32)
    blend = [eos.morphablemodel.Blendshape(n, np.ascontiguousarray(E[:, k])) for k, n in
             enumerate(model.expression_names)]
    return eos.morphablemodel.MorphableModel(shape, blend, eos.morphablemodel.PcaModel())


def eos_pca_expression_model(emodel, model):
    """The eos model ``emodel`` with ``model``'s blendshapes as a PCA expression model.

    The orthonormal basis is each blendshape column divided by its norm and the eigenvalue the
    norm squared, so eos's rescaled basis is the blendshape matrix itself and its coefficients are
    blendshape weights (prior N(0, 1) weighted by ``lambda_expressions``, no bounds).

    Parameters
    ----------
    emodel : eos MorphableModel from :func:`eos_model` (its identity part is kept).
    model : MorphableModel, mm.

    Returns
    -------
    eos MorphableModel, mm.
    """
    eos = require_eos()
    E = np.asarray(model.expression_basis, np.float64)
    n = np.linalg.norm(E, axis=0)
    n[n == 0] = 1.0  # blendshapes that move nothing (e.g. pupil size) stay zero columns
    expr = _pca_model(eos, model, np.zeros(E.shape[0]), E / n, n * n)
    return eos.morphablemodel.MorphableModel(emodel.get_shape_model(), expr, eos.morphablemodel.PcaModel())


def nearest_corner_vertices(model, corr):
    """For each surface point of ``corr``, the corner vertex of its triangle nearest to it on the
    mean face: the vertex ids eos can take. Returns (n,) int64."""
    P = corr.points(model.mean)
    corners = corr.vertex_ids
    d = np.linalg.norm(np.asarray(model.mean, np.float64)[corners] - P[:, None, :], axis=2)
    return corners[np.arange(len(corners)), np.argmin(d, axis=1)]


def make_faces(model, n_faces, *, seed=1000, noise_px=1.0, corr=None):
    """Synthetic faces with ground truth, seeds ``seed .. seed + n_faces - 1``.

    Parameters
    ----------
    model : MorphableModel.
    n_faces : int.
    seed : first seed; noise_px : Gaussian noise per coordinate (px).
    corr : SurfaceCorrespondence or None (the model's 68 landmark vertices). With one, the
        face's identity, expression and camera are those of :func:`fxlab.fitting.synthetic_face`
        for the same seed, and its points are ``corr``'s surface points, projected, with noise
        from a second stream of the same seed.

    Returns
    -------
    list of dict: ``alpha``, ``beta``, ``camera``, ``vertices`` (N, 3) mm, ``points`` (n, 2)
    noise-free px, ``noisy`` (n, 2) px.
    """
    faces = []
    for s in range(seed, seed + n_faces):
        f = synthetic_face(model, s, noise_px=noise_px, width=IMAGE_SIZE[0], height=IMAGE_SIZE[1])
        V = model.geometry(f.alpha, f.beta)
        if corr is None:
            pts, noisy = f.landmarks, f.noisy
        else:
            pts = f.camera.project(corr.points(V))
            noisy = pts + noise_px * np.random.default_rng([s, corr.n_points]).standard_normal(pts.shape)
        faces.append({"alpha": f.alpha, "beta": f.beta, "camera": f.camera, "vertices": V, "points": pts,
                      "noisy": noisy})
    return faces


def _rms(a, b):
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=1))))


def _scores(model, face, alpha, beta, projected):
    V = model.geometry(alpha, beta)
    return {"rms_input_px": _rms(projected, face["noisy"]), "rms_true_px": _rms(projected, face["points"]),
            "face_mm": geometry_error(model, V, face["vertices"], region="face", align="similarity")["rmse"],
            "expression_rel": expression_displacement_error(model, beta, face["beta"])["relative"]}


def fit_eos_once(emodel, landmarks, vertex_ids, *, settings=None):
    """One eos fit, timed.

    Parameters
    ----------
    emodel : eos MorphableModel (:func:`eos_model` or :func:`eos_pca_expression_model`).
    landmarks : (n, 2) px in fxlab's image frame, :data:`IMAGE_SIZE` image.
    vertex_ids : (n,) int, the model vertex of each landmark.
    settings : overrides of :data:`EOS_DEFAULTS`, or None.

    Returns
    -------
    ``(alpha (K,), beta (M,), projected (n, 2) px, wall ms, CPU ms)``: ``projected`` are eos's
    fitted mesh vertices ``vertex_ids`` through its fitted scaled-orthographic camera, in the frame
    of ``landmarks``.
    """
    eos = require_eos()
    kw = {**EOS_DEFAULTS, **(settings or {})}
    lms = [eos.core.Landmark(str(int(v)), np.asarray(p, np.float32)) for p, v in zip(landmarks, vertex_ids)]
    mapper = eos.core.LandmarkMapper()  # identity: the landmark names are vertex ids
    W, H = IMAGE_SIZE
    c0, t0 = time.process_time(), time.perf_counter()
    mesh, pose, alpha, beta = eos.fitting.fit_shape_and_pose(emodel, lms, mapper, W, H, **kw)
    wall, cpu = 1e3 * (time.perf_counter() - t0), 1e3 * (time.process_time() - c0)
    P = np.asarray(eos.fitting.get_3x4_affine_camera_matrix(pose, W, H), np.float64)
    V = np.asarray(mesh.vertices, np.float64)[np.asarray(vertex_ids)]  # one conversion of the whole list
    projected = (np.c_[V, np.ones(len(V))] @ P.T)[:, :2]
    return np.asarray(alpha, np.float64), np.asarray(beta, np.float64), projected, wall, cpu


def run_peer_benchmark(model=None, *, n_faces=20, seed=1000, noise_px=1.0, schemes=SCHEMES, eos_settings=None):
    """fxlab's sparse fit and eos on the same synthetic faces, per landmark scheme.

    Parameters
    ----------
    model : MorphableModel (default :func:`fxlab.load_model`).
    n_faces : faces per scheme; seed : first seed; noise_px : landmark noise (px per coordinate).
    schemes : subset of ``("ibug68", "mediapipe478")``; the 478 need the shipped correspondence.
    eos_settings : overrides of :data:`EOS_DEFAULTS`.

    Returns
    -------
    dict scheme -> method -> ``{"ms": [...], "cpu_ms": [...], "rms_input_px": [...], "rms_true_px":
    [...], "face_mm": [...], "expression_rel": [...]}`` (one entry per face), plus ``"n_faces"`` and
    ``"noise_px"``. Methods: ``fxlab fixed`` (fixed correspondences, like eos), ``fxlab default``
    (sliding jaw/face-oval contour, the default), ``eos blendshapes`` (NNLS), ``eos PCA expr``.
    """
    require_eos()
    with blas_threads(1):
        return _run(model, n_faces, seed, noise_px, schemes, eos_settings)


def _run(model, n_faces, seed, noise_px, schemes, eos_settings):
    if model is None:
        model = load_model()
    em_blend = eos_model(model)
    em_pca = eos_pca_expression_model(em_blend, model)
    warmup()  # compile (or load from numba's cache) the solver kernels: no JIT in the timings
    out = {"n_faces": int(n_faces), "noise_px": float(noise_px)}
    for scheme in schemes:
        corr = None if scheme == "ibug68" else load_correspondence(scheme, model)
        lc = None if corr is None else corr.landmark_correspondence()
        eos_ids = np.asarray(model.landmark_ids) if corr is None else nearest_corner_vertices(model, corr)
        faces = make_faces(model, n_faces, seed=seed, noise_px=noise_px, corr=corr)
        methods = {"fxlab fixed": "fixed", "fxlab default": "contour", "eos blendshapes": em_blend,
                   "eos PCA expr": em_pca}
        res = {m: {k: [] for k in ("ms", "cpu_ms", "rms_input_px", "rms_true_px", "face_mm", "expression_rel")}
               for m in methods}
        for m, how in methods.items():  # one untimed fit each: caches, first-call costs
            if isinstance(how, str):
                fit_landmarks(model, faces[0]["noisy"], IMAGE_SIZE, jaw=how, correspondence=lc)
            else:
                fit_eos_once(how, faces[0]["noisy"], eos_ids, settings=eos_settings)
        for f in faces:
            for m, how in methods.items():
                if isinstance(how, str):
                    c0, t0 = time.process_time(), time.perf_counter()
                    fit = fit_landmarks(model, f["noisy"], IMAGE_SIZE, jaw=how, correspondence=lc)
                    wall, cpu = 1e3 * (time.perf_counter() - t0), 1e3 * (time.process_time() - c0)
                    alpha, beta, projected = fit.alpha, fit.beta, fit.landmarks_fit
                else:
                    alpha, beta, projected, wall, cpu = fit_eos_once(how, f["noisy"], eos_ids, settings=eos_settings)
                r = res[m]
                r["ms"].append(wall)
                r["cpu_ms"].append(cpu)
                for k, v in _scores(model, f, alpha, beta, projected).items():
                    r[k].append(v)
        out[scheme] = res
    return out


def peer_table(result):
    """Medians of :func:`run_peer_benchmark` as a table dict (``fxlab.bench.report.to_text``).

    Each row's ``x fxlab`` is its median wall time, and its median CPU time, over those of
    ``fxlab fixed`` on the same faces (on a busy machine the CPU ratio is the steadier one); an
    fxlab row's ``eos / this`` is the median CPU time of each eos variant present (blendshapes,
    PCA expressions) over its own.
    """
    rows = []
    for scheme in SCHEMES:
        if scheme not in result:
            continue
        res = result[scheme]
        base, base_cpu = (float(np.median(res["fxlab fixed"][k])) for k in ("ms", "cpu_ms"))
        eos_cpu = [float(np.median(r["cpu_ms"])) for m, r in res.items() if m.startswith("eos")]
        for m, r in res.items():
            med = {k: float(np.median(v)) for k, v in r.items()}
            over = " / ".join(f"{e / med['cpu_ms']:.1f}" for e in eos_cpu) if m.startswith("fxlab") else ""
            rows.append([f"{scheme} {m}", f"{med['ms']:.1f}", f"{med['cpu_ms']:.1f}",
                         f"{med['ms'] / base:.1f} / {med['cpu_ms'] / base_cpu:.1f}", over,
                         f"{med['rms_input_px']:.2f}", f"{med['rms_true_px']:.2f}", f"{med['face_mm']:.2f}",
                         f"{med['expression_rel']:.3f}"])
    return {"columns": ["scheme / method", "ms/fit", "CPU ms", "x fxlab wall / CPU", "eos / this CPU",
                        "RMS input px", "RMS true px", "face mm", "expr rel"],
            "rows": rows,
            "caption": (f"Medians over the same {result['n_faces']} synthetic faces per scheme (512 x 512 px, "
                        f"{result['noise_px']:g} px noise), same model, warm, one process. face mm: RMS over the "
                        "face region after a similarity alignment; expr rel: ||E(beta - beta_true)|| / "
                        "||E beta_true||; x fxlab: wall and CPU time over fxlab fixed's; eos / this: CPU time of "
                        "eos blendshapes / eos PCA expr over the row's.")}
