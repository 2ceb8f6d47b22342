"""Every exported mesh format read back by independent readers with the 11,248 skin vertices in order.

Readers: trimesh (``process=False``), meshio, VTK (the ``vtk`` wheel as a test oracle) and,
for the legacy ``.vtk`` that meshio does not read (it reads no POLYDATA), ITK's own VTK polydata
reader (the ``itk-io`` wheel; independent of VTK's code) and anatoface's reader.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from anatoface.model import ModelBundle
from anatoface.outputs import export_layers

vtk = pytest.importorskip("vtk")
meshio = pytest.importorskip("meshio")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402


@pytest.fixture(scope="module")
def exported(tmp_path_factory, prototype):
    """The prototype skin as a model folder, exported in every format (and a texture for OBJ)."""
    root = tmp_path_factory.mktemp("export")
    s, sk = prototype.skin, prototype.skull
    status = (np.arange(len(s.vertices)) % 3 > 0).astype(np.int8)
    dist = np.linspace(0.0, 2.0, len(s.vertices))
    b = ModelBundle(skin_vertices=s.vertices, skin_faces=s.faces, ict_index=s.ict_index, status=status,
                    skull_vertices=sk.vertices, skull_faces=sk.faces, muscles=prototype.muscles.to_dict(),
                    meta={"name": "subject_07", "units": "m"}, extra={"skin_distance": dist})
    b.save(root / "model" / "model.npz")
    up = np.zeros((2, len(s.vertices), 3), np.float32)
    up[0, :, 1], up[1, :, 2] = 1.0, -1.0
    np.savez(root / "model" / "expressions.npz", names=np.array(["up", "back"]), displacements=up)
    img = np.zeros((32, 64, 3), np.uint8)  # the atlas: tile u in [0, 1] red, tile [1, 2] blue
    img[:, :32, 0] = 220
    img[:, 32:, 2] = 220
    from PIL import Image

    Image.fromarray(img).save(root / "atlas.png")
    for fmt in ("ply", "obj", "vtk", "glb"):
        tex = root / "atlas.png" if fmt in ("obj", "glb") else None
        export_layers(root / "model", root / fmt, fmt=fmt, texture=tex)
    export_layers(root / "model", root / "ply_m", fmt="ply", units="scan")
    return root, s.vertices, status, dist


def _vtk_points(reader_cls, path):
    r = reader_cls()
    r.SetFileName(str(path))
    r.Update()
    out = r.GetOutput()
    return vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64), out


def test_ply_three_readers(exported):
    root, v, status, dist = exported
    p = root / "ply" / "skin.ply"
    t = trimesh.load(p, process=False)
    m = meshio.read(p)
    pv, out = _vtk_points(vtk.vtkPLYReader, p)
    for got in (t.vertices, m.points):
        np.testing.assert_array_equal(np.asarray(got), v)
    np.testing.assert_allclose(pv, v, atol=1e-4)  # VTK's PLY reader keeps float32 points
    np.testing.assert_array_equal(m.point_data["observed"], status > 0)
    np.testing.assert_allclose(m.point_data["distance_mm"], dist)
    assert b"comment UNITS=mm" in p.read_bytes()[:300]


def test_obj_three_readers_keep_order_and_texture(exported, prototype):
    root, v, *_ = exported
    p = root / "obj" / "skin.obj"
    t = trimesh.load(p, process=False)
    m = meshio.read(p)
    pv, out = _vtk_points(vtk.vtkOBJReader, p)
    for got, tol in ((t.vertices, 1e-12), (m.points, 1e-12), (pv, 1e-4)):  # VTK: float32 points
        assert len(got) == 11248
        np.testing.assert_allclose(np.asarray(got), v, atol=tol)
    uv = prototype.skin.uv
    np.testing.assert_allclose(np.asarray(t.visual.uv), uv * [0.5, 1.0], atol=1e-12)  # one image, both tiles
    rgb = np.asarray(t.visual.to_color().vertex_colors)[:, :3].astype(int)
    first, second = uv[:, 0] < 0.95, uv[:, 0] > 1.05
    assert (rgb[first, 0] > 150).mean() > 0.99 and (rgb[second, 2] > 150).mean() > 0.99
    text = p.read_text()
    assert "mtllib skin.mtl" in text and "# UNITS=mm" in text
    assert "map_Kd skin.png" in (root / "obj" / "skin.mtl").read_text() and (root / "obj" / "skin.png").is_file()
    assert np.asarray(t.visual.material.image).shape[:2] == (32, 64)


@pytest.mark.filterwarnings("ignore:builtin type .* has no __module__ attribute:DeprecationWarning")  # ITK's SWIG
def test_vtk_three_readers_with_point_data_and_units(exported):
    from anatoface.io import read_scan

    itk = pytest.importorskip("itk")
    root, v, status, dist = exported
    p = root / "vtk" / "skin.vtk"
    pv, out = _vtk_points(vtk.vtkPolyDataReader, p)
    np.testing.assert_array_equal(pv, v)
    np.testing.assert_array_equal(read_scan(p).vertices, v)
    np.testing.assert_array_equal(vtk_to_numpy(out.GetPointData().GetArray("observed")), status > 0)
    np.testing.assert_allclose(vtk_to_numpy(out.GetPointData().GetArray("distance_mm")), dist)
    assert out.GetFieldData().GetArray("mm_per_unit").GetValue(0) == 1.0
    m = itk.meshread(str(p), pixel_type=itk.F)  # ITK's VTKPolyDataMeshIO: float32 points
    pi = itk.array_from_vector_container(m.GetPoints())
    assert pi.shape == (11248, 3)
    np.testing.assert_allclose(pi, v, atol=1e-4)
    cells = itk.array_from_vector_container(m.GetCellsArray()).reshape(-1, 5)  # type, 3, i, j, k
    np.testing.assert_array_equal(cells[:, 2:], read_scan(p).faces)
    np.testing.assert_array_equal(itk.array_from_vector_container(m.GetPointData()), status > 0)


def test_glb_three_readers(exported):
    from anatoface.io import read_glb

    root, v, *_ = exported
    p = root / "glb" / "head.glb"
    scene = trimesh.load(p)
    skin = next(g for g in scene.dump() if g.metadata.get("name") == "skin")
    np.testing.assert_allclose(np.asarray(skin.vertices), v / 1000.0, atol=1e-6)  # metres, in order
    np.testing.assert_allclose(read_glb(p).vertices, v, atol=1e-4)
    r = vtk.vtkGLTFReader()
    r.SetFileName(str(p))
    r.Update()
    block = r.GetOutput().GetBlock(0)
    while not hasattr(block, "GetPoints"):
        block = block.GetBlock(0)
    np.testing.assert_allclose(vtk_to_numpy(block.GetPoints().GetData()), v / 1000.0, atol=1e-7)  # metres too
    g = read_glb(p)
    assert g.texture is not None and 0 <= g.uv[:, 0].min() and g.uv[:, 0].max() <= 1.0
    assert g.target_names == ["up", "back"] and np.allclose(g.morph_targets["back"][:, 2], -1.0)
    assert [a["name"] for a in g.animations] == ["neutral-to-up", "neutral-to-back"]
    sys.path.insert(0, str(Path(__file__).parent))
    from gltf_oracle import assert_valid

    assert_valid(p)


def test_output_units_scan(exported):
    root, v, *_ = exported
    p = root / "ply_m" / "skin.ply"
    np.testing.assert_allclose(meshio.read(p).points, v / 1000.0)
    assert b"comment UNITS=m\n" in p.read_bytes()[:300]


def test_landmarks_are_named_after_the_model(exported):
    root, *_ = exported
    names = {q.name for q in (root / "ply").iterdir()}
    assert {"subject_07.mrk.json", "subject_07.fcsv", "subject_07.pp"} <= names
    assert "landmarks.mrk.json" not in names


def test_texture_in_ply_is_refused(exported):
    from anatoface.errors import InputError

    root, *_ = exported
    with pytest.raises(InputError, match="cannot hold a texture"):
        export_layers(root / "model", root / "bad", fmt="ply", texture=root / "atlas.png")
    assert not (root / "bad").exists()
