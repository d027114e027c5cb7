"""Build fxlab's ICT-FaceKit HDF5 file from the original OBJ files of an ICT-FaceKit checkout.

The public repository `ICT-VGL/ICT-FaceKit <https://github.com/ICT-VGL/ICT-FaceKit>`_ (MIT) keeps
its face model in ``FaceXModel/``: ``generic_neutral_mesh.obj``, ``identity000.obj`` ...
``identity099.obj`` (identity modes, already at one standard deviation) and one OBJ per expression
blendshape named like Apple's ARKit shapes (``browDown_L.obj``, ``jawOpen.obj``, ...), all with the
same vertex order, in centimetres. :func:`convert_ict` writes the layout that
``../shared/models/ict-facekit/README.md`` documents and :func:`fxlab.load_model` reads:

* ``mesh/vertices`` (N, 3) float32: the neutral mesh, cm;
* ``mesh/polygons`` (P, 4) int32: quads and triangles, 0-based, -1 pads a triangle;
* ``mesh/uv`` (U, 2), ``mesh/polygon_uv`` (P, 4): texture coordinates and per-corner ids;
* ``mesh/polygon_material`` (P,), ``mesh/material_names``: the ``usemtl`` of each polygon (names
  sorted);
* ``identity/deltas`` (K, N, 3), ``identity/names``: ``identityNNN.obj - neutral``;
* ``expression/deltas`` (M, N, 3), ``expression/names``: ``<name>.obj - neutral`` (names sorted);
* ``expression/arkit_fitting_set``: from ``vertex_indices.json`` when present;
* ``landmarks/*``, ``vertex_sets/*``: see below;
* ``regions/<name>`` (4,): ``[v0, v1, p0, p1)`` vertex and polygon ranges.

Index tables: ``vertex_indices.json`` of the same checkout gives the 68 landmark vertex ids
(``idx_to_landmark_verts``), the rigid landmarks and the fitting vertex sets (``idx_to_*_verts``).
For the ICT mesh itself (26,719 vertices, 26,384 polygons) the region ranges, the jaw-contour
candidates and -- where the checkout has no JSON -- the landmark ids come from constants below,
facts of the public asset as packed in fxlab's reference file.
"""
from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np

from ..core.errors import FxlabError, ModelFileError
from ..core.io import atomic_write
from .export import MeshFileError
from .export import read_obj_polygons as _read_obj_polygons

__all__ = ["convert_ict", "read_obj_polygons", "read_obj_vertices", "find_model_folder", "ICT_REGIONS",
           "ICT_IBUG68", "ICT_N_VERTICES", "ICT_N_POLYGONS"]

#: Size of the ICT-FaceKit (Light) mesh the constants below belong to.
ICT_N_VERTICES = 26719
ICT_N_POLYGONS = 26384

#: ``[first_vertex, end_vertex, first_polygon, end_polygon)`` of each part of the ICT mesh
#: (the ranges of the ICT-FaceKit README's geometry table, 0-based, half-open).
ICT_REGIONS = {
    "face": (0, 9409, 0, 9230),
    "narrow_face": (0, 6706, 0, 6560),
    "head_and_neck": (9409, 11248, 9230, 11144),
    "mouth_socket": (11248, 13294, 11144, 13226),
    "eye_socket_left": (13294, 13678, 13226, 13630),
    "eye_socket_right": (13678, 14062, 13630, 14034),
    "gums_and_tongue": (14062, 17039, 14034, 17006),
    "teeth": (17039, 21451, 17006, 21496),
    "eyeball_left": (21451, 23021, 21496, 23094),
    "sclera_left": (21451, 22221, 21496, 22296),
    "iris_left": (22221, 23021, 22296, 23094),
    "eyeball_right": (23021, 24591, 23094, 24692),
    "sclera_right": (23021, 23791, 23094, 23894),
    "iris_right": (23791, 24591, 23894, 24692),
    "lacrimal_fluid_left": (24591, 24795, 24692, 24855),
    "lacrimal_fluid_right": (24795, 24999, 24855, 25018),
    "eye_blend_left": (24999, 25023, 25018, 25033),
    "eye_blend_right": (25023, 25047, 25033, 25048),
    "eye_occlusion_left": (25047, 25199, 25048, 25176),
    "eye_occlusion_right": (25199, 25351, 25176, 25304),
    "eyelashes_left": (25351, 26035, 25304, 25844),
    "eyelashes_right": (26035, 26719, 25844, 26384),
}

