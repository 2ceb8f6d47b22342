"""``.vtp`` files as the ``vtk`` wheel's XML writer writes them, at its defaults and in every mode."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from anatoface.errors import InputError
from anatoface.io import read_scan, read_vtk_xml

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray  # noqa: E402

#: writer set-ups: VTK's defaults (appended, base64, zlib) and each alternative
MODES = {
    "defaults": (),
    "raw-appended": ("EncodeAppendedDataOff",),
    "inline-binary": ("SetDataModeToBinary",),
    "ascii": ("SetDataModeToAscii",),
    "uncompressed": ("SetCompressorTypeToNone",),
    "lzma": ("SetCompressorTypeToLZMA",),
    "uint64-header": ("SetHeaderTypeToUInt64",),
    "uint64-uncompressed": ("SetHeaderTypeToUInt64", "SetCompressorTypeToNone"),
    "big-blocks": ("SetBlockSize:65536",),
}


def _polydata(v, f, normals=None):
    pts = vtk.vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(v), deep=True))
    cells = vtk.vtkCellArray()
    cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, 3 * len(f) + 1, 3, dtype=np.int64), deep=True),
                  numpy_to_vtkIdTypeArray(np.ascontiguousarray(f, dtype=np.int64).ravel(), deep=True))
    pd = vtk.vtkPolyData()
    pd.SetPoints(pts)
    pd.SetPolys(cells)
    if normals is not None:
        arr = numpy_to_vtk(np.ascontiguousarray(normals), deep=True)
        arr.SetName("Normals")
        pd.GetPointData().SetNormals(arr)
    return pd


def _write(path, pd, mode):
    w = vtk.vtkXMLPolyDataWriter()
    w.SetInputData(pd)
    w.SetFileName(str(path))
    for call in MODES[mode]:
        name, _, arg = call.partition(":")
        getattr(w, name)(*([int(arg)] if arg else []))
    assert w.Write() == 1
    return path


@pytest.mark.parametrize("mode", list(MODES))
def test_vtk_written_vtp_reads_exactly(tmp_path, prototype, mode):
    s = prototype.skin
    from anatoface.mesh import vertex_normals

    n = vertex_normals(s.vertices, s.faces)
    p = _write(tmp_path / "skin.vtp", _polydata(s.vertices, s.faces, n), mode)
    d = read_vtk_xml(p)
    np.testing.assert_array_equal(d["vertices"], s.vertices)
    np.testing.assert_array_equal(d["faces"], s.faces)
    np.testing.assert_array_equal(d["normals"], n)
    np.testing.assert_array_equal(read_scan(p).vertices, s.vertices)


def test_unsupported_compressor_is_one_line_exit_2(tmp_path, prototype):
    from anatoface.cli import _register, app

    s = prototype.skin
    p = _write(tmp_path / "skin.vtp", _polydata(s.vertices, s.faces), "defaults")
    bad = tmp_path / "lz4.vtp"
    bad.write_bytes(p.read_bytes().replace(b"vtkZLibDataCompressor", b"vtkLZ4DataCompressor"))
    with pytest.raises(InputError, match="vtkLZ4DataCompressor"):
        read_vtk_xml(bad)
    _register()
    r = CliRunner().invoke(app, ["reconstruct", str(bad), "--no-landmarks", "-o", str(tmp_path / "out")])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "vtkLZ4DataCompressor" in lines[0], r.output
    assert not (tmp_path / "out").exists()


def test_truncated_base64_appended_data(tmp_path):
    v = np.array([[0., 0, 0], [60, 0, 0], [0, 60, 0]])
    p = _write(tmp_path / "t.vtp", _polydata(v, np.array([[0, 1, 2]])), "defaults")
    raw = p.read_bytes()
    cut = raw.index(b"_", raw.index(b"<AppendedData")) + 20
    (tmp_path / "cut.vtp").write_bytes(raw[:cut])
    with pytest.raises(InputError, match="cut.vtp"):
        read_vtk_xml(tmp_path / "cut.vtp")
