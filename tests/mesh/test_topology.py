import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.mesh import (
    adjacency,
    boundary_loops,
    boundary_vertices,
    check_mesh,
    edge_lengths,
    edges,
    hop_distance,
    weld_seams,
)


def grid(n=5):
    """A flat n x n vertex grid in the xy plane, spacing 1 mm."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    v = np.stack([i.ravel(), j.ravel(), np.zeros(n * n)], axis=1).astype(float)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


def test_edges_of_grid():
    v, f = grid(4)
    e = edges(f)
    # 3 triangles' worth: horizontal 12 + vertical 12 + diagonals 9
    assert len(e) == 33
    assert (e[:, 0] < e[:, 1]).all()
    ln = edge_lengths(v, e)
    assert np.isclose(np.sort(np.unique(ln.round(6))), [1.0, np.sqrt(2)]).all()


def test_boundary_of_grid_is_one_loop():
    v, f = grid(5)
    loops = boundary_loops(f)
    assert len(loops) == 1 and len(loops[0]) == 16
    mask = boundary_vertices(f, len(v))
    assert mask.sum() == 16 and not mask[12]


def test_hole_gives_second_loop():
    v, f = grid(6)
    centre = np.flatnonzero(np.linalg.norm(v[:, :2] - 2.5, axis=1) < 1.0)
    keep = ~np.isin(f, centre).any(axis=1)
    loops = boundary_loops(f[keep])
    assert len(loops) == 2


def test_hop_distance_and_limit():
    v, f = grid(5)
    adj = adjacency(f, len(v))
    d = hop_distance(adj, [0])
    assert d[0] == 0 and d[24] == 4  # diagonal edges shorten the path
    d2 = hop_distance(adj, [0], limit=2)
    assert np.isinf(d2[24]) and d2[12] == 2


def test_invalid_input():
    with pytest.raises(InputError, match="shape"):
        check_mesh(np.zeros((4, 2)))
    with pytest.raises(InputError, match="NaN"):
        check_mesh([[0, 0, np.nan]])
    with pytest.raises(InputError, match="no vertices"):
        check_mesh(np.zeros((0, 3)))
    with pytest.raises(InputError, match="indices"):
        check_mesh(np.zeros((3, 3)), [[0, 1, 3]])


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 9), st.integers(0, 10_000))
def test_adjacency_symmetric_degree(n, seed):
    rng = np.random.default_rng(seed)
    v, f = grid(n)
    f = f[rng.permutation(len(f))]
    a = adjacency(f, len(v))
    assert (a != a.T).nnz == 0
    assert a.sum() == 2 * len(edges(f))


def _split_along(v, f, cut_faces):
    """Give the faces in ``cut_faces`` their own copies of the vertices they share with the rest (a seam)."""
    side = np.zeros(len(f), dtype=bool)
    side[cut_faces] = True
    shared = np.intersect1d(f[side].ravel(), f[~side].ravel())
    copy = np.full(len(v), -1)
    copy[shared] = len(v) + np.arange(len(shared))
    f2 = f.copy()
    sub = f2[side]
    sub[np.isin(sub, shared)] = copy[sub[np.isin(sub, shared)]]
    f2[side] = sub
    return np.vstack([v, v[shared]]), f2, shared


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 8), st.integers(0, 10_000), st.booleans())
def test_weld_seams_gives_the_boundary_of_the_unsplit_mesh(n, seed, hole):
    rng = np.random.default_rng(seed)
    v, f = grid(n)
    if hole and n >= 5:
        f = f[~np.isin(f, [(n // 2) * n + n // 2]).any(axis=1)]
    cut = rng.choice(len(f), size=rng.integers(1, len(f)), replace=False)
    v2, f2, shared = _split_along(v, f, cut)
    rep, bnd = weld_seams(v2, f2)
    truth = boundary_vertices(f, len(v))
    np.testing.assert_array_equal(bnd[: len(v)], truth)
    np.testing.assert_array_equal(bnd[len(v):], truth[shared])
    np.testing.assert_array_equal(rep[len(v):], shared)  # each copy merged into the original
    np.testing.assert_array_equal(np.sort(np.unique(rep[f2])), np.unique(f))


def test_weld_seams_leaves_distinct_or_interior_vertices():
    v, f = grid(4)
    rep, bnd = weld_seams(v, f)
    np.testing.assert_array_equal(rep, np.arange(len(v)))
    np.testing.assert_array_equal(bnd, boundary_vertices(f, len(v)))
    # a second, separate sheet on top: its rim vertices coincide in x, y but not in z
    v2 = np.vstack([v, v + [0, 0, 1.0]])
    rep2, _ = weld_seams(v2, np.vstack([f, f + len(v)]))
    np.testing.assert_array_equal(rep2, np.arange(len(v2)))


def test_adjacency_with_edge_weights():
    v, f = grid(3)
    e = edges(f)
    w = edge_lengths(v, e) ** 2
    a = adjacency(f, len(v), weights=w)
    assert (a != a.T).nnz == 0
    assert np.allclose([a[i, j] for i, j in e], w)
    assert np.array_equal(a.indptr, adjacency(f, len(v)).indptr)  # same pattern as the ones
    with pytest.raises(InputError, match="one per edge"):
        adjacency(f, len(v), weights=w[:-1])
