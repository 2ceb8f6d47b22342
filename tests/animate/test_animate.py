"""The expression solver on a flat sheet, the FACS table, presets and input checks."""

from __future__ import annotations

import numpy as np
import pytest
from animate_testdata import grid_sheet

from anatoface.animate import (
    PRESETS,
    Animator,
    AnimParams,
    activations_from_aus,
    au_names,
    facs_table,
    preset,
    preset_aus,
    resolve_controls,
)
from anatoface.errors import InputError
from anatoface.mesh import MeshClosestPoint, flipped_faces
from anatoface.muscles.types import Fibre, LinearMuscle, MuscleSet, SkinAnchor


def _anchor(v, f, p):
    _, _, face, bary = MeshClosestPoint(v, f).query(np.asarray(p, dtype=float)[None])
    return SkinAnchor(int(face[0]), bary[0])


@pytest.fixture(scope="module")
def sheet_animator():
    v, f = grid_sheet(31, 2.0)
    skull = v + [0.0, 0.0, -6.0]
    att = np.array([-24.0, 0.0, -6.0])
    fib = Fibre(att, _anchor(v, f, [0.0, 0.0, 0.0]), _anchor(v, f, [-24.0, 0, 0]), np.array([0, 0, 6.0]))
    ms = MuscleSet((LinearMuscle("puller_R", "R", fib, 40.0, 1.0, 34.0),))
    return Animator(v, f, ms, skull, f, landmarks={})


def test_rest_for_zero_activation(sheet_animator):
    a = sheet_animator
    assert a.controls == ["puller_R"]
    assert np.array_equal(a.pose({}), a.rest)
    assert np.array_equal(a.pose(np.zeros(1)), a.rest)


def test_muscle_pulls_toward_attachment(sheet_animator):
    a = sheet_animator
    d = a.displacement({"puller_R": 0.5})
    moved = np.linalg.norm(d, axis=1)
    i = int(np.argmax(moved))
    assert moved[i] > 0.2
    assert d[i, 0] < 0                       # toward the attachment at x = -24
    assert abs(a.rest[i, 1]) < 10             # near the fibre line y = 0
    # the motion decays away from the field (through the springs only)
    far = np.linalg.norm(a.rest - [30.0, 0, 0], axis=1) < 4
    assert moved[far].max() < 0.6 * moved[i]
    assert not flipped_faces(a.rest, a.rest + d, a.faces).any()


def test_response_grows_with_activation(sheet_animator):
    a = sheet_animator
    d1 = a.displacement({"puller_R": 0.2})
    d2 = a.displacement({"puller_R": 0.4})
    n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
    assert 1.6 < n2 / n1 < 2.4                   # close to linear for small activations
    cos = (d1.ravel() @ d2.ravel()) / n1 / n2
    assert cos > 0.98


def test_sequence_ramps_from_neutral(sheet_animator):
    a = sheet_animator
    seq = a.sequence({"puller_R": 0.5}, 6)
    assert seq.shape == (6, a.n_vertices, 3)
    assert np.allclose(seq[0], a.rest)
    assert np.allclose(seq[-1], a.pose({"puller_R": 0.5}), atol=0.05)
    amp = np.linalg.norm(seq - a.rest, axis=(1, 2))
    assert np.all(np.diff(amp) >= -1e-6)


@pytest.mark.parametrize("keyframes", [3, 0])
def test_sequence_weights_are_the_projection_of_the_frames(sheet_animator, keyframes):
    """The morph-target weights equal each frame's projection onto the final displacement."""
    s = sheet_animator
    a = Animator(s.rest, s.faces, s.muscles, s.skull_vertices, s.skull_faces, landmarks={},
                 params=AnimParams(sequence_keyframes=keyframes))
    seq = a.sequence({"puller_R": 0.5}, 9)
    final, w = a.sequence_weights({"puller_R": 0.5}, 9)
    d = seq[-1] - a.rest
    want = np.einsum("tvk,vk->t", seq - a.rest, d) / (d * d).sum()
    assert np.allclose(final, seq[-1]) and np.allclose(w, want, atol=1e-9)
    assert w[0] == pytest.approx(0.0) and w[-1] == pytest.approx(1.0)
    _, none = a.sequence_weights({}, 4)
    assert np.array_equal(none, np.zeros(4))


def test_skin_stays_outside_skull(sheet_animator):
    a = sheet_animator
    x = a.pose({"puller_R": 1.0})
    # the skull plane is z = -6; the solver keeps at least the clearance above it
    assert (x[:, 2] > -6.0 + min(1.0, 6.0) - 1e-6).all()


def test_facs_table_is_consistent():
    t = facs_table()
    for au, row in t["au"].items():
        assert au.startswith("AU") and row["name"] and row["muscles"]
        for v in row["muscles"].values():
            assert 0 < v <= 1
    assert set(t["presets"]) == set(PRESETS)
    for name in PRESETS:
        assert set(preset_aus(name)) <= set(au_names())


def test_activations_from_aus():
    a = activations_from_aus({"AU12": 0.8, "au6": 0.5})
    assert a["zygomaticus_major_R"] == pytest.approx(0.8) and a["zygomaticus_major_L"] == pytest.approx(0.8)
    assert a["orbicularis_oculi_R:outer"] == pytest.approx(0.5)
    # contributions add and clip at 1
    b = activations_from_aus({"AU26": 1.0, "AU27": 1.0})
    assert b == {"jaw": 1.0}
    assert activations_from_aus({"12": 1.0}) == activations_from_aus({"AU12": 1.0})
    assert preset("neutral") == {}
    h = preset("happiness")
    assert h["zygomaticus_major_R"] == pytest.approx(1.0)


def test_resolve_controls():
    have = ["mentalis", "frontalis_R", "frontalis_L", "orbicularis_oculi_R:inner", "jaw"]
    r = resolve_controls({"mentalis_R": 0.4, "mentalis_L": 0.6, "frontalis_R:medial": 0.7,
                          "orbicularis_oculi_R:inner": 0.2, "platysma_R": 1.0, "jaw": 0.3}, have)
    assert r == {"mentalis": 0.6, "frontalis_R": 0.7, "orbicularis_oculi_R:inner": 0.2, "jaw": 0.3}


def test_invalid_input(sheet_animator):
    a = sheet_animator
    with pytest.raises(InputError, match="unknown muscle"):
        a.pose({"nope": 0.5})
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        a.pose({"puller_R": 1.5})
    with pytest.raises(InputError):
        a.pose(np.zeros(3))
    with pytest.raises(InputError):
        a.sequence({"puller_R": 0.5}, 1)
    with pytest.raises(InputError, match="unknown action unit"):
        activations_from_aus({"AU99": 0.5})
    with pytest.raises(InputError):
        activations_from_aus({"AU12": -0.1})
    with pytest.raises(InputError, match="unknown expression"):
        preset("smug")
    with pytest.raises(InputError):
        AnimParams(tissue_shear=0.0)
    with pytest.raises(InputError):
        AnimParams(depth_min_mm=30.0, depth_max_mm=20.0)
    v, f = grid_sheet(5, 2.0)
    with pytest.raises(InputError):
        Animator(v[:, :2], f, MuscleSet(()), v, f)
    with pytest.raises(InputError):
        Animator(v, f, {"muscles": []}, v, f)  # type: ignore[arg-type]
