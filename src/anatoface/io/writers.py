"""Mesh writers: PLY (binary or ASCII), OBJ (+ MTL + texture), legacy VTK, and a dispatcher.

Vertex order is written exactly as given (no merging, no reordering), so a mesh in
the prototype's topology stays in dense correspondence. Coordinates are written at
full float64 precision (PLY ``double``, OBJ ``%.17g``), so a write→read round trip
returns the same numbers. Every file is written atomically (temporary file in the
same folder, then :func:`os.replace`).
"""

from __future__ import annotations

import io
import logging
import shutil
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_open, atomic_write_bytes, atomic_write_text
from ._arrays import as_colors, as_faces, as_points
from ._image import encode_png, texture_bytes
from ._warn import warn
from .gltf import write_glb
from .scans import check_space

log = logging.getLogger(__name__)

MESH_WRITE_SUFFIXES = (".obj", ".ply", ".glb", ".vtk")


def _check_common(vertices, faces, normals, colors):
    v = as_points("vertices", vertices)
    n = len(v)
    f = None if faces is None else as_faces("faces", faces, n)
    if f is not None and len(f) == 0:
        f = None
    nr = None
    if normals is not None:
        nr = as_points("normals", normals)
        if nr.shape != (n, 3):
            raise InputError(f"`normals` should have shape ({n}, 3), shape is {nr.shape}")
    c = None if colors is None else as_colors("colors", colors, n)[:, :3]
    return v, f, nr, c


def _point_data(point_data, n: int) -> dict[str, np.ndarray]:
    """``point_data`` checked: name (a plain identifier) -> (n,) float64 or int."""
    out: dict[str, np.ndarray] = {}
    for key, arr in (point_data or {}).items():
        if not (isinstance(key, str) and key.isidentifier() and key.isascii()):
            raise InputError(f"`point_data` names should be plain identifiers (letters, digits, _), got {key!r}")
        a = np.asarray(arr)
        if a.shape != (n,) or a.dtype.kind not in "biuf":
            raise InputError(f"`point_data[{key!r}]` should be {n} numbers (one per vertex), shape is {a.shape}")
        out[key] = a.astype(np.int32) if a.dtype.kind in "biu" else a.astype(np.float64)
    return out


_MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


def _check_units(units: str | None) -> None:
    if units is not None and units not in ("mm", "cm", "m"):
        raise InputError(f"`units` should be 'mm', 'cm', 'm' or None, got {units!r}")


