"""Mesh output: Wavefront OBJ (with UVs, a texture image and its ``.mtl``) and PLY (vertex colours,
binary or ASCII), with readers that round-trip what the writers produce.

Every file is written atomically (:func:`fxlab.core.atomic_write`): an interrupted export leaves
no half-written file. Coordinates are written as given (fxlab's model space is millimetres, x to
the subject's left, y up, z towards the viewer), which standard viewers (MeshLab, Blender,
ParaView, ``pyvista.read``) show upright.

Colours: PLY stores 8-bit display colours. Floats in [0, 1] are taken as *display* (sRGB) values
and rounded to ``uint8``; to export a model's linear albedo use :func:`export_face`, which encodes
it to sRGB first.

Examples
--------
>>> import fxlab                                               # doctest: +SKIP
>>> from fxlab.model.export import export_face, read_ply      # doctest: +SKIP
>>> m = fxlab.load_model()                                     # doctest: +SKIP
>>> export_face("smile.ply", m, beta=m.expression_vector(mouthSmile_L=1, mouthSmile_R=1))  # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ..core.errors import FxlabError, InvalidInputError
from ..core.images import linear_to_srgb, to_uint8, write_image
from ..core.io import atomic_write

__all__ = ["MeshData", "write_obj", "read_obj", "read_obj_polygons", "write_ply", "read_ply", "write_mesh", "read_mesh",
           "export_face", "MeshFileError"]


class MeshFileError(FxlabError):
    """A mesh file is missing, unreadable or malformed."""


@dataclass
class MeshData:
    """A triangle mesh as read back from a file.

    Attributes
    ----------
    vertices : (N, 3) float64, the file's unit (mm for fxlab's exports).
    triangles : (T, 3) int64, 0-based (polygons fan-triangulated).
    uv : (U, 2) float64 or None; triangle_uv : (T, 3) int64 or None (0-based ids into ``uv``).
    normals : (N, 3) float64 or None (PLY per-vertex normals).
    colors : (N, 3) uint8 or None (PLY / OBJ vertex colours, display values).
    texture : Path or None, the ``map_Kd`` image named by the OBJ's material.
    material : str or None.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    uv: Optional[np.ndarray] = None
    triangle_uv: Optional[np.ndarray] = None
    normals: Optional[np.ndarray] = None
    colors: Optional[np.ndarray] = None
    texture: Optional[Path] = None
    material: Optional[str] = None
    comments: list = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
def _check_mesh(vertices, triangles):
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InvalidInputError(f"vertices must have shape (N, 3), got {v.shape}")
    if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
        raise InvalidInputError(f"triangles must be integers of shape (T, 3), got {t.shape} {t.dtype}")
    if len(t) and (t.min() < 0 or t.max() >= len(v)):
        raise InvalidInputError(f"triangle vertex ids must be in [0, {len(v)}), got [{t.min()}, {t.max()}]")
    if not np.all(np.isfinite(v)):
        raise InvalidInputError("vertices must be finite")
    return v, t.astype(np.int64)


def _colors_u8(colors, n):
    if colors is None:
        return None
    c = np.asarray(colors)
    if c.shape != (n, 3) and c.shape != (n, 4):
        raise InvalidInputError(f"colors must have shape ({n}, 3), got {c.shape}")
    c = c[:, :3]
    if c.dtype == np.uint8:
        return c
    if np.issubdtype(c.dtype, np.integer):
        return np.clip(c, 0, 255).astype(np.uint8)
    return to_uint8(c)


def _fmt_rows(a, fmt, whole=False):
    """Text of a 2-D array, one row per line: ``fmt`` per value, or for the whole row (``whole``)."""
    if len(a) == 0:
        return ""
    line = fmt if whole else " ".join([fmt] * a.shape[1])
    # one %-format over the whole array: a third less CPU than formatting row by row
    return ((line + "\n") * len(a)) % tuple(np.asarray(a).ravel().tolist())


