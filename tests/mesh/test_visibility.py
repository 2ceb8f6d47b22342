"""mesh.visibility: the share of view directions that see each vertex."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from anatoface.mesh import fibonacci_directions, openness


def _sphere_hull(n: int, seed: int, radius: float = 30.0):
    """A convex polyhedron: the hull of random points on a sphere (mm), triangles wound outwards."""
    p = np.random.default_rng(seed).standard_normal((n, 3))
    p = radius * p / np.linalg.norm(p, axis=1, keepdims=True)
    hull = ConvexHull(p)
    f = hull.simplices.copy()
    c = p[f].mean(axis=1)
    nrm = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    inward = np.einsum("ij,ij->i", nrm, c) < 0
    f[inward] = f[inward][:, ::-1]
    used = np.unique(f)
    remap = np.full(n, -1)
    remap[used] = np.arange(len(used))
    return p[used], remap[f]


def _plate_with_well(n=41, spacing=1.0, well_radius=4.0, depth=20.0):
    """A flat square (z = 0, normals +z) with a steep, narrow well at its centre; returns mesh and the well's bottom vertices."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = (i.ravel() - n // 2) * spacing
    y = (j.ravel() - n // 2) * spacing
    inside = np.hypot(x, y) < well_radius
    v = np.stack([x, y, np.where(inside, -depth, 0.0)], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]), inside


def test_fibonacci_directions_are_unit_and_spread():
    d = fibonacci_directions(64)
    assert d.shape == (64, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    # no two directions much closer than the lattice spacing (about 0.44 rad for 64)
    g = d @ d.T
    np.fill_diagonal(g, -1.0)
    assert np.arccos(g.max()) > 0.2
    with pytest.raises(ValueError):
        fibonacci_directions(0)


@settings(max_examples=15, deadline=None)
@given(st.integers(40, 200), st.integers(0, 10_000))
def test_the_outside_of_a_convex_surface_is_open(n, seed):
    v, f = _sphere_hull(n, seed)
    op = openness(v, f)
    assert op.shape == (len(v),)
    assert op.min() >= 0.9


def test_the_bottom_of_a_deep_narrow_well_is_hidden_and_the_plate_around_it_is_open():
    v, f, inside = _plate_with_well(well_radius=6.0, depth=30.0)
    op = openness(v, f)
    r = np.hypot(v[:, 0], v[:, 1])
    assert op[r > 10.0].min() > 0.95
    # the middle of the bottom (3 mm and more from the walls; closer occluders are within the
    # depth tolerance of 1 mm pixels) sees out only through the well's mouth, under 20° wide
    assert op[inside & (r <= 3.0)].max() <= 0.2
    assert ((0.0 <= op) & (op <= 1.0)).all()


def test_the_result_depends_only_on_the_seed():
    v, f, _ = _plate_with_well(n=21)
    assert np.array_equal(openness(v, f, seed=3), openness(v, f, seed=3))


def test_bad_arguments_are_refused():
    v, f, _ = _plate_with_well(n=5)
    with pytest.raises(ValueError):
        openness(v, f, pixel_mm=0.0)
    with pytest.raises(ValueError):
        openness(v, f, normals=np.zeros((3, 3)))
    with pytest.raises(ValueError):
        openness(v[:, :2], f)
    with pytest.raises(ValueError):
        openness(v, f, directions=np.zeros((2, 3)))
    with pytest.raises(ValueError):
        openness(v, f, directions=np.ones((2, 2)))
    with pytest.raises(ValueError, match="larger pixel_mm"):
        openness(v * 1e4, f, pixel_mm=0.01)


def test_given_directions_are_used_as_they_are():
    v, f, _ = _plate_with_well(n=11, well_radius=0.0)  # a flat plate
    assert (openness(v, f, directions=np.array([[0.0, 0.0, 2.0]])) == 1.0).all()  # straight down onto the plate
    assert (openness(v, f, directions=np.array([[0.0, 0.0, -1.0]])) == 0.0).all()  # from below: faces none
