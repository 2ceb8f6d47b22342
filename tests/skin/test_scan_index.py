"""ScanIndex: hole rims of a mesh scan, and meshes too fragmented for rims to mean holes."""

from __future__ import annotations

import logging

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.mesh import vertex_normals
from anatoface.skin.correspond import (
    MAX_BORDER_SHARE,
    MAX_OPPOSED_NORMALS,
    ScanIndex,
    opposed_normal_share,
)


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


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 3.0), st.booleans())
def test_opposed_normal_share_is_zero_on_a_consistently_wound_mesh(seed, bump, reverse):
    pts, faces = _grid(20)
    rng = np.random.default_rng(seed)
    pts[:, 2] = bump * np.sin(pts[:, 0] / 3.0 + rng.uniform(0, 6)) * np.cos(pts[:, 1] / 4.0)
    faces = faces[:, ::-1] if reverse else faces  # wound the other way round: still consistent
    assert opposed_normal_share(faces, vertex_normals(pts, faces)) < 0.01


def test_a_mesh_wound_both_ways_is_indexed_like_a_cloud(caplog):
    pts, faces = _grid()
    pts[:, 2] = 0.02 * (pts[:, 0] - 20) ** 2
    flip = np.random.default_rng(1).random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    assert opposed_normal_share(faces, vertex_normals(pts, faces)) > MAX_OPPOSED_NORMALS
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        idx = ScanIndex.build(pts, faces)
    assert "wound inconsistently" in caplog.text
    assert idx.normals is None and not idx.oriented
    assert idx.boundary.sum() == 4 * 39  # the rims still come from the triangles
    n = idx.normals_at(np.arange(len(pts)))
    true = np.c_[-0.04 * (pts[:, 0] - 20), np.zeros(len(pts)), np.ones(len(pts))]
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    assert np.median(np.abs(np.einsum("ij,ij->i", n, true))) > 0.99  # the surface's, up to sign


def test_rim_tolerance_ramps_the_weight_of_pairs_at_the_data_edge():
    """Rim pairs are rejected by default; with a tolerance, a vertex over the rim point keeps full
    weight, one farther along the tangent plane less, one beyond the tolerance (out over the hole) none."""
    from anatoface.params import CorrespondenceParams
    from anatoface.skin.correspond import model_to_scan

    pts, faces = _grid()  # unit spacing, z = 0; its border x = 0 is rim
    idx = ScanIndex.build(pts, faces)
    # over the rim point (0, 10), 0.5 and 1.5 mm out beyond the border, and an interior vertex
    x = np.array([[0.0, 10.0, 0.3], [-0.5, 10.0, 0.3], [-1.5, 10.0, 0.3], [5.0, 5.0, 0.3]])
    nx = np.tile([0.0, 0.0, 1.0], (4, 1))
    kw = dict(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0)
    assert model_to_scan(idx, x, nx, params=CorrespondenceParams(**kw)).weight.tolist() == [0.0, 0.0, 0.0, 1.0]
    c = model_to_scan(idx, x, nx, params=CorrespondenceParams(rim_tolerance_mm=1.0, **kw))
    assert np.allclose(c.weight, [1.0, 0.5, 0.0, 1.0])
    assert np.allclose(c.target[:2], [[0.0, 10.0, 0.0], [-0.5, 10.0, 0.0]])  # onto the tangent plane
    assert model_to_scan(idx, x, nx, params=CorrespondenceParams(rim_tolerance_mm=1.0, reject_boundary=False,
                                                                  **kw)).weight.tolist() == [1.0] * 4
