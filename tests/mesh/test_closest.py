import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from anatoface.mesh import (
    barycentric,
    closest_points,
    exhaustive_distances,
    face_areas,
    lumped_areas,
    point_triangle_closest,
    points_from_barycentric,
    vertex_normals,
)


def brute_force(p, a, b, c, n=121):
    g = np.linspace(0, 1, n)
    u, w = np.meshgrid(g, g)
    m = u + w <= 1
    pts = a + u[m, None] * (b - a) + w[m, None] * (c - a)
    return np.linalg.norm(pts - p, axis=1).min()


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (4, 3), elements=st.floats(-10, 10)))
def test_point_triangle_matches_brute_force(x):
    p, a, b, c = x
    if np.linalg.norm(np.cross(b - a, c - a)) < 1e-2:
        return
    q, w = point_triangle_closest(p[None], a[None], b[None], c[None])
    d = np.linalg.norm(q[0] - p)
    # the sampled brute force is an upper bound, within grid resolution
    assert d <= brute_force(p, a, b, c) + 1e-9
    assert d >= brute_force(p, a, b, c) - 0.3
    assert (w >= -1e-12).all() and np.isclose(w.sum(), 1)


def test_closest_points_on_sphere_exact(rng):
    s = trimesh.creation.icosphere(3)
    p = rng.normal(size=(500, 3)) * 2
    q, d, f, w = closest_points(s.vertices, s.faces, p)
    assert np.allclose(d, exhaustive_distances(s.vertices, s.faces, p), atol=1e-9)
    assert np.allclose(points_from_barycentric(s.vertices, s.faces, f, w), q)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(3.0, 60.0), st.floats(0.0, 5.0))
def test_mesh_closest_point_exact_with_mixed_triangle_sizes(seed, big, max_distance):
    """A fine grid plus a few huge triangles (the subdivided path) against exhaustive search."""
    rng = np.random.default_rng(seed)
    g = trimesh.creation.box().subdivide().subdivide()  # many small triangles
    v = np.concatenate([g.vertices, big * rng.normal(size=(9, 3))])
    n = len(g.vertices)
    f = np.concatenate([g.faces, n + np.arange(9).reshape(3, 3)])
    p = rng.normal(size=(60, 3)) * rng.choice([0.3, 2.0, big], size=(60, 1))
    from anatoface.mesh import MeshClosestPoint

    q, d, face, w = MeshClosestPoint(v, f).query(p, k=4, max_distance=max_distance or np.inf)
    best = exhaustive_distances(v, f, p)
    exact = best <= (max_distance or np.inf)
    assert np.allclose(d[exact], best[exact], atol=1e-9)
    assert (d >= best - 1e-9).all()  # beyond max_distance: a surface point, maybe not the closest
    assert np.allclose(points_from_barycentric(v, f, face, w), q)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(3.0, 60.0), st.floats(0.0, 5.0), st.floats(0.01, 3.0))
def test_query_clustered_is_exact(seed, big, max_distance, spread):
    """Clustered queries give the exhaustive answer up to max_distance, like query()."""
    rng = np.random.default_rng(seed)
    g = trimesh.creation.box().subdivide().subdivide()
    v = np.concatenate([g.vertices, big * rng.normal(size=(9, 3))])
    n = len(g.vertices)
    f = np.concatenate([g.faces, n + np.arange(9).reshape(3, 3)])
    centres = rng.normal(size=(12, 3)) * rng.choice([0.3, 2.0, big], size=(12, 1))
    label = rng.integers(0, 12, 80)
    p = centres[label] + spread * rng.normal(size=(80, 3))
    from anatoface.mesh import MeshClosestPoint

    m = MeshClosestPoint(v, f)
    limit = max_distance or np.inf
    q, d, face, w = m.query_clustered(p, label * 7 - 3, max_distance=limit)  # any integer labels
    best = exhaustive_distances(v, f, p)
    exact = best <= limit
    assert np.allclose(d[exact], best[exact], atol=1e-9)
    assert (d >= best - 1e-9).all()
    found = face >= 0
    assert found[exact].all() and np.isinf(d[~found]).all()
    assert np.allclose(points_from_barycentric(v, f, face[found], w[found]), q[found])
    _, d1, _, _ = m.query(p, max_distance=limit)
    assert np.allclose(d1[exact], d[exact], atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 3.0), st.sampled_from([12, 700]), st.booleans())
def test_query_near_the_surface_is_exact(seed, max_distance, spots, per_point):
    """Near-surface points (bunched around 12 spots or spread over 700) take query()'s voxel-clustered
    path, or with ``per_point`` the per-point search; far ones the per-point one."""
    rng = np.random.default_rng(seed)
    g = trimesh.creation.icosphere(3)
    v = g.vertices * 40.0
    centre = v[rng.integers(0, len(v), spots)]
    near = centre[rng.integers(0, spots, 700)] + rng.normal(0.0, 1.0 if spots > 100 else 0.4, (700, 3))
    far = rng.normal(size=(50, 3)) * 80.0
    p = np.concatenate([near, far])
    from anatoface.mesh import MeshClosestPoint

    limit = max_distance or np.inf
    q, d, face, w = MeshClosestPoint(v, g.faces).query(p, max_distance=limit, per_point=per_point,
                                                       k=24 if per_point else 8)
    best = exhaustive_distances(v, g.faces, p)
    exact = best <= limit
    assert np.allclose(d[exact], best[exact], atol=1e-9)
    assert (d >= best - 1e-9).all() and (face >= 0).all() and np.isfinite(d).all()
    assert np.allclose(points_from_barycentric(v, g.faces, face, w), q)