#: Vertex ids of the 68 iBUG / Multi-PIE landmarks on the ICT mesh, in the standard order.
ICT_IBUG68 = [1225, 1888, 1052, 367, 1719, 1722, 2199, 1447, 966, 3661, 4390, 3927, 3924, 2608, 3272, 4088,
              3443, 268, 493, 1914, 2044, 1401, 3615, 4240, 4114, 2734, 2509, 978, 4527, 4942, 4857, 1140,
              2075, 1147, 4269, 3360, 1507, 1542, 1537, 1528, 1518, 1511, 3742, 3751, 3756, 3721, 3725, 3732,
              5708, 5695, 2081, 0, 4275, 6200, 6213, 6346, 6461, 5518, 5957, 5841, 5702, 5711, 5533, 6216,
              6207, 6470, 5517, 5966]
#: Jaw-contour candidate vertices (substitutes for the silhouette landmarks on a turned head).
ICT_JAWLINES = {
    "jawline_left": [3661, 4390, 3022, 2484, 4036, 2253, 3490, 3496],
    "jawline_right": [1278, 1272, 12, 1834, 243, 781, 2199, 1447],
    "extended_jawline_left": [3041, 3661, 3042, 4390, 3880, 3022, 3085, 2484, 4102, 4036, 3061, 2253, 3466,
                              3490, 3493, 3496, 3498],
    "extended_jawline_right": [1280, 1278, 1275, 1272, 1248, 12, 820, 1834, 1902, 243, 844, 781, 1673, 2199,
                               801, 1447, 800],
}
#: Which of the 68 points are rigid (eye corners, nose, jaw ends).
ICT_RIGID_LANDMARK_POINTS = [0, 36, 39, 42, 45, 16, 28, 31, 35]

NEUTRAL = "generic_neutral_mesh.obj"
_IDENTITY = re.compile(r"^identity(\d{3})\.obj$")


