"""Lip and eyelid contact: margins found from an opening, an analytic two-sheet case, eyelid closure."""

from __future__ import annotations

import numpy as np
import pytest
from animate_testdata import grid_sheet

from anatoface.animate import Animator, AnimParams, activations_from_aus, resolve_controls
from anatoface.mesh import boundary_loops, flipped_faces
from anatoface.muscles.types import Fibre, LinearMuscle, MuscleSet, SkinAnchor
from anatoface.prototype.margins import find_fissures, fissure_gaps


def slit_sheet():
    """Two sheets (upper y > 0, lower y < 0) joined beyond a mouth-like slit |x| < 13 mm, 4 mm open."""
    v, f = grid_sheet(31, 2.0)
    c = v[f].mean(axis=1)
    f = f[~((np.abs(c[:, 0]) < 12) & (np.abs(c[:, 1]) < 2))]
    used = np.unique(f)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    v, f = v[used].copy(), remap[f]
    corner = np.flatnonzero((np.abs(np.abs(v[:, 0]) - 12) < 1e-9) & (np.abs(v[:, 1]) < 1e-9))
    v[corner, 0] *= 13 / 12          # pointed corners: unique extremes of the slit
    lms = {"cheilion_R": int(corner[np.argmin(v[corner, 0])]), "cheilion_L": int(corner[np.argmax(v[corner, 0])])}
    return v, f, lms


def test_find_fissures_on_a_slit():
    v, f, lms = slit_sheet()
    assert len(boundary_loops(f)) == 2          # the sheet's border and the slit
    fs = find_fissures(v, f, lms)["lips"]
    g = fissure_gaps(fs, v)
    assert g.min() > 0                          # open at rest
    assert g.max() == pytest.approx(4.0)        # 4 mm at the middle
    assert fs.upper.sum() > 5 and (~fs.upper).sum() > 5
    assert (v[fs.vertex[fs.upper], 1] > 0).all() and (v[fs.vertex[~fs.upper], 1] < 0).all()
    # moving the upper margin down by 5 mm crosses the lower one by 1 mm in the middle
    x = v.copy()
    x[v[:, 1] > 0.5, 1] -= 5.0
    assert fissure_gaps(fs, x).min() == pytest.approx(-1.0)
    # a skin without the corners' landmarks or without an opening has no fissure
    assert find_fissures(v, f, {}) == {}
    gv, gf = grid_sheet(31, 2.0)
    mid = [int(np.argmin(np.linalg.norm(gv - [x, 0, 0], axis=1))) for x in (-4.0, 4.0)]
    assert find_fissures(gv, gf, {"cheilion_R": mid[0], "cheilion_L": mid[1]}) == {}   # the border is far


@pytest.fixture(scope="module")
def two_sheets():
    v, f, lms = slit_sheet()
    lone = Fibre(np.array([0.0, 20.0, -6.0]), SkinAnchor(0, np.array([1.0, 0, 0])), SkinAnchor(0, np.array([1.0, 0, 0])),
                 np.array([0, 0, 6.0]))
    return v, f, lms, MuscleSet((LinearMuscle("unused", "M", lone, 10.0, 1.0, 2.0),))


def _pushed(anim, levels=(0.25, 0.5, 0.75, 1.0), push_mm=10.0):
    """The supports of the two sheets moved toward each other by ``push_mm`` x level each: the lips pushed
    into each other."""
    fs = anim.fissures["lips"]
    x, gaps = anim.rest.copy(), []
    r = anim.rest
    near = np.abs(r[:, 1]) > 0.5
    for lv in levels:
        target = np.zeros_like(anim.rest)
        target[near, 1] = -np.sign(r[near, 1]) * push_mm * lv
        x = anim._equilibrium(np.zeros(len(anim.controls)), target, x).vertices
        gaps.append(fissure_gaps(fs, x).min())
    return np.array(gaps), x


def test_sheets_press_but_never_cross(two_sheets):
    v, f, lms, ms = two_sheets
    skull = v + [0.0, 0.0, -6.0]
    free = Animator(v, f, ms, skull, f, landmarks=lms, params=AnimParams(margin_stiffness=0.0))
    g_free, _ = _pushed(free)
    assert g_free.min() < -0.5                  # without contact the margins pass each other (the check can fail)
    anim = Animator(v, f, ms, skull, f, landmarks=lms)
    g, x = _pushed(anim)
    assert (g >= 0).all()                       # never crossed, at any level
    assert g[-1] < 0.5                          # and pressed together
    assert not flipped_faces(v, x, f).any()


def test_margin_projection_removes_a_crossing(two_sheets):
    v, f, lms, ms = two_sheets
    anim = Animator(v, f, ms, v + [0.0, 0.0, -6.0], f, landmarks=lms)
    x = v.copy()
    x[v[:, 1] > 0.5, 1] -= 5.0
    y = anim._clear_margins(x)
    fs = anim.fissures["lips"]
    assert fissure_gaps(fs, x).min() < -0.9
    assert fissure_gaps(fs, y).min() >= 0
    assert np.abs(y - x).max() < 1.5            # a local correction, not a reset


@pytest.mark.slow
def test_blink_closes_the_eyes_on_the_prototype(prototype):
    from anatoface.prototype.margins import fissure_gaps as gaps

    p = prototype
    anim = Animator(p.skin.vertices, p.skin.faces, p.muscles, p.skull.vertices, p.skull.faces)
    act = resolve_controls(activations_from_aus({"AU45": 1.0}), anim.controls)
    assert "orbicularis_oculi_R:palpebral" in act
    x = anim.rest.copy()
    for lv in (0.5, 1.0):
        x = anim.solve({k: lv * a for k, a in act.items()}, start=x).vertices
        for k in ("eye_R", "eye_L"):
            assert gaps(anim.fissures[k], x).min() >= 0
    for k in ("eye_R", "eye_L"):
        g = gaps(anim.fissures[k], x)
        assert g.max() <= 0.5, k                # closed along the whole fissure
        assert gaps(anim.fissures[k], anim.rest).max() > 10   # from an open eye
    assert not flipped_faces(anim.rest, x, anim.faces).any()
