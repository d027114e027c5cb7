"""The sparse fit against a peer: eos (``eos-py``, Huber et al.), same faces, same model.

eos fits a scaled-orthographic camera, identity and expression blendshapes to landmarks
(``eos.fitting.fit_shape_and_pose``, its linear alternating solver). :func:`eos_model` turns a
:class:`~fxlab.model.MorphableModel` into an eos model with the same prior (the identity basis
orthonormalised by an SVD, its singular values squared as the eigenvalues, so the Gaussian
prior is the same one; the expressions as blendshapes). :func:`compare_eos` fits the same
synthetic faces (known identity, expression and perspective camera, landmark noise) with both
and reports time per fit and accuracy.

eos is optional (``pip install eos-py``, in fxlab's dev extras); without it the comparison
raises :class:`ImportError` and its benchmark is skipped.
"""
from __future__ import annotations

import time

import numpy as np


def eos_model(model):
    """An ``eos.morphablemodel.MorphableModel`` with ``model``'s mean, identity prior and blendshapes.

    Returns
    -------
    eos MorphableModel (units: mm, like ``model``).
    """
    import eos

    B = np.asarray(model.identity_basis, np.float64)
    U, S, _ = np.linalg.svd(B, full_matrices=False)  # B a ~ N(0, B B^T) = N(0, U S^2 U^T)
    tris = np.asarray(model.triangles).tolist()
    shape = eos.morphablemodel.PcaModel(np.asarray(model.mean, np.float32).reshape(-1), U.astype(np.float32),
                                        (S ** 2).astype(np.float32), tris)
    E = np.asarray(model.expression_basis, np.float32)
    blend = [eos.morphablemodel.Blendshape(n, np.ascontiguousarray(E[:, k])) for k, n in
             enumerate(model.expression_names)]
    return eos.morphablemodel.MorphableModel(shape, blend, eos.morphablemodel.PcaModel())


def fit_eos(emodel, landmarks, vertex_ids, image_size, *, iterations=5, lambda_identity=30.0):
    """One eos fit: ``(vertices (N, 3) mm, projected landmarks (n, 2) px, seconds)``."""
    import eos

    lms = [eos.core.Landmark(str(int(v)), [float(x), float(y)]) for (x, y), v in zip(landmarks, vertex_ids)]
    mapper = eos.core.LandmarkMapper()  # identity: landmark names are vertex ids
    W, H = image_size
    t0 = time.perf_counter()
    mesh, pose, _, _ = eos.fitting.fit_shape_and_pose(emodel, lms, mapper, W, H, num_iterations=iterations,
                                                     lambda_identity=lambda_identity)
    dt = time.perf_counter() - t0
    V = np.asarray(mesh.vertices, np.float64)
    P = np.asarray(eos.fitting.get_3x4_affine_camera_matrix(pose, W, H), np.float64)
    uv = (np.c_[V[vertex_ids], np.ones(len(vertex_ids))] @ P.T)[:, :2]
    return V, uv, dt


def aligned_rmse(A, B):
    """RMSE (units of A, B) after the best similarity transform of A onto B (Umeyama)."""
    A, B = np.asarray(A, np.float64), np.asarray(B, np.float64)
    ma, mb = A.mean(0), B.mean(0)
    a, b = A - ma, B - mb
    U, S, Vt = np.linalg.svd(b.T @ a)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.sum(a ** 2)
    return float(np.sqrt(np.mean(np.sum((s * a @ R.T - b) ** 2, axis=1))))


def compare_eos(model, *, n_faces=12, noise_px=1.0, seed=0, image_size=(640, 480)):
    """fxlab's sparse fit and eos's on the same synthetic faces (68 landmarks).

    Parameters
    ----------
    model : MorphableModel with 68 landmark vertex ids.
    n_faces : synthetic faces (seeds ``seed .. seed + n_faces - 1``).
    noise_px : landmark noise (px, per coordinate).
    image_size : (W, H) of the synthetic camera.

    Returns
    -------
    dict ``{"fxlab": {...}, "eos": {...}, "ratio": eos median time / fxlab median time}``; each
    method's dict holds ``ms`` (per fit, list), ``landmark_px`` (fitted vs noise-free landmarks,
    RMSE per face) and ``face_mm`` (fitted vs true face vertices after a similarity alignment,
    RMSE per face).
    """
    from ..fitting import fit_landmarks, synthetic_face

    emodel = eos_model(model)
    ids = np.asarray(model.landmark_ids)
    face = model.vertex_regions.get("face", np.arange(model.n_vertices))
    out = {k: {"ms": [], "landmark_px": [], "face_mm": []} for k in ("fxlab", "eos")}
    first = synthetic_face(model, seed, noise_px=noise_px)
    fit_landmarks(model, first.noisy, image_size)  # warm-up (numba kernels)
    fit_eos(emodel, first.noisy, ids, image_size)
    for k in range(n_faces):
        f = synthetic_face(model, seed + k, noise_px=noise_px)
        truth = model.geometry(f.alpha, f.beta)[face]
        t0 = time.perf_counter()
        fit = fit_landmarks(model, f.noisy, image_size)
        out["fxlab"]["ms"].append(1e3 * (time.perf_counter() - t0))
        uv = fit.camera.project(model.landmark_geometry(fit.alpha, fit.beta))
        out["fxlab"]["landmark_px"].append(float(np.sqrt(np.mean(np.sum((uv - f.landmarks) ** 2, 1)))))
        out["fxlab"]["face_mm"].append(aligned_rmse(model.geometry(fit.alpha, fit.beta)[face], truth))
        V, uv, dt = fit_eos(emodel, f.noisy, ids, image_size)
        out["eos"]["ms"].append(1e3 * dt)
        out["eos"]["landmark_px"].append(float(np.sqrt(np.mean(np.sum((uv - f.landmarks) ** 2, 1)))))
        out["eos"]["face_mm"].append(aligned_rmse(V[face], truth))
    out["ratio"] = float(np.median(out["eos"]["ms"]) / np.median(out["fxlab"]["ms"]))
    return out


def eos_table(result):
    """Table (the report's format) of :func:`compare_eos`: median time per fit and accuracy."""
    rows = []
    for k, label in (("fxlab", "fxlab fit_landmarks (perspective)"), ("eos", "eos fit_shape_and_pose (scaled ortho)")):
        r = result[k]
        rows.append([label, f"{np.median(r['ms']):.1f}", f"{np.median(r['landmark_px']):.2f}",
                     f"{np.median(r['face_mm']):.2f}"])
    n = len(result["fxlab"]["ms"])
    return {"columns": ["Sparse fit, 68 landmarks", "ms per fit (median)", "landmark error (px)",
                        "face error (mm, aligned)"],
            "rows": rows,
            "caption": f"Same {n} synthetic faces and model, warm, one process; eos / fxlab time: "
                       f"{result['ratio']:.1f}x. Errors: fitted vs noise-free landmarks (RMSE) and fitted vs true "
                       "face vertices after a similarity alignment (RMSE), medians over the faces."}
