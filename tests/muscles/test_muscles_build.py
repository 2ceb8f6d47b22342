"""The prototype muscle layer: definitions, geometry on skin and skull (issue 2, section 5)."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.mesh import MeshClosestPoint, vertex_normals
from anatoface.muscles import MuscleSet
from anatoface.muscles.build import (
    REQUIRED_LINEAR,
    build_muscles,
    expand_definitions,
    load_definitions,
)
from anatoface.prototype import load_prototype_muscles

MIRROR = np.array([-1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def muscles(prototype) -> MuscleSet:
    return load_prototype_muscles()


@pytest.fixture(scope="module")
def skin(prototype):
    return prototype.skin


def _fibres(m):
    return [m.fibre] if m.kind == "linear" else list(m.fibres) if m.kind == "sheet" else []


def _signed_skin(points, skin):
    """Signed distance of points to the skin, negative inside (interpolated vertex normal)."""
    q, d, f, w = MeshClosestPoint(skin.vertices, skin.faces).query(points)
    vn = vertex_normals(skin.vertices, skin.faces)
    n = np.einsum("nk,nkj->nj", w, vn[skin.faces[f]])
    return np.where(np.einsum("nj,nj->n", points - q, n) >= 0, d, -d)


# ----------------------------------------------------------------------------- analytic cases


def _sphere(radius: float, subdivisions: int = 4):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def test_build_on_concentric_spheres():
    """Skin sphere r=100 over skull sphere r=90: attachments on the skull, radial 10 mm depth."""
    sv, sf = _sphere(100.0)
    kv, kf = _sphere(90.0)
    lm = {"front": int(np.argmax(sv[:, 2])), "up": int(np.argmax(sv[:, 1])), "right": int(np.argmin(sv[:, 0]))}
    defs = load_definitions("""
[[linear]]
name = "test"
bilateral = true
attachment = { front = [-30.0, 20.0] }
insertion = { landmark = "front", offset = [-10.0, -5.0, 0.0] }
zone_angle_deg = 40.0
falloff = [0.1, 1.2]

[[sphincter]]
name = "ring"
side = "M"
centre = { landmarks = ["front"] }
axis_u = ["right", "front"]
up = ["front", "up"]
semi_u_mm = 20.0
semi_v_mm = 10.0
""")
    ms = build_muscles(sv, sf, lm, kv, kf, definitions=defs)
    assert ms.names == ["test_R", "test_L", "ring"]
    for m in ms.of_kind("linear"):
        a = m.fibre.attachment
        assert abs(np.linalg.norm(a) - 90.0) < 0.3            # on the (faceted) skull sphere
        depth = m.fibre.tissue_depth
        assert abs(np.linalg.norm(depth) - 10.0) < 0.5
        assert np.dot(depth, a) / (np.linalg.norm(depth) * np.linalg.norm(a)) > 0.999   # radial
        cp = m.fibre.attachment_skin.position(sv, sf)
        assert np.allclose(cp, a + depth, atol=1e-9)
        length = np.linalg.norm(m.fibre.insertion.position(sv, sf) - a)
        assert m.falloff_start_mm == pytest.approx(0.1 * length)
        assert m.falloff_end_mm == pytest.approx(1.2 * length)
    r, left = ms["test_R"], ms["test_L"]
    assert np.linalg.norm(r.fibre.attachment * MIRROR - left.fibre.attachment) < 1.0
    ring = ms["ring"]
    assert np.isclose(ring.axis_u @ ring.axis_v, 0.0, atol=1e-12)
    assert np.isclose(np.linalg.norm(ring.axis_u), 1.0) and np.isclose(np.linalg.norm(ring.axis_v), 1.0)


def test_expand_mirrors_specs():
    defs = load_definitions("""
