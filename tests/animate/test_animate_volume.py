"""The soft-tissue volume layer: the prism kernel, volume preservation on a block, the prototype."""

from __future__ import annotations

import numpy as np
import pytest
from animate_testdata import anchor_at, grid_sheet
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from anatoface.animate import (
    Animator,
    AnimParams,
    preset,
    prism_volumes,
    resolve_controls,
    volume_layer,
)
from anatoface.errors import InputError
from anatoface.muscles.types import Fibre, LinearMuscle, MuscleSet

coords = arrays(np.float64, (3, 3), elements=st.floats(-10, 10, allow_nan=False, allow_infinity=False))


def _rotation(angles: np.ndarray) -> np.ndarray:
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    ry = np.array([[np.cos(c), 0, np.sin(c)], [0, 1, 0], [-np.sin(c), 0, np.cos(c)]])
    return rx @ rz @ ry


def test_prism_volume_of_right_and_sheared_prisms():
    top = np.array([[[0.0, 0, 2], [1, 0, 2], [0, 1, 2]]])
    assert prism_volumes(top, top - [0, 0, 2])[0] == pytest.approx(1.0)
    # a sheared prism (planar sides) has base area x height
    assert prism_volumes(top, top - [0.7, -0.4, 2])[0] == pytest.approx(1.0)
    # top and bottom swapped: the volume changes sign
    assert prism_volumes(top - [0, 0, 2], top)[0] == pytest.approx(-1.0)
    # a frustum: bottom twice the size, V = h/3 (A1 + A2 + sqrt(A1 A2))
    bottom = 2 * (top - top.mean(axis=1, keepdims=True)) + [0, 0, -1]
    assert prism_volumes(top, bottom)[0] == pytest.approx(3 / 3 * (0.5 + 2.0 + 1.0))


@settings(max_examples=40, deadline=None)
@given(coords, arrays(np.float64, (3, 3), elements=st.floats(-2, 2)), arrays(np.float64, 3, elements=st.floats(-3, 3)),
       arrays(np.float64, 3, elements=st.floats(-50, 50)))
def test_prism_volume_is_rigid_invariant_and_its_gradient_exact(top, jitter, angles, shift):
    top = top[None]
    bottom = top - [0, 0, 5] + jitter[None]
    v, g = prism_volumes(top, bottom, gradient=True)
    rot = _rotation(angles)
    v2 = prism_volumes(top @ rot.T + shift, bottom @ rot.T + shift)
    assert v2[0] == pytest.approx(v[0], abs=1e-9 * (1 + abs(v[0])) + 1e-8)
    eps = 1e-6
    for i in range(3):
        for j in range(3):
            tp, tm = top.copy(), top.copy()
            tp[0, i, j] += eps
            tm[0, i, j] -= eps
            fd = (prism_volumes(tp, bottom) - prism_volumes(tm, bottom))[0] / (2 * eps)
            assert fd == pytest.approx(g[0, i, j], abs=1e-5 * (1 + abs(g).max()))


def test_prisms_of_a_closed_column_sum_to_its_volume():
    # a grid over a curved floor: the prisms tile the column between the two surfaces
    v, f = grid_sheet(6, 2.0)
    floor = v - [0, 0, 4] + np.c_[np.zeros((len(v), 2)), 0.3 * np.sin(v[:, 0])]
    faces, bottom, vol = volume_layer(v, f, floor, np.linalg.norm(v - floor, axis=1), 20.0)
    assert len(faces) == len(f)
    # the floor is z = -4 + 0.3 sin x under the 10 x 10 mm square
    # exact: 10 mm x the integral of 4 - 0.3 sin x over [-5, 5] (sin is odd)
    assert vol.sum() == pytest.approx(400.0, rel=2e-3)


@pytest.fixture(scope="module")
def block():
    """A block of tissue 6 mm deep under a 60 x 60 mm sheet; one linear muscle shortens its top face."""
    v, f = grid_sheet(31, 2.0)
    skull = v + [0.0, 0.0, -6.0]
    fib = Fibre(np.array([-24.0, 0.0, -6.0]), anchor_at(v, f, [0.0, 0.0, 0.0]), anchor_at(v, f, [-24.0, 0, 0]),
                np.array([0, 0, 6.0]))
    ms = MuscleSet((LinearMuscle("puller_R", "R", fib, 40.0, 1.0, 34.0),))

    def solve(kv: float):
        a = Animator(v, f, ms, skull, f, landmarks={}, params=AnimParams(volume_stiffness=kv, muscle_bulge=0.0))
        r = a.solve({"puller_R": 1.0})
        assert r.converged
        return a, r.vertices

    return v, solve


