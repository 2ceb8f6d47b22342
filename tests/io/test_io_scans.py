"""read_scan / Scan / estimate_normals: every format, units, bad inputs, property tests."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from anatoface.errors import InputError
from anatoface.io import (
    Scan,
    ScanWarning,
    UnitsWarning,
    estimate_normals,
    read_scan,
    write_glb,
    write_obj,
    write_ply,
)

HYP = settings(max_examples=40, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture()
def head(rng):
    """A head-sized (180 mm) sphere mesh with jittered vertices."""
    m = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(m.vertices) * 90.0 + rng.normal(scale=0.5, size=m.vertices.shape)
    return v, np.asarray(m.faces, dtype=np.int64)


# ---------------------------------------------------------------- analytic cases


def test_plane_normals_point_to_viewer():
    g = np.stack(np.meshgrid(np.linspace(0, 100, 12), np.linspace(0, 100, 12)), -1).reshape(-1, 2)
    p = np.column_stack([g, np.zeros(len(g))])
    n = estimate_normals(p, k=8, orient="+z")
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (len(p), 1)), atol=1e-9)
    n = estimate_normals(p, k=8, orient=np.array([50.0, 50, -100]))
    np.testing.assert_allclose(n[:, 2], -1.0, atol=1e-9)


def test_sphere_normals_point_away_from_centroid(head):
    v, _ = head
    n = estimate_normals(v, k=10)
    radial = (v - v.mean(0)) / np.linalg.norm(v - v.mean(0), axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", n, radial)
    assert cos.min() > 0.9
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)


def test_from_arrays_units_and_computed_normals(head):
    v, f = head
    s = Scan.from_arrays(v / 1000.0, f, units="m")
    np.testing.assert_allclose(s.vertices, v)
    assert s.faces.dtype == np.int64 and s.normals_source == "faces"
    from anatoface.mesh import vertex_normals

    np.testing.assert_allclose(s.normals, vertex_normals(v, f))
    cloud = Scan.from_arrays(v)
    assert cloud.is_point_cloud and cloud.normals_source == "pca"


@HYP
@given(arrays(np.float64, (12, 3), elements=st.floats(-1e3, 1e3, allow_nan=False)))
def test_rebuilding_a_scan_keeps_its_normals_bit_for_bit(n):
    """``dataclasses.replace`` runs ``__post_init__`` again, which normalises the given normals: normalising
    twice must change nothing (a 2e-16 change in james's normals moved its fit by 1.6 um)."""
    import dataclasses

    v = np.arange(36, dtype=np.float64).reshape(12, 3)
    s = Scan(v, normals=n)
    t = dataclasses.replace(s)
    assert np.array_equal(s.normals, t.normals)
    ln = np.linalg.norm(s.normals, axis=1)
    nonzero = np.linalg.norm(n, axis=1) > 0
    assert np.allclose(ln[nonzero], 1.0, atol=1e-12)
    assert np.all(s.normals[~nonzero] == 0)


def test_from_arrays_drops_nan_points_and_their_faces(head):
    v, f = head
    v = v.copy()
    v[[0, 5]] = np.nan
    with pytest.warns(ScanWarning, match="dropped 2 of 162"):
        s = Scan.from_arrays(v, f)
    assert len(s.vertices) == 160
    np.testing.assert_array_equal(s.source_index, np.setdiff1d(np.arange(162), [0, 5]))
    np.testing.assert_array_equal(s.vertices, v[s.source_index])
    kept = ~np.isin(f, [0, 5]).any(axis=1)
    np.testing.assert_array_equal(s.source_index[s.faces], f[kept])


# ---------------------------------------------------------------- round trips per format


@pytest.mark.parametrize("binary", [True, False])
def test_ply_mesh_round_trip(tmp_path, head, rng, binary):
    v, f = head
    colors = rng.random(v.shape)
    normals = rng.normal(size=v.shape)
    p = write_ply(tmp_path / "m.ply", v, f, colors=colors, normals=normals, binary=binary)
    s = read_scan(p)
    np.testing.assert_array_equal(s.vertices, v)
    np.testing.assert_array_equal(s.faces, f)
    np.testing.assert_allclose(s.colors, np.round(colors * 255) / 255)
    np.testing.assert_allclose(s.normals, normals / np.linalg.norm(normals, axis=1, keepdims=True))
    assert s.normals_source == "file"


def test_ply_point_cloud_gets_pca_normals(tmp_path, head):
    v, _ = head
    s = read_scan(write_ply(tmp_path / "c.ply", v))
    assert s.faces is None and s.normals_source == "pca"
    np.testing.assert_array_equal(s.vertices, v)
    assert np.einsum("ij,ij->i", s.normals, v - v.mean(0)).min() > 0


def test_obj_round_trip_with_texture(tmp_path, head, rng):
    v, f = head
    uv = rng.random((len(v), 2))
    tex = rng.integers(0, 256, (6, 5, 3), dtype=np.uint8)
    p = write_obj(tmp_path / "face.obj", v, f, uv=uv, texture=tex)
    s = read_scan(p)
    np.testing.assert_array_equal(s.vertices, v)
    np.testing.assert_array_equal(s.faces, f)
    np.testing.assert_array_equal(s.uv, uv)
    np.testing.assert_array_equal(s.corner_uv, uv[f])
    assert s.texture == tmp_path / "face.png"
    np.testing.assert_array_equal(s.texture_array(), tex)


def test_ply_texture_comment_and_uv(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((4, 4, 3), 200, np.uint8)).save(tmp_path / "skin tex.png")
    v = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 10.0]])
    uv = np.array([[0, 0], [1, 0], [0, 1], [1, 0.5]])
    lines = ["ply", "format ascii 1.0", "comment TextureFile skin tex.png", "element vertex 4",
             *[f"property float {c}" for c in ("x", "y", "z", "texture_u", "texture_v")],
             "element face 2", "property list uchar int vertex_indices", "end_header",
             *[" ".join(map(str, [*a, *b])) for a, b in zip(v, uv, strict=True)], "3 0 1 2", "3 1 3 2"]
    (tmp_path / "m.ply").write_text("\n".join(lines) + "\n")
    s = read_scan(tmp_path / "m.ply")
    np.testing.assert_allclose(s.uv, uv)
    assert s.texture == tmp_path / "skin tex.png"
    np.testing.assert_allclose(s.corner_uv, uv[[[0, 1, 2], [1, 3, 2]]])


