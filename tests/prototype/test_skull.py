"""Tests of the prototype skull (anatoface.prototype.skull)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from anatoface.align import umeyama
from anatoface.errors import InputError
from anatoface.mesh import boundary_loops, vertex_normals
from anatoface.prototype import load_prototype
from anatoface.prototype.skull import (
    DepthPoint,
    Skull,
    depth_points,
    depth_report,
    load_skull,
    ray_first_hit,
    tissue_depth_table,
)

#: per-point tolerance |achieved - target| (mm): what the placement achieves plus a margin.
#: Most points are within 1 mm; the concave lower-face midline points are not (their nearest
#: bone competes with the lip-margin points' constraints), nor the philtrum/upper-lip pair.
TOL_DEFAULT = 1.0
TOL = {"nasion": 1.5, "end_of_nasals": 1.2, "mid_philtrum": 1.5, "upper_lip_margin": 1.5,
       "chin_lip_fold": 3.0, "mental_eminence": 1.8, "supra_m2_L": 1.5, "supra_m2_R": 1.5}


@pytest.fixture(scope="module")
def skull() -> Skull:
    return load_skull()


@pytest.fixture(scope="module")
def skin():
    return load_prototype().skin


def _capped(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Close every boundary loop of the skin with a fan around its centroid."""
    loops = boundary_loops(f)
    cents = np.array([v[lp].mean(axis=0) for lp in loops])
    caps = [np.column_stack([np.roll(lp, -1), lp, np.full(len(lp), len(v) + i)]) for i, lp in enumerate(loops)]
    return np.vstack([v, cents]), np.vstack([f, *caps])