def test_barycentric_roundtrip(rng):
    a, b, c = rng.normal(size=(3, 50, 3))
    w = rng.dirichlet([1, 1, 1], size=50)
    p = w[:, [0]] * a + w[:, [1]] * b + w[:, [2]] * c
    assert np.allclose(barycentric(p, a, b, c), w)


def test_normals_and_areas_of_sphere():
    s = trimesh.creation.icosphere(4)
    n = vertex_normals(s.vertices, s.faces)
    assert np.allclose(n, s.vertices / np.linalg.norm(s.vertices, axis=1, keepdims=True), atol=1e-2)
    assert np.isclose(lumped_areas(s.vertices, s.faces).sum(), face_areas(s.vertices, s.faces).sum())
    assert abs(face_areas(s.vertices, s.faces).sum() - 4 * np.pi) < 0.05


def test_mesh_closest_point_with_mostly_degenerate_triangles():
    """Zero-area triangles (duplicate vertices of a messy scan) leave the search exact and small."""
    from anatoface.mesh import MeshClosestPoint

    g = trimesh.creation.box()
    v = np.asarray(g.vertices, dtype=np.float64)
    f = np.asarray(g.faces, dtype=np.int64)
    degen = np.repeat(np.arange(len(v))[:, None], 3, axis=1)  # (i, i, i): a point each
    faces = np.concatenate([f, np.tile(degen, (5, 1))])
    m = MeshClosestPoint(v, faces)
    assert len(m.centroids) <= 4 * len(faces)
    p = np.array([[0.0, 0.0, 2.0], [0.1, 0.2, 0.3]])
    _, d, _, _ = m.query(p)
    assert np.allclose(d, exhaustive_distances(v, faces, p))


def test_queries_refuse_non_finite_points():
    from anatoface.mesh import MeshClosestPoint

    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    m = MeshClosestPoint(v, np.array([[0, 1, 2]]))
    for bad in (np.array([[0.2, 0.2, np.nan]]), np.array([[np.inf, 0, 0]])):
        with pytest.raises(ValueError, match="must be finite"):
            m.query(bad)
        with pytest.raises(ValueError, match="must be finite"):
            m.query_clustered(bad, np.zeros(1, dtype=np.int64))
    with pytest.raises(ValueError, match=r"\(N, 3\) array"):
        m.query(np.zeros(3))
    with pytest.raises(ValueError, match="one label per point"):
        m.query_clustered(np.zeros((2, 3)), np.zeros(3, dtype=np.int64))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(3.0, 60.0), st.floats(0.0, 5.0), st.sampled_from([1, 4, 16, 24]))
def test_surface_distances_exact_with_mixed_triangle_sizes(seed, big, max_distance, k):
    """The one-batch kernel against exhaustive search: a fine grid plus a few huge triangles, points near and far."""
    from anatoface.mesh import MeshClosestPoint, surface_distances

    rng = np.random.default_rng(seed)
    g = trimesh.creation.box().subdivide().subdivide()
    v = np.concatenate([g.vertices, big * rng.normal(size=(9, 3))])
    n = len(g.vertices)
    f = np.concatenate([g.faces, n + np.arange(9).reshape(3, 3)])
    p = rng.normal(size=(80, 3)) * rng.choice([0.05, 0.3, 2.0, big], size=(80, 1))
    limit = max_distance or np.inf
    d = surface_distances(v, f, p, max_distance=limit, k=k)
    best = exhaustive_distances(v, f, p)
    exact = best <= limit
    assert np.allclose(d[exact], best[exact], atol=1e-9)
    assert (d >= best - 1e-9).all() and (d[~exact] >= limit - 1e-9).all()  # beyond: a surface point, farther
    _, d1, _, _ = MeshClosestPoint(v, f).query(p, max_distance=limit)
    assert np.allclose(d1[exact], d[exact], atol=1e-9)


def test_surface_distances_near_a_dense_surface_and_in_batches():
    """Points bunched near a fine sphere (the skin against its scan) and far off it; batches give the same."""
    from anatoface.mesh import surface_distances

    rng = np.random.default_rng(5)
    g = trimesh.creation.icosphere(4)
    v, f = g.vertices * 40.0, np.asarray(g.faces, dtype=np.int64)
    p = np.concatenate([v[rng.integers(0, len(v), 600)] + rng.normal(0.0, 0.3, (600, 3)),
                        rng.normal(size=(60, 3)) * 80.0])
    best = exhaustive_distances(v, f, p)
    d = surface_distances(v, f, p, max_distance=20.0)
    exact = best <= 20.0
    assert np.allclose(d[exact], best[exact], atol=1e-9) and (d[~exact] >= 20.0).all()
    assert np.array_equal(surface_distances(v, f, p, max_distance=20.0, chunk=7), d)


def test_surface_distances_invalid_input():
    from anatoface.mesh import surface_distances

    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    with pytest.raises(ValueError, match="must be finite"):
        surface_distances(v, f, np.array([[0.2, 0.2, np.nan]]))
    with pytest.raises(ValueError, match=r"\(N, 3\) array"):
        surface_distances(v, f, np.zeros(3))
    with pytest.raises(ValueError, match="at least one triangle"):
        surface_distances(v, np.zeros((0, 3), dtype=np.int64), np.zeros((1, 3)))
    assert surface_distances(v, f, np.zeros((0, 3))).shape == (0,)
