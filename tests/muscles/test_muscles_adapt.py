"""Muscle- and skull-layer adaptation after skin fitting (issue 4, "Muscle-layer adaptation")."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.muscles import MuscleSet
from anatoface.muscles.adapt import (
    AdaptedLayers,
    AdaptParams,
    adapt_model,
    adapt_muscles,
    adapt_skull,
    local_similarities,
    skull_control_points,
    skull_outside_skin,
    tissue_depth_stats,
)


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def _fibres(m):
    return [m.fibre] if m.kind == "linear" else list(m.fibres) if m.kind == "sheet" else []


def _attachments(ms: MuscleSet) -> np.ndarray:
    return np.array([fb.attachment for m in ms for fb in _fibres(m)])


def _flat(ms: MuscleSet) -> np.ndarray:
    out = []
    for m in ms:
        if m.kind == "sphincter":
            out += [m.centre, m.axis_u, m.axis_v, [m.semi_u_mm, m.semi_v_mm, m.depth_mm]]
        else:
            for fb in _fibres(m):
                out += [fb.attachment, fb.tissue_depth]
            out.append([m.falloff_start_mm, m.falloff_end_mm])
    return np.concatenate([np.ravel(x) for x in out])


@pytest.fixture(scope="module")
def layer(prototype):
    skin, skull = prototype.skin, prototype.skull
    cv, cp = skull_control_points(skull.vertices, skull.faces, skin.vertices, skin.faces)
    return prototype.muscles, cv, cp


# ----------------------------------------------------------------------------- analytic


def test_local_similarities_recovers_rotation_and_scale(rng):
    pts = rng.normal(size=(40, 3)) * 10
    r1, r2 = _rotation(rng), _rotation(rng)
    tgt = pts.copy()
    tgt[:20] = 1.5 * pts[:20] @ r1.T + [1.0, 2.0, 3.0]
    tgt[20:] = pts[20:] @ r2.T - 4.0
    rows = np.repeat([0, 1], 20)
    rot, scale, cs, ct = local_similarities(rows, np.arange(40), 2, pts, tgt)
    assert np.allclose(rot[0], r1, atol=1e-10) and np.allclose(rot[1], r2, atol=1e-10)
    assert np.allclose(scale, [1.5, 1.0])
    assert np.allclose(cs[0], pts[:20].mean(axis=0)) and np.allclose(ct[1], tgt[20:].mean(axis=0))
    assert np.allclose(np.linalg.det(rot), 1.0)


def test_local_similarities_reflection_is_not_a_rotation(rng):
    pts = rng.normal(size=(10, 3))
    rot, _, _, _ = local_similarities(np.zeros(10, int), np.arange(10), 1, pts, pts * [-1, 1, 1])
    assert np.linalg.det(rot[0]) == pytest.approx(1.0)


# ----------------------------------------------------------------------------- muscles


def test_identity_returns_same_layer(prototype):
    v, f = prototype.skin.vertices, prototype.skin.faces
    ms = prototype.muscles
    out = adapt_muscles(v, v.copy(), f, ms)
    assert out.names == ms.names
    assert np.abs(_flat(out) - _flat(ms)).max() < 1e-9


def test_rigid_motion_moves_muscles_rigidly(prototype, rng):
    v, f = prototype.skin.vertices, prototype.skin.faces
    ms = prototype.muscles
    r, t = _rotation(rng), np.array([12.0, -30.0, 7.5])
    out = adapt_muscles(v, v @ r.T + t, f, ms)
    assert np.abs(_attachments(out) - (_attachments(ms) @ r.T + t)).max() < 1e-6
    for m0, m1 in zip(ms, out, strict=True):
        if m0.kind == "sphincter":
            assert np.allclose(m1.centre, r @ m0.centre + t, atol=1e-6)
            assert np.allclose(m1.axis_u, r @ m0.axis_u, atol=1e-9)
            assert np.allclose(m1.axis_v, r @ m0.axis_v, atol=1e-9)
            assert m1.semi_u_mm == pytest.approx(m0.semi_u_mm, rel=1e-9)
            assert m1.semi_v_mm == pytest.approx(m0.semi_v_mm, rel=1e-9)
        else:
            assert m1.falloff_end_mm == pytest.approx(m0.falloff_end_mm, rel=1e-9)
            for a, b in zip(_fibres(m0), _fibres(m1), strict=True):
                assert np.allclose(b.tissue_depth, r @ a.tissue_depth, atol=1e-9)


def test_uniform_scaling_scales_ellipses(prototype):
    v, f = prototype.skin.vertices, prototype.skin.faces
    ms = prototype.muscles
    s = 1.12
    out = adapt_muscles(v, s * v, f, ms)
    for m0, m1 in zip(ms.of_kind("sphincter"), out.of_kind("sphincter"), strict=True):
        assert m1.semi_u_mm == pytest.approx(s * m0.semi_u_mm, rel=1e-9)
        assert m1.semi_v_mm == pytest.approx(s * m0.semi_v_mm, rel=1e-9)
        assert np.allclose(m1.centre, s * m0.centre, atol=1e-8)
        assert np.allclose(m1.axis_u, m0.axis_u, atol=1e-9)
    # depth vectors keep their length by default: a' = s c - d
    for m0, m1 in zip(ms, out, strict=True):
        for a, b in zip(_fibres(m0), _fibres(m1), strict=True):
            c = a.attachment + a.tissue_depth
            assert np.allclose(b.attachment, s * c - a.tissue_depth, atol=1e-8)
    # with scale_depth the whole layer scales
    out2 = adapt_muscles(v, s * v, f, ms, params=AdaptParams(scale_depth=True))
    assert np.allclose(_attachments(out2), s * _attachments(ms), atol=1e-8)


def test_local_deformation_stays_local(prototype):
    """Moving only the chin leaves the brow muscles where they were."""
    v, f = prototype.skin.vertices, prototype.skin.faces
    ms = prototype.muscles
    v1 = v.copy()
    chin = v[:, 1] < -50
    v1[chin, 2] += 5.0
    out = adapt_muscles(v, v1, f, ms)
    assert np.allclose(out["frontalis_R"].fibres[0].attachment, ms["frontalis_R"].fibres[0].attachment)
    assert np.allclose(out["orbicularis_oculi_L"].centre, ms["orbicularis_oculi_L"].centre, atol=1e-9)
    moved = out["mentalis_R"].fibre.attachment - ms["mentalis_R"].fibre.attachment
    assert moved[2] > 2.0


# ----------------------------------------------------------------------------- skull


def test_skull_identity_and_rigid(prototype, layer, rng):
    skin, skull = prototype.skin, prototype.skull
    ms, cv, cp = layer
    k = adapt_skull(skull.vertices, skin.vertices, skin.vertices, skin.faces, ms, ms, skull_faces=skull.faces,
                    control_skin_vertices=cv, control_skull_points=cp)
    assert np.abs(k - skull.vertices).max() < 1e-9
    r, t = _rotation(rng), np.array([-3.0, 8.0, 20.0])
    v1 = skin.vertices @ r.T + t
    ms1 = adapt_muscles(skin.vertices, v1, skin.faces, ms)
    k1 = adapt_skull(skull.vertices, skin.vertices, v1, skin.faces, ms, ms1, skull_faces=skull.faces,
                     control_skin_vertices=cv, control_skull_points=cp)
    assert np.abs(k1 - (skull.vertices @ r.T + t)).max() < 1e-6


def test_adapt_model_identity(prototype):
    out = adapt_model(prototype, prototype.skin.vertices)
    assert isinstance(out, AdaptedLayers)
    assert np.abs(out.skull_vertices - prototype.skull.vertices).max() < 1e-9
    assert np.abs(_flat(out.muscles) - _flat(prototype.muscles)).max() < 1e-9
    ref = tissue_depth_stats(prototype.skin.vertices, prototype.skin.faces, prototype.skull.vertices,
                             skull_faces=prototype.skull.faces, mask=prototype.skin.face_region)
    assert out.depth_stats == pytest.approx(ref)
    d = out.as_dict()
    assert d["muscles"]["format"] == "anatoface-muscles" and d["skull_faces"].shape[1] == 3
    assert d["skull_check"]["ok"] and d["skull_check"]["max_stretch"] == pytest.approx(1.0)


def test_tissue_depth_stats_casts_on_a_given_caster_of_its_skull_only(prototype):
    from anatoface.mesh.ray import MeshRayCaster

    skin, skull = prototype.skin, prototype.skull
    args = (skin.vertices, skin.faces, skull.vertices)
    ref = tissue_depth_stats(*args, skull_faces=skull.faces, mask=skin.face_region)
    same = MeshRayCaster(skull.vertices, skull.faces)
    assert tissue_depth_stats(*args, skull_faces=skull.faces, mask=skin.face_region, rays=same) == ref
    assert "_embree" in same.__dict__ or same.backend == "numpy"  # it was cast on
    other = MeshRayCaster(skull.vertices + [0.0, 0.0, 5.0], skull.faces)  # another skull's: not used
    assert tissue_depth_stats(*args, skull_faces=skull.faces, mask=skin.face_region, rays=other) == ref
    assert "_embree" not in other.__dict__ and "tree" not in other.__dict__


def _ict_subject(prototype, seed: int, sigma: float = 1.0) -> np.ndarray:
    from anatoface import assets

    deltas = np.load(assets.fetch("ict/ict_identity_modes.npz"))["deltas"]
    w = np.random.default_rng(seed).normal(scale=sigma, size=len(deltas))
    n = len(prototype.skin.vertices)
    return prototype.skin.vertices + 10.0 * np.einsum("k,kvj->vj", w, deltas[:, :n].astype(np.float64))


@pytest.mark.parametrize("seed", [1])
def test_ict_identity_skull_stays_inside(prototype, seed):
    skin = prototype.skin
    v1 = _ict_subject(prototype, seed)
    out = adapt_model(prototype, v1)
    # the skull never pierces the fitted skin (away from the eye/mouth openings and the neck cut)
    assert not skull_outside_skin(out.skull_vertices, v1, skin.faces).any()
    # ≥ 1 mm under the skin wherever it lies under it, no depth ray leaving through it, no stretched triangle
    assert out.skull_check["ok"], out.skull_check
    # tissue depths stay plausible: same median as the prototype within 2 mm, no vanishing depth
    proto = tissue_depth_stats(skin.vertices, skin.faces, prototype.skull.vertices,
                               skull_faces=prototype.skull.faces, mask=skin.face_region)
    assert abs(out.depth_stats["median"] - proto["median"]) < 2.0
    assert out.depth_stats["p05"] > 0.5 * proto["p05"]
    assert out.depth_stats["min"] >= 0.0
    # adapted fibres still run under the fitted skin and attachments stay on the adapted skull
    from anatoface.mesh import MeshClosestPoint

    att = _attachments(out.muscles)
    _, d, _, _ = MeshClosestPoint(out.skull_vertices, out.skull_faces).query(att)
    assert np.median(d) < 0.5 and d.max() < 2.0
    from anatoface.mesh import vertex_normals

    mids = np.array([0.5 * (fb.attachment + fb.insertion.position(v1, skin.faces))
                     for m in out.muscles for fb in _fibres(m)])
    q, _, fi, w = MeshClosestPoint(v1, skin.faces).query(mids)
    n = np.einsum("nk,nkj->nj", w, vertex_normals(v1, skin.faces)[skin.faces[fi]])
    assert (np.einsum("nj,nj->n", mids - q, n) < 0).all()


def test_invalid_input(prototype):
    v, f = prototype.skin.vertices, prototype.skin.faces
    ms = prototype.muscles
    with pytest.raises(InputError, match="fitted_skin_vertices"):
        adapt_muscles(v, v[:-1], f, ms)
    with pytest.raises(InputError, match="NaN"):
        bad = v.copy()
        bad[0, 0] = np.nan
        adapt_muscles(v, bad, f, ms)
    with pytest.raises(InputError, match="MuscleSet"):
        adapt_muscles(v, v, f, list(ms))
    with pytest.raises(InputError, match="faces"):
        adapt_muscles(v, v, f[:10], ms)
    with pytest.raises(InputError, match="ring"):
        AdaptParams(ring=0)
    with pytest.raises(InputError, match="clearance"):
        AdaptParams(clearance_mm=-1.0)
    sk = prototype.skull
    with pytest.raises(InputError, match="same muscles"):
        adapt_skull(sk.vertices, v, v, f, ms, MuscleSet(ms.muscles[:-1]), skull_faces=sk.faces)
    with pytest.raises(InputError, match="mask"):
        tissue_depth_stats(v, f, sk.vertices, mask=np.ones(3, bool))
    with pytest.raises(InputError, match="exclude_skin"):
        skull_control_points(sk.vertices, sk.faces, v, f, exclude_skin=np.ones(3, bool))


def test_the_ears_drive_no_skull_control_point(prototype, layer):
    """The basis leaves the ears out (cartilage: a fit of a scan without ears says nothing of the bone)."""
    skin, skull = prototype.skin, prototype.skull
    _, cv_all, _ = layer
    assert prototype.ears[cv_all].any()  # without the mask some ear vertices drive it
    b = prototype.skull_basis()
    assert not prototype.ears[b.control_skin_vertices].any()
    cv, cp = skull_control_points(skull.vertices, skull.faces, skin.vertices, skin.faces,
                                  exclude_skin=prototype.ears)
    assert not prototype.ears[cv].any()
    # elsewhere the same points (one per voxel: a voxel across the ear's border may pick another vertex)
    rest = cv_all[~prototype.ears[cv_all]]
    assert np.isin(rest, cv).mean() > 0.95


def test_skull_basis_from_the_cache_is_the_computed_one(prototype, tmp_path, monkeypatch):
    """The prototype's cached skull basis (memory and disk) gives what computing it gives,
    for a template too, and the adaptation takes it as its default."""
    from anatoface.muscles.adapt import SkullBasis, skull_basis
    from anatoface.prototype import _cache

    monkeypatch.setattr(_cache, "cache_dir", lambda: tmp_path)
    fresh = skull_basis(prototype)
    proto = type(prototype)(prototype.skin, prototype.landmarks)  # an instance with empty memos
    for p in (proto, type(prototype)(prototype.skin, prototype.landmarks)):  # computed + written, then read
        b = p.skull_basis()
        assert isinstance(b, SkullBasis) and b is p.skull_basis()
        for k, v in fresh.as_arrays().items():
            assert getattr(b, k).dtype == v.dtype and np.array_equal(getattr(b, k), v)
    assert len(list(tmp_path.glob("skull-basis-*.npz"))) == 1
    s0 = prototype.skin.vertices
    tpl = prototype.with_template(s0 * 1.02)
    assert np.array_equal(tpl.skull_basis().control_skull_points, skull_basis(tpl).control_skull_points)
    assert len(list(tmp_path.glob("skull-basis-*.npz"))) == 1  # a template's stays in memory
    v1 = s0 * 1.03 + 1.0
    a = adapt_model(proto, v1)
    b = adapt_model(proto, v1, basis=fresh)
    assert np.array_equal(a.skull_vertices, b.skull_vertices)
    with pytest.raises(InputError, match="control_skull_points"):
        adapt_skull(prototype.skull.vertices, s0, s0, prototype.skin.faces, prototype.muscles, prototype.muscles,
                    skull_faces=prototype.skull.faces, control_skin_vertices=fresh.control_skin_vertices,
                    control_skull_points=np.zeros((3, 3)))


def test_vertices_outside_the_skin_are_pushed_under_it():
    """`_push_outside_in`: a sphere skull with a few vertices poked out through a sphere skin comes
    back under it at the clearance; the other vertices do not move."""
    import trimesh

    from anatoface.muscles.clearance import _push_outside_in

    skin = trimesh.creation.icosphere(3, radius=50.0)
    bone = np.asarray(trimesh.creation.icosphere(3, radius=45.0).vertices) * 1.0
    poked = np.array([0, 7, 40])
    bone[poked] *= 53.0 / 45.0
    out, moved = _push_outside_in(bone, np.asarray(skin.vertices), np.asarray(skin.faces, dtype=np.int64), 1.0)
    r = np.linalg.norm(out, axis=1)
    assert moved == 3 and np.all(r[poked] < 49.2) and np.all(r[poked] > 48.8)
    keep = np.setdiff1d(np.arange(len(bone)), poked)
    assert np.array_equal(out[keep], bone[keep])


@pytest.mark.slow
def test_an_extreme_identity_keeps_its_skull_under_the_skin(prototype):
    """An ICT identity with 10x mode weights (seed 4 of bench_muscles.py) used as the fitted skin: the
    smooth clearance correction alone left 14 skull vertices outside it; none are left."""
    from anatoface import assets
    from anatoface.muscles.adapt import skull_outside_skin

    skin = prototype.skin
    deltas = np.load(assets.fetch("ict/ict_identity_modes.npz"))["deltas"]
    w = np.random.default_rng(4).normal(size=len(deltas))
    v1 = skin.vertices + 10.0 * np.einsum("k,kvj->vj", w, deltas[:, :len(skin.vertices)].astype(np.float64))
    out = adapt_model(prototype, v1)
    assert not skull_outside_skin(out.skull_vertices, v1, skin.faces).any()
    assert out.skull_check["outside"] == 0
