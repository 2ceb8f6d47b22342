"""GLB for DCC tools: metres, normals, texture material, several morph targets, layers as nodes.

Checked with the Khronos glTF-Validator (npm), trimesh and pygltflib.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

sys.path.insert(0, str(Path(__file__).parent))
from gltf_oracle import assert_valid, validate  # noqa: E402

from anatoface.errors import InputError  # noqa: E402
from anatoface.io import read_glb, write_glb  # noqa: E402
from anatoface.io.gltf import MM_TO_M, GlbLayer  # noqa: E402
from anatoface.outputs import write_head_glb  # noqa: E402


@pytest.fixture(scope="module")
def head_glb(tmp_path_factory, prototype):
    s = prototype.skin
    rng = np.random.default_rng(7)
    img = (rng.random((64, 128, 3)) * 255).astype(np.uint8)
    up = np.zeros_like(s.vertices)
    up[:, 1] = 2.0
    grow = (s.vertices - s.vertices.mean(axis=0)) * 0.02
    times = np.linspace(0, 1, 5)
    out = tmp_path_factory.mktemp("glb") / "head.glb"
    write_head_glb(out, s.vertices, s.faces, uv=s.uv, texture=img, expressions={"up": up, "grow": grow},
                   animations=[{"name": "neutral-to-up", "times": times, "weights": {"up": times}},
                               {"name": "neutral-to-grow", "times": times, "weights": {"grow": times ** 2}}],
                   skull_vertices=prototype.skull.vertices, skull_faces=prototype.skull.faces,
                   muscles=prototype.muscles.to_dict())
    return out


def test_head_glb_passes_the_khronos_validator(head_glb):
    assert_valid(head_glb)


def _nodes_in_metres(head_glb) -> dict[str, np.ndarray]:
    """Each node's vertices as Blender imports them: trimesh applies the node transforms (+Y up)."""
    return {g.metadata.get("name"): np.asarray(g.vertices) for g in trimesh.load(head_glb).dump()}


def test_head_above_the_gnathion_is_0_15_to_0_30_m_in_blender_convention(head_glb, prototype):
    """The Numbers' Blender check, on the head itself: vertex to gnathion (menton), 0.15-0.30 m each way.

    The prototype head measures 0.184 (width) x 0.221 (vertex to gnathion) x 0.218 (depth) m.
    """
    v = _nodes_in_metres(head_glb)["skin"]
    assert v.shape == (11248, 3)
    assert np.allclose(v, prototype.skin.vertices * MM_TO_M, atol=1e-7)  # order kept, metres
    chin = v[prototype.landmarks["gnathion"], 1]
    head = v[v[:, 1] >= chin]
    ext = head.max(axis=0) - head.min(axis=0)
    assert np.all((ext >= 0.15) & (ext <= 0.30)), ext
    assert 0.20 < v[:, 1].max() - chin < 0.25  # head height, vertex to gnathion (an adult's is ~0.22-0.24 m)


def test_whole_skin_with_its_neck_is_0_338_m_tall_and_every_node_is_in_metres(head_glb, prototype):
    """The whole skin is not within 0.15-0.30 m: its neck reaches 0.117 m below the gnathion.

    Whole skin: 0.248 x 0.338 x 0.223 m (width, height, depth); skull and muscles lie inside it,
    so the 0.001 scale reached every node (a node left in mm would be 1000 times larger).
    """
    nodes = _nodes_in_metres(head_glb)
    assert set(nodes) == {"skin", "skull", "muscles"}
    skin = nodes["skin"]
    lo, hi = skin.min(axis=0), skin.max(axis=0)
    np.testing.assert_allclose(hi - lo, np.ptp(prototype.skin.vertices, axis=0) * MM_TO_M, atol=1e-7)
    np.testing.assert_allclose(hi - lo, [0.248, 0.338, 0.223], atol=0.001)
    assert skin[prototype.landmarks["gnathion"], 1] - lo[1] > 0.10  # the neck below the chin
    for name in ("skull", "muscles"):
        assert np.all(nodes[name].min(axis=0) > lo) and np.all(nodes[name].max(axis=0) < hi), name


def test_pygltflib_reads_targets_animations_material(head_glb):
    pygltflib = pytest.importorskip("pygltflib")
    g = pygltflib.GLTF2().load(str(head_glb))
    root = g.nodes[g.scenes[0].nodes[0]]
    assert root.scale == [MM_TO_M] * 3
    prim = g.meshes[0].primitives[0]
    assert prim.attributes.NORMAL is not None and prim.attributes.TEXCOORD_0 is not None
    assert g.meshes[0].extras["targetNames"] == ["up", "grow"]
    assert all(t.get("NORMAL") is not None for t in prim.targets)
    assert [a.name for a in g.animations] == ["neutral-to-up", "neutral-to-grow"]
    mat = g.materials[prim.material]
    assert mat.pbrMetallicRoughness.baseColorTexture.index == 0
    assert g.images[0].mimeType == "image/png"


def test_read_glb_keeps_millimetres_and_both_animations(head_glb, prototype):
    g = read_glb(head_glb)
    assert np.array_equal(g.vertices.astype(np.float32), prototype.skin.vertices.astype(np.float32))
    assert g.target_names == ["up", "grow"]
    w = {a["name"]: a["weights"] for a in g.animations}
    assert np.allclose(w["neutral-to-grow"][:, 1], np.linspace(0, 1, 5) ** 2)
    assert np.allclose(w["neutral-to-grow"][:, 0], 0.0)
    assert g.texture is not None and g.normals is not None


def test_plain_write_glb_is_valid_too(tmp_path):
    v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    a = write_glb(tmp_path / "a.glb", v, f)
    b = write_glb(tmp_path / "b.glb", v, f, node_scale=MM_TO_M,
                  layers={"line": GlbLayer(v, np.array([[0, 1], [1, 2]]))})
    reps = validate(a, b)
    assert [(r["errors"], r["warnings"]) for r in reps] == [(0, 0), (0, 0)]


def test_invalid_dcc_options(tmp_path):
    v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    with pytest.raises(InputError, match="node_scale"):
        write_glb(tmp_path / "x.glb", v, f, node_scale=0)
    with pytest.raises(InputError, match="needs `normals`"):
        write_glb(tmp_path / "x.glb", v, f, morph_targets={"a": v}, morph_normals={"a": v})
    with pytest.raises(InputError, match="names no morph target"):
        write_glb(tmp_path / "x.glb", v, f, normals=v, morph_targets={"a": v}, morph_normals={"b": v})
    with pytest.raises(InputError, match="outside its 3 vertices"):
        write_glb(tmp_path / "x.glb", v, f, layers={"l": GlbLayer(v, np.array([[0, 5]]))})
    with pytest.raises(InputError, match="GlbLayer"):
        write_glb(tmp_path / "x.glb", v, f, layers={"l": (v, f)})
    assert not any(tmp_path.iterdir())