def test_layer_falls_back_to_normal_offsets_where_the_anchors_cross():
    # a strip of two faces whose anchors cross under the first one: its prism to the anchors is inverted
    v = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 2, 0]])
    f = np.array([[0, 1, 2], [1, 3, 2]])
    depth = np.full(4, 3.0)
    anchors = v - [0, 0, 3.0]
    anchors[[0, 1]] = anchors[[1, 0]]
    faces, bottom, vol = volume_layer(v, f, anchors, depth, 20.0)
    assert list(faces) == [1]
    normals = np.tile([0.0, 0, 1], (4, 1))
    faces, bottom, vol = volume_layer(v, f, anchors, depth, 20.0, normals=normals)
    assert list(faces) == [0, 1]
    np.testing.assert_allclose(bottom[0], v[f[0]] - [0, 0, 3.0])
    np.testing.assert_allclose(vol, [6.0, 6.0])


def _area_change(a: Animator, x: np.ndarray) -> np.ndarray:
    def area(y):
        t = y[a.faces[a.volume_faces]]
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    return area(x) / area(a.rest) - 1


def test_block_keeps_its_volume_and_bulges_where_compressed(block):
    v, solve = block
    a0, x0 = solve(0.0)
    a, x = solve(5.0)
    assert len(a.volume_faces) == 2 * 30 * 30
    rel0 = a0.layer_volumes(x0) / a0._vol0 - 1
    rel = a.layer_volumes(x) / a._vol0 - 1
    # without the layer the skin slides over the tissue at constant thickness: the shortened skin loses
    # volume (10.8 % measured), with it every prism keeps its volume within 1.5 %
    assert np.abs(rel0).max() > 0.08
    assert np.abs(rel).max() < 0.015
    assert abs(a.layer_volumes(x).sum() / a._vol0.sum() - 1) < 1e-3
    assert np.abs(x0[:, 2]).max() < 1e-6
    # where the top face shortened the block thickens, where it is stretched it thins
    dz = x[a.faces[a.volume_faces], 2].mean(axis=1)
    shrink = -_area_change(a, x)
    assert np.corrcoef(shrink, dz)[0, 1] > 0.8
    assert x[:, 2].max() > 0.3 and x[:, 2].min() < -0.1


def test_volume_preservation_grows_with_stiffness(block):
    _, solve = block
    worst = []
    for kv in (0.2, 1.0, 5.0):
        a, x = solve(kv)
        worst.append(np.abs(a.layer_volumes(x) / a._vol0 - 1).max())
    assert worst[0] > worst[1] > worst[2]


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf")])
def test_bad_volume_stiffness(bad):
    with pytest.raises(InputError, match="volume_stiffness"):
        AnimParams(volume_stiffness=bad)


def test_layer_volumes_checks_its_input(block):
    _, solve = block
    a, _ = solve(0.0)
    with pytest.raises(InputError, match="shape"):
        a.layer_volumes(np.zeros((3, 3)))


@pytest.fixture(scope="module")
def proto_volume(prototype):
    sk = prototype.skull
    return Animator(prototype.skin.vertices, prototype.skin.faces, prototype.muscles, sk.vertices, sk.faces,
                    params=AnimParams())


def test_prototype_layer_covers_the_face(proto_volume, prototype):
    a = proto_volume
    # the faces over bone within 20 mm whose prism is not inverted: 80 % of the face region (measured;
    # 73 % without the normal offsets where the closest skull points of neighbouring vertices cross)
    fr = prototype.skin.face_region[prototype.skin.faces].all(axis=1)
    assert np.isin(np.flatnonzero(fr), a.volume_faces).mean() > 0.78
    assert (a._vol0 > 0).all()


@pytest.mark.parametrize("name", ["happiness", pytest.param("surprise", marks=pytest.mark.slow),
                                  pytest.param("anger", marks=pytest.mark.slow),
                                  pytest.param("sadness", marks=pytest.mark.slow),
                                  pytest.param("disgust", marks=pytest.mark.slow),
                                  pytest.param("fear", marks=pytest.mark.slow)])
def test_prototype_posed_keeps_its_tissue_volume(proto_volume, name):
    a = proto_volume
    act = resolve_controls(preset(name), a.controls)
    x = a.pose(act)
    # the layer's total volume changes by at most 0.99 % at the default stiffness (happiness, at 304e47d; 0.70 %
    # when this test was written), by up to 2.15 % (fear) with the term off: the margin is the outward pushes
    # of cheek_raiser_bulge and muscle_bulge (results_volume.md, "Why the happiness preset's volume grew")
    total = a.layer_volumes(x, act).sum() / a._vol0.sum() - 1
    assert abs(total) < 0.01


def test_prototype_layer_bottoms_move_with_the_jaw(proto_volume):
    """The prisms' skull side follows the mandible: over the opened jaw the rest skin's prisms change."""
    a = proto_volume
    moved = (a._jaw["swing_weight"][a.faces[a.volume_faces]] > 1e-4).any(axis=1)   # the opening's share
    assert 0 < moved.sum() < len(moved)
    np.testing.assert_allclose(a.layer_volumes(a.rest), a._vol0)
    v = a.layer_volumes(a.rest, {"jaw": 1.0})
    np.testing.assert_allclose(v[~moved], a._vol0[~moved])
    assert np.abs(v[moved] / a._vol0[moved] - 1).max() > 0.1