# ---------------------------------------------------------------------------------------------
def read_obj_vertices(path):
    """Only the ``v`` lines of an OBJ, fast: (N, 3) float64 in the file's unit (cm for ICT)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ModelFileError(f"cannot read {path}: {e}") from None
    rows = [ln[2:] for ln in text.splitlines() if ln.startswith("v ")]
    try:
        vals = np.array(" ".join(r.split("#")[0] for r in rows).split(), dtype=np.float64)
    except ValueError as e:
        raise ModelFileError(f"{path}: malformed vertex line ({e})") from None
    if len(rows) == 0 or vals.size < 3 * len(rows):
        raise ModelFileError(f"{path} holds no vertices (is it an OBJ mesh?)")
    if vals.size != 3 * len(rows):  # vertex colours or w: keep x y z of each row
        vals = np.array([[float(x) for x in r.split()[:3]] for r in rows])
    return vals.reshape(-1, 3)


def read_obj_polygons(path):
    """Read an OBJ's full polygon mesh in the layout of fxlab's ICT file.

    :func:`fxlab.model.export.read_obj_polygons` (fxlab's one OBJ parser) with ICT's checks and
    dtypes: ``vertices`` (N, 3) float64 (file unit), ``polygons`` (P, 4) int32 (-1 pads
    triangles), ``uv`` (U, 2) float64, ``polygon_uv`` (P, 4) int32, ``polygon_material`` (P,)
    int16 into ``material_names``.

    Raises
    ------
    ModelFileError
    """
    try:
        d = _read_obj_polygons(path)
    except MeshFileError as e:
        raise ModelFileError(str(e)) from None
    if not len(d["vertices"]) or not len(d["polygons"]):
        raise ModelFileError(f"{path} has no {'vertices' if not len(d['vertices']) else 'faces'}; "
                             "expected the ICT neutral mesh")
    return {"vertices": d["vertices"], "polygons": d["polygons"].astype(np.int32), "uv": d["uv"],
            "polygon_uv": d["polygon_uv"].astype(np.int32), "polygon_material": d["polygon_material"],
            "material_names": d["material_names"]}


def find_model_folder(path):
    """The folder holding ``generic_neutral_mesh.obj``: ``path`` itself or ``path/FaceXModel``.

    Raises
    ------
    ModelFileError
        Neither holds the neutral mesh; the message lists what is needed.
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise ModelFileError(f"{p} does not exist; give the path of an ICT-FaceKit checkout "
                             "(git clone https://github.com/ICT-VGL/ICT-FaceKit)")
    for cand in (p, p / "FaceXModel"):
        if (cand / NEUTRAL).is_file():
            return cand
    raise ModelFileError(
        f"{p} is not an ICT-FaceKit checkout: neither it nor {p / 'FaceXModel'} holds {NEUTRAL}. "
        "fxlab convert-ict needs the FaceXModel/ folder of https://github.com/ICT-VGL/ICT-FaceKit "
        "with generic_neutral_mesh.obj, identity000.obj ... and one OBJ per expression (browDown_L.obj, ...).")


def _index_tables(folder, n, n_polys, log):
    """Landmarks, jaw lines, vertex sets, fitting set and regions for a mesh of n vertices."""
    out = {"landmarks": {}, "vertex_sets": {}, "regions": {}, "fitting_set": None, "notes": []}
    js = folder / "vertex_indices.json"
    cfg = {}
    if js.is_file():
        try:
            cfg = json.loads(js.read_text())
        except (OSError, ValueError) as e:
            raise ModelFileError(f"{js} is not valid JSON ({e})") from None

    def ids(values, what):
        a = np.asarray(values, np.int64).reshape(-1)
        if a.size and (a.min() < 0 or a.max() >= n):
            raise ModelFileError(f"{js}: {what} has vertex ids outside [0, {n}); does the JSON belong "
                                 "to these OBJ files?")
        return a.astype(np.int32)

    standard = n == ICT_N_VERTICES and n_polys == ICT_N_POLYGONS
    if "idx_to_landmark_verts" in cfg:
        lm = ids(cfg["idx_to_landmark_verts"], "idx_to_landmark_verts")
        if lm.shape != (68,):
            raise ModelFileError(f"{js}: idx_to_landmark_verts must hold 68 ids, has {lm.size}")
        out["landmarks"]["ibug68"] = lm
        out["notes"].append("landmarks from vertex_indices.json")
    elif standard:
        out["landmarks"]["ibug68"] = np.asarray(ICT_IBUG68, np.int32)
        out["notes"].append("landmarks from fxlab's ICT constants")
    out["landmarks"]["rigid_landmark_points"] = np.asarray(
        cfg.get("idx_to_rigid_landmark_idx", ICT_RIGID_LANDMARK_POINTS), np.int32)
    for k, v in cfg.items():
        m = re.fullmatch(r"idx_to_(\w+)_verts", k)
        if m and m.group(1) != "landmark" and isinstance(v, list):
            out["vertex_sets"][f"{m.group(1)}_verts"] = ids(v, k)
    for key in ICT_JAWLINES:
        if key in cfg:
            out["landmarks"][key] = ids(cfg[key], key)
        elif standard:
            out["landmarks"][key] = np.asarray(ICT_JAWLINES[key], np.int32)
    if "fitting_expressions" in cfg:
        out["fitting_set"] = list(cfg["fitting_expressions"])
    elif "expressions" in cfg:
        out["fitting_set"] = list(cfg["expressions"])
    if standard:
        out["regions"] = {k: np.asarray(v, np.int32) for k, v in ICT_REGIONS.items()}
    else:
        out["notes"].append(f"mesh has {n} vertices / {n_polys} polygons, not ICT's "
                            f"{ICT_N_VERTICES} / {ICT_N_POLYGONS}: no region table written")
    return out


def convert_ict(src, out, *, compression="gzip", log=print):
    """Convert an ICT-FaceKit checkout's OBJ files into fxlab's HDF5 model file.

    Parameters
    ----------
    src : str or Path
        The checkout (with ``FaceXModel/``) or the ``FaceXModel`` folder itself.
    out : str or Path
        The ``.h5`` file to write (atomically: an interrupted run leaves no partial file).
    compression : str or None
        HDF5 compression of the delta arrays (``"gzip"``, ``"lzf"`` or None).
    log : callable or None
        Progress messages (``print`` by default).

    Returns
    -------
    Path of the written file. Units stay centimetres, as in the source; the loader converts to mm.

    Raises
    ------
    ModelFileError
        The folder lacks the neutral mesh, the identity OBJs or the expression OBJs, or a shape
        has a different vertex count than the neutral mesh.

    Examples
    --------
    >>> convert_ict("ICT-FaceKit", "ict_facekit_light.h5")     # doctest: +SKIP
    >>> import fxlab; fxlab.load_model("ict_facekit_light.h5")  # doctest: +SKIP
    """
    import h5py

    say = log or (lambda *a, **k: None)
    t0 = time.perf_counter()
    folder = find_model_folder(src)
    objs = sorted(p.name for p in folder.glob("*.obj"))
    id_files = sorted((f for f in objs if _IDENTITY.match(f)), key=lambda f: int(_IDENTITY.match(f).group(1)))
    ex_files = [f for f in objs if f != NEUTRAL and not _IDENTITY.match(f)]
    missing = []
    if not id_files:
        missing.append("identity000.obj, identity001.obj, ... (identity modes)")
    if not ex_files:
        missing.append("the expression blendshapes (browDown_L.obj, jawOpen.obj, ...)")
    if missing:
        raise ModelFileError(f"{folder} holds {NEUTRAL} but lacks {' and '.join(missing)}; "
                             "is the ICT-FaceKit checkout complete (git lfs / full clone)?")
    numbers = [int(_IDENTITY.match(f).group(1)) for f in id_files]
    if numbers != list(range(len(numbers))):
        gap = sorted(set(range(max(numbers) + 1)) - set(numbers))
        raise ModelFileError(f"{folder}: identity OBJs are not numbered 000..{len(numbers) - 1:03d} "
                             f"(missing identity{gap[0]:03d}.obj)")

    say(f"reading {folder / NEUTRAL}")
    mesh = read_obj_polygons(folder / NEUTRAL)
    neutral = mesh["vertices"]
    n = len(neutral)

    def deltas(files, what):
        d = np.empty((len(files), n, 3), np.float32)
        for k, f in enumerate(files):
            v = read_obj_vertices(folder / f)
            if v.shape != (n, 3):
                raise ModelFileError(f"{folder / f} has {len(v)} vertices, the neutral mesh {n}: "
                                     "all ICT shapes must share one topology")
            d[k] = v - neutral
            if log and (k + 1) % 20 == 0:
                say(f"  {what}: {k + 1}/{len(files)}")
        return d

    say(f"reading {len(id_files)} identity shapes")
    id_d = deltas(id_files, "identity")
    say(f"reading {len(ex_files)} expression shapes")
    ex_d = deltas(ex_files, "expressions")
    tables = _index_tables(folder, n, len(mesh["polygons"]), say)
    for note in tables["notes"]:
        say("  " + note)

    out = Path(out)
    str_t = h5py.string_dtype()
    comp = {"compression": compression, "shuffle": True} if compression else {}
    try:
        with atomic_write(out, "wb") as fh:
            with h5py.File(fh.name, "w") as f:  # the temporary file, renamed on success
                f.attrs["units"] = "cm"
                f.attrs["axes"] = "x: subject left(+)/right(-), y: up, z: towards the viewer (face looks along +z)"
                f.attrs["name"] = "ICT-FaceKit Light (ICT Face Model Light)"
                f.attrs["license"] = "MIT, Copyright (c) 2020 USC Institute for Creative Technologies"
                f.attrs["source"] = f"converted by fxlab convert-ict from {folder}"
                f["mesh/vertices"] = neutral.astype(np.float32)
                f["mesh/polygons"] = mesh["polygons"]
                f["mesh/uv"] = mesh["uv"].astype(np.float32)
                f["mesh/polygon_uv"] = mesh["polygon_uv"]
                f["mesh/polygon_material"] = mesh["polygon_material"]
                f.create_dataset("mesh/material_names", data=np.array(mesh["material_names"], dtype=object), dtype=str_t)
                f.create_dataset("identity/deltas", data=id_d, **comp)
                f.create_dataset("identity/names", data=np.array([x[:-4] for x in id_files], dtype=object), dtype=str_t)
                f.create_dataset("expression/deltas", data=ex_d, **comp)
                f.create_dataset("expression/names", data=np.array([x[:-4] for x in ex_files], dtype=object), dtype=str_t)
                if tables["fitting_set"]:
                    f.create_dataset("expression/arkit_fitting_set",
                                     data=np.array(tables["fitting_set"], dtype=object), dtype=str_t)
                for k, v in tables["landmarks"].items():
                    f[f"landmarks/{k}"] = v
                for k, v in tables["vertex_sets"].items():
                    f[f"vertex_sets/{k}"] = v
                for k, v in tables["regions"].items():
                    f[f"regions/{k}"] = v
    except OSError as e:
        raise FxlabError(f"cannot write {out}: {e}") from None
    say(f"wrote {out} ({n} vertices, {len(mesh['polygons'])} polygons, {len(id_files)} identity modes, "
        f"{len(ex_files)} expressions) in {time.perf_counter() - t0:.1f} s")
    return out
