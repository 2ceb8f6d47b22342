"""Tests for anatoface.synth.subjects (ICT ground-truth subjects)."""

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.prototype import load_prototype
from anatoface.synth import expression_names, ict_subject


def test_neutral_subject_is_the_prototype_skin():
    s = ict_subject(0, n_modes=0)
    proto = load_prototype()
    np.testing.assert_allclose(s.skin_vertices, proto.skin.vertices, atol=1e-9)
    assert s.skin_vertices.shape == (11248, 3)
    assert s.weights.shape == (0,)


def test_skin_faces_are_the_prototype_triangles():
    s = ict_subject(0, n_modes=0)
    proto = load_prototype()
    mine = np.sort(s.faces[s.skin_faces], axis=1)
    theirs = np.sort(proto.skin.faces, axis=1)
    assert len(mine) == len(theirs)
    assert {tuple(f) for f in mine} == {tuple(f) for f in theirs}
    # eyelashes (ICT 25351..) and the other see-through overlays are not scannable
    assert s.faces.max() < 24591


def test_identity_is_seeded_and_plausible():
    a, b, c = ict_subject(3), ict_subject(3), ict_subject(4)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert not np.allclose(a.vertices, c.vertices)
    d = np.linalg.norm(a.skin_vertices - ict_subject(0, n_modes=0).skin_vertices, axis=1)
    assert 0.5 < d.mean() < 30.0  # a different face, not a different species
    assert a.weights.shape == (100,)


def test_expression_moves_the_chin_not_the_forehead():
    proto = load_prototype()
    rest = ict_subject(0, n_modes=0)
    open_ = ict_subject(0, n_modes=0, expression={"jawOpen": 1.0})
    chin, brow = proto.landmarks["pogonion"], proto.landmarks["glabella"]
    drop = rest.skin_vertices[chin, 1] - open_.skin_vertices[chin, 1]
    assert drop > 5.0
    assert np.linalg.norm(open_.skin_vertices[brow] - rest.skin_vertices[brow]) < 1.0
    assert "jawOpen" in expression_names() and len(expression_names()) == 57


def test_invalid_input():
    with pytest.raises(InputError, match="unknown expression"):
        ict_subject(0, expression={"frown_everything": 1.0})
    with pytest.raises(InputError, match="n_modes"):
        ict_subject(0, n_modes=101)
    with pytest.raises(InputError, match="finite"):
        ict_subject(0, n_modes=0, expression={"jawOpen": float("nan")})
