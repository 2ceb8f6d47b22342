"""write_glb / read_glb: structure, round trips, morph targets, animations, trimesh interop."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from anatoface.errors import InputError
from anatoface.io import read_glb, write_glb


@pytest.fixture()
def sphere(rng):
    m = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(m.vertices) * 90.0 + rng.normal(scale=0.5, size=m.vertices.shape)
    return v, np.asarray(m.faces, dtype=np.int64)


def _json_chunk(path):
    raw = path.read_bytes()
    magic, version, total = struct.unpack_from("<III", raw, 0)
    length, kind = struct.unpack_from("<II", raw, 12)
    return raw, (magic, version, total), json.loads(raw[20:20 + length]), kind


def test_single_triangle_layout(tmp_path):
    v = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]])
    out = write_glb(tmp_path / "tri.glb", v, [[0, 1, 2]])
    raw, (magic, version, total), doc, kind = _json_chunk(out)
    assert magic == 0x46546C67 and version == 2 and total == len(raw) and total % 4 == 0
    assert kind == 0x4E4F534A
    assert doc["asset"]["version"] == "2.0"
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    assert acc["min"] == [0.0, 0.0, 0.0] and acc["max"] == [10.0, 10.0, 0.0]
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0
    g = read_glb(out)
    np.testing.assert_array_equal(g.vertices, v)
    np.testing.assert_array_equal(g.faces, [[0, 1, 2]])


def test_round_trip_all_attributes(tmp_path, sphere, rng):
    v, f = sphere
    n = len(v)
    uv = rng.random((n, 2))
    colors = rng.random((n, 3))
    normals = rng.normal(size=(n, 3))
    targets = {"smile": rng.normal(size=(n, 3)), "jawOpen": rng.normal(size=(n, 3)) * 3}
    tex = rng.integers(0, 256, size=(12, 20, 3), dtype=np.uint8)
    out = write_glb(tmp_path / "m.glb", v, f, normals=normals, uv=uv, texture=tex,
                    vertex_colors=colors, morph_targets=targets)
    g = read_glb(out)
    # float32 storage: relative precision ~6e-8
    np.testing.assert_allclose(g.vertices, v, atol=1e-4)
    np.testing.assert_array_equal(g.faces, f)
    np.testing.assert_allclose(g.uv, uv, atol=1e-6)
    np.testing.assert_allclose(g.colors[:, :3], colors, atol=1e-6)
    np.testing.assert_allclose(g.normals, normals / np.linalg.norm(normals, axis=1, keepdims=True), atol=1e-6)
    assert g.target_names == ["smile", "jawOpen"]
    for k in targets:
        np.testing.assert_allclose(g.morph_targets[k], targets[k], atol=1e-5)
    np.testing.assert_array_equal(g.weights, [0.0, 0.0])
    import io

    from PIL import Image

    assert g.texture_mime == "image/png"
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(g.texture))), tex)


def test_trimesh_loads_same_vertices_faces_uv(tmp_path, sphere, rng):
    v, f = sphere
    uv = rng.random((len(v), 2))
    tex = rng.integers(0, 256, size=(8, 8, 3), dtype=np.uint8)
    out = write_glb(tmp_path / "m.glb", v, f, uv=uv, texture=tex,
                    morph_targets={"a": np.ones_like(v)})
    m = trimesh.load(out, process=False, force="mesh")
    np.testing.assert_allclose(m.vertices, v, atol=1e-4)
    np.testing.assert_array_equal(m.faces, f)
    # trimesh flips glTF's top-left UV origin back to the OBJ convention, as read_glb does
    np.testing.assert_allclose(m.visual.uv, uv, atol=1e-6)


def test_animation_round_trip(tmp_path, sphere):
    v, f = sphere
    targets = {"a": np.zeros_like(v), "b": np.ones_like(v), "c": -np.ones_like(v)}
    times = np.array([0.0, 0.25, 1.0])
    w = np.array([[0, 0, 0], [1, 0.5, 0], [0, 1, 0.25]])
    out = write_glb(tmp_path / "anim.glb", v, f, morph_targets=targets,
                    animation=[{"times": times, "weights": w, "name": "smile"},
                               {"times": [0, 2], "weights": {"c": [0, 1]}, "interpolation": "step"}])
    g = read_glb(out)
    assert [a["name"] for a in g.animations] == ["smile", "animation_1"]
    np.testing.assert_allclose(g.animations[0]["times"], times)
    np.testing.assert_allclose(g.animations[0]["weights"], w, atol=1e-7)
    np.testing.assert_allclose(g.animations[1]["weights"], [[0, 0, 0], [0, 0, 1]])
    assert g.animations[1]["interpolation"] == "STEP"
    doc = _json_chunk(out)[2]
    sampler_input = doc["accessors"][doc["animations"][0]["samplers"][0]["input"]]
    assert sampler_input["min"] == [0.0] and sampler_input["max"] == [1.0]
    assert doc["animations"][0]["channels"][0]["target"] == {"node": 0, "path": "weights"}


def test_scale_to_metres(tmp_path, sphere):
    v, f = sphere
    g = read_glb(write_glb(tmp_path / "m.glb", v, f, scale=0.001, morph_targets={"a": np.ones_like(v)}))
    np.testing.assert_allclose(g.vertices, v / 1000, atol=1e-7)
    np.testing.assert_allclose(g.morph_targets["a"], 0.001, rtol=1e-6)
    with pytest.raises(InputError, match="scale"):
        write_glb(tmp_path / "m.glb", v, f, scale=0)


def test_point_primitive_and_jpeg_texture_kept(tmp_path, sphere, data_dir):
    v, _ = sphere
    out = write_glb(tmp_path / "pts.glb", v, None)
    g = read_glb(out)
    assert g.faces is None
    np.testing.assert_allclose(g.vertices, v, atol=1e-4)
    jpg = data_dir / "scans" / "james" / "james.jpg"
    out = write_glb(tmp_path / "tex.glb", v, sphere[1], uv=np.zeros((len(v), 2)), texture=jpg)
    g = read_glb(out)
    assert g.texture_mime == "image/jpeg" and g.texture == jpg.read_bytes()


def test_invalid_input(tmp_path, sphere):
    v, f = sphere
    p = tmp_path / "bad.glb"
    with pytest.raises(InputError, match="vertices"):
        write_glb(p, v[:, :2], f)
    with pytest.raises(InputError, match="NaN"):
        write_glb(p, np.vstack([v, [np.nan, 0, 0]]), f)
    with pytest.raises(InputError, match="faces"):
        write_glb(p, v, f + len(v))
    with pytest.raises(InputError, match="morph_targets"):
        write_glb(p, v, f, morph_targets={"a": np.zeros((3, 3))})
    with pytest.raises(InputError, match="uv"):
        write_glb(p, v, f, texture=np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match="no `morph_targets`"):
        write_glb(p, v, f, animation={"times": [0, 1], "weights": [[0], [1]]})
    with pytest.raises(InputError, match="increasing"):
        write_glb(p, v, f, morph_targets={"a": v * 0}, animation={"times": [1, 0], "weights": [[0], [1]]})
    with pytest.raises(InputError, match="shape"):
        write_glb(p, v, f, morph_targets={"a": v * 0}, animation={"times": [0, 1], "weights": [[0, 1]]})
    with pytest.raises(InputError, match="unknown targets"):
        write_glb(p, v, f, morph_targets={"a": v * 0}, animation={"times": [0, 1], "weights": {"zz": [0, 1]}})
    assert not p.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary files left behind


def test_read_glb_rejects_bad_files(tmp_path, sphere):
    with pytest.raises(InputError, match="no such file"):
        read_glb(tmp_path / "missing.glb")
    bad = tmp_path / "junk.glb"
    bad.write_bytes(b"not a glb file at all, just text")
    with pytest.raises(InputError, match="magic"):
        read_glb(bad)
    good = write_glb(tmp_path / "ok.glb", *sphere)
    trunc = tmp_path / "trunc.glb"
    trunc.write_bytes(good.read_bytes()[:-100])
    with pytest.raises(InputError, match="truncated"):
        read_glb(trunc)