# ---------------------------------------------------------------------------------------------
def write_obj(path, vertices, triangles, *, uv=None, triangle_uv=None, texture=None, colors=None,
              material="face", precision=6):
    """Write a Wavefront OBJ, with texture coordinates and an optional texture image + ``.mtl``.

    Parameters
    ----------
    path : str or Path
        The ``.obj`` file. With a texture, ``<stem>.mtl`` and ``<stem>_texture.png`` (or the given
        image file's name) are written beside it.
    vertices : (N, 3) float, mm.
    triangles : (T, 3) int, 0-based, counter-clockwise seen from outside.
    uv : (U, 2) float, optional
        Texture coordinates in OBJ's convention (origin at the *bottom* left of the image, v up).
    triangle_uv : (T, 3) int, optional
        Per-corner ids into ``uv`` (0-based). Default: ``uv`` is per vertex (U == N).
    texture : (H, W, 3) image array (float [0, 1] sRGB or uint8), or path to an image file, optional
        Written (or copied) beside the OBJ and referenced by the material's ``map_Kd``.
    colors : (N, 3) float [0, 1] or uint8, optional
        Per-vertex colours as the common ``v x y z r g b`` extension (read by MeshLab, Blender).
    material : str
        Material name (``usemtl``) when a texture or ``.mtl`` is written.
    precision : int
        Decimal places of the coordinates.

    Returns
    -------
    Path of the OBJ.
    """
    path = Path(path)
    v, t = _check_mesh(vertices, triangles)
    n = len(v)
    uvs = tuv = None
    if uv is not None:
        uvs = np.asarray(uv, dtype=np.float64)
        if uvs.ndim != 2 or uvs.shape[1] != 2:
            raise InvalidInputError(f"uv must have shape (U, 2), got {uvs.shape}")
        if triangle_uv is None:
            if len(uvs) != n:
                raise InvalidInputError(f"uv has {len(uvs)} rows but the mesh {n} vertices; give triangle_uv")
            tuv = t
        else:
            tuv = np.asarray(triangle_uv, dtype=np.int64)
            if tuv.shape != t.shape or tuv.min() < 0 or tuv.max() >= len(uvs):
                raise InvalidInputError(f"triangle_uv must be ({len(t)}, 3) ids into uv (U={len(uvs)})")
    cols = _colors_u8(colors, n)

    mtl_name = tex_name = None
    if texture is not None:
        if uvs is None:
            raise InvalidInputError("a texture needs texture coordinates (uv)")
        mtl_name = path.stem + ".mtl"
        if isinstance(texture, (str, Path)):
            src = Path(texture)
            if not src.is_file():
                raise InvalidInputError(f"texture image not found: {src}")
            tex_name = src.name if src.parent.resolve() == path.parent.resolve() else path.stem + "_texture" + src.suffix
            if (path.parent / tex_name).resolve() != src.resolve():
                data = src.read_bytes()
                with atomic_write(path.parent / tex_name, "wb") as f:
                    f.write(data)
        else:
            tex_name = path.stem + "_texture.png"
            write_image(path.parent / tex_name, np.asarray(texture))
        with atomic_write(path.parent / mtl_name, "w") as f:
            f.write(f"# fxlab material\nnewmtl {material}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n"
                    f"map_Kd {tex_name}\n")

    fp = f"%.{int(precision)}f"
    parts = [f"# fxlab mesh: {n} vertices, {len(t)} triangles; units mm; x left, y up, z to the viewer\n"]
    if mtl_name:
        parts.append(f"mtllib {mtl_name}\n")
    vrows = v if cols is None else np.concatenate([v, cols / 255.0], axis=1)
    parts.append(_fmt_rows(vrows, "v " + " ".join([fp] * vrows.shape[1]), whole=True))
    if uvs is not None:
        parts.append(_fmt_rows(uvs, f"vt {fp} {fp}", whole=True))
    if mtl_name:
        parts.append(f"usemtl {material}\n")
    if uvs is not None:
        idx = np.stack([t + 1, tuv + 1], axis=2).reshape(len(t), 6)
        parts.append(_fmt_rows(idx, "f %d/%d %d/%d %d/%d", whole=True))
    else:
        parts.append(_fmt_rows(t + 1, "f %d %d %d", whole=True))
    with atomic_write(path, "w") as f:
        f.write("".join(parts))
    return path


def _obj_index(tok, count):
    i = int(tok)
    return count + i if i < 0 else i - 1


