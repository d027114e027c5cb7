"""A generic albedo model for meshes that have none (such as ICT-FaceKit).

Skin gets a mean colour plus a smooth basis: the lowest-frequency eigenvectors of the graph
Laplacian of the skin vertices (functions that vary slowly over the surface), one copy per colour
channel, with standard deviations that decay with frequency. Other regions (lips, teeth, sclera,
iris, mouth socket, eyelashes) get fixed plausible colours. Colours are **linear RGB** in [0, 1].

The prior is N(0, 1) on the coefficients: column ``3 * k + c`` of the basis is mode ``k`` of
channel ``c`` scaled by ``sigma_k``. The first mode is constant (overall skin tone).
"""
from __future__ import annotations

import hashlib

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from matplotlib.path import Path as MplPath

from ..core.cache import cached_arrays
from ..core.errors import InvalidInputError

#: Linear-RGB base colours by region (sRGB about (0.80, 0.62, 0.52) for skin).
REGION_COLOURS = {
    "skin": (0.60, 0.38, 0.28),
    "lips": (0.52, 0.22, 0.20),
    "mouth_socket": (0.20, 0.05, 0.05),
    "gums_and_tongue": (0.50, 0.14, 0.14),
    "teeth": (0.72, 0.66, 0.55),
    "sclera": (0.75, 0.72, 0.68),
    "iris": (0.12, 0.07, 0.035),
    "eyelashes": (0.02, 0.015, 0.012),
    "eye_socket": (0.12, 0.05, 0.04),
}


def mesh_laplacian(n, triangles):
    """Combinatorial graph Laplacian (n, n) (sparse CSR) of a triangle mesh's edge graph."""
    t = np.asarray(triangles, np.int64)
    i = np.concatenate([t[:, 0], t[:, 1], t[:, 2], t[:, 1], t[:, 2], t[:, 0]])
    j = np.concatenate([t[:, 1], t[:, 2], t[:, 0], t[:, 0], t[:, 1], t[:, 2]])
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    A.data[:] = 1.0
    return (sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A).tocsr()


def laplacian_modes(n, triangles, vertex_ids, n_modes):
    """The ``n_modes`` smoothest eigenvectors (k, n_modes) of the Laplacian restricted to ``vertex_ids``.

    Each is scaled to unit RMS over the vertices; the first is constant.
    """
    ids = np.asarray(vertex_ids, np.int64)
    idx = -np.ones(n, np.int64)
    idx[ids] = np.arange(len(ids))
    t = idx[np.asarray(triangles)]
    t = t[np.all(t >= 0, axis=1)]
    L = mesh_laplacian(len(ids), t)
    # Shift-invert around a small negative value finds the smallest eigenvalues quickly and stably.
    vals, vecs = spla.eigsh(L.astype(np.float64), k=n_modes, sigma=-1e-3, which="LM",
                            v0=np.ones(len(ids)) / np.sqrt(len(ids)))
    order = np.argsort(vals)
    vecs = vecs[:, order]
    vecs /= np.sqrt(np.mean(vecs ** 2, axis=0, keepdims=True))
    vecs[:, 0] = np.abs(vecs[:, 0])  # the constant mode: positive = lighter skin
    return vecs, vals[order]


#: Colour directions (linear RGB, orthonormal rows) and their relative stddevs for
#: ``colour="skin"``: lightness along the mean skin colour, then redness (blood), then a small
#: remainder; real skin varies mostly along the first two (melanin and haemoglobin).
def skin_colour_axes():
    """(3, 3) orthonormal colour directions (rows) and (3,) relative scales for ``colour="skin"``."""
    u0 = np.asarray(REGION_COLOURS["skin"], np.float64)
    u0 /= np.linalg.norm(u0)
    red = np.array([1.0, -0.45, -0.25])
    u1 = red - (red @ u0) * u0
    u1 /= np.linalg.norm(u1)
    u2 = np.cross(u0, u1)
    return np.stack([u0, u1, u2]), np.array([1.0, 0.35, 0.1])


def colour_mixing(colour="skin"):
    """(3, 3) matrix ``M`` with ``basis[:, c, 3k + j] = channel_mode_k[:, c] * M[c, j]``.

    The generic basis of either kind is the per-channel Laplacian basis (column ``3k + c`` changes
    channel ``c`` by mode ``k``) with its three columns of each mode mixed by ``M``: the identity
    for ``"channels"``, the skin colour directions of :func:`skin_colour_axes` for ``"skin"``. The
    colour fit uses it to solve per channel (fast) under either prior.
    """
    if colour == "channels":
        return np.eye(3)
    if colour == "skin":
        U, scale = skin_colour_axes()
        return (U * scale[:, None]).T
    raise InvalidInputError(f"colour must be 'channels' or 'skin', got {colour!r}")