def _winding_number(points: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Generalised winding number of a closed triangle mesh at points (Jacobson et al. 2013)."""
    out = np.zeros(len(points))
    tri = v[f]
    for s in range(0, len(points), 64):
        a = tri[None, :, 0] - points[s:s + 64, None]
        b = tri[None, :, 1] - points[s:s + 64, None]
        c = tri[None, :, 2] - points[s:s + 64, None]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("pfk,pfk->pf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pfk,pfk->pf", a, b) * lc + np.einsum("pfk,pfk->pf", b, c) * la
               + np.einsum("pfk,pfk->pf", c, a) * lb)
        out[s:s + 64] = 2 * np.arctan2(det, den).sum(axis=1) / (4 * np.pi)
    return out


def test_skull_shape_and_faces(skull: Skull) -> None:
    assert skull.vertices.shape == (5154, 3) and skull.vertices.dtype == np.float64
    assert skull.faces.shape[1] == 3 and skull.faces.dtype == np.int64
    assert skull.faces.max() < len(skull.vertices)
    assert np.isfinite(skull.vertices).all()


def test_skull_inside_head(skull: Skull, skin) -> None:
    """Every skull vertex is inside the skin closed over its openings (winding number ~1)."""
    cv, cf = _capped(skin.vertices, skin.faces)
    d = cKDTree(skin.vertices).query(skull.vertices)[0]
    # the vertices nearest the skin (where piercing would happen), plus a spread sample of the rest
    rng = np.random.default_rng(0)
    pick = np.union1d(np.argsort(d)[:150], rng.choice(len(d), 50, replace=False))
    w = _winding_number(skull.vertices[pick], cv, cf)
    assert (w > 0.5).all(), f"{(w <= 0.5).sum()} skull vertices outside the skin"


def test_skull_clearance(skull: Skull, skin) -> None:
    """Away from the openings the skull stays at least ~1.5 mm under the skin."""
    from anatoface.prototype.skull import _SkinSide

    sd, _, near_opening = _SkinSide(skin.vertices, skin.faces).signed(skull.vertices)
    assert near_opening.mean() < 0.15
    assert -sd[~near_opening].max() >= 1.4
    assert skull.min_depth_mm >= 1.4


def test_depths_match_targets(skull: Skull) -> None:
    rows = depth_report(skull)
    assert len(rows) == 31  # 9 midline + 11 bilateral points of Rhine & Campbell's table
    for r in rows:
        tol = TOL.get(r["name"], TOL_DEFAULT)
        assert abs(r["achieved_mm"] - r["target_mm"]) <= tol, r
    errs = np.array([abs(r["error_mm"]) for r in rows])
    assert (errs <= 1.0).mean() >= 0.75


def test_warp_does_not_fold_the_skull(skull: Skull) -> None:
    """No triangle turns over between the similarity placement and the warped skull."""
    from anatoface import assets
    from anatoface.io.obj import read_obj
    from anatoface.mesh import face_normals

    raw = read_obj(assets.fetch("skull/skull_low_resolution.obj")).vertices
    v0 = raw @ skull.transform[:3, :3].T + skull.transform[:3, 3]
    dots = np.einsum("ij,ij->i", face_normals(v0, skull.faces), face_normals(skull.vertices, skull.faces))
    assert (dots > 0).all()
    e0 = np.linalg.norm(v0[skull.faces[:, 0]] - v0[skull.faces[:, 1]], axis=1)
    e1 = np.linalg.norm(skull.vertices[skull.faces[:, 0]] - skull.vertices[skull.faces[:, 1]], axis=1)
    ratio = e1 / e0
    # the clearance pushes squeeze the nasal cavity (inside the nostril pockets) the most
    assert ratio.min() > 0.2 and ratio.max() < 2.5
    assert 0.7 < np.percentile(ratio, 1) and np.percentile(ratio, 99) < 1.6


def test_depth_report_consistent(skull: Skull, skin) -> None:
    """The reported depth is the distance from the skin point to the reported skull point."""
    for r in depth_report(skull):
        d = np.linalg.norm(np.array(r["skull_point"]) - skin.vertices[r["skin_vertex"]])
        assert d == pytest.approx(r["achieved_mm"], abs=1e-2)
        assert r["measure"] in ("ray", "closest")
        assert r["closest_mm"] <= r["ray_mm"] + 1e-6


def test_skull_bounding_box_plausible(skull: Skull) -> None:
    ext = skull.vertices.max(axis=0) - skull.vertices.min(axis=0)
    width, height, length = ext
    assert 125 < width < 165      # cranial breadth / bizygomatic, adult male ~140 mm
    assert 190 < height < 240     # vertex to menton
    assert 170 < length < 215     # glabella to opisthocranion, ~190 mm


def test_mandible_below_maxilla(skull: Skull, skin) -> None:
    rows = {r.name: r for r in skull.depth_table}
    upper = rows["upper_lip_margin"].skull_point
    lower = rows["lower_lip_margin"].skull_point
    chin = rows["mental_eminence"].skull_point
    menton = rows["beneath_chin"].skull_point
    assert upper[1] > lower[1] > chin[1] > menton[1]
    nasion = rows["nasion"].skull_point
    assert nasion[1] > upper[1] + 40


def test_left_right_symmetric(skull: Skull) -> None:
    from anatoface.mesh import MeshClosestPoint

    mirrored = skull.vertices * [-1.0, 1.0, 1.0]
    d = MeshClosestPoint(skull.vertices, skull.faces).query(mirrored)[1]
    assert np.median(d) < 1.0
    assert np.percentile(d, 95) < 3.0
    rows = {r.name: r for r in skull.depth_table}
    for name in ("gonion", "zygomatic_arch", "frontal_eminence", "suborbital"):
        r, l_ = rows[f"{name}_R"].skull_point, rows[f"{name}_L"].skull_point
        assert np.linalg.norm(r * [-1, 1, 1] - l_) < 5.0


def test_skull_in_prototype_frame(skull: Skull, skin) -> None:
    """Placed in the skin's frame: centred in x, face forward (+z), under the nasion."""
    assert abs(skull.vertices[:, 0].mean()) < 2.0
    lm = load_prototype().landmarks
    assert skull.vertices[:, 2].max() < skin.vertices[lm["pronasale"], 2] - 15.0
    assert skull.vertices[:, 1].min() > skin.vertices[lm["gnathion"], 1] - 5.0
    assert skull.vertices[:, 1].max() < skin.vertices[:, 1].max()
    assert 10 < np.cbrt(np.linalg.det(skull.transform[:3, :3])) < 20  # ~16 mm per asset unit


def test_depth_points_table() -> None:
    table = tissue_depth_table()
    assert "Rhine" in table["source"]["citation"]
    pts = depth_points()
    names = [p.name for p in pts]
    assert len(set(names)) == len(names) == 31
    n_skin = len(load_prototype().skin.vertices)
    assert all(0 <= p.skin_vertex < n_skin for p in pts)
    by = {p.name: p for p in pts}
    assert by["glabella"].target_mm == 5.3 and by["supra_m2_R"].target_mm == 19.5
    # bilateral skin points mirror each other on the symmetric skin
    v = load_prototype().skin.vertices
    for p in pts:
        if p.name.endswith("_R"):
            q = by[p.name[:-2] + "_L"]
            assert np.linalg.norm(v[p.skin_vertex] * [-1, 1, 1] - v[q.skin_vertex]) < 2.0
            assert v[p.skin_vertex, 0] < 0 < v[q.skin_vertex, 0]


def test_ray_first_hit_single_triangle() -> None:
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    o = np.array([[0.2, 0.2, 2.0], [0.2, 0.2, 2.0], [2.0, 2.0, 2.0], [0.2, 0.2, -1.0]])
    d = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0]])
    t, face, bary = ray_first_hit(o, d, v, f)
    assert t[0] == pytest.approx(2.0) and face[0] == 0
    np.testing.assert_allclose(bary[0], [0.6, 0.2, 0.2])
    assert np.isinf(t[1]) and face[1] == -1      # pointing away
    assert np.isinf(t[2])                        # outside the triangle
    assert t[3] == pytest.approx(1.0)            # from behind