def read_obj_polygons(path):
    """Read an OBJ's polygons as they are (quads stay quads): fxlab's one OBJ parser.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict with ``vertices`` (N, 3) float64 (file unit), ``colors`` (N, 3) float64 or None
    (``v x y z r g b`` lines), ``polygons`` (P, 4) int64 (0-based, -1 pads triangles; polygons with more than
    4 corners are fanned into triangles), ``uv`` (U, 2) float64, ``polygon_uv`` (P, 4) int64 (-1
    where a corner has no uv), ``polygon_material`` (P,) int16 into ``material_names`` (sorted
    ``usemtl`` names; -1 before any ``usemtl``), ``material`` (the last ``usemtl`` name or None),
    ``mtllib`` (str or None).

    Raises
    ------
    MeshFileError
        Missing or unreadable file, a malformed line, or an index out of range (the message gives
        the line).
    """
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(f"mesh file not found: {path}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise MeshFileError(f"cannot read {path} as an OBJ text file: {e}") from None
    verts, cols, uvs, polys, puvs, pmat = [], [], [], [], [], []
    mats = {}
    current, material, mtllib = -1, None, None
    for lineno, line in enumerate(text.splitlines(), 1):
        p = line.split()
        if not p or p[0][0] == "#":
            continue
        key = p[0]
        try:
            if key == "v":
                verts.append((float(p[1]), float(p[2]), float(p[3])))
                if len(p) >= 7:
                    cols.append((float(p[4]), float(p[5]), float(p[6])))
            elif key == "vt":
                uvs.append((float(p[1]), float(p[2])))
            elif key == "f":
                nv, nt = len(verts), len(uvs)
                vi, ti = [], []
                for c in p[1:]:
                    q = c.split("/")
                    vi.append(_obj_index(q[0], nv))
                    ti.append(_obj_index(q[1], nt) if len(q) > 1 and q[1] else -1)
                if len(vi) < 3:
                    raise ValueError("a face needs at least 3 corners")
                if min(vi) < 0 or max(vi) >= nv:
                    raise ValueError(f"vertex index out of range (have {nv})")
                if max(ti) >= nt or (min(ti) < -1):
                    raise ValueError(f"uv index out of range (have {nt})")
                if len(vi) <= 4:
                    polys.append(vi + [-1] * (4 - len(vi)))
                    puvs.append(ti + [-1] * (4 - len(ti)))
                    pmat.append(current)
                else:
                    for k in range(1, len(vi) - 1):
                        polys.append([vi[0], vi[k], vi[k + 1], -1])
                        puvs.append([ti[0], ti[k], ti[k + 1], -1])
                        pmat.append(current)
            elif key == "usemtl":
                material = p[1] if len(p) > 1 else ""
                current = mats.setdefault(material, len(mats))
            elif key == "mtllib":
                mtllib = line.split(None, 1)[1].strip()
        except (ValueError, IndexError) as e:
            raise MeshFileError(f"{path}:{lineno}: malformed OBJ line {line[:60]!r} ({e})") from None
    names = sorted(mats)  # materials renumbered in sorted-name order (stable across exporters)
    remap = np.array([names.index(n) for n in sorted(mats, key=mats.get)] + [-1], np.int64)
    return {"vertices": np.asarray(verts, np.float64).reshape(-1, 3),
            "colors": np.asarray(cols, np.float64) if cols and len(cols) == len(verts) else None,
            "polygons": np.asarray(polys, np.int64).reshape(-1, 4),
            "uv": np.asarray(uvs, np.float64).reshape(-1, 2),
            "polygon_uv": np.asarray(puvs, np.int64).reshape(-1, 4),
            "polygon_material": remap[np.asarray(pmat, np.int64)].astype(np.int16),
            "material_names": names, "material": material, "mtllib": mtllib}


def read_obj(path):
    """Read a Wavefront OBJ: vertices, polygons (fan-triangulated), texture coordinates and texture.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    MeshData, 0-based indices; ``colors`` when vertices carry ``r g b``; ``texture`` from the
    ``mtllib``'s ``map_Kd`` when present.

    Raises
    ------
    MeshFileError
        Missing file, malformed line, or an index out of range.
    """
    path = Path(path)
    d = read_obj_polygons(path)
    P, PU = d["polygons"], d["polygon_uv"]
    quad = P[:, 3] >= 0
    tris = np.concatenate([P[:, :3], P[quad][:, [0, 2, 3]]])
    tuvs = np.concatenate([PU[:, :3], PU[quad][:, [0, 2, 3]]])
    order = np.argsort(np.concatenate([np.arange(len(P)), np.nonzero(quad)[0]]), kind="stable")
    tris, tuvs = tris[order], tuvs[order]  # both halves of a quad stay together, in file order
    has_uv = len(d["uv"]) > 0
    texture = None
    if d["mtllib"]:
        mp = path.parent / d["mtllib"]
        if mp.is_file():
            for ln in mp.read_text().splitlines():
                q = ln.split(None, 1)
                if len(q) == 2 and q[0] == "map_Kd":
                    texture = path.parent / q[1].strip()
    return MeshData(
        vertices=d["vertices"], triangles=tris,
        uv=d["uv"] if has_uv else None,
        triangle_uv=tuvs if has_uv and len(tris) and tuvs.min() >= 0 else None,
        colors=to_uint8(d["colors"]) if d["colors"] is not None else None, texture=texture,
        material=d["material"])


# ---------------------------------------------------------------------------------------------
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def write_ply(path, vertices, triangles, *, colors=None, normals=None, binary=True, comment=None):
    """Write a PLY mesh with optional per-vertex colours and normals.

    Parameters
    ----------
    path : str or Path
    vertices : (N, 3) float, mm (stored as float32).
    triangles : (T, 3) int, 0-based.
    colors : (N, 3) float in [0, 1] (display / sRGB values) or uint8, optional
        Stored as ``uchar red, green, blue``.
    normals : (N, 3) float, optional, stored as ``nx, ny, nz``.
    binary : bool
        ``binary_little_endian`` (default, compact) or ``ascii``.
    comment : str, optional, one header comment line.

    Returns
    -------
    Path of the file.
    """
    path = Path(path)
    v, t = _check_mesh(vertices, triangles)
    n = len(v)
    cols = _colors_u8(colors, n)
    nrm = None
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != (n, 3):
            raise InvalidInputError(f"normals must have shape ({n}, 3), got {nrm.shape}")
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    if nrm is not None:
        fields += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
    if cols is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(n, dtype=[(k, "<" + d) for k, d in fields])
    rec["x"], rec["y"], rec["z"] = v.T
    if nrm is not None:
        rec["nx"], rec["ny"], rec["nz"] = nrm.T
    if cols is not None:
        rec["red"], rec["green"], rec["blue"] = cols.T
    names = {"f4": "float", "u1": "uchar"}
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
              "comment fxlab mesh; units mm; x left, y up, z to the viewer"]
    if comment:
        header.append("comment " + " ".join(str(comment).split()))
    header.append(f"element vertex {n}")
    header += [f"property {names[d]} {k}" for k, d in fields]
    header += [f"element face {len(t)}", "property list uchar int vertex_indices", "end_header"]
    head = ("\n".join(header) + "\n").encode("ascii")
    with atomic_write(path, "wb") as f:
        f.write(head)
        if binary:
            f.write(rec.tobytes())
            faces = np.empty(len(t), dtype=[("n", "u1"), ("i", "<i4", (3,))])
            faces["n"] = 3
            faces["i"] = t
            f.write(faces.tobytes())
        else:
            lines = []
            for r in rec.tolist():
                lines.append(" ".join(("%d" % x) if isinstance(x, int) else repr(float(np.float32(x)))
                                      for x in r))
            f.write(("\n".join(lines) + ("\n" if lines else "")).encode("ascii"))
            f.write(_fmt_rows(np.concatenate([np.full((len(t), 1), 3), t], axis=1), "%d").encode("ascii"))
    return path