def test_obj_mtl_options_and_most_used_material(tmp_path, head):
    v, f = head
    from PIL import Image

    Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(tmp_path / "b tex.png")
    (tmp_path / "m.mtl").write_text("newmtl a\nmap_Kd missing.png\n"
                                    "newmtl b\nKd 1 1 1\nmap_Kd -s 1 1 1 -clamp on b tex.png\n")
    body = "".join(f"v {x!r} {y!r} {z!r}\nvt 0.5 0.5\n" for x, y, z in v.tolist())
    faces = "".join(f"f {a}/{a} {b}/{b} {c}/{c}\n" for a, b, c in (f + 1).tolist())
    k = 10
    (tmp_path / "m.obj").write_text(f"mtllib m.mtl\n{body}usemtl a\n" + "".join(faces.splitlines(True)[:k])
                                    + "usemtl b\n" + "".join(faces.splitlines(True)[k:]))
    s = read_scan(tmp_path / "m.obj")
    assert s.texture == tmp_path / "b tex.png"
    (tmp_path / "m.mtl").write_text("newmtl b\nmap_Kd gone.png\n")
    with pytest.warns(ScanWarning, match="gone.png"):
        assert read_scan(tmp_path / "m.obj").texture is None


def test_glb_round_trip(tmp_path, head, rng):
    v, f = head
    uv = rng.random((len(v), 2))
    tex = rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)
    s = read_scan(write_glb(tmp_path / "m.glb", v, f, uv=uv, texture=tex))
    np.testing.assert_allclose(s.vertices, v, atol=1e-4)  # float32 in glTF
    np.testing.assert_array_equal(s.faces, f)
    np.testing.assert_allclose(s.uv, uv, atol=1e-6)
    np.testing.assert_array_equal(s.texture_image, tex)
    cloud = read_scan(write_glb(tmp_path / "pts.glb", v, None))  # point primitive
    assert cloud.is_point_cloud and cloud.normals_source == "pca"
    np.testing.assert_allclose(cloud.vertices, v, atol=1e-4)


def test_stl_merges_soup_and_off_keeps_order(tmp_path, head):
    v, f = head
    m = trimesh.Trimesh(v, f, process=False)
    m.export(tmp_path / "m.stl")
    m.export(tmp_path / "m.off")
    s = read_scan(tmp_path / "m.stl")
    assert len(s.vertices) == len(v)  # corners merged back to shared vertices
    np.testing.assert_allclose(s.vertices[s.faces], v[f], atol=1e-4)  # float32 STL
    o = read_scan(tmp_path / "m.off")
    np.testing.assert_allclose(o.vertices, v, atol=1e-6)
    np.testing.assert_array_equal(o.faces, f)