def test_similarity_umeyama_recovers_transform() -> None:
    rng = np.random.default_rng(3)
    src = rng.normal(size=(8, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    dst = 16.0 * src @ q.T + [1.0, 2.0, 3.0]
    t = umeyama(src, dst, scale=True).matrix
    np.testing.assert_allclose(src @ t[:3, :3].T + t[:3, 3], dst, atol=1e-9)


def test_skin_normals_point_out(skin) -> None:
    """The depth rays go along minus the vertex normal: those must point out of the head."""
    n = vertex_normals(skin.vertices, skin.faces)
    tip = load_prototype().landmarks["pronasale"]
    assert n[tip, 2] > 0.9


def test_invalid_input() -> None:
    with pytest.raises(InputError, match="resolution"):
        load_skull(resolution="medium")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="measure"):
        DepthPoint("x", 1.0, 0, "needle")
    with pytest.raises(InputError, match="vertices"):
        Skull(np.zeros((3, 2)), np.zeros((1, 3), dtype=np.int64), (), 0.0, np.eye(4), None)  # type: ignore[arg-type]


@pytest.mark.slow
def test_rebuild_matches_cache(skull: Skull) -> None:
    fresh = load_skull(cache=False)
    np.testing.assert_allclose(fresh.vertices, skull.vertices, atol=1e-6)


@pytest.mark.slow
def test_skull_inside_head_all_vertices(skull: Skull, skin) -> None:
    cv, cf = _capped(skin.vertices, skin.faces)
    d = cKDTree(skin.vertices).query(skull.vertices)[0]
    at_risk = d < 6.0  # every vertex that could be outside at all (skin triangles are < 6 mm across)
    assert (_winding_number(skull.vertices[at_risk], cv, cf) > 0.5).all()


@pytest.mark.slow
def test_full_resolution_inside(skin) -> None:
    from anatoface.prototype.skull import _SkinSide

    full = load_skull(resolution="full")
    assert len(full.vertices) > 40000
    sd, _, near = _SkinSide(skin.vertices, skin.faces).signed(full.vertices)
    assert (sd[~near] < -1.0).all()
    assert (sd < 0).mean() > 0.999
