"""Tests of anatoface.pairs: the correspondence rules and their one capped nearest search."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from anatoface import params
from anatoface.errors import InputError
from anatoface.mesh import MeshClosestPoint
from anatoface.pairs import CorrespondenceParams, nearest_within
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