def test_text_clouds_with_normals_colors_header(tmp_path, head, rng):
    v, _ = head
    n = rng.normal(size=v.shape)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.savetxt(tmp_path / "a.xyz", np.column_stack([v, n]), fmt="%.17g")
    s = read_scan(tmp_path / "a.xyz")
    np.testing.assert_array_equal(s.vertices, v)
    np.testing.assert_allclose(s.normals, n)
    assert s.normals_source == "file"
    rgb = rng.integers(0, 256, v.shape)
    with open(tmp_path / "b.csv", "w") as fh:
        fh.write("x,y,z,red,green,blue\n")
        np.savetxt(fh, np.column_stack([v, rgb]), fmt="%.17g", delimiter=",")
    s = read_scan(tmp_path / "b.csv")
    np.testing.assert_array_equal(s.vertices, v)
    np.testing.assert_allclose(s.colors, rgb / 255)
    assert s.normals_source == "pca"
    with open(tmp_path / "c.pts", "w") as fh:  # Leica PTS: count line, x y z intensity r g b
        fh.write(f"{len(v)}\n")
        np.savetxt(fh, np.column_stack([v, np.zeros(len(v)), rgb]), fmt="%.17g")
    s = read_scan(tmp_path / "c.pts")
    np.testing.assert_array_equal(s.vertices, v)
    np.testing.assert_allclose(s.colors, rgb / 255)


def test_text_cloud_drops_nan_rows(tmp_path, head):
    v, _ = head
    w = v.copy()
    w[3] = np.nan
    np.savetxt(tmp_path / "n.xyz", w)
    with pytest.warns(ScanWarning, match="dropped 1 of"):
        s = read_scan(tmp_path / "n.xyz")
    assert len(s.vertices) == len(v) - 1 and 3 not in s.source_index


# ---------------------------------------------------------------- units


@pytest.mark.parametrize(("units", "factor"), [("mm", 1.0), ("cm", 10.0), ("m", 1000.0)])
def test_units_scale_to_mm(tmp_path, head, units, factor):
    v, f = head
    p = write_ply(tmp_path / "m.ply", v / factor, f, units=None)  # a file that states no unit
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = read_scan(p, units=units)
    np.testing.assert_allclose(s.vertices, v, rtol=1e-12)
    assert s.units == units


@pytest.mark.parametrize("fmt", ["ply", "obj", "vtk"])
@pytest.mark.parametrize(("units", "factor"), [("mm", 1.0), ("cm", 10.0), ("m", 1000.0)])
def test_the_unit_a_file_states_is_used_without_units(tmp_path, head, fmt, units, factor):
    """anatoface's own skin.ply/.obj/.vtk written in cm or m (``--output-units``) read back in mm."""
    from anatoface.io import declared_units, write_vtk

    v, f = head
    writer = {"ply": write_ply, "obj": write_obj, "vtk": write_vtk}[fmt]
    p = writer(tmp_path / f"s.{fmt}", v / factor, f, units=units)
    assert declared_units(p) == units
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no size warning: read in the stated unit
        s = read_scan(p)
        again = read_scan(p, units=units)  # the same unit given: no conflict
    np.testing.assert_allclose(s.vertices, v, rtol=1e-12)
    np.testing.assert_array_equal(again.vertices, s.vertices)
    assert s.units == again.units == units


def test_given_units_win_over_the_stated_unit_with_one_warning(tmp_path, head, caplog):
    v, f = head
    p = write_ply(tmp_path / "s.ply", v / 1000.0, f, units="m")
    with pytest.warns(UnitsWarning) as said:
        s = read_scan(p, units="cm")
    stated = [w for w in said if "states its coordinates are in m" in str(w.message)]
    assert len(stated) == 1 and "read in cm" in str(stated[0].message)
    assert "\n" not in str(stated[0].message)
    np.testing.assert_allclose(s.vertices, v / 100.0)  # as cm, as asked
    assert s.units == "cm"


def test_a_file_without_a_unit_tag_is_millimetres(tmp_path, head):
    from anatoface.io import declared_units

    v, f = head
    p = write_ply(tmp_path / "s.ply", v, f, units=None)
    (tmp_path / "tag.ply").write_bytes(p.read_bytes().replace(b"end_header", b"comment MY_UNITS=mmm\nend_header"))
    for q in (p, tmp_path / "tag.ply", tmp_path / "missing.ply"):
        assert declared_units(q) is None
    s = read_scan(p)
    np.testing.assert_array_equal(s.vertices, v)
    assert s.units is None


