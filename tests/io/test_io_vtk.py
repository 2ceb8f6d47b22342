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