def write_ply(path: str | Path, vertices, faces=None, *, colors=None, normals=None,
              binary: bool = True, space: str | None = None, units: str | None = "mm",
              point_data=None) -> Path:
    """Write a mesh or point cloud as PLY, keeping vertex order exactly.

    Parameters
    ----------
    path : str or Path
    vertices : (V, 3) float
        Positions, mm, written as ``double``.
    faces : (F, 3) int, optional
        Triangles (``int`` indices); omitted for a point cloud.
    colors : (V, 3) float in [0, 1] or uint8, optional
        Written as ``uchar red green blue`` (quantised to 1/255).
    normals : (V, 3) float, optional
        Written as ``double nx ny nz``.
    binary : bool
        ``binary_little_endian`` (default) or ``ascii``.
    space : {'LPS', 'RAS'} or None
        Written as 3D Slicer's ``comment SPACE=...`` header line (the anatomical coordinate
        system of the coordinates, as the scan declared it); ``None``: no such line.
    units : {'mm', 'cm', 'm'} or None
        The length unit of the coordinates, written as a ``comment UNITS=...`` header line
        (the numbers are written as given); ``None``: no such line.
    point_data : dict of str to (V,) numbers, optional
        Further per-vertex properties (``int`` for integer arrays, ``double`` otherwise),
        e.g. ``observed`` (1 where the fit found scan data) and ``distance_mm``.

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "tri.ply")
    >>> _ = write_ply(p, np.eye(3), [[0, 1, 2]])
    >>> open(p, "rb").read(3)
    b'ply'
    """
    path = Path(path)
    check_space(space)
    _check_units(units)
    v, f, nr, c = _check_common(vertices, faces, normals, colors)
    extra = _point_data(point_data, len(v))
    if f is not None and v.shape[0] > np.iinfo(np.int32).max:
        raise InputError("`vertices`: too many vertices for 32-bit PLY indices")
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    cols = [v]
    if nr is not None:
        fields += [("nx", "<f8"), ("ny", "<f8"), ("nz", "<f8")]
        cols.append(nr)
    if c is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        cols.append(np.clip(np.round(c * 255.0), 0, 255))
    for key, a in extra.items():
        fields.append((key, "<i4" if a.dtype.kind == "i" else "<f8"))
        cols.append(a[:, None])
    ply_type = {"<f8": "double", "u1": "uchar", "<i4": "int"}
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
              "comment written by anatoface", *([f"comment SPACE={space}"] if space else []),
              *([f"comment UNITS={units}"] if units else []), f"element vertex {len(v)}"]
    header += [f"property {ply_type[t]} {name}" for name, t in fields]
    if f is not None:
        header += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    head = ("\n".join(header) + "\n").encode("ascii")
    with atomic_open(path, "wb") as fh:
        fh.write(head)
        if binary:
            rec = np.empty(len(v), dtype=np.dtype(fields))
            k = 0
            for block in cols:
                for j in range(block.shape[1]):
                    rec[fields[k][0]] = block[:, j]
                    k += 1
            fh.write(rec.tobytes())
            if f is not None:
                frec = np.empty(len(f), dtype=np.dtype([("n", "u1"), ("v", "<i4", (3,))]))
                frec["n"] = 3
                frec["v"] = f
                fh.write(frec.tobytes())
        else:
            buf = io.StringIO()
            fmt = " ".join(["%.17g"] * (3 + (3 if nr is not None else 0)) + ["%d"] * (3 if c is not None else 0)
                           + ["%d" if a.dtype.kind == "i" else "%.17g" for a in extra.values()])
            np.savetxt(buf, np.column_stack(cols), fmt=fmt)
            if f is not None:
                np.savetxt(buf, f, fmt="3 %d %d %d")
            fh.write(buf.getvalue().encode("ascii"))
    log.info("wrote %s (%d vertices, %d faces)", path, len(v), 0 if f is None else len(f))
    return path