@pytest.mark.parametrize(("factor", "guess"), [(10.0, "cm"), (1000.0, "m")])
def test_wrong_unit_warning(tmp_path, head, factor, guess, caplog):
    v, f = head
    p = write_ply(tmp_path / "m.ply", v / factor, f)
    with pytest.warns(UnitsWarning, match=f"units='{guess}'"):
        s = read_scan(p)
    assert "implausible" in caplog.text
    np.testing.assert_allclose(s.vertices, v / factor)  # assumed mm: not rescaled


def test_plausible_mm_scan_does_not_warn(tmp_path, head):
    p = write_ply(tmp_path / "m.ply", *head)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_scan(p)


# ---------------------------------------------------------------- bad inputs


def test_invalid_input(tmp_path, head):
    with pytest.raises(InputError, match="no such file"):
        read_scan(tmp_path / "missing.ply")
    (tmp_path / "scan.3mf").write_text("x")
    with pytest.raises(InputError, match="unknown scan format"):
        read_scan(tmp_path / "scan.3mf")
    (tmp_path / "scan.vtk").write_text("x")
    with pytest.raises(InputError, match="not a legacy VTK file"):
        read_scan(tmp_path / "scan.vtk")
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(InputError, match="empty"):
        read_scan(tmp_path / "empty.obj")
    (tmp_path / "comments.xyz").write_text("# nothing here\n\n")
    with pytest.raises(InputError, match="empty"):
        read_scan(tmp_path / "comments.xyz")
    (tmp_path / "nan.xyz").write_text("nan nan nan\n1 2 3\nnan 0 0\n")
    with pytest.raises(InputError, match="fewer than 3"):
        read_scan(tmp_path / "nan.xyz")
    (tmp_path / "two.xyz").write_text("0 0 0\n1 1 1\n")
    with pytest.raises(InputError, match="need at least 3"):
        read_scan(tmp_path / "two.xyz")
    (tmp_path / "ragged.csv").write_text("1,2,3\n4,5\n")
    with pytest.raises(InputError, match="cannot parse"):
        read_scan(tmp_path / "ragged.csv")
    (tmp_path / "corrupt.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
                                            b"property float x\nend_header\n\x00\x01")
    with pytest.raises(InputError, match="corrupt.ply"):
        read_scan(tmp_path / "corrupt.ply")
    (tmp_path / "corrupt.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(InputError, match="corrupt.glb"):
        read_scan(tmp_path / "corrupt.glb")
    with pytest.raises(InputError, match="units"):
        read_scan(write_ply(tmp_path / "m.ply", *head), units="inch")
    with pytest.raises(InputError, match="shape"):
        Scan.from_arrays(np.zeros((4, 2)))
    with pytest.raises(InputError, match="faces"):
        Scan.from_arrays(head[0], head[1] + 1000)
    with pytest.raises(InputError, match="normals"):
        Scan(head[0], normals=np.zeros((3, 3)))
    with pytest.raises(InputError, match="NaN"):
        Scan(np.full((5, 3), np.nan))
    with pytest.raises(InputError):
        estimate_normals(np.zeros((2, 3)))


# ---------------------------------------------------------------- property tests

finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False, width=64)


@HYP
@given(pts=arrays(np.float64, st.tuples(st.integers(3, 40), st.just(3)), elements=finite),
       sep=st.sampled_from([" ", ",", "\t"]), suffix=st.sampled_from([".xyz", ".pts", ".csv"]))
def test_text_cloud_round_trip_property(tmp_path_factory, pts, sep, suffix):
    p = tmp_path_factory.mktemp("cloud") / f"c{suffix}"
    with open(p, "w") as fh:
        np.savetxt(fh, pts, fmt="%.17g", delimiter=sep)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnitsWarning)
        s = read_scan(p)
    np.testing.assert_array_equal(s.vertices, pts)
    assert np.isfinite(s.normals).all()


@HYP
@given(pts=arrays(np.float64, st.tuples(st.integers(3, 40), st.just(3)), elements=finite),
       binary=st.booleans())
def test_ply_cloud_round_trip_property(tmp_path_factory, pts, binary):
    p = write_ply(tmp_path_factory.mktemp("ply") / "c.ply", pts, binary=binary)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnitsWarning)
        s = read_scan(p)
    np.testing.assert_array_equal(s.vertices, pts)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=400),
                      st.text(alphabet="0123456789 .,-e\nnaif#vfply/", max_size=300).map(str.encode)),
       suffix=st.sampled_from([".obj", ".ply", ".stl", ".off", ".glb", ".xyz", ".pts", ".csv"]))
