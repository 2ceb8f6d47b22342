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


def test_a_texture_seam_is_no_hole_rim_and_keeps_the_normals_whole():
    # the right half of the grid gets its own copies of the middle column's vertices, as a mesh
    # written with one vertex per texture corner has along a UV seam
    pts, faces = _grid()
    n = 40
    pts[:, 2] = 0.01 * (pts[:, 0] - 20) ** 2  # a trough along the seam: one-sided seam normals would tilt
    mid = np.flatnonzero(pts[:, 0] == 20)
    right = (pts[faces, 0] > 20).any(axis=1)
    copy = np.full(len(pts), -1)
    copy[mid] = len(pts) + np.arange(len(mid))
    split = faces.copy()
    sub = split[right]
    on = np.isin(sub, mid)
    sub[on] = copy[sub[on]]
    split[right] = sub
    pts2 = np.vstack([pts, pts[mid]])
    idx = ScanIndex.build(pts2, split)
    assert idx.boundary.sum() == 4 * (n - 1) + 2  # the border, the seam's two border vertices counted twice
    assert not idx.boundary[mid[1:-1]].any() and not idx.boundary[len(pts) + 1:-1].any()
    seam = np.r_[mid[1:-1], len(pts) + np.arange(1, len(mid) - 1)]  # off the border
    np.testing.assert_allclose(idx.normals[seam], np.tile([0.0, 0.0, 1.0], (len(seam), 1)), atol=1e-9)
