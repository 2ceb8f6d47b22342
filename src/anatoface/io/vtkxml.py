"""VTK XML surface meshes (``.vtp`` PolyData, ``.vtu`` UnstructuredGrid of surface cells).

What VTK, ParaView and 3D Slicer write: ``ascii``, inline ``binary`` (base64) and
``appended`` data (raw, or base64 as VTK's XML writers write it by default), uncompressed or compressed block by block
(``vtkZLibDataCompressor``; ``vtkLZMADataCompressor`` too, through the standard
library), either byte order, ``UInt32`` or ``UInt64`` headers. Polygons become
triangle fans, triangle strips triangles; vertex and line cells are skipped, volume
cells refused. Point ``Normals`` (the PointData's ``Normals`` attribute, or an array of
that name) become the scan's normals, 3- or 4-component ``UInt8`` point arrays
(``RGB``, ``Colors``, or the ``Scalars`` attribute) its colours; a ``SPACE`` field-data
string (as 3D Slicer writes) its coordinate system.

References
----------
VTK file formats, "XML File Formats" (Kitware,
https://docs.vtk.org/en/latest/vtk_file_formats/vtkxml_file_format.html).
"""

from __future__ import annotations

import base64
import binascii
import lzma
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np

from ..errors import InputError
from ._xml import parse_xml
from .limits import current_limits
from .vtk import _polys_to_triangles, cell_triangles

_TYPES = {"Int8": "i1", "UInt8": "u1", "Int16": "i2", "UInt16": "u2", "Int32": "i4", "UInt32": "u4",
          "Int64": "i8", "UInt64": "u8", "Float32": "f4", "Float64": "f8"}
_DECOMPRESS = {"vtkZLibDataCompressor": zlib.decompress, "vtkLZMADataCompressor": lzma.decompress}


