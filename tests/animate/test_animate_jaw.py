"""Jaw kinematics: opening with the condyles' slide, protrusion, lateral excursion, the envelope."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.animate import JAW_FORWARD, JAW_LEFT, JAW_RIGHT, AnimParams, activations_from_aus
from anatoface.errors import InputError


def _targets(anim, act):
    a, clamped = anim.jaw_envelope(act)
    return anim._anchor_targets(a), clamped


def test_jaw_controls_and_aus(synth_animator):
    c = synth_animator.controls
    for k in ("jaw", JAW_FORWARD, JAW_LEFT, JAW_RIGHT):
        assert k in c
    assert activations_from_aus({"AU29": 1.0}) == {"jaw_forward": 1.0}
    assert activations_from_aus({"AU30L": 0.5}) == {"jaw_left": 0.5}
    assert activations_from_aus({"AU30R": 1.0}) == {"jaw_right": 1.0}
    # jaw_open is the opening control under its other name
    a = synth_animator.activation_vector({"jaw_open": 0.3})
    assert a[synth_animator.controls.index("jaw")] == 0.3


def test_opening_rotates_then_slides(synth_animator):
    anim = synth_animator
    jw = anim._jaw
    w = jw["swing_weight"]   # the opening's share (AnimParams.jaw_neck_mm)
    rigid = np.flatnonzero(w > 0.99)
    assert len(rigid) > 50
    wr = w[rigid]
    p = anim.params
    for o in (0.2, 1.0):
        t, clamped = _targets(anim, {"jaw": o})
        assert clamped is None
        rel = anim.anchors[rigid] - jw["hinge"]
        moved = rel + t[rigid]
        # the opening rotation keeps distances to the hinge axis; the slide changes them
        r0 = np.linalg.norm(rel - np.outer(rel @ jw["axis"], jw["axis"]), axis=1)
        em = np.deg2rad(p.jaw_eminence_deg)
        slope = np.cos(em) * jw["fwd"] - np.sin(em) * jw["up"]
        slide = p.jaw_open_slide_mm * max(0.0, (o - p.jaw_rotation_only) / (1 - p.jaw_rotation_only))
        back = moved - (wr * slide)[:, None] * slope   # undo the slide: a pure rotation about the hinge axis is left
        r1 = np.linalg.norm(back - np.outer(back @ jw["axis"], jw["axis"]), axis=1)
        np.testing.assert_allclose(r1, r0, atol=1e-9)
        # the rotation angle is jaw_max_deg x opening
        c = np.einsum("ij,ij->i", rel - np.outer(rel @ jw["axis"], jw["axis"]),
                      back - np.outer(back @ jw["axis"], jw["axis"])) / r0 ** 2
        np.testing.assert_allclose(np.degrees(np.arccos(np.clip(c, -1, 1))), p.jaw_max_deg * o * wr, atol=1e-6)
        if o <= p.jaw_rotation_only:
            assert slide == 0.0


def test_protrusion_and_lateral_move_the_chin(synth_animator):
    anim = synth_animator
    jw = anim._jaw
    i = int(np.argmax(jw["weight"] * (anim.rest @ jw["fwd"])))   # a front vertex of the mandible
    t, _ = _targets(anim, {JAW_FORWARD: 1.0})
    em = np.deg2rad(anim.params.jaw_eminence_deg)
    assert t[i] @ jw["fwd"] == pytest.approx(jw["weight"][i] * anim.params.jaw_protrusion_mm * np.cos(em), rel=1e-9)
    tl, cl = _targets(anim, {JAW_LEFT: 1.0})
    tr, cr = _targets(anim, {JAW_RIGHT: 1.0})
    assert cl is None and cr is None
    # left moves the chin toward the subject's left (+lr), right the other way, mirror images of each other
    assert tl[i] @ jw["axis"] > 5.0
    assert tr[i] @ jw["axis"] < -5.0
    assert tl[i] @ jw["axis"] == pytest.approx(-(tr[i] @ jw["axis"]), rel=1e-3)


def test_envelope_clamps_protrusion_with_full_opening(synth_animator):
    anim = synth_animator
    p = anim.params
    a, clamped = anim.jaw_envelope({"jaw": 1.0, JAW_FORWARD: 1.0})
    assert clamped is not None
    assert clamped["jaw"] == 1.0
    # the slide of the full opening leaves (travel - slide) mm for protrusion
    want = (p.jaw_condyle_travel_mm - p.jaw_open_slide_mm) / p.jaw_protrusion_mm
    assert clamped[JAW_FORWARD] == pytest.approx(want, rel=1e-6)
    # a pose inside the envelope is untouched, and the clamped one lies inside it
    a2, again = anim.jaw_envelope(a)
    assert again is None and np.array_equal(a2, a)
    _, inside = anim.jaw_envelope({"jaw": 1.0, JAW_FORWARD: 0.5 * want})
    assert inside is None
    # protrusion with lateral excursion is clamped too; the result is reported by solve
    r = anim.solve({JAW_FORWARD: 1.0, JAW_LEFT: 1.0})
    assert r.jaw_clamped is not None and r.jaw_clamped[JAW_LEFT] < 1.0
    assert r.jaw_clamped[JAW_FORWARD] == pytest.approx(r.jaw_clamped[JAW_LEFT])


def test_jaw_poses_move_the_chin_skin(synth_animator, prototype):
    anim = synth_animator
    gn = prototype.landmarks["gnathion"]
    d = anim.displacement({JAW_FORWARD: 1.0})
    assert d[gn] @ anim._jaw["fwd"] > 2.0
    dl = anim.displacement({JAW_LEFT: 1.0})
    assert dl[gn] @ anim._jaw["axis"] > 2.0


def test_invalid_jaw_input(synth_animator):
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        synth_animator.activation_vector({JAW_FORWARD: 1.5})
    with pytest.raises(InputError, match="unknown muscle or control"):
        synth_animator.activation_vector({"jaw_up": 0.5})
    with pytest.raises(InputError, match="jaw_condyle_travel_mm"):
        AnimParams(jaw_open_slide_mm=12.0, jaw_condyle_travel_mm=10.0)
    with pytest.raises(InputError, match="jaw_rotation_only"):
        AnimParams(jaw_rotation_only=1.0)


def test_both_sides_lateral_is_a_protrusion(synth_animator):
    """Both lateral pterygoids together protrude the jaw: the chin goes forward, not sideways."""
    anim = synth_animator
    jw = anim._jaw
    i = int(np.argmax(jw["weight"] * (anim.rest @ jw["fwd"])))
    t, _ = _targets(anim, {JAW_LEFT: 0.5, JAW_RIGHT: 0.5})
    assert t[i] @ jw["fwd"] > 0.5
    assert abs(t[i] @ jw["axis"]) < 0.2 * (t[i] @ jw["fwd"])
