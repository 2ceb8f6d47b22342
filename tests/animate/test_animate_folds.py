"""No folded skin: the skull projection never turns a triangle over, a sliver left turned over is unfolded."""

from __future__ import annotations

import numpy as np
import pytest
from animate_testdata import grid_sheet

from anatoface.animate import Animator, AnimParams
from anatoface.errors import InputError
from anatoface.mesh import flipped_faces
from anatoface.muscles.types import Fibre, LinearMuscle, MuscleSet, SkinAnchor


def _sheet(**kw):
    v, f = grid_sheet(11, 2.0)
    lone = Fibre(np.array([0.0, 20.0, -6.0]), SkinAnchor(0, np.array([1.0, 0, 0])),
                 SkinAnchor(0, np.array([1.0, 0, 0])), np.array([0, 0, 6.0]))
    ms = MuscleSet((LinearMuscle("unused", "M", lone, 10.0, 1.0, 2.0),))
    return Animator(v, f, ms, v + [0.0, 0.0, -6.0], f, landmarks={}, params=AnimParams(**kw))


def test_a_turned_over_sliver_is_unfolded_after_the_solve(monkeypatch):
    """Whatever the Newton iterations leave turned over (a sliver at a fitted skin's mouth corner) comes out of
    the solve unfolded, the rest of the skin unchanged."""
    anim = _sheet()
    c = int(np.argmin(np.linalg.norm(anim.rest, axis=1)))
    folded = anim.rest.copy()
    folded[c] += [3.0, 0.0, 0.0]                                   # past its +x neighbour, 2 mm away
    assert flipped_faces(anim.rest, folded, anim.faces).any()
    monkeypatch.setattr(anim, "_clear_skull", lambda x, target: folded)   # the solve's end state, folded
    x = anim._equilibrium(np.zeros(len(anim.controls)), np.zeros_like(folded), anim.rest.copy()).vertices
    assert not flipped_faces(anim.rest, x, anim.faces).any()
    far = np.linalg.norm(anim.rest - anim.rest[c], axis=1) > 5.0
    np.testing.assert_array_equal(x[far], folded[far])


def test_skull_projection_never_turns_a_triangle_over():
    """A vertex below the clearance whose anchor direction is oblique (the lips' inner surface against the
    teeth): pushed out in full it would pass its neighbour and fold the skin, so its push is cut back and a
    little penetration is left; a push that folds nothing is made in full."""
    anim = _sheet()
    x = anim.rest.copy()
    c = int(np.argmin(np.linalg.norm(x, axis=1)))                  # the centre vertex, neighbours 2 mm away
    d = np.array([1.0, 0.0, 0.3]) / np.linalg.norm([1.0, 0.0, 0.3])
    anim.anchor_dir[c] = d
    anim.anchors[c] = x[c] + 2.0 * d                               # 2 mm "inside": a 3 mm push along d
    zero = np.zeros_like(x)
    folded = x.copy()
    folded[c] += 3.0 * d
    assert flipped_faces(anim.rest, folded, anim.faces).any()       # the plain push would fold the sheet
    y = anim._clear_skull(x, zero)
    assert not flipped_faces(anim.rest, y, anim.faces).any()
    assert 0.0 < (y[c] - x[c]) @ d < 3.0
    np.testing.assert_array_equal(np.delete(y, c, axis=0), np.delete(x, c, axis=0))
    anim.anchors[c] = x[c] + 0.2 * d                               # a small push folds nothing: made in full
    y = anim._clear_skull(x, zero)
    assert (y[c] - anim.anchors[c]) @ d == pytest.approx(anim.params.clearance_mm)


@pytest.mark.parametrize("kw", [{"lip_suck_reach": 0.0}, {"cheek_raiser_bulge": -0.1},
                                {"lid_tightener_medial": float("nan")}, {"lip_suck_pivot_height": 1.5}])
def test_invalid_params(kw):
    with pytest.raises(InputError, match=next(iter(kw))):
        AnimParams(**kw)
