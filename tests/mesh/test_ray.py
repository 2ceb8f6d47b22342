"""Ray casting (Möller–Trumbore) against brute force and analytic cases, on both backends."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.mesh.ray import MeshRayCaster, embree_available, ray_triangle_intersect

BACKENDS = ["numpy", pytest.param("embree", marks=pytest.mark.skipif(
    not embree_available(), reason="embreex not installed (the `fast` extra)"))]


def _sphere(r=10.0, sub=3):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=sub, radius=r)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def test_single_triangle_hit_and_miss():
    a, b, c = np.zeros((2, 3)), np.tile([1.0, 0, 0], (2, 1)), np.tile([0.0, 1, 0], (2, 1))
    o = np.array([[0.25, 0.25, 2.0], [0.9, 0.9, 2.0]])
    d = np.tile([0.0, 0.0, -1.0], (2, 1))
    hit, t, w = ray_triangle_intersect(o, d, a, b, c)
    assert hit.tolist() == [True, False]
    assert t[0] == pytest.approx(2.0)
    assert np.allclose(w[0], [0.5, 0.25, 0.25])
    # parallel ray misses
    hit, _, _ = ray_triangle_intersect(o[:1], np.array([[1.0, 0, 0]]), a[:1], b[:1], c[:1])
    assert not hit[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_sphere_from_centre_hits_at_radius(rng, backend):
    v, f = _sphere(10.0, 4)
    d = rng.normal(size=(200, 3))
    hit, t, face, bary = MeshRayCaster(v, f, backend=backend).cast(np.zeros((200, 3)), d)
    assert hit.all()
    assert np.all((t > 9.8) & (t <= 10.0 + 1e-9))        # inscribed facets
    p = np.einsum("nk,nkj->nj", bary, v[f[face]])
    assert np.allclose(p, t[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_max_distance_and_t_min(backend):
    v, f = _sphere(10.0)
    rc = MeshRayCaster(v, f, backend=backend)
    o = np.array([[0.0, 0.0, -30.0]])
    d = np.array([[0.0, 0.0, 1.0]])
    hit, t, _, _ = rc.cast(o, d, max_distance=15.0)
    assert not hit[0] and np.isnan(t[0])
    hit, t, _, _ = rc.cast(o, d)
    assert hit[0] and t[0] == pytest.approx(20.0, abs=0.2)
    hit, t, _, _ = rc.cast(o, d, t_min=25.0)                 # skip the near side: far side
    assert hit[0] and t[0] == pytest.approx(40.0, abs=0.2)


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_matches_brute_force(backend, seed):
    rng = np.random.default_rng(seed)
    v, f = _sphere(10.0, 3)
    v = v + rng.normal(scale=0.3, size=v.shape)
    # a few stretched triangles (as a warp leaves at a skull's rim): split into several samples
    far = rng.choice(len(v), size=3, replace=False)
    v[far] *= rng.uniform(1.5, 2.5, size=(3, 1))
    rc = MeshRayCaster(v, f, backend=backend)
    tri = v[f]
    face_radius = np.linalg.norm(tri - tri.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    assert len(rc.samples) > len(f) and rc.radius < face_radius.max()  # the query balls did not widen
    assert np.array_equal(np.unique(rc.owner), np.arange(len(f)))  # every triangle is in the tree
    o = rng.uniform(-15, 15, size=(30, 3))
    d = rng.normal(size=(30, 3))
    hit, t, face, _ = rc.cast(o, d, max_distance=40.0)
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    n, m = len(o), len(f)
    hh, tt, _ = ray_triangle_intersect(np.repeat(o, m, 0), np.repeat(dn, m, 0), np.tile(v[f[:, 0]], (n, 1)),
                                       np.tile(v[f[:, 1]], (n, 1)), np.tile(v[f[:, 2]], (n, 1)))
    tt = np.where(hh & (tt >= 0) & (tt <= 40.0), tt, np.inf).reshape(n, m)
    best = tt.min(axis=1)
    assert np.array_equal(hit, np.isfinite(best))
    assert np.allclose(t[hit], best[hit], atol=1e-9)


@pytest.mark.skipif(not embree_available(), reason="embreex not installed (the `fast` extra)")
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), t_min=st.sampled_from([0.0, 0.5, 5.0]),
       span=st.sampled_from([None, 3.0, 12.0, 40.0]))
@example(seed=268641, t_min=0.0, span=None)  # rays starting on the surface: Embree missed one in a batch
@example(seed=63289, t_min=0.0, span=None)  # ... and reported a later triangle for another
def test_embree_gives_the_numpy_hits(seed, t_min, span):
    """Same hit, triangle, distance and barycentric coordinates, rays starting on the surface too.

    (Not from a vertex: a ray through a vertex or an edge, to float32 precision, is where Embree
    may miss, as the module docstring says.)"""
    rng = np.random.default_rng(seed)
    v, f = _sphere(10.0, 3)
    v = v * rng.uniform(0.6, 1.4, size=3) + rng.normal(scale=0.2, size=v.shape)
    w = rng.dirichlet([2.0, 2.0, 2.0], size=20)
    on_surface = np.einsum("nk,nkj->nj", w, v[f[rng.choice(len(f), 20)]])
    o = np.vstack([rng.uniform(-15, 15, size=(60, 3)), on_surface])
    d = rng.normal(size=(80, 3))
    max_distance = None if span is None else t_min + span
    a = MeshRayCaster(v, f, backend="numpy").cast(o, d, t_min=t_min, max_distance=max_distance)
    b = MeshRayCaster(v, f, backend="embree").cast(o, d, t_min=t_min, max_distance=max_distance)
    assert np.array_equal(a[0], b[0])
    assert np.array_equal(a[2], b[2])
    np.testing.assert_allclose(b[1], a[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b[3], a[3], rtol=0, atol=1e-12)


@pytest.mark.skipif(not embree_available(), reason="embreex not installed (the `fast` extra)")
@pytest.mark.parametrize("offset_rel", [0.0, 5e-4, 2e-3, 0.02, 0.1])
def test_embree_gives_the_numpy_hits_just_off_the_surface(rng, offset_rel):
    """Rays starting at, or a little off, the surface (inside and outside the distance within which Embree's
    rays go to numpy, 1e-3 of the mesh's size) get the numpy backend's hits (not through a vertex or an edge)."""
    v, f = _sphere(10.0, 3)
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    tri = rng.choice(len(f), 200)
    w = rng.dirichlet([3.0, 3.0, 3.0], size=200)
    p = np.einsum("nk,nkj->nj", w, v[f[tri]])
    n = np.cross(v[f[tri, 1]] - v[f[tri, 0]], v[f[tri, 2]] - v[f[tri, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    side = np.where(rng.random(200) < 0.5, -1.0, 1.0)[:, None]
    o = p + side * offset_rel * diag * n
    d = rng.normal(size=(200, 3))
    a = MeshRayCaster(v, f, backend="numpy").cast(o, d)
    b = MeshRayCaster(v, f, backend="embree").cast(o, d)
    assert np.array_equal(a[0], b[0])
    assert np.array_equal(a[2], b[2])
    np.testing.assert_allclose(b[1], a[1], rtol=0, atol=1e-12)


def test_auto_backend_and_unknown_backend():
    v, f = _sphere()
    assert MeshRayCaster(v, f).backend == ("embree" if embree_available() else "numpy")
    assert MeshRayCaster(v, f, backend="numpy").backend == "numpy"
    with pytest.raises(InputError, match="backend"):
        MeshRayCaster(v, f, backend="optix")
    with pytest.raises(InputError, match="index"):
        MeshRayCaster(v, f + len(v))


def test_invalid_input():
    v, f = _sphere()
    with pytest.raises(InputError, match="shape"):
        MeshRayCaster(v[:, :2], f)
    rc = MeshRayCaster(v, f)
    with pytest.raises(InputError, match="shape"):
        rc.cast(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError, match="non-zero"):
        rc.cast(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(InputError, match="max_distance"):
        rc.cast(np.zeros((1, 3)), np.ones((1, 3)), max_distance=1.0, t_min=2.0)


@pytest.mark.skipif(not embree_available(), reason="embreex not installed (the `fast` extra)")
def test_embree_scene_is_trimeshs_without_trimesh(rng):
    """The direct embreex scene picks the same float32 triangles as trimesh's intersector,
    unreferenced vertices (which trimesh leaves out of its scale) included."""
    trimesh = pytest.importorskip("trimesh")
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from anatoface.mesh.ray import _EmbreeScene

    v, f = _sphere(30.0, 3)
    v = np.vstack([v * [1.0, 0.8, 1.2] + 200.0, [[-500.0, 0.0, 0.0]]])  # one far unused vertex
    o = 200.0 + rng.uniform(-50, 50, size=(3000, 3))
    d = rng.normal(size=(3000, 3))
    want = RayMeshIntersector(trimesh.Trimesh(v, f, process=False, validate=False)).intersects_first(o, d)
    got = _EmbreeScene(v, f).first(o, d)
    assert 0.2 < (got >= 0).mean() < 0.9
    assert np.array_equal(np.asarray(want, dtype=np.int64), got)