class _Decoder:
    """Decodes the DataArrays of one file (its byte order, header type, compressor and appended block)."""

    def __init__(self, root: ET.Element, appended: bytes | None, appended_base64: bool, path: Path) -> None:
        self.path = path
        self.order = ">" if root.get("byte_order", "LittleEndian") == "BigEndian" else "<"
        self.header = np.dtype(self.order + ("u8" if root.get("header_type", "UInt32") == "UInt64" else "u4"))
        comp = root.get("compressor")
        if comp and comp not in _DECOMPRESS:
            raise InputError(f"{path}: VTK XML data compressed with {comp}, which anatoface cannot read; "
                             "save the file uncompressed or with zlib")
        self.decompress = _DECOMPRESS.get(comp) if comp else None
        self.appended, self.appended_base64 = appended, appended_base64

    def fail(self, what: str) -> InputError:
        return InputError(f"{self.path}: not a readable VTK XML file ({what})")

    def array(self, el: ET.Element) -> np.ndarray:
        """A DataArray's values, (n, components) for several components."""
        kind = _TYPES.get(el.get("type", ""))
        if kind is None:
            raise self.fail(f"DataArray of type {el.get('type')!r}")
        dtype = np.dtype(self.order + kind)
        ncomp = int(el.get("NumberOfComponents", "1"))
        fmt = el.get("format", "ascii")
        if fmt == "ascii":
            try:
                out = np.array((el.text or "").split(), dtype=np.float64)
            except ValueError:
                raise self.fail("an ASCII value that is not a number") from None
        elif fmt == "binary":
            out = np.frombuffer(self._inline((el.text or "").strip().encode("ascii", "replace")), dtype=dtype)
        elif fmt == "appended":
            if self.appended is None:
                raise self.fail("an appended DataArray without AppendedData")
            out = np.frombuffer(self._appended(int(el.get("offset", "0"))), dtype=dtype)
        else:
            raise self.fail(f"DataArray format {fmt!r}")
        if dtype.kind in "iu" and fmt == "ascii" and not (np.isfinite(out).all() and (out == np.round(out)).all()
                                                           and (np.abs(out) < 2.0**62).all()):
            raise self.fail(f"values that are not integers in a DataArray of type {el.get('type')}")
        out = out.astype(np.int64) if dtype.kind in "iu" else out.astype(np.float64)
        if ncomp > 1:
            if out.size % ncomp:
                raise self.fail(f"{out.size} values for {ncomp} components")
            out = out.reshape(-1, ncomp)
        return out

    def _b64(self, text: bytes) -> bytes:
        try:
            return base64.b64decode(text, validate=False)
        except (binascii.Error, ValueError):
            raise self.fail("bad base64 data") from None

    def _inline(self, text: bytes) -> bytes:
        """Inline base64: the header and the data are encoded apart (VTK) or together."""
        hs = self.header.itemsize
        if self.decompress is None:
            head_len = hs
        else:
            first = self._b64(text[:4 * hs])  # three header integers: a whole number of base64 groups
            if len(first) < 3 * hs:
                raise self.fail("truncated compression header")
            head_len = hs * (3 + int(np.frombuffer(first[:hs], self.header)[0]))
        chars = -(-head_len // 3) * 4
        if head_len % 3 and text[chars - 1:chars] == b"=":  # the header was encoded on its own
            head, body = self._b64(text[:chars]), self._b64(text[chars:])
        else:
            both = self._b64(text)
            head, body = both[:head_len], both[head_len:]
        return self._payload(head, body)

    def _appended(self, offset: int) -> bytes:
        data, hs = self.appended, self.header.itemsize
        assert data is not None
        if self.appended_base64:
            return self._appended_b64(offset)
        if self.decompress is None:
            n = int(np.frombuffer(data, self.header, count=1, offset=offset)[0]) if offset + hs <= len(data) else -1
            if n < 0 or offset + hs + n > len(data):
                raise self.fail("appended data shorter than its header says")
            return data[offset + hs:offset + hs + n]
        if offset + 3 * hs > len(data):
            raise self.fail("appended data shorter than its header says")
        nb = int(np.frombuffer(data, self.header, count=1, offset=offset)[0])
        head_len = hs * (3 + nb)
        if offset + head_len > len(data):
            raise self.fail("appended data shorter than its header says")
        head = data[offset:offset + head_len]
        sizes = np.frombuffer(head, self.header)[3:]
        return self._payload(head, data[offset + head_len:offset + head_len + int(sizes.sum())])

    def _appended_b64(self, offset: int) -> bytes:
        """An array of base64 AppendedData (VTK's writer default): ``offset`` counts characters.

        VTK encodes the header and the data of each array as two base64 runs; a writer that
        encodes them as one run is read too.
        """
        text, hs = self.appended, self.header.itemsize
        assert text is not None

        def chars(nbytes: int) -> int:
            return -(-nbytes // 3) * 4

        first = self._b64(text[offset:offset + chars(hs)])
        if len(first) < hs:
            raise self.fail("appended data shorter than its header says")
        head_len = hs if self.decompress is None else hs * (3 + int(np.frombuffer(first[:hs], self.header)[0]))
        hc = chars(head_len)
        if self.decompress is not None:
            got = self._b64(text[offset:offset + hc])
            if len(got) < head_len:
                raise self.fail("appended data shorter than its header says")
            sizes = np.frombuffer(got[:head_len], self.header)[3:]
            body_len = int(sizes.sum())
        else:
            body_len = int(np.frombuffer(first[:hs], self.header)[0])
        if head_len % 3 == 0 or text[offset + hc - 1:offset + hc] == b"=":  # two runs (VTK)
            head = self._b64(text[offset:offset + hc])[:head_len]
            body = self._b64(text[offset + hc:offset + hc + chars(body_len)])
        else:  # one run
            both = self._b64(text[offset:offset + chars(head_len + body_len)])
            head, body = both[:head_len], both[head_len:]
        if len(head) < head_len or len(body) < body_len:
            raise self.fail("appended data shorter than its header says")
        return self._payload(head, body)

    def _payload(self, head: bytes, body: bytes) -> bytes:
        """The uncompressed bytes of an array from its header and the bytes after it."""
        h = np.frombuffer(head, self.header)
        if self.decompress is None:
            n = int(h[0])
            if n > len(body):
                raise self.fail("binary data shorter than its header says")
            return body[:n]
        nb, sizes = int(h[0]), h[3:].astype(np.int64)
        if len(sizes) != nb or sizes.sum() > len(body):
            raise self.fail("compressed data shorter than its header says")
        ends = np.cumsum(sizes)
        block = max(int(h[1]), 1)  # each block expands to at most this (the last to h[2], when set)
        lim = current_limits()
        if nb * block > lim.max_input_bytes:
            raise lim.too_large(f"{self.path}: compressed arrays declaring {nb * block / 2**20:.0f} MiB",
                                "max_input_mib")
        try:
            out = [_inflate(self.decompress, body[e - s:e], block) for s, e in zip(sizes, ends, strict=True)]
        except (zlib.error, lzma.LZMAError):
            raise self.fail("a compressed block does not decompress") from None
        if any(len(b) > block for b in out):
            raise self.fail("a compressed block larger than the header's block size")
        return b"".join(out)


def _inflate(fn, raw: bytes, block: int) -> bytes:
    """One compressed block, expanded to at most ``block + 1`` bytes (a hostile block cannot balloon)."""
    d = zlib.decompressobj() if fn is zlib.decompress else lzma.LZMADecompressor()
    return d.decompress(raw, block + 1)


def _split_appended(data: bytes) -> tuple[bytes, bytes | None, bool]:
    """The XML part of a file (AppendedData cut out) and the appended bytes after its ``_``."""
    i = data.find(b"<AppendedData")
    if i < 0:
        return data, None, False
    j = data.find(b">", i)
    u = data.find(b"_", j)
    if j < 0 or u < 0:
        return data, None, False
    tag = data[i:j].decode("latin-1")
    end = data.rfind(b"</AppendedData>")
    body = data[u + 1:end if end > u else len(data)]
    return data[:i] + b"</VTKFile>", body, 'encoding="base64"' in tag.replace("'", '"')


def read_vtk_xml(path: str | Path) -> dict:
    """Read a VTK XML PolyData (``.vtp``) or UnstructuredGrid (``.vtu``) surface mesh.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``vertices`` (N, 3) float64; ``faces`` (F, 3) int64 or None (points only);
        ``normals`` and ``colors`` (N, 3) when the file has them; ``space`` ('LPS', 'RAS')
        when it declares one.

    Raises
    ------
    InputError
        Not VTK XML, another dataset type, volume cells, an unsupported compressor,
        truncated or inconsistent data, or cells that index missing points.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "tri.vtp")
    >>> _ = open(p, "w").write('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="3" NumberOfPolys="1">'
    ...     '<Points><DataArray type="Float32" NumberOfComponents="3">0 0 0 1 0 0 0 1 0</DataArray></Points>'
    ...     '<Polys><DataArray type="Int32" Name="connectivity">0 1 2</DataArray>'
    ...     '<DataArray type="Int32" Name="offsets">3</DataArray></Polys></Piece></PolyData></VTKFile>')
    >>> read_vtk_xml(p)["faces"].tolist()
    [[0, 1, 2]]
    """
    path = Path(path)
    xml, appended, b64 = _split_appended(path.read_bytes())
    root = parse_xml(xml, path, "VTK XML")
    if root.tag != "VTKFile":
        raise InputError(f"{path}: not a VTK XML file (root element {root.tag!r})")
    kind = root.get("type", "")
    if kind not in ("PolyData", "UnstructuredGrid"):
        raise InputError(f"{path}: a VTK {kind or '?'} dataset; only surface meshes (PolyData, or an "
                         "UnstructuredGrid of triangles and polygons) are read")
    dec = _Decoder(root, appended, b64, path)
    try:
        return _read_pieces(dec, root, kind)
    except InputError:
        raise
    except (ValueError, IndexError, OverflowError, TypeError):  # numbers and shapes that do not add up
        raise dec.fail("inconsistent values (counts, offsets or array sizes)") from None


def _read_pieces(dec: _Decoder, root: ET.Element, kind: str) -> dict:
    """Points, triangles and point attributes of every Piece, concatenated."""
    path = dec.path
    pieces = root.findall(f"./{kind}/Piece")
    if not pieces:
        raise dec.fail(f"no {kind} Piece")
    verts_all, tris_all, normals_all, colors_all = [], [], [], []
    base = 0
    for piece in pieces:
        pts_el = piece.find("./Points/DataArray")
        if pts_el is None:
            raise dec.fail("a Piece without Points")
        v = dec.array(pts_el)
        v = v.reshape(-1, 3) if v.ndim == 1 else v
        if v.shape[1] != 3:
            raise dec.fail("Points without 3 components")
        tris = []
        if kind == "PolyData":
            for name, strips in (("Polys", False), ("Strips", True)):
                got = _cells(dec, piece.find(name))
                if got is not None:
                    tris.append(_polys_to_triangles(got[0], got[1], strips=strips))
        else:
            got = _cells(dec, piece.find("Cells"))
            if got is not None:
                if got[2] is None or len(got[2]) != len(got[0]):
                    raise dec.fail("Cells without types")
                tris += cell_triangles(*got, path)
        f = np.concatenate(tris) if tris else np.zeros((0, 3), np.int64)
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise InputError(f"{path}: cells index points that are not in the file ({len(v)} points)")
        n_, c_ = _point_attributes(dec, piece.find("PointData"), len(v))
        verts_all.append(v)
        tris_all.append(f + base)
        normals_all.append(n_)
        colors_all.append(c_)
        base += len(v)
    out: dict = {"vertices": np.concatenate(verts_all)}
    if len(out["vertices"]) == 0:
        raise InputError(f"empty scan: {path} has no points")
    faces = np.concatenate(tris_all)
    out["faces"] = faces if len(faces) else None
    if all(n is not None for n in normals_all):
        out["normals"] = np.concatenate(normals_all)
    if all(c is not None for c in colors_all):
        out["colors"] = np.concatenate(colors_all)
    space = _field_space(root.find(f"./{kind}/FieldData"), dec)
    if space is not None:
        out["space"] = space
    return out


def _cells(dec: _Decoder, el: ET.Element | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None] | None:
    """Per-cell vertex counts, connectivity and (grids) cell types of a Polys/Strips/Cells element."""
    if el is None:
        return None
    arrs = {a.get("Name"): a for a in el.findall("DataArray")}
    if "connectivity" not in arrs or "offsets" not in arrs:
        return None
    conn, offs = dec.array(arrs["connectivity"]).ravel(), dec.array(arrs["offsets"]).ravel()
    counts = np.diff(np.concatenate([[0], offs])).astype(np.int64)
    if len(offs) and (offs[-1] != len(conn) or (counts < 0).any()):
        raise dec.fail("inconsistent cell offsets")
    types = dec.array(arrs["types"]).ravel() if "types" in arrs else None
    return counts, conn, types


def _point_attributes(dec: _Decoder, pd: ET.Element | None, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Point normals and colours of a Piece's PointData, when it has them."""
    if pd is None:
        return None, None
    arrays = {a.get("Name") or "": a for a in pd.findall("DataArray")}
    normals = colors = None
    nname = pd.get("Normals") or ("Normals" if "Normals" in arrays else None)
    if nname in arrays:
        a = dec.array(arrays[nname])
        if a.shape == (n, 3):
            normals = a
    for cname in (pd.get("Scalars"), "RGB", "RGBA", "Colors", "colors"):
        el = arrays.get(cname or "")
        if el is not None and el.get("type") == "UInt8" and el.get("NumberOfComponents") in ("3", "4"):
            a = dec.array(el)
            if len(a) == n:
                colors = a[:, :3] / 255.0
                break
    return normals, colors


def _field_space(fd: ET.Element | None, dec: _Decoder) -> str | None:
    """3D Slicer's ``SPACE`` field-data string (``RAS`` or ``LPS``), if any."""
    if fd is None:
        return None
    for a in fd.findall("DataArray"):
        if (a.get("Name") or "").upper() == "SPACE":
            if a.get("type") != "String":
                return None
            fmt = a.get("format", "ascii")
            if fmt == "ascii":  # the characters as numbers, each string 0-terminated
                raw = bytes(int(c) for c in (a.text or "").split() if c.isdigit() and 0 < int(c) < 256)
            elif fmt == "binary":
                raw = dec._inline((a.text or "").strip().encode("ascii", "replace"))
            elif dec.appended is not None:
                raw = dec._appended(int(a.get("offset", "0")))
            else:
                return None
            text = raw.decode("latin-1", "replace").upper()
            return next((sp for sp in ("LPS", "RAS") if sp in text), None)
    return None
