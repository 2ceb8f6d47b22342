"""Legacy VTK files (``.vtk``): a reader for the surface meshes 3D Slicer, VTK and meshio save.

Reads ``DATASET POLYDATA`` and ``DATASET UNSTRUCTURED_GRID`` (of surface cells) in ASCII
and BINARY (big-endian) encoding, both the classic cell layout of file versions up to 4.2
(``POLYGONS n size`` followed by ``k i1 .. ik`` records) and the ``OFFSETS``/``CONNECTIVITY``
layout of version 5.1. Polygons are split into triangle fans and triangle strips into
triangles; vertex and line cells are skipped; volume cells (tetrahedra, hexahedra, ...)
are refused. Point data: ``NORMALS`` (or a 3-component ``FIELD`` array named ``Normals``)
become the scan's normals, ``COLOR_SCALARS`` (or 3- and 4-component unsigned-char
``SCALARS``) its colours; other attributes are read past.

References
----------
VTK file formats, "Simple Legacy Formats" (Kitware, https://docs.vtk.org/en/latest/design_documents/VTKFileFormats.html).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ._common import _SPACE_TAG

#: legacy VTK data type names -> big-endian numpy dtypes
_TYPES = {
    "bit": ">u1", "unsigned_char": ">u1", "char": ">i1", "unsigned_short": ">u2", "short": ">i2",
    "unsigned_int": ">u4", "int": ">i4", "unsigned_long": ">u8", "long": ">i8", "float": ">f4",
    "double": ">f8", "vtktypeint64": ">i8", "vtktypeuint64": ">u8", "vtkidtype": ">i8",
}
_CELLS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS")
#: VTK cell types of unstructured grids: surface cells kept, point/line cells skipped
_FAN_TYPES = (5, 7, 9)      # triangle, polygon, quad (corners in order around the face)
_STRIP, _PIXEL = 6, 8       # triangle strip; pixel (corners 0 1 3 2 around the face)
_SKIPPED_TYPES = (1, 2, 3, 4)  # vertex, poly-vertex, line, poly-line


class _Cursor:
    """Reads keyword lines and data blocks (ASCII tokens or raw big-endian bytes) from a file's body."""

    def __init__(self, data: bytes, pos: int, binary: bool, path: Path) -> None:
        self.data, self.pos, self.binary, self.path = data, pos, binary, path

    def fail(self, what: str) -> InputError:
        return InputError(f"{self.path}: not a readable VTK file ({what})")

    def line(self) -> list[str] | None:
        """The next non-empty line's words, or None at the end."""
        while self.pos < len(self.data):
            end = self.data.find(b"\n", self.pos)
            end = len(self.data) if end < 0 else end
            raw = self.data[self.pos:end]
            self.pos = end + 1
            words = raw.decode("latin-1").split()
            if words:
                return words
        return None

    def array(self, count: int, vtk_type: str) -> np.ndarray:
        """``count`` values of a VTK type (float64 for real types, int64 for integers)."""
        dtype = _TYPES.get(vtk_type.lower())
        if dtype is None:
            raise self.fail(f"unknown data type {vtk_type!r}")
        if count < 0:
            raise self.fail("negative count")
        if self.binary and vtk_type.lower() == "bit":  # packed, 8 values a byte
            return np.unpackbits(self._take(-(-count // 8), np.uint8))[:count].astype(np.int64)
        if self.binary:
            out = self._take(count, dtype)
        else:
            out = self._tokens(count)
            try:
                out = out.astype(np.float64)
            except ValueError:
                raise self.fail("a value that is not a number") from None
        kind = np.dtype(dtype).kind
        if kind in "iu" and not self.binary and not (np.isfinite(out).all() and (out == np.round(out)).all()
                                                      and (np.abs(out) < 2.0**62).all()):
            raise self.fail(f"values that are not integers in a block of type {vtk_type}")
        return out.astype(np.int64) if kind in "iu" else out.astype(np.float64)

    def _take(self, count: int, dtype) -> np.ndarray:
        """The next ``count`` raw binary values of ``dtype`` (and the line end after them)."""
        size = count * np.dtype(dtype).itemsize
        if self.pos + size > len(self.data):
            raise self.fail("the file ends inside a data block")
        out = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += size
        if self.data[self.pos:self.pos + 1] == b"\n":
            self.pos += 1
        return out

    def _tokens(self, count: int) -> np.ndarray:
        """The next ``count`` whitespace-separated ASCII tokens (as a bytes array)."""
        if count == 0:
            return np.zeros(0, dtype="S1")
        toks: list[bytes] = []
        while len(toks) < count:
            if self.pos >= len(self.data):
                raise self.fail("the file ends inside a data block")
            # Whole lines (a keyword always starts a line, so a line never holds two sections'
            # values), many at once: a span of 2r bytes holds at most r values (each takes a
            # character and a separator), so the lines that end inside it are all this block's.
            end = self.data.find(b"\n", self.pos)
            end = len(self.data) if end < 0 else end
            nl = self.data.rfind(b"\n", self.pos, min(self.pos + 2 * (count - len(toks)), len(self.data)))
            end = max(end, nl)
            toks.extend(self.data[self.pos:end].split())
            self.pos = end + 1
        if len(toks) != count:
            raise self.fail("a data block has more values than its header says")
        return np.array(toks)


def _polys_to_triangles(counts: np.ndarray, conn: np.ndarray, strips: bool) -> np.ndarray:
    """Triangles of polygons (fans) or triangle strips given per-cell vertex counts and connectivity."""
    if len(counts) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = np.maximum(counts - 2, 0)
    cell = np.repeat(np.arange(len(counts)), ntri)
    k = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)  # triangle index within its cell
    s = starts[cell]
    if strips:
        a, b, c = conn[s + k], conn[s + k + 1], conn[s + k + 2]
        odd = k % 2 == 1  # every other strip triangle is wound the other way round
        a, b = np.where(odd, b, a), np.where(odd, a, b)
    else:
        a, b, c = conn[s], conn[s + k + 1], conn[s + k + 2]
    return np.stack([a, b, c], axis=1)


def _cells(cur: _Cursor, words: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell vertex counts and connectivity of one cell section (classic or 5.1 layout)."""
    try:
        n, size = int(words[1]), int(words[2])
    except (IndexError, ValueError):
        raise cur.fail(f"bad {words[0]} line") from None
    save = cur.pos
    nxt = cur.line()
    if nxt and nxt[0].upper() == "OFFSETS":  # version 5.1: n + 1 offsets, then the connectivity
        offsets = cur.array(n, nxt[1] if len(nxt) > 1 else "vtktypeint64")
        conn_words = cur.line()
        if not conn_words or conn_words[0].upper() != "CONNECTIVITY":
            raise cur.fail("OFFSETS without CONNECTIVITY")
        conn = cur.array(size, conn_words[1] if len(conn_words) > 1 else "vtktypeint64")
        counts = np.diff(offsets) if n else np.zeros(0, np.int64)
        if n and (offsets[0] != 0 or offsets[-1] != len(conn) or (counts < 0).any()):
            raise cur.fail("inconsistent cell offsets")
        return counts, conn
    cur.pos = save
    flat = cur.array(size, "int")
    counts = np.zeros(n, dtype=np.int64)
    keep = np.zeros(size, dtype=bool)
    i = 0
    # Each count's position depends on every earlier count. Meshes of one cell size (all
    # triangles, all quads) are checked for that layout at once; mixed cells take the walk.
    k0 = int(flat[0]) if size else 0
    if n and k0 >= 1 and size == (k0 + 1) * n and (flat[::k0 + 1] == k0).all():
        counts[:] = k0
        keep[:] = True
        keep[::k0 + 1] = False
        return counts, flat[keep]
    for c in range(n):
        if i >= size:
            raise cur.fail(f"{words[0]} data shorter than its header says")
        k = int(flat[i])
        if k < 0 or i + 1 + k > size:
            raise cur.fail(f"bad cell size {k} in {words[0]}")
        counts[c] = k
        keep[i + 1:i + 1 + k] = True
        i += 1 + k
    return counts, flat[keep]


def _attributes(cur: _Cursor, owner: str, count: int, out: dict) -> None:
    """Read the POINT_DATA / CELL_DATA attribute blocks that follow, keeping point normals and colours.

    ``owner`` and ``count``: the block just opened (``'point'`` or ``'cell'``) and its size;
    a later POINT_DATA or CELL_DATA line switches to the other.
    """
    while True:
        save = cur.pos
        words = cur.line()
        if words is None:
            return
        key = words[0].upper()
        n = count
        if key == "POINT_DATA":
            owner, count = "point", int(words[1])
        elif key == "CELL_DATA":
            owner, count = "cell", int(words[1])
        elif key == "NORMALS":
            arr = cur.array(3 * n, words[2] if len(words) > 2 else "float").reshape(-1, 3)
            if owner == "point":
                out["normals"] = arr
        elif key in ("VECTORS",):
            cur.array(3 * n, words[2] if len(words) > 2 else "float")
        elif key == "TENSORS":
            cur.array(9 * n, words[2] if len(words) > 2 else "float")
        elif key == "TEXTURE_COORDINATES":
            cur.array(int(words[2]) * n, words[3] if len(words) > 3 else "float")
        elif key == "SCALARS":
            ncomp = int(words[3]) if len(words) > 3 else 1
            lut = cur.line()
            if not lut or lut[0].upper() != "LOOKUP_TABLE":
                raise cur.fail("SCALARS without LOOKUP_TABLE")
            arr = cur.array(ncomp * n, words[2])
            if owner == "point" and ncomp in (3, 4) and words[2].lower() == "unsigned_char" and "colors" not in out:
                out["colors"] = arr.reshape(-1, ncomp)[:, :3] / 255.0
        elif key == "COLOR_SCALARS":
            ncomp = int(words[2])
            if cur.binary:
                arr = cur.array(ncomp * n, "unsigned_char") / 255.0
            else:
                arr = cur.array(ncomp * n, "float")
            if owner == "point" and ncomp >= 3:
                out["colors"] = arr.reshape(-1, ncomp)[:, :3]
        elif key == "LOOKUP_TABLE":
            size = int(words[2])
            if cur.binary:
                cur.array(4 * size, "unsigned_char")
            else:
                cur.array(4 * size, "float")
        elif key == "FIELD":
            for _ in range(int(words[2])):
                spec = cur.line()
                if spec is not None and spec[0].upper() == "METADATA":
                    _skip_metadata(cur)
                    spec = cur.line()
                if spec is None or len(spec) < 4:
                    raise cur.fail("bad FIELD array line")
                arr = cur.array(int(spec[1]) * int(spec[2]), spec[3])
                if (owner == "point" and spec[0].lower() == "normals" and int(spec[1]) == 3
                        and int(spec[2]) == n and "normals" not in out):
                    out["normals"] = arr.reshape(-1, 3)
        elif key == "METADATA":
            _skip_metadata(cur)
        elif key in _CELLS or key == "POINTS":
            cur.pos = save
            return
        else:
            raise cur.fail(f"unknown section {words[0]!r}")


def _skip_metadata(cur: _Cursor) -> None:
    """Skip a METADATA block (its lines up to the next blank line)."""
    while cur.pos < len(cur.data):
        end = cur.data.find(b"\n", cur.pos)
        end = len(cur.data) if end < 0 else end
        blank = not cur.data[cur.pos:end].strip()
        cur.pos = end + 1
        if blank:
            return


def read_vtk(path: str | Path) -> dict:
    """Read a legacy VTK polydata file.

    Parameters
    ----------
    path : str or Path
        ``.vtk`` file (``DATASET POLYDATA``, ASCII or BINARY).

    Returns
    -------
    dict
        ``vertices`` (N, 3) float64; ``faces`` (F, 3) int64 or None (no polygons: a point
        cloud); ``normals`` (N, 3) float64 when the file has point normals; ``colors``
        (N, 3) float64 in [0, 1] when it has point colours; ``space`` ('LPS', 'RAS') when
        the title line declares one (3D Slicer's ``SPACE=``).

    Raises
    ------
    InputError
        Not a legacy VTK file, another dataset type than polydata, a truncated or
        inconsistent file, or cells that index missing points.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "tri.vtk")
    >>> _ = open(p, "w").write("# vtk DataFile Version 4.2\\ntri\\nASCII\\nDATASET POLYDATA\\n"
    ...                        "POINTS 3 float\\n0 0 0 1 0 0 0 1 0\\nPOLYGONS 1 4\\n3 0 1 2\\n")
    >>> read_vtk(p)["faces"].tolist()
    [[0, 1, 2]]
    """
    path = Path(path)
    data = path.read_bytes()
    lines = data[:4096].split(b"\n", 3)  # version, title, encoding (the body is not copied)
    if len(lines) < 4 or not lines[0].lower().startswith(b"# vtk datafile"):
        raise InputError(f"{path}: not a legacy VTK file (no '# vtk DataFile' header)")
    encoding = lines[2].strip().upper()
    if encoding not in (b"ASCII", b"BINARY"):
        raise InputError(f"{path}: not a readable VTK file (encoding {encoding.decode('latin-1')!r})")
    pos = sum(len(ln) + 1 for ln in lines[:3])
    tag = _SPACE_TAG.search(lines[1])  # 3D Slicer's "3D Slicer output. SPACE=LPS" title
    cur = _Cursor(data, pos, encoding == b"BINARY", path)
    dataset = cur.line()
    if not dataset or dataset[0].upper() != "DATASET":
        raise cur.fail("no DATASET line")
    kind = dataset[1].upper() if len(dataset) > 1 else "?"
    if kind not in ("POLYDATA", "UNSTRUCTURED_GRID"):
        raise InputError(f"{path}: a VTK {kind} dataset; only surface meshes (POLYDATA, or an UNSTRUCTURED_GRID "
                         "of triangles and polygons) are read")
    out: dict = {}
    verts = None
    tris: list[np.ndarray] = []
    grid_cells = grid_types = None
    while True:
        words = cur.line()
        if words is None:
            break
        key = words[0].upper()
        try:
            if key == "POINTS":
                npts = int(words[1])
                verts = cur.array(3 * npts, words[2] if len(words) > 2 else "float").reshape(-1, 3)
            elif key == "CELLS" and kind == "UNSTRUCTURED_GRID":
                grid_cells = _cells(cur, words)
            elif key == "CELL_TYPES" and kind == "UNSTRUCTURED_GRID":
                grid_types = cur.array(int(words[1]), "int")
            elif key in _CELLS:
                counts, conn = _cells(cur, words)
                if key == "POLYGONS":
                    tris.append(_polys_to_triangles(counts, conn, strips=False))
                elif key == "TRIANGLE_STRIPS":
                    tris.append(_polys_to_triangles(counts, conn, strips=True))
            elif key in ("POINT_DATA", "CELL_DATA"):
                if verts is None:
                    raise cur.fail(f"{key} before POINTS")
                _attributes(cur, "point" if key == "POINT_DATA" else "cell", int(words[1]), out)
            elif key == "METADATA":
                _skip_metadata(cur)
            elif key == "FIELD":  # dataset-level field data
                for _ in range(int(words[2])):
                    spec = cur.line()
                    if spec is None or len(spec) < 4:
                        raise cur.fail("bad FIELD array line")
                    cur.array(int(spec[1]) * int(spec[2]), spec[3])
            else:
                raise cur.fail(f"unknown section {words[0]!r}")
        except InputError:
            raise
        except (IndexError, ValueError):
            raise cur.fail(f"bad {words[0]} line") from None
    if verts is None or len(verts) == 0:
        raise InputError(f"empty scan: {path} has no points")
    if grid_cells is not None:
        if grid_types is None or len(grid_types) != len(grid_cells[0]):
            raise cur.fail("CELLS without a CELL_TYPES section of the same length")
        tris += cell_triangles(*grid_cells, grid_types, path)
    faces = np.concatenate(tris) if tris else np.zeros((0, 3), np.int64)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(verts)):
        raise InputError(f"{path}: cells index points that are not in the file ({len(verts)} points)")
    for k in ("normals", "colors"):
        if k in out and len(out[k]) != len(verts):
            del out[k]
    out["vertices"] = verts
    out["faces"] = faces if len(faces) else None
    if tag:
        out["space"] = tag.group(1).decode()
    return out


def cell_triangles(counts: np.ndarray, conn: np.ndarray, types: np.ndarray, path: Path) -> list[np.ndarray]:
    """Triangles of an unstructured grid's surface cells, by VTK cell type (legacy and XML grids).

    Triangles, polygons and quads become fans, strips and pixels triangles; vertex and line
    cells are skipped; volume cells are an :class:`InputError` (``path`` names the file).
    """
    known = np.isin(types, (*_FAN_TYPES, _STRIP, _PIXEL, *_SKIPPED_TYPES))
    if not known.all():
        bad = sorted(set(types[~known].tolist()))
        raise InputError(f"{path}: a VTK grid of volume cells (cell types {bad[:5]}); only surface meshes are "
                         "read: extract the surface first")
    out = []
    for mask, strips in ((np.isin(types, _FAN_TYPES), False), (types == _STRIP, True)):
        if mask.any():
            out.append(_polys_to_triangles(counts[mask], conn[np.repeat(mask, counts)], strips=strips))
    pix = (types == _PIXEL) & (counts == 4)
    if pix.any():
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        q = conn[starts[pix][:, None] + np.arange(4)][:, [0, 1, 3, 2]]
        out.append(_polys_to_triangles(np.full(len(q), 4), q.ravel(), strips=False))
    return out