def write_obj(path: str | Path, vertices, faces, *, uv=None, texture=None, normals=None,
              colors=None, corner_uv=None, space: str | None = None, units: str | None = "mm") -> Path:
    """Write a mesh as Wavefront OBJ, with an MTL file and the texture beside it.

    Parameters
    ----------
    path : str or Path
        Output ``.obj``; the material goes to ``<stem>.mtl`` and the texture to
        ``<stem>.png`` / ``<stem>.jpg`` in the same folder.
    vertices : (V, 3) float
        Positions, mm (``%.17g``: exact round trip).
    faces : (F, 3) int or None
        Triangles; ``None`` writes vertices only.
    uv : (V, 2) float, optional
        One texture coordinate per vertex (OBJ convention); ``vt`` k belongs to vertex k.
    texture : str, Path or (H, W, 3|4) uint8 array, optional
        Copied (PNG/JPEG) or encoded (array, other formats) as the ``map_Kd`` image.
        Needs ``uv`` or ``corner_uv``.
    normals : (V, 3) float, optional
        Per-vertex ``vn``.
    colors : (V, 3) float in [0, 1] or uint8, optional
        Written as ``v x y z r g b``.
    corner_uv : (F, 3, 2) float, optional
        Per-corner texture coordinates; overrides ``uv`` for the faces. When every vertex
        has one coordinate at all its corners they are written one ``vt`` per ``v`` (as
        ``uv``), which common readers (trimesh, meshio, VTK, Blender) load without
        reordering or splitting the vertices. A layout with UV seams is written with
        its seams and a warning: those readers then split the seam vertices, and the
        file no longer lists the vertices in correspondence order for them (write PLY or
        VTK, or pass ``uv``, when the order matters).
    space : {'LPS', 'RAS'} or None
        Written as 3D Slicer's ``# SPACE=...`` header comment (the anatomical coordinate
        system of the coordinates); ``None``: no such line.
    units : {'mm', 'cm', 'm'} or None
        Length unit of the coordinates, written as a ``# UNITS=...`` comment.

    Returns
    -------
    Path
    """
    path = Path(path)
    check_space(space)
    _check_units(units)
    v, f, nr, c = _check_common(vertices, faces, normals, colors)
    n = len(v)
    vt = None
    ft = None
    if corner_uv is not None:
        if f is None:
            raise InputError("`corner_uv` needs `faces`")
        cu = np.asarray(corner_uv, dtype=np.float64)
        if cu.shape != (len(f), 3, 2) or not np.isfinite(cu).all():
            raise InputError(f"`corner_uv` should be finite with shape ({len(f)}, 3, 2), shape is {cu.shape}")
        per_vertex = np.zeros((n, 2))
        per_vertex[f.reshape(-1)] = cu.reshape(-1, 2)
        if np.array_equal(per_vertex[f], cu):  # no seams: one vt per v keeps the order in every reader
            vt, ft = per_vertex, f
        else:
            vt, inv = np.unique(cu.reshape(-1, 2), axis=0, return_inverse=True)
            ft = inv.reshape(-1, 3)
            seam = int(np.any(per_vertex[f] != cu, axis=2).sum())
            warn(f"{path.name}: the UV layout has seams ({seam} corners differ from their vertex's UV), so "
                 "trimesh, meshio and VTK split the seam vertices on reading and lose the vertex order; "
                 "write PLY or VTK (or one UV per vertex) where correspondence matters")
    elif uv is not None:
        vt = as_points("uv", uv, width=2)
        if vt.shape != (n, 2):
            raise InputError(f"`uv` should have shape ({n}, 2), shape is {vt.shape}")
        ft = f
    if texture is not None and vt is None:
        raise InputError("`texture` needs `uv` or `corner_uv`")

    folder = path.parent
    mtl_name = None
    if texture is not None:
        if isinstance(texture, (str, Path)):
            src = Path(texture)
            data, _, suffix = texture_bytes(src)
            tex_name = path.stem + suffix
            dest = folder / tex_name
            if not (dest.exists() and src.exists() and dest.resolve() == src.resolve()):
                if suffix == src.suffix.lower() or (suffix == ".jpg" and src.suffix.lower() == ".jpeg"):
                    with atomic_open(dest, "wb") as fh, open(src, "rb") as sf:
                        shutil.copyfileobj(sf, fh)
                else:
                    atomic_write_bytes(dest, data)
        else:
            tex_name = path.stem + ".png"
            atomic_write_bytes(folder / tex_name, encode_png(np.asarray(texture)))
        mtl_name = path.stem + ".mtl"
        atomic_write_text(folder / mtl_name, (
            "# written by anatoface\n"
            "newmtl material_0\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nNs 0\nillum 1\n"
            f"map_Kd {tex_name}\n"))

    buf = io.StringIO()
    buf.write("# written by anatoface\n")
    if units:
        buf.write(f"# UNITS={units}\n")
    if space:
        buf.write(f"# SPACE={space}\n")  # 3D Slicer's coordinate-system tag
    if mtl_name:
        buf.write(f"mtllib {mtl_name}\n")
    if c is not None:
        np.savetxt(buf, np.column_stack([v, c]), fmt="v %.17g %.17g %.17g %.9g %.9g %.9g")
    else:
        np.savetxt(buf, v, fmt="v %.17g %.17g %.17g")
    if vt is not None:
        np.savetxt(buf, vt, fmt="vt %.17g %.17g")
    if nr is not None:
        np.savetxt(buf, nr, fmt="vn %.17g %.17g %.17g")
    if f is not None:
        if mtl_name:
            buf.write("usemtl material_0\n")
        f1 = f + 1
        if vt is not None and nr is not None:
            t1 = ft + 1
            cols = np.stack([f1, t1, f1], axis=2).reshape(len(f), 9)
            np.savetxt(buf, cols, fmt="f %d/%d/%d %d/%d/%d %d/%d/%d")
        elif vt is not None:
            cols = np.stack([f1, ft + 1], axis=2).reshape(len(f), 6)
            np.savetxt(buf, cols, fmt="f %d/%d %d/%d %d/%d")
        elif nr is not None:
            cols = np.stack([f1, f1], axis=2).reshape(len(f), 6)
            np.savetxt(buf, cols, fmt="f %d//%d %d//%d %d//%d")
        else:
            np.savetxt(buf, f1, fmt="f %d %d %d")
    atomic_write_text(path, buf.getvalue())
    log.info("wrote %s (%d vertices, %d faces%s)", path, n, 0 if f is None else len(f),
             f", texture {mtl_name}" if mtl_name else "")
    return path


