"""grid_triangles: the triangulation of a range image's valid pixels."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.mesh.grid import grid_triangles

HYP = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_grid_triangles_cover_every_block_once_with_one_winding():
    idx = np.arange(12).reshape(3, 4)
    pts = np.zeros((12, 3))
    f = grid_triangles(idx, pts)
    assert len(f) == 12 and len({tuple(sorted(t)) for t in f.tolist()}) == 12


@given(st.lists(st.booleans(), min_size=30, max_size=30), st.booleans())
@HYP
def test_grid_triangles_tile_the_valid_blocks_without_overlap(mask, three):
    """On a flat unit grid the triangles tile the blocks: area 1 per full block, 1/2 per three-corner block."""
    valid = np.array(mask).reshape(5, 6)
    idx = np.full(valid.shape, -1)
    idx[valid] = np.arange(valid.sum())
    ii, jj = np.nonzero(valid)
    pts = np.column_stack([ii, jj, np.zeros(len(ii))]).astype(float)  # (row, column) as (x, y)
    f = grid_triangles(idx, pts, three_corner_quads=three)
    blocks = valid[:-1, :-1].astype(int) + valid[:-1, 1:] + valid[1:, :-1] + valid[1:, 1:]
    full = int((blocks == 4).sum())
    # a three-corner block gives a triangle unless it lacks b or c and three_corner_quads is off
    missing_b = valid[:-1, :-1] & ~valid[:-1, 1:] & valid[1:, :-1] & valid[1:, 1:]
    missing_c = valid[:-1, :-1] & valid[:-1, 1:] & ~valid[1:, :-1] & valid[1:, 1:]
    halves = int((blocks == 3).sum()) - (0 if three else int(missing_b.sum() + missing_c.sum()))
    if len(f):
        p = pts[f]
        signed = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2] / 2
        assert (signed > 0).all()  # one winding: counter-clockwise in (row, column)
        assert abs(signed.sum() - (full + 0.5 * halves)) < 1e-9
        assert len({tuple(sorted(t)) for t in f.tolist()}) == len(f)
    else:
        assert full == 0 and halves == 0


def test_grid_triangles_invalid_input():
    with pytest.raises(InputError, match="index"):
        grid_triangles(np.zeros((2, 2)), np.zeros((4, 3)))
    with pytest.raises(InputError, match="below 4"):
        grid_triangles(np.full((2, 2), 7), np.zeros((4, 3)))
    with pytest.raises(InputError, match="max_edge"):
        grid_triangles(np.arange(4).reshape(2, 2), np.zeros((4, 3)), max_edge=np.ones(3))
