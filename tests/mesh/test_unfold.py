"""mesh.unfold: turned-over triangles are turned back, and only around them."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.mesh import flipped_faces, unfold


def grid(n=8, spacing=1.0):
    """A flat n x n vertex grid in the xy plane (mm), triangles wound counter-clockwise."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    v = np.stack([i.ravel(), j.ravel(), np.zeros(n * n)], axis=1).astype(float) * spacing
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def test_a_mesh_without_folds_comes_back_unchanged():
    v, f = grid()
    bent = v + np.array([0.0, 0.0, 1.0]) * np.sin(v[:, :1])  # bent, nothing turned over
    x, before, after = unfold(bent, v, f)
    assert (before, after) == (0, 0)
    assert np.array_equal(x, bent) and x is not bent


def test_a_vertex_pushed_through_its_neighbours_goes_back_and_nothing_far_moves():
    v, f = grid(10)
    centre = 44
    folded = v.copy()
    folded[centre] += [2.5, 0.3, 0.0]  # past two rings of neighbours: its fan turns over
    moved_far = folded.copy()
    moved_far[0] += [0.0, 0.0, 0.2]  # an unrelated displacement far away, no fold
    x, before, after = unfold(moved_far, v, f)
    assert before > 0 and after == 0
    assert not flipped_faces(v, x, f).any()
    assert np.allclose(x[0], moved_far[0])  # the far displacement is kept
    far = np.linalg.norm(v - v[centre], axis=1) > 4.0
    assert np.allclose(x[far], moved_far[far])


def test_tiny_triangles_next_to_large_ones_unfold_in_one_solve():
    """Edge weights 1/length² keep a patch of tiny triangles smooth in space (cf. a mouth corner)."""
    v, f = grid(9, spacing=2.0)
    # squeeze one column of the grid into a sliver 0.01 mm wide
    col = np.isclose(v[:, 0], 8.0)
    v = v.copy()
    v[col, 0] = 6.01
    # a smooth displacement of everything plus a small push across the sliver at one vertex
    x0 = v + 0.05 * v[:, [1, 0, 2]]
    k = int(np.flatnonzero(col)[4])
    x0[k, 0] -= 0.05
    assert flipped_faces(v, x0, f).any()
    x, before, after = unfold(x0, v, f, max_rounds=1)
    assert before > 0 and after == 0


@settings(max_examples=40, deadline=None)
@given(st.integers(11, 88), st.floats(-4.0, 4.0), st.floats(-4.0, 4.0), st.floats(-1.0, 1.0))
def test_property_one_pushed_vertex_is_either_left_or_restored(k, dx, dy, dz):
    v, f = grid(10)
    pushed = v.copy()
    pushed[k] += [dx, dy, dz]
    x, before, after = unfold(pushed, v, f)
    assert after == 0
    if before == 0:
        assert np.array_equal(x, pushed)
    else:  # the harmonic displacement with the rest of the grid at rest is no displacement
        assert np.allclose(x, v, atol=1e-8)


def test_normal_cosines_are_one_for_unturned_faces_minus_one_for_flipped_and_zero_for_degenerate():
    from anatoface.mesh import flipped_faces, normal_cosines

    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    assert np.allclose(normal_cosines(v, v, f), [1.0])
    mirrored = v * [1.0, -1.0, 1.0]  # the same triangle seen from behind
    assert np.allclose(normal_cosines(v, mirrored, f), [-1.0]) and flipped_faces(v, mirrored, f).all()
    flat = v.copy()
    flat[2] = [2.0, 0, 0]  # collinear: no normal
    assert np.allclose(normal_cosines(v, flat, f), [0.0]) and not flipped_faces(v, flat, f).any()