def generic_albedo(model, *, n_modes=30, sigma_tone=0.10, sigma_detail=0.05, decay=6.0,
                   skin_regions=("face", "head_and_neck"), cache=True, colour="skin"):
    """Build a generic albedo model ``(albedo_mean (N, 3), albedo_basis (3N, 3 n_modes))`` for ``model``.

    Parameters
    ----------
    model : MorphableModel
    n_modes : int
        Laplacian modes per channel on the skin.
    sigma_tone : float
        Standard deviation (linear RGB) of the constant mode: overall skin tone.
    sigma_detail, decay : float
        Mode ``k >= 1`` has ``sigma_detail / (1 + k / decay)``: smooth variation dominates.
    skin_regions : names of the regions that get the smooth basis (those present in the model;
        all vertices when none is).
    cache : bool
        Keep the eigenvectors in fxlab's cache folder (:func:`fxlab.core.cache.cache_dir`) keyed by the mesh.
    colour : ``"skin"`` (default) or ``"channels"``
        ``"skin"``: column ``3 k + j`` changes the colour along direction ``j`` of
        :func:`skin_colour_axes` (lightness, redness, remainder), so that samples look like skin.
        ``"channels"``: column ``3 k + c`` changes channel ``c`` only (independent R, G, B; the
        colour fit can then solve the three channels separately, which is faster), but samples
        from that prior have implausible hues (green or magenta patches).

    Returns
    -------
    albedo_mean : (N, 3) float32, albedo_basis : (3N, 3 n_modes) float32.
    """
    n = model.n_vertices
    regs = [r for r in skin_regions if r in model.vertex_regions]
    skin = model.region_vertices(*regs) if regs else np.arange(n)
    n_modes = int(min(n_modes, max(1, len(skin) - 2)))
    key = hashlib.sha1(np.ascontiguousarray(model.triangles).tobytes() + skin.tobytes()
                       + str(n_modes).encode()).hexdigest()[:16]

    def compute():
        vecs, _ = laplacian_modes(n, model.triangles, skin, n_modes)
        return {"modes": vecs.astype(np.float32)}, {"n_modes": n_modes}

    if cache:
        arrays, _, _ = cached_arrays("albedo_modes", key, compute, mmap=False)
    else:
        arrays, _ = compute()
    vecs = arrays["modes"]
    if vecs.shape != (len(skin), n_modes):  # an entry from another mesh under a colliding key
        vecs = compute()[0]["modes"]
    mean = np.tile(np.asarray(REGION_COLOURS["skin"], np.float32), (n, 1))
    for ids, rgb in region_colours(model):
        mean[ids] = rgb
    sig = np.array([sigma_tone] + [sigma_detail / (1.0 + k / decay) for k in range(1, n_modes)], np.float32)
    basis = np.zeros((3 * n, 3 * n_modes), np.float32)
    if colour == "channels":
        for c in range(3):
            basis[3 * skin + c, c::3] = vecs * sig
    elif colour == "skin":
        U, scale = skin_colour_axes()
        for j in range(3):
            for c in range(3):
                basis[3 * skin + c, j::3] = vecs * sig * np.float32(scale[j] * U[j, c])
    else:
        raise InvalidInputError(f"colour must be 'channels' or 'skin', got {colour!r}")
    return mean, basis


def region_colours(model):
    """``[(vertex_ids, linear_rgb), ...]`` for the non-skin regions present in the model, lips included."""
    vr = model.vertex_regions
    out = []
    for names, key in ((["mouth_socket"], "mouth_socket"), (["gums_and_tongue"], "gums_and_tongue"),
                       (["teeth"], "teeth"), (["sclera_left", "sclera_right"], "sclera"),
                       (["iris_left", "iris_right"], "iris"), (["eyelashes_left", "eyelashes_right"], "eyelashes"),
                       (["eye_socket_left", "eye_socket_right"], "eye_socket")):
        ids = [vr[n] for n in names if n in vr]
        if ids:
            out.append((np.concatenate(ids), REGION_COLOURS[key]))
    lips = lip_vertices(model)
    if len(lips):
        out.append((lips, REGION_COLOURS["lips"]))
    return out


def lip_vertices(model, *, depth_mm=6.0):
    """Vertex ids of the lips: face vertices inside the outer lip contour (landmarks 48-59) seen
    from the front, and within ``depth_mm`` of the lip landmarks' depth (so the chin and the
    mouth socket behind are excluded). Empty without landmarks."""
    if model.landmark_ids is None or len(model.landmark_ids) != 68:
        return np.zeros(0, np.int64)
    lm = model.mean[model.landmark_ids].astype(np.float64)
    outer = lm[48:60]
    cand = model.vertex_regions.get("face", np.arange(model.n_vertices))
    v = model.mean[cand].astype(np.float64)
    inside = MplPath(outer[:, :2]).contains_points(v[:, :2])
    zmin = outer[:, 2].min() - depth_mm
    return np.asarray(cand)[inside & (v[:, 2] > zmin)]