def write_vtk(path: str | Path, vertices, faces=None, *, normals=None, colors=None, binary: bool = True,
              space: str | None = None, units: str | None = "mm", point_data=None) -> Path:
    """Write a mesh or point cloud as legacy VTK polydata (version 4.2, as 3D Slicer writes models).

    Parameters
    ----------
    path : str or Path
    vertices : (V, 3) float
        mm; written as ``double`` (exact round trip).
    faces : (F, 3) int, optional
        Triangles (``POLYGONS``); without them the points are written alone.
    normals : (V, 3) float, optional
        Point ``NORMALS``.
    colors : (V, 3) float in [0, 1] or uint8, optional
        Point ``COLOR_SCALARS`` (8 bits per channel in binary files).
    binary : bool
        Big-endian binary (default) or ASCII.
    space : {'LPS', 'RAS'} or None
        Written as 3D Slicer's ``SPACE=`` tag in the title line, so that Slicer places the
        mesh in that anatomical coordinate system (``None``: no tag; Slicer then assumes LPS).
    units : {'mm', 'cm', 'm'} or None
        Length unit of the coordinates: a ``UNITS=`` tag in the title line and a one-value
        field ``mm_per_unit`` of the dataset (1, 10 or 1000; ParaView shows it as field data).
    point_data : dict of str to (V,) numbers, optional
        Further point scalars (``int`` or ``double``), e.g. ``observed`` and ``distance_mm``: the
        first as ``SCALARS`` (the active scalars), the others in a ``FIELD`` (so that VTK's reader,
        which keeps one ``SCALARS`` block, keeps them all, and ITK's reader, which refuses a
        ``POINT_DATA`` section that opens with a ``FIELD``, reads the mesh).

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile, os
    >>> from anatoface.io import read_scan
    >>> p = os.path.join(tempfile.mkdtemp(), "tri.vtk")
    >>> _ = write_vtk(p, [[0., 0, 0], [50, 0, 0], [0, 50, 0]], [[0, 1, 2]], space="RAS")
    >>> s = read_scan(p)
    >>> s.faces.tolist(), s.space
    ([[0, 1, 2]], 'RAS')
    """
    check_space(space)
    _check_units(units)
    v, f, nr, c = _check_common(vertices, faces, normals, colors)
    extra = _point_data(point_data, len(v))

    def block(a: np.ndarray, dtype: str) -> bytes:
        if binary:
            return np.ascontiguousarray(a, dtype=dtype).tobytes() + b"\n"
        fmt = "%.17g" if np.dtype(dtype).kind == "f" else "%d"
        buf = io.StringIO()
        np.savetxt(buf, np.asarray(a).reshape(len(a), -1), fmt=fmt)
        return buf.getvalue().encode()

    title = "anatoface" + (f" UNITS={units}" if units else "") + (f" SPACE={space}" if space else "")
    parts = [f"# vtk DataFile Version 4.2\n{title}\n{'BINARY' if binary else 'ASCII'}\nDATASET POLYDATA\n".encode()]
    if units:  # the unit as a number too, in the dataset's field data (readers keep numeric fields)
        parts += [b"FIELD FieldData 1\nmm_per_unit 1 1 double\n",
                  block(np.array([[_MM_PER_UNIT[units]]]), ">f8")]
    parts += [f"POINTS {len(v)} double\n".encode(), block(v, ">f8")]
    if f is not None:
        cells = np.column_stack([np.full(len(f), 3, dtype=np.int64), f])
        parts += [f"POLYGONS {len(f)} {cells.size}\n".encode(), block(cells, ">i4")]
    if nr is not None or c is not None or extra:
        parts.append(f"POINT_DATA {len(v)}\n".encode())
    if extra:  # the first as SCALARS (ITK's reader refuses POINT_DATA that opens with a FIELD),
        # the others as a field of arrays (VTK's reader keeps only the first SCALARS block of several)
        arrays = [(key, *(("int", ">i4") if a.dtype.kind == "i" else ("double", ">f8")), a)
                  for key, a in extra.items()]
        key, kind, dt, a = arrays[0]
        parts += [f"SCALARS {key} {kind} 1\nLOOKUP_TABLE default\n".encode(), block(a[:, None], dt)]
        if len(arrays) > 1:
            parts.append(f"FIELD FieldData {len(arrays) - 1}\n".encode())
        for key, kind, dt, a in arrays[1:]:
            parts += [f"{key} 1 {len(v)} {kind}\n".encode(), block(a[:, None], dt)]
    if nr is not None:
        parts += [b"NORMALS Normals double\n", block(nr, ">f8")]
    if c is not None:
        parts.append(b"COLOR_SCALARS Colors 3\n")
        parts.append(block(np.clip(np.rint(c * 255), 0, 255), ">u1") if binary else block(c, ">f8"))
    with atomic_open(path, "wb") as fh:
        fh.write(b"".join(parts))
    return Path(path)


