"""Tests of anatoface.pairs: the correspondence rules and their one capped nearest search."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from anatoface import params
from anatoface.errors import InputError
from anatoface.mesh import MeshClosestPoint
from anatoface.pairs import CorrespondenceParams, NearestTracker, nearest_within
from anatoface.skin import correspond


def test_one_class_and_one_search_everywhere():
    assert params.CorrespondenceParams is CorrespondenceParams
    assert correspond.nearest_within is nearest_within


def test_derived_limits_keep_the_other_rules():
    p = CorrespondenceParams(max_distance_mm=8.0, max_angle_deg=45.0, huber_mm=0.5)
    w, c, c_high = p.widened(4.0), p.capped(5.0), p.capped(50.0)
    assert (w.max_distance_mm, c.max_distance_mm, c_high.max_distance_mm) == (32.0, 5.0, 8.0)
    for q in (w, c, c_high):
        assert (q.max_angle_deg, q.huber_mm) == (45.0, 0.5)
    assert p.distance_text() == "8.0 mm"


def test_tree_search_rejects_at_the_limit():
    tree = cKDTree(np.zeros((1, 3)))
    pts = np.array([[4.999, 0.0, 0.0], [5.0, 0.0, 0.0], [7.0, 0.0, 0.0]])
    d, j = nearest_within(tree, pts, CorrespondenceParams(max_distance_mm=5.0))
    assert np.isfinite(d).tolist() == [True, False, False]
    assert j.tolist() == [0, 1, 1]
    d, _ = nearest_within(tree, pts, CorrespondenceParams(max_distance_mm=5.0).widened(2.0))
    assert np.allclose(d, pts[:, 0])


def test_surface_search_is_the_closest_point_within_the_limit():
    v = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]])
    f = np.array([[0, 1, 2]])
    pts = np.array([[2.0, 2.0, 3.0], [2.0, 2.0, -6.0], [2.0, 2.0, 5.0]])
    d, face = nearest_within(MeshClosestPoint(v, f), pts, CorrespondenceParams(max_distance_mm=5.0), per_point=True)
    assert d[0] == pytest.approx(3.0) and np.isinf(d[1:]).all()
    assert face[0] == 0


def test_invalid_input():
    with pytest.raises(InputError, match="max_distance_mm"):
        CorrespondenceParams().widened(0.0)
    with pytest.raises(InputError, match="max_distance_mm"):
        CorrespondenceParams().capped(-1.0)


def test_tracker_gives_the_search_of_every_step_with_fewer_searches():
    rng = np.random.default_rng(3)
    scan = rng.uniform(-20.0, 20.0, size=(3000, 3))
    tree = cKDTree(scan)
    p = CorrespondenceParams(max_distance_mm=2.0)
    track = NearestTracker(tree, p)
    x = rng.uniform(-25.0, 25.0, size=(2000, 3))  # some beyond the scan: none within the limit
    x[:5] = 0.5 * (scan[:5] + scan[5:10])  # midway between two scan points: ties kept as the search breaks them
    for step in range(30):
        d, j = track.query(x)
        d0, j0 = nearest_within(tree, x, p)
        assert np.array_equal(j, j0)
        assert np.allclose(d[np.isfinite(d0)], d0[np.isfinite(d0)], rtol=0, atol=1e-12)
        assert np.array_equal(np.isfinite(d), np.isfinite(d0))
        x = x + rng.normal(scale=0.01 if step % 10 else 0.5, size=x.shape)  # small moves, now and then a jump
    assert track.searched < 0.6 * 30 * len(x)


def test_tracker_must_track_the_scans_tree():
    from anatoface.skin.correspond import ScanIndex, model_to_scan
    pts = np.random.default_rng(0).normal(scale=50.0, size=(5000, 3))
    scan = ScanIndex.build(pts)
    p = CorrespondenceParams()
    up = np.tile([0.0, 0.0, 1.0], (10, 1))
    with pytest.raises(InputError, match="nearest"):
        model_to_scan(scan, pts[:10], up, params=p, nearest=NearestTracker(cKDTree(pts), p))
    with pytest.raises(InputError, match="nearest"):
        model_to_scan(scan, pts[:10], up, params=p, nearest=NearestTracker(scan.tree, p.widened(2.0)))
    d0 = model_to_scan(scan, pts[:10], up, params=p)
    d1 = model_to_scan(scan, pts[:10], up, params=p, nearest=NearestTracker(scan.tree, p))
    assert np.array_equal(d0.target, d1.target) and np.array_equal(d0.weight, d1.weight)
