"""Binary PLY triangle meshes read straight into numpy, without trimesh.

Most PLY scans (and every ``skin.ply`` anatoface writes) are one binary block of vertices with
scalar properties (position, normal, colour) and one of triangles as a list property: numpy reads
that as two structured arrays. :func:`read_binary_ply` takes exactly that layout and gives what
trimesh's reader gives for it (positions as float64, triangles as int64, the normals and colours
of the file's own vertex properties); for anything else (ASCII, polygons, texture coordinates,
further elements or properties, a size that does not match the header) it returns ``None`` and
the caller hands the file to trimesh, whose import alone costs more than reading a large scan.

Examples
--------
>>> import tempfile
>>> from anatoface.io.writers import write_ply
>>> p = Path(tempfile.mkdtemp()) / "t.ply"
>>> _ = write_ply(p, np.eye(3), np.array([[0, 1, 2]]), normals=np.eye(3))
>>> out = read_binary_ply(p)
>>> out["vertices"].tolist(), out["faces"].tolist(), out["normals"].shape
([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [[0, 1, 2]], (3, 3))
>>> read_binary_ply(p.with_name("missing.ply")) is None
True
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

#: PLY scalar types as numpy type codes (byte order added per file)
_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
          "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
#: vertex properties this reader takes (others, e.g. texture coordinates, go to trimesh)
_VERTEX_PROPERTIES = {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha"}
_ORDER = {"binary_little_endian": "<", "binary_big_endian": ">"}


def read_binary_ply(path: str | Path) -> dict | None:
    """A binary PLY triangle mesh as arrays, or ``None`` when the file is not of the simple layout.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict or None
        ``vertices`` (V, 3) float64, ``faces`` (F, 3) int64, and ``normals`` (V, 3) float64 /
        ``colors`` (V, 3) float64 in [0, 1] where the vertices carry ``nx ny nz`` /
        ``red green blue``, as :func:`anatoface.io.scans.read_scan` takes them from trimesh.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError:
        return None
    end = re.search(rb"end_header[ \t]*\r?\n", raw[:1 << 16])
    if not raw.startswith(b"ply") or end is None:
        return None
    order = None
    elements: list[tuple[str, int, list[list[str]]]] = []
    for line in raw[:end.start()].decode("latin-1").splitlines()[1:]:
        w = line.split()
        if not w or w[0] == "obj_info":
            continue
        if w[0] == "comment":
            if len(w) > 1 and w[1].lower() == "texturefile":
                return None
        elif w[0] == "format" and len(w) == 3 and w[2] == "1.0" and w[1] in _ORDER:
            order = _ORDER[w[1]]
        elif w[0] == "element" and len(w) == 3 and w[2].isdigit():
            elements.append((w[1], int(w[2]), []))
        elif w[0] == "property" and elements:
            elements[-1][2].append(w[1:])
        else:
            return None
    if order is None or [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, nv, vprops), (_, nf, fprops) = elements
    names = [p[-1] for p in vprops]
    if (nv == 0 or nf == 0 or any(len(p) != 2 or p[0] not in _TYPES for p in vprops)
            or not set(names) <= _VERTEX_PROPERTIES or len(set(names)) != len(names)
            or not {"x", "y", "z"} <= set(names) or not _all_or_none(names, ("nx", "ny", "nz"))
            or not _all_or_none(names, ("red", "green", "blue", "alpha"), need=("red", "green", "blue"))):
        return None
    if (len(fprops) != 1 or len(fprops[0]) != 4 or fprops[0][0] != "list"
            or fprops[0][3] not in ("vertex_indices", "vertex_index")
            or _TYPES.get(fprops[0][1], "f")[0] not in "iu" or _TYPES.get(fprops[0][2], "f")[0] not in "iu"):
        return None
    vdt = np.dtype([(n, order + _TYPES[t]) for t, n in vprops])
    fdt = np.dtype([("n", order + _TYPES[fprops[0][1]]), ("i", order + _TYPES[fprops[0][2]], (3,))])
    start = end.end()
    if len(raw) - start != nv * vdt.itemsize + nf * fdt.itemsize:  # polygons, trailing data: not this layout
        return None
    v = np.frombuffer(raw, vdt, count=nv, offset=start)
    f = np.frombuffer(raw, fdt, count=nf, offset=start + nv * vdt.itemsize)
    if (f["n"] != 3).any():
        return None
    faces = f["i"].astype(np.int64)
    if faces.min() < 0 or faces.max() >= nv:
        return None  # trimesh names the problem
    out: dict = {"vertices": np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64), "faces": faces}
    if {"nx", "ny", "nz"} <= set(names):
        out["normals"] = np.column_stack([v[n] for n in ("nx", "ny", "nz")]).astype(np.float64)
    if {"red", "green", "blue"} <= set(names):
        c = np.column_stack([v[n] for n in ("red", "green", "blue")]).astype(np.float64)
        out["colors"] = c / 255.0 if v["red"].dtype.kind in "iu" or c.max() > 1 else c
    return out


def _all_or_none(names: list[str], group: tuple[str, ...], need: tuple[str, ...] | None = None) -> bool:
    """None of ``group`` among ``names``, or at least ``need`` (default: the whole group)."""
    present = set(group) & set(names)
    return not present or set(need or group) <= present


__all__ = ["read_binary_ply"]