def _parse_ply_header(fh, path):
    first = fh.readline()
    if first.strip() != b"ply":
        raise MeshFileError(f"{path} is not a PLY file (first line {first[:20]!r})")
    fmt = None
    elements = []  # [name, count, [(prop, dtype) or (prop, ('list', count_t, item_t))]]
    comments = []
    while True:
        line = fh.readline()
        if not line:
            raise MeshFileError(f"{path}: PLY header has no end_header (truncated file?)")
        p = line.decode("ascii", "replace").split()
        if not p:
            continue
        if p[0] == "format":
            fmt = p[1]
        elif p[0] == "comment":
            comments.append(" ".join(p[1:]))
        elif p[0] == "element":
            elements.append([p[1], int(p[2]), []])
        elif p[0] == "property":
            if not elements:
                raise MeshFileError(f"{path}: PLY property before any element")
            if p[1] == "list":
                elements[-1][2].append((p[4], ("list", _PLY_TYPES[p[2]], _PLY_TYPES[p[3]])))
            else:
                elements[-1][2].append((p[2], _PLY_TYPES[p[1]]))
        elif p[0] == "end_header":
            break
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFileError(f"{path}: unsupported PLY format {fmt!r}")
    return fmt, elements, comments


def read_ply(path):
    """Read a PLY mesh (ASCII or binary): vertices, faces (fan-triangulated), colours, normals.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    MeshData (``colors`` uint8 when the file has ``red green blue``; ``normals`` with ``nx ny nz``).

    Raises
    ------
    MeshFileError
        Missing, truncated or malformed file.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(f"mesh file not found: {path}")
    data = {}
    with open(path, "rb") as fh:
        try:
            fmt, elements, comments = _parse_ply_header(fh, path)
        except KeyError as e:
            raise MeshFileError(f"{path}: unknown PLY property type {e}") from None
        body = fh.read()
    end = "<" if fmt == "binary_little_endian" else ">"
    pos = 0
    tokens = body.split() if fmt == "ascii" else None
    ti = 0
    try:
        for name, count, props in elements:
            lists = [(k, d) for k, d in props if isinstance(d, tuple)]
            if fmt == "ascii":
                if not lists:
                    w = len(props)
                    arr = np.asarray(tokens[ti:ti + w * count], dtype=np.float64).reshape(count, w)
                    ti += w * count
                    data[name] = {k: arr[:, j] for j, (k, _) in enumerate(props)}
                else:
                    rows = {k: [] for k, _ in props}
                    for _ in range(count):
                        for k, d in props:
                            if isinstance(d, tuple):
                                m = int(tokens[ti])
                                rows[k].append([int(x) for x in tokens[ti + 1:ti + 1 + m]])
                                ti += 1 + m
                            else:
                                rows[k].append(float(tokens[ti]))
                                ti += 1
                    data[name] = rows
            else:
                if not lists:
                    dt = np.dtype([(k, end + d) for k, d in props])
                    nbytes = dt.itemsize * count
                    if pos + nbytes > len(body):
                        raise MeshFileError(f"{path}: PLY body is shorter than its header says (truncated file?)")
                    rec = np.frombuffer(body, dtype=dt, count=count, offset=pos)
                    pos += nbytes
                    data[name] = {k: rec[k] for k, _ in props}
                elif len(props) == 1:
                    k, (_, ct, it) = props[0]
                    ctd, itd = np.dtype(end + ct), np.dtype(end + it)
                    # fast path: every face has the same corner count as the first one
                    m = int(np.frombuffer(body, ctd, 1, pos)[0]) if count else 0
                    dt = np.dtype([("n", ctd), ("i", itd, (m,))])
                    if count and pos + dt.itemsize * count <= len(body):
                        rec = np.frombuffer(body, dt, count, pos)
                        if np.all(rec["n"] == m):
                            data[name] = {k: rec["i"].astype(np.int64)}
                            pos += dt.itemsize * count
                            continue
                    rows = []
                    for _ in range(count):
                        mm = int(np.frombuffer(body, ctd, 1, pos)[0])
                        pos += ctd.itemsize
                        rows.append(np.frombuffer(body, itd, mm, pos).astype(np.int64).tolist())
                        pos += itd.itemsize * mm
                    data[name] = {k: rows}
                else:
                    raise MeshFileError(f"{path}: binary PLY element {name!r} mixes lists and scalars; "
                                        "not supported")
    except (ValueError, IndexError) as e:
        raise MeshFileError(f"{path}: malformed or truncated PLY body ({e})") from None
    vx = data.get("vertex")
    if vx is None or not all(k in vx for k in ("x", "y", "z")):
        raise MeshFileError(f"{path}: PLY file has no vertex x, y, z")
    v = np.stack([np.asarray(vx[k], np.float64) for k in "xyz"], axis=1)
    tris = np.zeros((0, 3), np.int64)
    fc = data.get("face", {})
    key = "vertex_indices" if "vertex_indices" in fc else ("vertex_index" if "vertex_index" in fc else None)
    if key is not None:
        faces = fc[key]
        if isinstance(faces, np.ndarray) and faces.ndim == 2 and faces.shape[1] == 3:
            tris = faces
        else:
            out = [[f[0], f[k], f[k + 1]] for f in faces for k in range(1, len(f) - 1)]
            tris = np.asarray(out, np.int64).reshape(-1, 3)
    if len(tris) and (tris.min() < 0 or tris.max() >= len(v)):
        raise MeshFileError(f"{path}: face vertex ids out of range [0, {len(v)})")
    cols = None
    if all(k in vx for k in ("red", "green", "blue")):
        cols = np.stack([np.asarray(vx[k]) for k in ("red", "green", "blue")], axis=1)
        cols = cols.astype(np.uint8) if cols.max() > 1.0 or np.issubdtype(cols.dtype, np.integer) else to_uint8(cols)
    nrm = None
    if all(k in vx for k in ("nx", "ny", "nz")):
        nrm = np.stack([np.asarray(vx[k], np.float64) for k in ("nx", "ny", "nz")], axis=1)
    return MeshData(vertices=v, triangles=tris, colors=cols, normals=nrm, comments=comments)


# ---------------------------------------------------------------------------------------------
def write_mesh(path, vertices, triangles, **kwargs):
    """Write ``.obj`` or ``.ply`` by the suffix of ``path`` (see :func:`write_obj`, :func:`write_ply`)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".obj":
        return write_obj(path, vertices, triangles, **kwargs)
    if suffix == ".ply":
        return write_ply(path, vertices, triangles, **kwargs)
    raise InvalidInputError(f"unknown mesh format {suffix!r} for {path}; use .obj or .ply")


