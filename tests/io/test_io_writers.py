"""write_ply / write_obj / write_mesh: exact order-preserving round trips, texture files, atomicity."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from anatoface.errors import InputError
from anatoface.io import (
    read_glb,
    read_obj,
    read_scan,
    read_vtk,
    write_mesh,
    write_obj,
    write_ply,
    write_vtk,
)


@pytest.fixture()
def grid(rng):
    """A 6x5 vertex sheet (40 triangles) in shuffled vertex order, mm."""
    g = np.stack(np.meshgrid(np.arange(6.0), np.arange(5.0), indexing="ij"), -1).reshape(-1, 2) * 20
    v = np.column_stack([g, rng.normal(size=len(g))])
    idx = np.arange(30).reshape(6, 5)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    perm = rng.permutation(len(v))
    inv = np.argsort(perm)
    return v[perm], inv[f]


def test_single_triangle_ply_ascii_text(tmp_path):
    p = write_ply(tmp_path / "t.ply", [[0, 0, 0], [1.5, 0, 0], [0, 2, 0]], [[0, 1, 2]], binary=False)
    text = p.read_text()
    assert "format ascii 1.0" in text and "element face 1" in text
    assert text.strip().splitlines()[-1] == "3 0 1 2"
    assert "1.5 0 0" in text


@pytest.mark.parametrize("binary", [True, False])
def test_ply_exact_round_trip_via_trimesh(tmp_path, grid, binary):
    v, f = grid
    p = write_ply(tmp_path / "g.ply", v, f, binary=binary)
    m = trimesh.load(p, process=False)
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.faces, f)


def test_obj_round_trip_uv_normals_colors(tmp_path, grid, rng):
    v, f = grid
    uv = rng.random((len(v), 2))
    n = rng.normal(size=v.shape)
    c = rng.random(v.shape)
    p = write_obj(tmp_path / "g.obj", v, f, uv=uv, normals=n, colors=c)
    o = read_obj(p)
    np.testing.assert_array_equal(o.vertices, v)
    np.testing.assert_array_equal(o.faces, f)
    np.testing.assert_array_equal(o.uv[o.face_uv], uv[f])
    np.testing.assert_array_equal(o.normals[o.face_normal], n[f])
    np.testing.assert_allclose(o.colors, c, atol=1e-9)
    assert o.mtllib is None and not (tmp_path / "g.mtl").exists()


def test_obj_corner_uv_keeps_seams(tmp_path, grid, rng):
    v, f = grid
    cu = rng.random((len(f), 3, 2))
    o = read_obj(write_obj(tmp_path / "s.obj", v, f, corner_uv=cu))
    np.testing.assert_array_equal(o.uv[o.face_uv], cu)
    assert len(o.uv) == len(f) * 3  # all corners distinct


def test_obj_texture_copied_or_encoded(tmp_path, grid, rng, data_dir):
    v, f = grid
    uv = rng.random((len(v), 2))
    jpg = data_dir / "scans" / "james" / "james.jpg"
    out = tmp_path / "out"
    out.mkdir()
    write_obj(out / "head.obj", v, f, uv=uv, texture=jpg)
    assert (out / "head.jpg").read_bytes() == jpg.read_bytes()
    assert "map_Kd head.jpg" in (out / "head.mtl").read_text()
    o = read_obj(out / "head.obj")
    assert o.mtllib == "head.mtl" and o.materials == ["material_0"]
    img = rng.integers(0, 256, (3, 7, 3), dtype=np.uint8)
    write_obj(out / "px.obj", v, f, uv=uv, texture=img)
    from PIL import Image

    np.testing.assert_array_equal(np.asarray(Image.open(out / "px.png")), img)
    # rewriting onto the texture's own location must not truncate it
    write_obj(out / "head.obj", v, f, uv=uv, texture=out / "head.jpg")
    assert (out / "head.jpg").read_bytes() == jpg.read_bytes()


def test_write_mesh_dispatch(tmp_path, grid):
    v, f = grid
    for suffix in (".ply", ".obj", ".glb", ".vtk"):
        p = write_mesh(tmp_path / f"m{suffix}", v, f)
        assert p.is_file()
    np.testing.assert_array_equal(read_vtk(tmp_path / "m.vtk")["vertices"], v)
    np.testing.assert_allclose(read_glb(tmp_path / "m.glb").vertices, v, atol=1e-4)
    np.testing.assert_array_equal(read_obj(tmp_path / "m.obj").vertices, v)
    with pytest.raises(InputError, match="unknown mesh format"):
        write_mesh(tmp_path / "m.stl", v, f)
    with pytest.raises(InputError, match="cannot store morph_targets"):
        write_mesh(tmp_path / "m.obj", v, f, morph_targets={"a": v})
    with pytest.raises(InputError, match="cannot store texture, uv"):
        write_mesh(tmp_path / "m.ply", v, f, uv=np.zeros((len(v), 2)), texture=np.zeros((2, 2, 3), np.uint8))


def test_invalid_input_and_atomicity(tmp_path, grid, monkeypatch):
    v, f = grid
    good = write_ply(tmp_path / "keep.ply", v, f)
    before = good.read_bytes()
    with pytest.raises(InputError, match="NaN"):
        write_ply(good, np.full_like(v, np.nan), f)
    with pytest.raises(InputError, match="faces"):
        write_ply(good, v, f + 100)
    with pytest.raises(InputError, match="colors"):
        write_ply(good, v, f, colors=np.full(v.shape, 2.0))
    with pytest.raises(InputError, match="texture"):
        write_obj(tmp_path / "t.obj", v, f, texture=np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(InputError, match="does not exist"):
        write_obj(tmp_path / "nodir" / "t.obj", v, f)

    # a failure half-way leaves the old file intact and no temporary file behind
    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_ply(good, v * 2, f)
    monkeypatch.undo()
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.ply"]


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(v=arrays(np.float64, st.tuples(st.integers(3, 30), st.just(3)),
                elements=st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)),
       seed=st.integers(0, 2**31), fmt=st.sampled_from(["ply-bin", "ply-ascii", "obj", "vtk-bin", "vtk-ascii"]))
def test_mesh_round_trip_property(tmp_path_factory, v, seed, fmt):
    f = np.random.default_rng(seed).integers(0, len(v), size=(len(v), 3))
    d = tmp_path_factory.mktemp("rt")
    if fmt == "obj":
        o = read_obj(write_obj(d / "m.obj", v, f))
        got_v, got_f = o.vertices, o.faces
    elif fmt.startswith("vtk"):
        r = read_vtk(write_vtk(d / "m.vtk", v, f, binary=fmt == "vtk-bin"))
        got_v, got_f = r["vertices"], r["faces"]
    else:
        m = trimesh.load(write_ply(d / "m.ply", v, f, binary=fmt == "ply-bin"), process=False)
        got_v, got_f = m.vertices, m.faces
    np.testing.assert_array_equal(got_v, v)
    np.testing.assert_array_equal(got_f, f)


@pytest.mark.parametrize("binary", [True, False])
def test_vtk_round_trip_normals_colours_and_space(tmp_path, grid, rng, binary):
    v, f = grid
    n = rng.normal(size=v.shape)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    c = rng.integers(0, 256, size=(len(v), 3)).astype(np.uint8)
    s = read_scan(write_vtk(tmp_path / "m.vtk", v, f, normals=n, colors=c, binary=binary, space="LPS"))
    np.testing.assert_array_equal(s.vertices, v)
    np.testing.assert_array_equal(s.faces, f)
    np.testing.assert_allclose(s.normals, n, atol=1e-12)
    np.testing.assert_allclose(s.colors * 255, c, atol=1e-6)
    assert s.space == "LPS" and s.normals_source == "file"
    cloud = read_vtk(write_vtk(tmp_path / "c.vtk", v, binary=binary))
    assert cloud["faces"] is None and read_scan(tmp_path / "c.vtk").space is None
    with pytest.raises(InputError, match="space"):
        write_vtk(tmp_path / "x.vtk", v, f, space="lps")


def test_obj_corner_uv_without_seams_is_one_vt_per_vertex(tmp_path, prototype):
    """Common readers keep the vertex order of an OBJ with one vt per v; a seam layout warns."""
    from anatoface.io import ScanWarning

    s = prototype.skin
    p = write_obj(tmp_path / "a.obj", s.vertices, s.faces, corner_uv=s.uv[s.faces])
    t = trimesh.load(p, process=False)
    assert len(t.vertices) == len(s.vertices)
    np.testing.assert_allclose(t.vertices, s.vertices)
    assert sum(ln.startswith("vt ") for ln in p.read_text().splitlines()) == len(s.vertices)
    with pytest.warns(ScanWarning, match="seams .* PLY or VTK"):
        write_obj(tmp_path / "b.obj", s.vertices, s.faces, corner_uv=s.corner_uv)