def write_mesh(path: str | Path, vertices, faces=None, *, normals=None, uv=None, texture=None,
               colors=None, corner_uv=None, morph_targets=None, animation=None,
               binary: bool = True) -> Path:
    """Write a mesh, choosing the format from the extension (``.obj``, ``.ply``, ``.glb``, ``.vtk``).

    Parameters
    ----------
    path : str or Path
    vertices : (V, 3) float
        mm.
    faces : (F, 3) int, optional
    normals, uv, texture, colors, corner_uv
        As in :func:`write_obj` / :func:`write_ply` / :func:`anatoface.io.write_glb`.
    morph_targets, animation
        GLB only (see :func:`anatoface.io.write_glb`).
    binary : bool
        PLY and VTK only.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Unknown extension, or an option the format cannot store (e.g. a texture in PLY,
        morph targets in OBJ).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    given = {k for k, val in {"normals": normals, "uv": uv, "texture": texture, "colors": colors,
                             "corner_uv": corner_uv, "morph_targets": morph_targets,
                             "animation": animation}.items() if val is not None}
    supported = {
        ".ply": {"normals", "colors"},
        ".vtk": {"normals", "colors"},
        ".obj": {"normals", "uv", "texture", "colors", "corner_uv"},
        ".glb": {"normals", "uv", "texture", "colors", "morph_targets", "animation"},
    }
    if suffix not in supported:
        raise InputError(f"{path}: unknown mesh format {suffix or '(no extension)'!r}; "
                         f"expected one of {', '.join(MESH_WRITE_SUFFIXES)}")
    extra = sorted(given - supported[suffix])
    if extra:
        raise InputError(f"{suffix} files cannot store {', '.join(extra)}; "
                         f"use {'.glb' if 'morph_targets' in extra or 'animation' in extra else '.obj'}")
    if suffix == ".ply":
        return write_ply(path, vertices, faces, colors=colors, normals=normals, binary=binary)
    if suffix == ".vtk":
        return write_vtk(path, vertices, faces, colors=colors, normals=normals, binary=binary)
    if suffix == ".obj":
        return write_obj(path, vertices, faces, uv=uv, texture=texture, normals=normals,
                         colors=colors, corner_uv=corner_uv)
    return write_glb(path, vertices, faces, normals=normals, uv=uv, texture=texture,
                     vertex_colors=colors, morph_targets=morph_targets, animation=animation)