def test_junk_raises_input_error_only(tmp_path_factory, data, suffix):
    p = tmp_path_factory.mktemp("junk") / f"j{suffix}"
    p.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            s = read_scan(p)
        except InputError:
            return
    # junk that happens to parse must still give a valid scan
    assert s.vertices.shape[1] == 3 and np.isfinite(s.vertices).all() and len(s.vertices) >= 3


def test_computed_normals_span_a_texture_seam(tmp_path):
    """A mesh written with two copies of each seam vertex gets one normal per seam vertex, from both sides."""
    n = 30
    i, j = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    v = np.c_[i.ravel(), j.ravel(), 0.02 * (i.ravel() - 15) ** 2]  # a trough along the seam x = 15
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    mid = np.flatnonzero(v[:, 0] == 15)
    right = (v[f, 0] > 15).any(axis=1)
    copy = np.full(len(v), -1)
    copy[mid] = len(v) + np.arange(len(mid))
    sub = f[right]
    on = np.isin(sub, mid)
    sub[on] = copy[sub[on]]
    f[right] = sub
    write_ply(tmp_path / "seam.ply", 3.0 * np.vstack([v, v[mid]]), f)  # 3 mm spacing: face-sized
    s = read_scan(tmp_path / "seam.ply")
    seam = np.r_[mid[1:-1], len(v) + np.arange(1, len(mid) - 1)]  # off the border
    np.testing.assert_allclose(s.normals[seam], np.tile([0.0, 0.0, 1.0], (len(seam), 1)), atol=1e-9)


def test_declared_coordinate_system_of_slicer_meshes(tmp_path):
    """3D Slicer's SPACE= header tag is read from OBJ comments, PLY comments and STL headers."""
    import struct

    from anatoface.io import read_scan, write_ply
    from anatoface.io.scans import declared_space

    v = np.array([[0.0, 0, 0], [60, 0, 0], [0, 60, 0], [0, 0, 60]])
    f = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    obj = tmp_path / "m.obj"
    (tmp_path / "m.mtl").write_text("newmtl m\n")
    obj.write_text("# 3D Slicer output. SPACE=RAS\nmtllib m.mtl\n" + "".join(f"v {a} {b} {c}\n" for a, b, c in v)
                   + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    assert declared_space(obj) == "RAS" and read_scan(obj).space == "RAS"
    late = tmp_path / "late.obj"  # a tag after the data is not a header
    late.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v) + "# SPACE=RAS\n")
    assert declared_space(late) is None
    for binary in (True, False):
        ply = write_ply(tmp_path / f"m{int(binary)}.ply", v, f, binary=binary)
        raw = ply.read_bytes()
        ply.write_bytes(raw.replace(b"\nelement vertex", b"\ncomment SPACE=LPS\nelement vertex", 1))
        assert read_scan(ply).space == "LPS"
    stl = tmp_path / "m.stl"
    tri = v[f].astype(np.float32)
    body = b"".join(struct.pack("<12fH", *np.cross(t[1] - t[0], t[2] - t[0]).astype(np.float32), *t.ravel(), 0)
                    for t in tri)
    stl.write_bytes(b"3D Slicer output. SPACE=LPS".ljust(80, b" ") + struct.pack("<I", len(tri)) + body)
    assert read_scan(stl).space == "LPS"
    ascii_stl = tmp_path / "a.stl"
    ascii_stl.write_text("solid 3D Slicer output. SPACE=RAS\n" + "".join(
        "facet normal 0 0 1\nouter loop\n" + "".join(f"vertex {a} {b} {c}\n" for a, b, c in t)
        + "endloop\nendfacet\n" for t in v[f]) + "endsolid\n")
    assert declared_space(ascii_stl) == "RAS"
    assert read_scan(write_ply(tmp_path / "plain.ply", v, f)).space is None


def test_isolated_mesh_vertices_agree_with_the_faces_around_them():
    """A return in no triangle (a range image's lone pixel) faces the way the surface around it faces."""
    jj, ii = np.meshgrid(np.arange(12.0), np.arange(12.0))
    v = np.column_stack([jj.ravel() * 10, ii.ravel() * 10, np.zeros(144)])
    idx = np.arange(144).reshape(12, 12)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])  # normals towards -z
    lone = [[55.0, 55.0, 0.3], [3.0, 104.0, -0.2]]
    s = Scan.from_arrays(np.vstack([v, lone]), f)
    assert np.allclose(s.normals[:144], [0, 0, -1])
    assert np.allclose(s.normals[144:], [0, 0, -1], atol=0.05)
