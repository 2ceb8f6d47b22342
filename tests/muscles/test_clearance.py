"""Skin–skull clearance of an adapted skull: the measure and the smooth correction (issue 30)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from anatoface.errors import InputError
from anatoface.muscles.clearance import (
    ClearanceParams,
    SkullCheck,
    check_skull,
    edge_stretch,
    enforce_clearance,
    failing_rays,
)

SKIN_R, BONE_R = 50.0, 45.0


@pytest.fixture(scope="module")
def spheres():
    skin = trimesh.creation.icosphere(4, radius=SKIN_R)
    bone = trimesh.creation.icosphere(3, radius=BONE_R)
    return (np.asarray(skin.vertices, dtype=np.float64), np.asarray(skin.faces, dtype=np.int64),
            np.asarray(bone.vertices, dtype=np.float64), np.asarray(bone.faces, dtype=np.int64))


def _bump(v: np.ndarray, height: float, *, width_deg: float = 20.0) -> np.ndarray:
    """``v`` with a smooth radial bump of ``height`` mm around +z (cos² profile)."""
    r = np.linalg.norm(v, axis=1)
    ang = np.degrees(np.arccos(np.clip(v[:, 2] / r, -1, 1)))
    w = np.where(ang < width_deg, np.cos(0.5 * np.pi * ang / width_deg) ** 2, 0.0)
    return v * ((r + height * w) / r)[:, None]


# ----------------------------------------------------------------------------- the measure


def test_concentric_spheres_measure(spheres):
    sv, sf, kv, kf = spheres
    c = check_skull(kv, kf, sv, sf, reference_vertices=kv)
    assert isinstance(c, SkullCheck) and c.ok
    assert c.vertices_under == len(kv) and c.outside == 0 and c.below_min == 0
    # along the outward ray, to a faceted sphere of radius 50: between 5 mm less the facets' sag and 5 mm
    sag = SKIN_R * (1 - np.cos(np.radians(3.0)))
    assert 5.0 - sag <= c.clearance_mm["min"] <= c.clearance_mm["median"] <= 5.0 + 1e-9
    assert c.rays == len(sv) and c.rays_leaving == 0 and c.ray_depth_min_mm == pytest.approx(5.0, abs=0.2)
    assert c.stretched_triangles == 0 and c.max_stretch == pytest.approx(1.0)
    # a scale to another frame scales the figures, not the counts of vertices
    c2 = check_skull(kv, kf, sv, sf, report_scale=0.1)
    assert c2.clearance_mm["min"] == pytest.approx(0.1 * c.clearance_mm["min"])
    assert c2.below_min == c2.vertices_under and not c2.ok


def test_dented_skull_measure_counts(spheres):
    """A bump of the bone toward the skin: the vertices within 1 mm of it are short; through it, outside."""
    sv, sf, kv, kf = spheres
    k = _bump(kv, 4.5)  # peak at 49.5 mm, under the skin
    r = np.linalg.norm(k, axis=1)
    c = check_skull(k, kf, sv, sf, reference_vertices=kv)
    assert not c.ok and c.outside == 0 and c.vertices_under == len(kv)
    # the clearance along the outward ray is at most 50 - r
    assert c.below_min >= int((r > SKIN_R - 1.0).sum()) > 0
    assert c.below_min <= int((r > SKIN_R - 1.0 - 0.2).sum())
    assert c.clearance_mm["min"] <= SKIN_R - r.max() + 1e-9
    assert c.stretched_triangles == 0
    k = _bump(kv, 7.0)  # peak at 52 mm, through the skin
    r = np.linalg.norm(k, axis=1)
    c = check_skull(k, kf, sv, sf, reference_vertices=kv)
    sag = SKIN_R * (1 - np.cos(np.radians(3.0)))  # the skin's facets lie up to this inside its sphere
    assert int((r > SKIN_R + 0.01).sum()) <= c.outside <= int((r > SKIN_R - sag).sum())
    assert c.vertices_under + c.outside <= len(kv)


def _shell(kv: np.ndarray, kf: np.ndarray, inner: float) -> tuple[np.ndarray, np.ndarray]:
    """A bone shell: the sphere ``kv`` and a copy of radius ``inner`` inside it, facing inward."""
    v_in = kv * (inner / BONE_R)
    return np.vstack([kv, v_in]), np.vstack([kf, kf[:, ::-1] + len(kv)])


def test_skin_inside_bone_rays_leave(spheres):
    sv, sf, kv, kf = spheres
    bv, bf = _shell(kv, kf, 38.0)
    assert check_skull(bv, bf, sv, sf).rays_leaving == 0
    s = _bump(sv, -8.0, width_deg=15.0)  # the skin pressed to 42 mm, into the 38-45 mm shell
    c = check_skull(bv, bf, s, sf)
    r = np.linalg.norm(s, axis=1)
    assert c.rays_leaving >= int((r < 44.5).sum()) > 0
    assert c.rays_leaving <= int((r < BONE_R).sum())
    # a solid ball has no inner wall for the rays to leave through, but its vertices stand out of the skin
    c = check_skull(kv, kf, s, sf)
    assert c.outside > 0


def test_stretch():
    v0 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    f = np.array([[0, 1, 2], [1, 3, 2]])
    v1 = v0.copy()
    v1[3] = [4.0, 4.0, 0.0]
    s = edge_stretch(v1, v0, f)
    assert s[0] == pytest.approx(1.0) and s[1] == pytest.approx(5.0)  # |(4,4)-(0,1)| = 5 against 1
    assert edge_stretch(3 * v1, v0, f, scale=3.0) == pytest.approx(s)


# ----------------------------------------------------------------------------- the correction


def test_enforce_dented_sphere(spheres):
    sv, sf, kv, kf = spheres
    k = _bump(kv, 7.0)  # through the skin
    out, c = enforce_clearance(k, kf, sv, sf, reference_vertices=kv)
    assert c.ok, c
    assert c == check_skull(out, kf, sv, sf, reference_vertices=kv)
    r = np.linalg.norm(out, axis=1)
    assert r.max() <= SKIN_R - 1.0
    # smooth: no triangle stretched by more than half its prototype length, and the far side unmoved
    assert c.max_stretch < 1.5
    far = kv[:, 2] < 0
    assert np.abs(out[far] - k[far]).max() < 0.05
    # it moved the bone inward (the smoothed push, mostly along -z, leans a little outward where it
    # fades on the sphere's flanks: by hundredths of a mm), and not more than the bump needs
    assert (r <= np.linalg.norm(k, axis=1) + 0.01).all()
    assert (np.linalg.norm(k, axis=1) - r).max() < 7.0 + 1.0 + ClearanceParams().margin_mm


def test_enforce_skin_dent_inside_bone(spheres):
    """The skin pressed into a bone shell: its rays leave through the skull until the bone gives way."""
    sv, sf, kv, kf = spheres
    bv, bf = _shell(kv, kf, 38.0)
    s = _bump(sv, -8.0, width_deg=15.0)
    out, c = enforce_clearance(bv, bf, s, sf, reference_vertices=bv)
    assert c.rays_leaving == 0 and c.rays_below_min == 0 and c.below_min == 0 and c.outside == 0
    assert c.stretched_triangles == 0


def test_enforce_unchanged_when_clear(spheres):
    sv, sf, kv, kf = spheres
    out, c = enforce_clearance(kv, kf, sv, sf)
    assert c.ok and np.array_equal(out, kv)
    # a per-vertex clearance larger than the gap moves every vertex under it
    out, c = enforce_clearance(kv, kf, sv, sf, clearance_mm=np.full(len(kv), 6.0))
    assert np.linalg.norm(out, axis=1).max() < SKIN_R - 6.0 + 0.3


def test_failing_rays(spheres):
    sv, sf, kv, kf = spheres
    assert not failing_rays(kv, kf, sv, sf).any()
    bv, bf = _shell(kv, kf, 38.0)
    s = _bump(sv, -8.0, width_deg=15.0)
    bad = failing_rays(bv, bf, s, sf)
    assert bad.any() and (s[bad, 2] > 0).all()
    assert check_skull(bv, bf, s, sf, skip_skin=bad).rays_leaving == 0


def test_prototype_is_clear(prototype):
    from anatoface.muscles.adapt import nostril_rays

    sk, skin = prototype.skull, prototype.skin
    c = check_skull(sk.vertices, sk.faces, skin.vertices, skin.faces, reference_vertices=sk.vertices,
                    skip_skin=nostril_rays(prototype))
    assert c.ok, c
    assert c.clearance_mm["min"] > 1.5 and c.vertices_under > 0.8 * len(sk.vertices)
    from anatoface.muscles.adapt import unjudged_rays

    c2 = check_skull(sk.vertices, sk.faces, skin.vertices, skin.faces, reference_vertices=sk.vertices,
                     skip_skin=unjudged_rays(prototype), boneless_skin=prototype.ears)
    assert c2.ok, c2
    assert c2.rays < c.rays and c2.vertices_under <= c.vertices_under


def test_boneless_skin_is_not_judged(spheres):
    """Bone up to the skin under a patch: failing, unless that patch is boneless (then only it is left out)."""
    sv, sf, kv, kf = spheres
    bv = _bump(kv, 4.8, width_deg=25.0)  # 0.2 mm under the skin round +z
    c = check_skull(bv, kf, sv, sf)
    assert c.below_min > 0
    patch = sv[:, 2] > 0.8 * SKIN_R
    skip = check_skull(bv, kf, sv, sf, boneless_skin=patch, skip_skin=patch)
    assert skip.ok and skip.below_min == 0
    near_patch = patch[cKDTree(sv).query(bv)[1]]
    assert skip.vertices_under == c.vertices_under - near_patch.sum()
    # the correction leaves the bone under a boneless patch where it is
    out, chk = enforce_clearance(bv, kf, sv, sf, boneless_skin=patch, skip_skin=patch)
    assert chk.ok and np.allclose(out, bv)
    with pytest.raises(InputError, match="boneless_skin"):
        check_skull(bv, kf, sv, sf, boneless_skin=patch[:-1])


def test_invalid_input(spheres):
    sv, sf, kv, kf = spheres
    with pytest.raises(InputError, match="skull: vertices"):
        check_skull(kv[:, :2], kf, sv, sf)
    with pytest.raises(InputError, match="skin: face indices"):
        check_skull(kv, kf, sv, sf + len(sv))
    with pytest.raises(InputError, match="skull: has no faces"):
        check_skull(kv, kf[:0], sv, sf)
    with pytest.raises(InputError, match="skip_skin"):
        check_skull(kv, kf, sv, sf, skip_skin=np.zeros(3, bool))
    with pytest.raises(InputError, match="report_scale"):
        check_skull(kv, kf, sv, sf, report_scale=0.0)
    with pytest.raises(InputError, match="reference_vertices"):
        check_skull(kv, kf, sv, sf, reference_vertices=kv[:-1])
    with pytest.raises(InputError, match="clearance_mm"):
        enforce_clearance(kv, kf, sv, sf, clearance_mm=-1.0)
    with pytest.raises(InputError, match="NaN"):
        bad = kv.copy()
        bad[0, 0] = np.nan
        enforce_clearance(bad, kf, sv, sf)
    with pytest.raises(InputError, match="rounds"):
        ClearanceParams(rounds=0)
    with pytest.raises(InputError, match="stretch_limit"):
        ClearanceParams(stretch_limit=0.0)
    with pytest.raises(InputError, match="min_clearance_mm"):
        ClearanceParams(min_clearance_mm=-1.0)


# ----------------------------------------------------------------------------- properties


@settings(max_examples=15, deadline=None)
@given(r=st.floats(30.0, 49.9), scale=st.floats(0.5, 2.0))
def test_concentric_clearance_property(spheres, r, scale):
    """Concentric spheres, in any frame scale: the clearance is the gap (less the skin's facet sag), and the
    skull is short exactly where the gap is under the minimum."""
    sv, sf, kv, kf = spheres
    k = kv * (r / BONE_R)
    c = check_skull(k, kf, sv, sf, reference_vertices=kv, report_scale=scale)
    sag = SKIN_R * (1 - np.cos(np.radians(3.0)))
    gap = (SKIN_R - r) * scale
    assert c.vertices_under == len(kv) and c.outside == 0
    assert gap - sag * scale - 1e-9 <= c.clearance_mm["min"] <= gap + 1e-9
    if gap - sag * scale >= 1.0:
        assert c.below_min == 0
    if gap < 1.0:
        assert c.below_min == len(kv)
    # the stretch is scale-free and exact for a uniform scaling of the reference
    assert c.max_stretch == pytest.approx(r / BONE_R)
