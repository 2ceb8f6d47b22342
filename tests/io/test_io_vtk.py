"""read_vtk: legacy VTK polydata and unstructured grids, ASCII and binary, classic and 5.1 cell layouts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.io import read_scan
from anatoface.io.vtk import read_vtk

HYP = settings(max_examples=40, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _polydata(path, v, polys, *, binary, title="3D Slicer output. SPACE=LPS", normals=None, strips=(),
              extra_point_data=True):
    """A legacy VTK 4.2 polydata file as VTK (and 3D Slicer) write it."""
    out = [b"# vtk DataFile Version 4.2\n", title.encode() + b"\n", b"BINARY\n" if binary else b"ASCII\n",
           b"DATASET POLYDATA\n", f"POINTS {len(v)} float\n".encode()]

    def block(a, dtype):
        a = np.asarray(a)
        if binary:
            return a.astype(dtype).tobytes() + b"\n"
        return (" ".join(repr(float(x)) if a.dtype.kind == "f" else str(int(x)) for x in a.ravel()) + "\n").encode()

    out.append(block(np.asarray(v, np.float32), ">f4"))
    for key, cells in (("POLYGONS", polys), ("TRIANGLE_STRIPS", strips)):
        if len(cells):
            flat = np.concatenate([[len(c), *c] for c in cells])
            out += [f"{key} {len(cells)} {len(flat)}\n".encode(), block(flat.astype(np.int64), ">i4")]
    if normals is not None:
        out += [f"POINT_DATA {len(v)}\n".encode(), b"NORMALS Normals float\n", block(np.asarray(normals, np.float32), ">f4")]
        if extra_point_data:
            out += [b"SCALARS curvature float 1\n", b"LOOKUP_TABLE default\n", block(np.arange(len(v), dtype=np.float32), ">f4"),
                    b"FIELD FieldData 1\n", f"labels 1 {len(v)} int\n".encode(), block(np.arange(len(v)), ">i4"),
                    b"METADATA\n", b"INFORMATION 0\n", b"\n"]
    path.write_bytes(b"".join(out))
    return path


@pytest.mark.parametrize("binary", [True, False])
def test_slicer_polydata_with_normals_strips_and_point_data(tmp_path, binary):
    v = np.array([[0.0, 0, 0], [50, 0, 0], [50, 50, 0], [0, 50, 0], [25, 80, 10], [60, 90, 5]])
    n = np.tile([0.0, 0.0, 1.0], (6, 1))
    p = _polydata(tmp_path / "m.vtk", v, [[0, 1, 2, 3], [3, 2, 4]], binary=binary, normals=n, strips=[[2, 4, 5, 1]])
    d = read_vtk(p)
    np.testing.assert_allclose(d["vertices"], v)
    # the quad as a fan, the triangle, and the strip's two triangles (the second wound back)
    assert d["faces"].tolist() == [[0, 1, 2], [0, 2, 3], [3, 2, 4], [2, 4, 5], [5, 4, 1]]
    np.testing.assert_allclose(d["normals"], n)
    scan = read_scan(p)
    assert scan.space == "LPS" and scan.normals_source == "file" and len(scan.faces) == 5


def test_points_only_is_a_cloud_and_bad_files_are_input_errors(tmp_path):
    v = np.random.default_rng(0).normal(scale=40, size=(50, 3))
    p = _polydata(tmp_path / "cloud.vtk", v, [], binary=True, title="cloud")
    d = read_vtk(p)
    assert d["faces"] is None and d["vertices"].shape == (50, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert read_scan(p).faces is None
    bad = tmp_path / "bad.vtk"
    bad.write_text("solid x\n")
    with pytest.raises(InputError, match="not a legacy VTK file"):
        read_vtk(bad)
    bad.write_text("# vtk DataFile Version 3.0\nimg\nASCII\nDATASET STRUCTURED_POINTS\nDIMENSIONS 2 2 2\n")
    with pytest.raises(InputError, match="STRUCTURED_POINTS dataset; only surface meshes"):
        read_vtk(bad)
    raw = _polydata(tmp_path / "t.vtk", v[:4], [[0, 1, 2]], binary=True).read_bytes()
    (tmp_path / "cut.vtk").write_bytes(raw[:len(raw) - 6])  # inside the polygon block
    with pytest.raises(InputError, match="ends inside a data block"):
        read_vtk(tmp_path / "cut.vtk")
    _polydata(tmp_path / "idx.vtk", v[:4], [[0, 1, 9]], binary=False)
    with pytest.raises(InputError, match="index points that are not in the file"):
        read_vtk(tmp_path / "idx.vtk")
    bad.write_text("# vtk DataFile Version 4.2\nt\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS 4 float\n"
                   "0 0 0 1 0 0 0 1 0 0 0 1\nCELLS 1 5\n4 0 1 2 3\nCELL_TYPES 1\n10\n")
    with pytest.raises(InputError, match="volume cells"):
        read_vtk(bad)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=300),
                      st.text(alphabet="# vtkDataFileVersion4.2\nASCIIBINARYDATASETPOLYDATAPOINTSfloat 0123456789-",
                              max_size=300).map(str.encode)))
def test_junk_raises_input_error_only(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("junk") / "j.vtk"
    p.write_bytes(b"# vtk DataFile Version 4.2\nj\nASCII\nDATASET POLYDATA\n" + data)
    try:
        d = read_vtk(p)
    except InputError:
        return
    assert d["vertices"].ndim == 2 and d["vertices"].shape[1] == 3


meshio = pytest.importorskip("meshio")


@HYP
@given(seed=st.integers(0, 2**31 - 1), n_tri=st.integers(0, 30), n_quad=st.integers(0, 20),
       version=st.sampled_from(["4.2", "5.1"]), binary=st.booleans())
def test_meshio_unstructured_grids_read_back(tmp_path_factory, seed, n_tri, n_quad, version, binary):
    """Grids of triangles and quads written by meshio (an independent writer) read back exactly."""
    from meshio.vtk import _vtk_42, _vtk_51

    rng = np.random.default_rng(seed)
    v = rng.normal(scale=50, size=(40, 3))
    cells = []
    if n_tri:
        cells.append(("triangle", rng.integers(0, 40, size=(n_tri, 3))))
    if n_quad:
        cells.append(("quad", rng.integers(0, 40, size=(n_quad, 4))))
    if not cells:
        cells.append(("vertex", np.arange(5)[:, None]))
    nrm = rng.normal(size=(40, 3))
    p = tmp_path_factory.mktemp("vtk") / "g.vtk"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        (_vtk_42 if version == "4.2" else _vtk_51).write(str(p), meshio.Mesh(v, cells, point_data={"Normals": nrm}),
                                                         binary=binary)
    d = read_vtk(p)
    np.testing.assert_allclose(d["vertices"], v)
    want = [t for name, c in cells if name == "triangle" for t in c.tolist()]
    want += [t for name, c in cells if name == "quad" for q in c.tolist() for t in ([q[0], q[1], q[2]], [q[0], q[2], q[3]])]
    assert (d["faces"].tolist() if d["faces"] is not None else []) == want
    np.testing.assert_allclose(d["normals"], nrm)


def test_large_ascii_blocks_on_one_line_match_binary(tmp_path):
    """Blocks of thousands of values written on one line each (then more sections) read as in binary."""
    rng = np.random.default_rng(3)
    v = rng.normal(scale=60, size=(3000, 3))
    f = rng.integers(0, 3000, size=(6000, 3))
    n = rng.normal(size=(3000, 3))
    a = read_vtk(_polydata(tmp_path / "a.vtk", v, f.tolist(), binary=False, normals=n))
    b = read_vtk(_polydata(tmp_path / "b.vtk", v, f.tolist(), binary=True, normals=n))
    assert a["faces"].tolist() == b["faces"].tolist() == f.tolist()
    np.testing.assert_allclose(a["vertices"], b["vertices"], rtol=1e-6)
    np.testing.assert_allclose(a["normals"], b["normals"], rtol=1e-6)


def test_binary_bit_arrays_are_packed(tmp_path):
    """A binary ``bit`` attribute takes ceil(n / 8) bytes; the normals after it are still found."""
    v = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]], dtype=">f4")
    n = np.tile(np.array([0.0, 0, 1], dtype=">f4"), (3, 1))
    raw = (b"# vtk DataFile Version 4.2\nbits\nBINARY\nDATASET POLYDATA\nPOINTS 3 float\n" + v.tobytes()
           + b"\nPOLYGONS 1 4\n" + np.array([3, 0, 1, 2], ">i4").tobytes() + b"\nPOINT_DATA 3\n"
           + b"SCALARS mask bit 1\nLOOKUP_TABLE default\n" + bytes([0b10100000]) + b"\n"
           + b"NORMALS Normals float\n" + n.tobytes() + b"\n")
    (tmp_path / "b.vtk").write_bytes(raw)
    d = read_vtk(tmp_path / "b.vtk")
    np.testing.assert_allclose(d["normals"], n)


# ---------------------------------------------------------------- VTK XML (.vtp, .vtu)

def _vtp_appended(path, v, polys, *, normals=None, compress=True, header="UInt64", order="<", space="LPS"):
    """A .vtp with raw appended data as VTK writes it (zlib blocks or uncompressed, a SPACE field string)."""
    import zlib

    hdt = np.dtype(order + ("u8" if header == "UInt64" else "u4"))
    blobs, offsets = [], []

    def add(a, dtype):
        raw = np.ascontiguousarray(a, dtype=order + dtype).tobytes()
        if compress:
            bs = 37  # small blocks, so several per array
            blocks = [raw[i:i + bs] for i in range(0, len(raw), bs)] or [b""]
            comp = [zlib.compress(b) for b in blocks]
            last = len(blocks[-1]) if len(blocks[-1]) != bs else 0
            head = np.array([len(blocks), bs, last, *map(len, comp)], dtype=hdt).tobytes()
            blob = head + b"".join(comp)
        else:
            blob = np.array([len(raw)], dtype=hdt).tobytes() + raw
        offsets.append(sum(map(len, blobs)))
        blobs.append(blob)
        return offsets[-1]

    conn = np.concatenate([np.asarray(c) for c in polys]) if polys else np.zeros(0, np.int64)
    offs = np.cumsum([len(c) for c in polys]) if polys else np.zeros(0, np.int64)
    o_pts = add(v, "f4")
    o_conn, o_offs = add(conn, "i8"), add(offs, "i8")
    o_n = add(normals, "f4") if normals is not None else None
    comp_attr = ' compressor="vtkZLibDataCompressor"' if compress else ""
    bo = "BigEndian" if order == ">" else "LittleEndian"
    space_codes = " ".join(str(b) for b in space.encode()) + " 0"
    pd = (f'<PointData Normals="Normals"><DataArray type="Float32" Name="Normals" NumberOfComponents="3" '
          f'format="appended" offset="{o_n}"/></PointData>' if o_n is not None else "")
    xml = (f'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" byte_order="{bo}" header_type="{header}"'
           f'{comp_attr}>\n<PolyData><FieldData><DataArray type="String" Name="SPACE" NumberOfTuples="1" '
           f'format="ascii">{space_codes}</DataArray></FieldData>'
           f'<Piece NumberOfPoints="{len(v)}" NumberOfPolys="{len(polys)}">{pd}'
           f'<Points><DataArray type="Float32" Name="Points" NumberOfComponents="3" format="appended" '
           f'offset="{o_pts}"/></Points><Polys>'
           f'<DataArray type="Int64" Name="connectivity" format="appended" offset="{o_conn}"/>'
           f'<DataArray type="Int64" Name="offsets" format="appended" offset="{o_offs}"/></Polys></Piece></PolyData>\n'
           '<AppendedData encoding="raw">\n_')
    path.write_bytes(xml.encode() + b"".join(blobs) + b"\n</AppendedData>\n</VTKFile>\n")
    return path


@pytest.mark.parametrize("compress", [True, False])
@pytest.mark.parametrize("header,order", [("UInt64", "<"), ("UInt32", "<"), ("UInt64", ">")])
def test_vtp_appended_raw_as_vtk_writes_it(tmp_path, compress, header, order):
    v = np.array([[0.0, 0, 0], [50, 0, 0], [50, 50, 0], [0, 50, 0], [25, 80, 10]])
    n = np.tile([0.0, 0.0, 1.0], (5, 1))
    p = _vtp_appended(tmp_path / "m.vtp", v, [[0, 1, 2, 3], [3, 2, 4]], normals=n, compress=compress,
                      header=header, order=order)
    s = read_scan(p)
    np.testing.assert_allclose(s.vertices, v)
    assert s.faces.tolist() == [[0, 1, 2], [0, 2, 3], [3, 2, 4]]
    np.testing.assert_allclose(s.normals, n)
    assert s.space == "LPS" and s.normals_source == "file"


def test_vtk_xml_bad_files_are_input_errors(tmp_path):
    from anatoface.io.vtkxml import read_vtk_xml

    v = np.array([[0.0, 0, 0], [50, 0, 0], [50, 50, 0]])
    good = _vtp_appended(tmp_path / "g.vtp", v, [[0, 1, 2]]).read_bytes()
    (tmp_path / "cut.vtp").write_bytes(good[:good.index(b"_") + 30])
    with pytest.raises(InputError, match="shorter than its header|not a readable"):
        read_vtk_xml(tmp_path / "cut.vtp")
    (tmp_path / "img.vti").write_text('<VTKFile type="ImageData"><ImageData/></VTKFile>')
    with pytest.raises(InputError, match="ImageData dataset"):
        read_vtk_xml(tmp_path / "img.vti")
    (tmp_path / "lz4.vtp").write_bytes(good.replace(b"vtkZLibDataCompressor", b"vtkLZ4DataCompressor"))
    with pytest.raises(InputError, match="vtkLZ4DataCompressor"):
        read_vtk_xml(tmp_path / "lz4.vtp")
    (tmp_path / "x.vtp").write_text("<not xml")
    with pytest.raises(InputError, match="not a readable VTK XML"):
        read_scan(tmp_path / "x.vtp")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=200), cut=st.integers(0, 2000))
def test_vtk_xml_junk_raises_input_error_only(tmp_path_factory, data, cut):
    from anatoface.io.vtkxml import read_vtk_xml

    d = tmp_path_factory.mktemp("junkxml")
    good = _vtp_appended(d / "g.vtp", np.eye(3) * 50, [[0, 1, 2]]).read_bytes()
    p = d / "j.vtp"
    p.write_bytes(good[:cut] + data + good[cut:])
    try:
        got = read_vtk_xml(p)
    except InputError:
        return
    assert got["vertices"].ndim == 2 and got["vertices"].shape[1] == 3


@HYP
@given(seed=st.integers(0, 2**31 - 1), n_tri=st.integers(1, 30), n_quad=st.integers(0, 20),
       binary=st.booleans(), compression=st.sampled_from(["zlib", "lzma", None]),
       header_type=st.sampled_from(["UInt32", "UInt64"]))
def test_meshio_vtu_files_read_back(tmp_path_factory, seed, n_tri, n_quad, binary, compression, header_type):
    """.vtu files written by meshio (inline base64, compressed or not, or ASCII) read back exactly."""
    from meshio import vtu

    rng = np.random.default_rng(seed)
    v = rng.normal(scale=50, size=(40, 3))
    cells = [("triangle", rng.integers(0, 40, size=(n_tri, 3)))]
    if n_quad:
        cells.append(("quad", rng.integers(0, 40, size=(n_quad, 4))))
    nrm = rng.normal(size=(40, 3))
    p = tmp_path_factory.mktemp("vtu") / "g.vtu"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vtu.write(str(p), meshio.Mesh(v, cells, point_data={"Normals": nrm}), binary=binary,
                  compression=compression if binary else None, header_type=header_type)
    s = read_scan(p)
    np.testing.assert_allclose(s.vertices, v)
    want = cells[0][1].tolist() + [t for name, c in cells[1:] for q in c.tolist()
                                   for t in ([q[0], q[1], q[2]], [q[0], q[2], q[3]])]
    assert s.faces.tolist() == want
    np.testing.assert_allclose(s.normals, nrm / np.linalg.norm(nrm, axis=1, keepdims=True))  # unit, as read_scan gives


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(binary=st.booleans(), at=st.integers(0, 4000), cut=st.integers(0, 12), data=st.binary(max_size=12))
def test_damaged_legacy_files_raise_input_error_only(tmp_path_factory, binary, at, cut, data):
    """A valid legacy file with bytes cut out and others put in: read, or an InputError, never a traceback."""
    d = tmp_path_factory.mktemp("dmg")
    v = np.random.default_rng(0).normal(scale=40, size=(30, 3))
    good = _polydata(d / "g.vtk", v, [[i, (i + 1) % 30, (i + 2) % 30] for i in range(30)], binary=binary,
                     normals=v).read_bytes()
    at = at % len(good)
    (d / "d.vtk").write_bytes(good[:at] + data + good[at + cut:])
    try:
        got = read_vtk(d / "d.vtk")
    except InputError:
        return
    assert got["vertices"].shape[1] == 3


@pytest.mark.filterwarnings("error")
def test_ascii_indices_out_of_any_integer_range_are_refused_quietly(tmp_path):
    """Cell indices like 1e300 in an ASCII file: an InputError, and no overflow warning on the way."""
    from anatoface.io.vtkxml import read_vtk_xml

    (tmp_path / "a.vtk").write_text("# vtk DataFile Version 4.2\nt\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n"
                                    "0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 1e300\n")
    with pytest.raises(InputError, match="not integers"):
        read_vtk(tmp_path / "a.vtk")
    (tmp_path / "a.vtp").write_text(
        '<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="3" NumberOfPolys="1"><Points>'
        '<DataArray type="Float32" NumberOfComponents="3">0 0 0 1 0 0 0 1 0</DataArray></Points><Polys>'
        '<DataArray type="Int64" Name="connectivity">0 1 -1e300</DataArray>'
        '<DataArray type="Int64" Name="offsets">3</DataArray></Polys></Piece></PolyData></VTKFile>')
    with pytest.raises(InputError, match="not integers"):
        read_vtk_xml(tmp_path / "a.vtp")
