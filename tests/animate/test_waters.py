"""Waters contraction fields on analytic cases (a flat sheet)."""

from __future__ import annotations

import numpy as np
import pytest
from animate_testdata import grid_sheet

from anatoface.errors import InputError
from anatoface.muscles.types import Fibre, LinearMuscle, SheetMuscle, SkinAnchor, SphincterMuscle
from anatoface.muscles.waters import (
    MuscleField,
    linear_field,
    muscle_field,
    muscle_forces,
    radial_falloff,
    sheet_field,
    sphincter_field,
)


def _anchor_near(v, f, p):
    from anatoface.mesh import MeshClosestPoint

    _, _, face, bary = MeshClosestPoint(v, f).query(np.asarray(p, dtype=float)[None])
    return SkinAnchor(int(face[0]), bary[0])


def _linear(v, f, *, zone=30.0, rs=10.0, rf=24.0):
    att = np.array([-18.0, 0.0, -5.0])
    ins = _anchor_near(v, f, [0.0, 0.0, 0.0])
    fib = Fibre(att, ins, _anchor_near(v, f, [-18.0, 0.0, 0.0]), np.array([0.0, 0.0, 5.0]))
    return LinearMuscle("m_R", "R", fib, zone, rs, rf)


def test_radial_falloff_profile():
    d = np.linspace(0, 40, 81)
    r = radial_falloff(d, 10.0, 30.0)
    assert r[0] == pytest.approx(0.0, abs=1e-12)          # nothing over the bone
    assert r[20] == pytest.approx(1.0)                     # full at R_s
    assert (r[d > 30] == 0).all()
    assert np.all(np.diff(r[d <= 10]) >= 0) and np.all(np.diff(r[(d >= 10) & (d <= 30)]) <= 0)
    assert radial_falloff(np.array([20.0]), 10.0, 30.0)[0] == pytest.approx(np.cos(np.pi / 4))


def test_linear_field_cone_and_pull():
    v, f = grid_sheet(31, 2.0)
    m = _linear(v, f)
    fld = linear_field(m, v, f)
    att = m.fibre.attachment
    assert len(fld.index) > 10
    # every influenced vertex lies inside the cone around the fibre
    axis = m.fibre.insertion.position(v, f) - att
    rel = v[fld.index] - att
    cosmu = rel @ axis / np.linalg.norm(rel, axis=1) / np.linalg.norm(axis)
    assert (np.degrees(np.arccos(np.clip(cosmu, -1, 1))) <= 30.0 + 1e-9).all()
    assert (np.linalg.norm(rel, axis=1) <= 24.0 + 1e-9).all()
    assert np.allclose(fld.pull, att)
    # the strongest vertex lies on the fibre axis, between R_s and R_f, and the
    # pull vanishes toward the bony attachment
    best = fld.index[np.argmax(fld.weight)]
    assert 10.0 - 2.0 <= np.linalg.norm(v[best] - att) <= 24.0
    assert np.degrees(np.arccos(cosmu[np.argmax(fld.weight)])) < 10.0
    near = np.linalg.norm(rel, axis=1) < 6.0
    assert (fld.weight[near] < 0.5 * fld.weight.max()).all()
    # wider cone: more vertices
    assert len(linear_field(_linear(v, f, zone=60.0), v, f).index) > len(fld.index)


def test_sheet_field_band():
    v, f = grid_sheet(31, 2.0)
    fibres = []
    for x in (-6.0, -2.0, 2.0, 6.0, 10.0):
        fibres.append(Fibre(np.array([x, 25.0, -3.0]), _anchor_near(v, f, [x, -10.0, 0.0]),
                            _anchor_near(v, f, [x, 25.0, 0.0]), np.array([0.0, 0.0, 3.0])))
    m = SheetMuscle("frontalis_R", "R", tuple(fibres), 4.0, 1.0, 40.0)
    fld = sheet_field(m, v, f)
    xs = v[fld.index, 0]
    assert xs.min() >= -6.0 - 4.0 and xs.max() <= 10.0 + 4.0
    # pulled along the fibres (+y, toward the attachment line), not sideways
    d = fld.pull - v[fld.index]
    assert np.allclose(d[:, 0], 0.0, atol=1e-9) and (d[:, 1] > 0).all()


def test_sphincter_field_ellipse():
    v, f = grid_sheet(31, 2.0)
    m = SphincterMuscle("orbicularis_oris", "M", np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                        20.0, 10.0, _anchor_near(v, f, [20, 0, 0]), _anchor_near(v, f, [0, 10, 0]))
    fld = sphincter_field(m, v, f)
    p = v[fld.index]
    assert ((p[:, 0] / 20) ** 2 + (p[:, 1] / 10) ** 2 < 1).all()
    # symmetric under x -> -x: same total weight on both halves
    assert fld.weight[p[:, 0] > 0].sum() == pytest.approx(fld.weight[p[:, 0] < 0].sum())
    assert np.allclose(fld.pull, 0.0)


def test_muscle_forces_direction_and_scale():
    fld = MuscleField("m", "linear", np.array([0, 2]), np.array([1.0, 0.5]),
                      np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]))
    x = np.array([[0.0, 0, 0], [9, 9, 9], [0, 0, 2]])
    out = muscle_forces([fld], np.array([1.0]), np.array([2.0]), np.array([1.0, 1.0, 4.0]), x)
    assert np.allclose(out[0], 2.0 * np.array([0.6, 0.8, 0.0]))
    assert np.allclose(out[1], 0.0)
    assert np.allclose(out[2], [0, 0, -4.0])
    half = muscle_forces([fld], np.array([0.5]), np.array([2.0]), np.array([1.0, 1.0, 4.0]), x)
    assert np.allclose(half, out / 2)


def test_invalid_input():
    v, f = grid_sheet(5, 2.0)
    with pytest.raises(InputError):
        linear_field(_linear(v, f, rs=10.0, rf=5.0), v, f)
    with pytest.raises(InputError):
        linear_field(_linear(v, f, zone=0.0), v, f)
    bad = SphincterMuscle("o", "M", np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.0, 1.0,
                          SkinAnchor(0, np.array([1, 0, 0.0])), SkinAnchor(0, np.array([1, 0, 0.0])))
    with pytest.raises(InputError):
        muscle_field(bad, v, f)