[[linear]]
name = "m"
bilateral = true
attachment = { front = [-20.0, 5.0] }
insertion = { landmark = "cheilion_R", offset = [-3.0, 1.0, 2.0] }
zone_angle_deg = 30.0
falloff = [0.1, 1.0]
""")
    (k1, s1, r), (k2, s2, left) = expand_definitions(defs)
    assert (s1, s2) == ("R", "L") and r["name"] == "m_R" and left["name"] == "m_L"
    assert left["attachment"] == {"front": [20.0, 5.0]}
    assert left["insertion"] == {"landmark": "cheilion_L", "offset": [3.0, 1.0, 2.0]}


# ----------------------------------------------------------------------------- the prototype


def test_required_muscles_present(muscles):
    names = set(muscles.names)
    assert len(muscles) >= 24
    for base in REQUIRED_LINEAR:
        for side in ("R", "L"):
            assert muscles[f"{base}_{side}"].kind == "linear"
    assert muscles["procerus"].kind == "linear"
    for name in ("frontalis_R", "frontalis_L"):
        assert muscles[name].kind == "sheet"
        assert len(muscles[name].fibres) >= 5
    for name in ("orbicularis_oris", "orbicularis_oculi_R", "orbicularis_oculi_L"):
        assert muscles[name].kind == "sphincter"
    assert {m.kind for m in muscles} == {"linear", "sheet", "sphincter"}
    assert len(names) == len(muscles)           # unique names


def test_attachments_lie_on_skull(muscles, prototype):
    skull = prototype.skull
    att = np.array([fb.attachment for m in muscles for fb in _fibres(m)])
    _, d, _, _ = MeshClosestPoint(skull.vertices, skull.faces).query(att)
    assert d.max() <= 0.5


def test_anchors_inside_their_triangles(muscles, skin):
    anchors = []
    for m in muscles:
        for fb in _fibres(m):
            anchors += [fb.insertion, fb.attachment_skin]
        if m.kind == "sphincter":
            anchors += [m.ref_u, m.ref_v]
    faces = np.array([a.face for a in anchors])
    bary = np.stack([a.bary for a in anchors])
    assert faces.min() >= 0 and faces.max() < len(skin.faces)
    assert bary.min() >= -1e-12
    assert np.allclose(bary.sum(axis=1), 1.0, atol=1e-9)


def test_counterparts_and_tissue_depth(muscles, skin):
    for m in muscles:
        for fb in _fibres(m):
            cp = fb.attachment_skin.position(skin.vertices, skin.faces)
            assert np.allclose(cp, fb.attachment + fb.tissue_depth, atol=1e-9), m.name
            depth = np.linalg.norm(fb.tissue_depth)
            assert 0.5 < depth < 40.0, (m.name, depth)


def test_left_right_mirror(muscles, skin):
    v, f = skin.vertices, skin.faces
    pairs = [(m, muscles[m.name[:-2] + "_L"]) for m in muscles if m.name.endswith("_R")]
    assert len(pairs) >= 12
    for r, left in pairs:
        assert r.kind == left.kind
        if r.kind == "sphincter":
            assert np.linalg.norm(r.centre * MIRROR - left.centre) < 3.0
            for a, b in ((r.ref_u, left.ref_u), (r.ref_v, left.ref_v)):
                assert np.linalg.norm(a.position(v, f) * MIRROR - b.position(v, f)) < 3.0, r.name
            continue
        # left linear and sheet muscles are the right ones mirrored: insertions and skin
        # counterparts up to the skin's asymmetry (0.05 mm per vertex, 0.25 mm as closest points), attachments up to the skull's
        # (the closest skull point to the mirrored attachment; the skull asset is a real skull)
        assert r.falloff_start_mm == left.falloff_start_mm and r.falloff_end_mm == left.falloff_end_mm
        for a, b in zip(_fibres(r), _fibres(left), strict=True):
            assert np.linalg.norm(a.attachment * MIRROR - b.attachment) < 2.0, r.name
            assert np.linalg.norm(a.insertion.position(v, f) * MIRROR - b.insertion.position(v, f)) < 0.25, r.name
            cp_r = a.attachment_skin.position(v, f)
            cp_l = b.attachment_skin.position(v, f)
            assert np.linalg.norm(cp_r * MIRROR - cp_l) < 0.25, r.name


def test_midline_muscles_on_midline(muscles, skin):
    p = muscles["procerus"]
    assert abs(p.fibre.attachment[0]) < 2.0
    assert abs(p.fibre.insertion.position(skin.vertices, skin.faces)[0]) < 2.0
    assert abs(muscles["orbicularis_oris"].centre[0]) < 1.0


def test_fibres_run_under_the_skin(muscles, skin):
    t = np.linspace(0.02, 0.98, 25)
    for m in muscles:
        for fb in _fibres(m):
            a = fb.attachment
            b = fb.insertion.position(skin.vertices, skin.faces)
            sd = _signed_skin(a + t[:, None] * (b - a), skin)
            mid = (t > 0.25) & (t < 0.75)
            assert sd[mid].max() < 0.0, m.name           # the body of the fibre is inside the head
            assert sd.max() < 0.3, m.name                # and never more than a hair outside near the ends


def test_anatomical_placement(muscles, prototype):
    """Coarse atlas checks against landmarks (subject's right side, -x)."""
    v, f = prototype.skin.vertices, prototype.skin.faces
    lm = {n: v[i] for n, i in prototype.landmarks.items()}
    zyg = muscles["zygomaticus_major_R"].fibre
    # origin on the cheekbone above the mouth corner and lateral to it; insertion near the mouth corner
    assert zyg.attachment[1] > lm["cheilion_R"][1] + 25 and zyg.attachment[0] < lm["cheilion_R"][0] - 10
    assert np.linalg.norm(zyg.insertion.position(v, f) - lm["cheilion_R"]) < 15
    dao = muscles["depressor_anguli_oris_R"].fibre
    assert dao.attachment[1] < lm["cheilion_R"][1] - 10                   # pulls the corner down
    fr = muscles["frontalis_R"]
    ins_y = [fb.insertion.position(v, f)[1] for fb in fr.fibres]
    att_y = [fb.attachment[1] for fb in fr.fibres]
    assert min(att_y) > max(ins_y) + 20                                     # fibres run up the forehead
    assert min(ins_y) > lm["exocanthion_R"][1] + 10                         # insert at the brow
    oc = muscles["orbicularis_oculi_R"]
    mid_eye = 0.5 * (lm["endocanthion_R"] + lm["exocanthion_R"])
    assert np.linalg.norm(oc.centre - mid_eye) < 5
    oris = muscles["orbicularis_oris"]
    assert oris.semi_u_mm > np.linalg.norm(lm["cheilion_L"] - lm["cheilion_R"]) / 2


def test_sphincter_ellipses(muscles, skin):
    for m in muscles.of_kind("sphincter"):
        assert np.isclose(np.linalg.norm(m.axis_u), 1.0) and np.isclose(np.linalg.norm(m.axis_v), 1.0)
        assert abs(m.axis_u @ m.axis_v) < 1e-12
        assert m.semi_u_mm > 0 and m.semi_v_mm > 0
        # reference points: skin points near the two axis ends
        ru = m.ref_u.position(skin.vertices, skin.faces)
        rv = m.ref_v.position(skin.vertices, skin.faces)
        assert np.linalg.norm(ru - (m.centre + m.semi_u_mm * m.axis_u)) < 10.0, m.name
        assert np.linalg.norm(rv - (m.centre + m.semi_v_mm * m.axis_v)) < 10.0, m.name


def test_waters_parameters(muscles, skin):
    for m in muscles:
        if m.kind == "sphincter":
            continue
        assert 0 <= m.falloff_start_mm < m.falloff_end_mm, m.name
        if m.kind == "linear":
            assert 0 < m.zone_angle_deg < 90
            # Waters' fall-off end lies beyond the insertion (fe > |head - tail| in muscle.dat)
            length = np.linalg.norm(m.fibre.insertion.position(skin.vertices, skin.faces) - m.fibre.attachment)
            assert m.falloff_end_mm > length
        else:
            assert m.band_width_mm > 0


def test_dict_round_trip(muscles):
    back = MuscleSet.from_dict(muscles.to_dict())
    assert back.names == muscles.names
    for a, b in zip(muscles, back, strict=True):
        assert a.kind == b.kind
        for fa, fb in zip(_fibres(a), _fibres(b), strict=True):
            assert np.array_equal(fa.attachment, fb.attachment)
            assert fa.insertion.face == fb.insertion.face


def test_invalid_input(prototype):
    skin, skull = prototype.skin, prototype.skull
    args = (skin.vertices, skin.faces, prototype.landmarks, skull.vertices, skull.faces)
    with pytest.raises(InputError, match="unknown landmark"):
        build_muscles(*args, definitions=load_definitions(
            '[[linear]]\nname="x"\nattachment={landmark="nope"}\ninsertion={front=[0.0,0.0]}\n'
            'zone_angle_deg=30.0\nfalloff=[0.1,1.0]\n'))
    with pytest.raises(InputError, match="front"):
        build_muscles(*args, definitions=load_definitions(
            '[[linear]]\nname="x"\nattachment={foo=1}\ninsertion={front=[0.0,0.0]}\n'
            'zone_angle_deg=30.0\nfalloff=[0.1,1.0]\n'))
    with pytest.raises(InputError, match="miss the skin"):
        build_muscles(*args, definitions=load_definitions(
            '[[linear]]\nname="x"\nattachment={front=[900.0,0.0]}\ninsertion={front=[0.0,0.0]}\n'
            'zone_angle_deg=30.0\nfalloff=[0.1,1.0]\n'))
    with pytest.raises(InputError, match="falloff"):
        build_muscles(*args, definitions=load_definitions(
            '[[linear]]\nname="x"\nattachment={front=[-20.0,0.0]}\ninsertion={front=[0.0,0.0]}\n'
            'zone_angle_deg=30.0\nfalloff=[1.0,0.5]\n'))
    with pytest.raises(InputError, match="TOML"):
        load_definitions("[[linear]\nname=")
    with pytest.raises(InputError, match="shape"):
        build_muscles(skin.vertices[:, :2], skin.faces, prototype.landmarks, skull.vertices, skull.faces)


def test_disk_cache_round_trips_and_survives_a_broken_file(tmp_path, monkeypatch, caplog):
    """The cached layer is the built one exactly; an unreadable cache file is rebuilt, with a warning."""
    import json

    import anatoface.prototype as build

    path = tmp_path / "muscles" / "muscles-test.json"
    monkeypatch.setattr(build, "_muscle_cache_path", lambda: path)
    built = build._build_muscles()
    build._muscles.cache_clear()
    try:
        assert build._muscles("test").to_dict() == built.to_dict() and path.is_file()   # built, then written
        build._muscles.cache_clear()
        again = build._muscles("test")                                                   # read back
        assert json.dumps(again.to_dict()) == json.dumps(built.to_dict())
        path.write_text("{not json")
        build._muscles.cache_clear()
        with caplog.at_level("WARNING", logger="anatoface.prototype"):
            assert build._muscles("test").to_dict() == built.to_dict()
        assert "unreadable muscle cache" in caplog.text
        assert json.loads(path.read_text())["format"] == "anatoface-muscles"            # rewritten
    finally:
        build._muscles.cache_clear()
