"""Tests of anatoface.prototype.ibug68: the iBUG-68 set on the prototype."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.io.landmarks import IBUG68_TO_PROTOTYPE
from anatoface.prototype.ibug68 import (
    IBUG68_CONTOURS,
    IBUG68_REGIONS,
    contour_polylines,
    ibug68_contour_points,
    ibug68_definitions,
    ibug68_indices,
    region_of,
)

#: iBUG-68 mirror partner of each point (subject's right <-> left)
MIRROR = {**{i: 16 - i for i in range(17)}, **{17 + k: 26 - k for k in range(5)}, 27: 27, 28: 28, 29: 29, 30: 30,
          31: 35, 32: 34, 33: 33, 36: 45, 37: 44, 38: 43, 39: 42, 40: 47, 41: 46, 48: 54, 49: 53, 50: 52, 51: 51,
          55: 59, 56: 58, 57: 57, 60: 64, 61: 63, 62: 62, 65: 67, 66: 66}


def test_set_is_on_the_face_sided_and_symmetric(prototype):
    """68 face-region vertices; right points at -x, their partners mirrored within 1 mm; the shared points are
    the 23-set's where the definitions agree."""
    ids = ibug68_indices()
    v = prototype.skin.vertices
    assert ids.shape == (68,) and len(set(ids.tolist())) == 68
    assert prototype.skin.face_region[ids].all()
    for a, b in MIRROR.items():
        assert np.linalg.norm(v[ids[a]] * [-1, 1, 1] - v[ids[b]]) < 1.0, (a, b)
        if a != b:
            assert v[ids[a], 0] * v[ids[b], 0] < 0, (a, b)
    right = [*range(0, 8), *range(17, 22), 31, 32, *range(36, 42), 48, 49, 50, 58, 59, 60, 61, 67]
    assert (v[ids[right], 0] < 0).all()  # the subject's right is -x
    for name in ("exocanthion_R", "endocanthion_L", "cheilion_R", "labiale_superius", "subnasale", "gnathion"):
        assert ids[IBUG68_TO_PROTOTYPE[name]] == prototype.landmarks[name]


def test_definitions_and_regions():
    d = ibug68_definitions()
    assert len(d) == 68 and all(len(t) > 10 for t in d)
    assert "eyebrow hair" in d[17] and "subject's right" in d[17] and "subject's left" in d[26]
    assert sorted(i for r in IBUG68_REGIONS.values() for i in r) == list(range(68))
    assert region_of(36) == "eye_R" and region_of(0) == "jaw"
    with pytest.raises(ValueError, match="0..67"):
        region_of(68)


def test_contour_paths_follow_the_points_in_order(prototype):
    """Each contour's vertex path is an edge path through its iBUG vertices, in order."""
    skin = prototype.skin
    paths = contour_polylines(skin.vertices, skin.faces)
    ids = ibug68_indices()
    adj = skin.adjacency
    assert set(paths) == set(IBUG68_CONTOURS)
    for name, path in paths.items():
        assert all(adj[a, b] for a, b in zip(path[:-1], path[1:], strict=True)), name
        where = [int(np.flatnonzero(path == ids[i])[0]) for i in IBUG68_CONTOURS[name][:-1]]
        assert where == sorted(where), name
        step = np.linalg.norm(np.diff(skin.vertices[path], axis=0), axis=1).sum()
        direct = np.linalg.norm(np.diff(skin.vertices[ids[list(IBUG68_CONTOURS[name])]], axis=0), axis=1).sum()
        assert direct <= step < 1.6 * direct, name  # along the feature, not around it


def test_contour_points_from_a_file_with_missing_points():
    pts = {f"ibug_{i:02d}": np.full(3, float(i)) for i in range(68) if i not in (36, 37, 38, 39)}
    got = ibug68_contour_points(pts, skip=("jaw",))
    assert "upper_lid_R" not in got and "jaw" not in got
    np.testing.assert_array_equal(got["lower_lid_R"], [[40.0] * 3, [41.0] * 3])
    with pytest.raises(ValueError, match="shape"):
        ibug68_contour_points(np.zeros((5, 3)))
