"""ScanIndex: hole rims of a mesh scan, and meshes too fragmented for rims to mean holes."""

from __future__ import annotations

import logging

import numpy as np

from anatoface.skin.correspond import MAX_BORDER_SHARE, ScanIndex


def _grid(n: int = 40):
    u, v = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    pts = np.c_[u.ravel(), v.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.r_[np.c_[a, b, c], np.c_[a, c, d]].astype(np.int64)
    return pts, faces


def test_a_whole_grid_has_only_its_border_as_rim():
    pts, faces = _grid()
    idx = ScanIndex.build(pts, faces)
    assert idx.boundary.sum() == 4 * 39
    assert idx.boundary.mean() < MAX_BORDER_SHARE


def test_a_shredded_mesh_keeps_its_points_without_rim_rejection(caplog):
    pts, faces = _grid()
    rng = np.random.default_rng(0)
    faces = faces[rng.random(len(faces)) < 0.15]  # what scattered NaN samples leave of the triangles
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        idx = ScanIndex.build(pts, faces)
    assert "fragmented" in caplog.text
    assert idx.is_mesh and not idx.boundary.any()
    assert len(idx.points) > 0.5 * len(pts)