def read_mesh(path):
    """Read ``.obj`` or ``.ply`` by the suffix of ``path``; returns :class:`MeshData`."""
    suffix = Path(path).suffix.lower()
    if suffix == ".obj":
        return read_obj(path)
    if suffix == ".ply":
        return read_ply(path)
    raise MeshFileError(f"unknown mesh format {suffix!r} for {path}; fxlab reads .obj and .ply")


def export_face(path, model, alpha=None, beta=None, gamma=None, *, vertices=None, texture=None,
                exclude_overlays=True, binary=True):
    """Export a model instance (geometry and sRGB-encoded albedo) as ``.ply`` or ``.obj``.

    Parameters
    ----------
    path : str or Path, ``.ply`` (vertex colours) or ``.obj`` (UVs, optional texture, vertex colours).
    model : MorphableModel
    alpha, beta, gamma : coefficient vectors (identity, expression, albedo), default zeros.
    vertices : (N, 3) mm, optional, overrides ``model.geometry(alpha, beta)`` (e.g. a fit result).
    texture : image or image path for the OBJ's ``map_Kd``, optional.
    exclude_overlays : bool
        Leave out the transparent overlay regions (``model.meta['overlay_regions']``, ICT's eye
        blend / occlusion / tear film), which look wrong as opaque surfaces.
    binary : bool, PLY encoding.

    Returns
    -------
    Path of the written file.
    """
    v = model.geometry(alpha, beta) if vertices is None else np.asarray(vertices, np.float64)
    if v.shape != (model.n_vertices, 3):
        raise InvalidInputError(f"vertices must have shape ({model.n_vertices}, 3), got {v.shape}")
    tri_keep = np.ones(model.n_triangles, bool)
    overlays = [r for r in model.meta.get("overlay_regions", []) if r in model.triangle_regions]
    if exclude_overlays and overlays:
        tri_keep[model.region_triangles(*overlays)] = False
    tris = model.triangles[tri_keep]
    colors = None
    if model.albedo_mean is not None:
        colors = linear_to_srgb(model.albedo(gamma))
    if Path(path).suffix.lower() == ".obj":
        uv = model.uv
        tuv = None if model.triangle_uv is None else model.triangle_uv[tri_keep]
        return write_obj(path, v, tris, uv=uv, triangle_uv=tuv if uv is not None else None,
                         texture=texture if uv is not None else None, colors=colors)
    return write_ply(path, v, tris, colors=colors, normals=model.vertex_normals(v), binary=binary,
                     comment=f"{model.name}")
