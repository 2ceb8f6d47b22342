"""The pull along the skin, the muscle bulge, and the lower-lid, cheek, lip-press and lip-suck controls."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.animate import (
    Animator,
    AnimParams,
    activations_from_aus,
    facs_table,
    resolve_controls,
    tangential_pull,
)
from anatoface.errors import InputError
from anatoface.mesh import flipped_faces
from anatoface.muscles.waters import MuscleField
from anatoface.prototype.margins import fissure_gaps


def test_tangential_pull_analytic():
    """A pull 3 mm along and 4 mm into a flat skin becomes a 5 mm pull along it; share 1 keeps it."""
    fld = MuscleField("m", "linear", np.array([0, 1]), np.array([1.0, 0.5]),
                      np.array([[3.0, 0.0, -4.0], [0.0, 0.0, -2.0]]))
    v = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    t = tangential_pull(fld, v, n, 0.0)
    np.testing.assert_allclose(t.pull[0], [5.0, 0.0, 0.0])
    np.testing.assert_allclose(t.pull[1], [0.0, 0.0, -2.0])      # straight down: nothing to turn
    np.testing.assert_array_equal(t.weight, fld.weight)
    assert tangential_pull(fld, v, n, 1.0) is fld
    half = tangential_pull(fld, v, n, 0.5).pull[0]
    np.testing.assert_allclose(np.linalg.norm(half), 5.0)
    np.testing.assert_allclose(half / 5.0, np.array([3.0, 0.0, -2.0]) / np.sqrt(13.0))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=3, max_size=3), st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       st.floats(0.0, 0.999))
def test_tangential_pull_keeps_distance_and_lowers_the_normal_part(d, nv, share):
    d, nv = np.array(d), np.array(nv)
    if np.linalg.norm(nv) < 1e-3 or np.linalg.norm(d) < 1e-3:
        return
    nv = nv / np.linalg.norm(nv)
    x = np.array([[1.0, 2.0, 3.0]])
    fld = MuscleField("m", "linear", np.array([0]), np.array([1.0]), x + d)
    p = tangential_pull(fld, x, nv[None], share).pull[0] - x[0]
    np.testing.assert_allclose(np.linalg.norm(p), np.linalg.norm(d), rtol=1e-9, atol=1e-9)
    assert abs(p @ nv) <= abs(d @ nv) + 1e-9


@pytest.mark.parametrize("kw", [
    {"muscle_normal_share": -0.1}, {"muscle_normal_share": 1.5}, {"muscle_normal_share": float("nan")},
    {"muscle_bulge": -0.1}, {"muscle_bulge": 2.0}, {"lip_press_force_mN": -1.0}, {"lip_press_upper_share": 1.2},
    {"lip_suck_force_mN": -5.0}, {"lip_suck_rings": 0}, {"lid_tightener_force_mN": -1.0},
    {"cheek_raiser_force_mN": float("nan")},
])
def test_invalid_params(kw):
    with pytest.raises(InputError, match=next(iter(kw))):
        AnimParams(**kw)


def test_lip_suck_in_the_facs_table():
    table = facs_table()["au"]
    for k in ("AU28", "AU28T", "AU28B"):
        assert k in table
    assert set(activations_from_aus({"AU28": 1.0})) == {"orbicularis_oris:suck_upper", "orbicularis_oris:suck_lower"}
    assert activations_from_aus({"AU28B": 0.5}) == {"orbicularis_oris:suck_lower": 0.5}
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        activations_from_aus({"AU28": 1.5})
    with pytest.raises(InputError, match="unknown action unit"):
        activations_from_aus({"AU28X": 0.5})


@pytest.fixture(scope="module")
def proto_anim(prototype):
    p = prototype
    return Animator(p.skin.vertices, p.skin.faces, p.muscles, p.skull.vertices, p.skull.faces)


def _pose(anim, aus, level):
    act = resolve_controls(activations_from_aus(aus), anim.controls)
    return anim.solve({k: level * a for k, a in act.items()}).vertices


def test_new_controls_exist(proto_anim):
    for c in ("orbicularis_oris:press", "orbicularis_oris:suck_upper", "orbicularis_oris:suck_lower",
              "orbicularis_oculi_R:palpebral_lower", "orbicularis_oculi_L:orbital_lower"):
        assert c in proto_anim.controls
    with pytest.raises(InputError):
        proto_anim.activation_vector({"orbicularis_oris:suck_lower": 1.5})


@pytest.mark.slow
def test_lip_suck_rolls_the_lip_in_without_crossing(proto_anim, prototype):
    anim = proto_anim
    lips = anim.fissures["lips"]
    lower = np.unique(lips.vertex[~lips.upper])
    upper = np.unique(lips.vertex[lips.upper])
    fwd = np.array([0.0, 0.0, 1.0])
    for au, moved, other in (("AU28B", lower, upper), ("AU28T", upper, lower)):
        x = _pose(anim, {au: 1.0}, 1.0)
        d = x - anim.rest
        assert (d[moved] @ fwd).mean() < -2.0, au              # the red margin goes back into the mouth
        assert (d[moved] @ fwd).mean() < (d[other] @ fwd).mean() - 1.0, au
        assert fissure_gaps(lips, x).min() >= 0, au
        assert not flipped_faces(anim.rest, x, anim.faces).any(), au


@pytest.mark.slow
def test_press_raises_the_lower_lip_and_lid_tightener_the_lower_lid(proto_anim):
    anim = proto_anim
    lips = anim.fissures["lips"]
    x = _pose(anim, {"AU24": 1.0}, 0.8)
    d = x - anim.rest
    lower, upper = np.unique(lips.vertex[~lips.upper]), np.unique(lips.vertex[lips.upper])
    assert d[lower, 1].mean() > 1.0 and d[lower, 1].mean() > d[upper, 1].mean()
    assert fissure_gaps(lips, x).min() >= 0
    x = _pose(anim, {"AU7": 1.0}, 0.7)
    d = x - anim.rest
    for k in ("eye_R", "eye_L"):
        fs = anim.fissures[k]
        low = np.unique(fs.vertex[~fs.upper])
        up = np.unique(fs.vertex[fs.upper])
        assert d[low, 1].mean() > 0.5, k                      # the lower lid rises ...
        assert abs(d[up, 1].mean()) < d[low, 1].mean(), k     # ... more than the upper lid moves
        assert fissure_gaps(fs, x).min() >= 0, k


def test_buccinator_in_the_muscles_and_the_facs_table(prototype):
    """The buccinator arises behind the lip corner (alveolar processes at the molars) and is AU14's muscle."""
    for side in ("R", "L"):
        m = prototype.muscles[f"buccinator_{side}"]
        ins = m.fibre.insertion.position(prototype.skin.vertices, prototype.skin.faces)
        cheilion = prototype.skin.vertices[prototype.landmarks[f"cheilion_{side}"]]
        assert np.linalg.norm(ins - cheilion) < 8.0                     # at the modiolus
        assert ins[2] - m.fibre.attachment[2] > 15.0                   # its origin lies well behind it
    au14 = activations_from_aus({"AU14": 1.0})
    assert au14["buccinator_R"] == au14["buccinator_L"] == 1.0
    assert "risorius_R" not in au14


def test_buccinator_pulls_the_lip_corner_back(proto_anim, prototype):
    d = proto_anim.displacement({"buccinator_R": 1.0, "buccinator_L": 1.0})
    for side, lateral in (("R", -1.0), ("L", 1.0)):
        c = d[prototype.landmarks[f"cheilion_{side}"]]
        assert c[2] < -2.5, side                                        # backward, toward the molars
        assert -c[2] > 3.0 * abs(c[1]), side                            # ... more than up or down
        assert c[0] * lateral > 0, side                                 # and outward, not across the midline


def test_buccinator_pulls_straight_back_against_the_teeth(proto_anim, prototype):
    """The buccinator lies deep, on the alveolar processes: it draws the corner back along the dental arch
    (more than twice as far back as outward), not along the skin's curve (which sent it 4.9 mm outward and
    4.1 mm back)."""
    d = proto_anim.displacement({"buccinator_R": 1.0, "buccinator_L": 1.0})
    for side in ("R", "L"):
        c = d[prototype.landmarks[f"cheilion_{side}"]]
        assert -c[2] > 2.0 * abs(c[0]), side


def test_cheek_raiser_lifts_the_cheek_not_the_nose(proto_anim, prototype):
    """AU6 raises the cheek below the outer eye and bulges it forward; the nose barely moves."""
    x0 = proto_anim.rest
    d = _pose(proto_anim, {"AU6": 1.0}, 0.6) - x0
    lm = prototype.landmarks
    cheek = int(np.argmin(np.linalg.norm(x0 - (x0[lm["exocanthion_R"]] + [0.0, -20.0, 5.0]), axis=1)))
    assert d[cheek, 1] > 2.0 and d[cheek, 2] > 1.0
    assert d[lm["pronasale"], 1] < 0.2 * d[cheek, 1]


def test_funnel_turns_both_lips_out(proto_anim):
    """AU22: both lips forward, the upper one up and the lower one down (each away from the fissure)."""
    lips = proto_anim.fissures["lips"]
    d = _pose(proto_anim, {"AU22": 1.0}, 1.0) - proto_anim.rest
    lower = d[np.unique(lips.vertex[~lips.upper])].mean(axis=0)
    upper = d[np.unique(lips.vertex[lips.upper])].mean(axis=0)
    assert lower[2] > 3.0 and upper[2] > 3.0
    assert lower[1] < -1.0 and upper[1] > 0.5


def test_lower_lip_suck_rolls_the_chin_skin_up(proto_anim, prototype):
    """AU28 (bottom lip): the lip rolls in about its incisal edge, so the skin below it rises."""
    d = _pose(proto_anim, {"AU28B": 1.0}, 1.0) - proto_anim.rest
    assert d[prototype.landmarks["sublabiale"], 1] > 2.0


def test_lip_suck_rolls_each_lip_about_its_own_middle(proto_anim):
    """AU28: each lip turns in about an axis at half its own height (the upper lip's is the taller), so its red
    margin goes back into the mouth, far more than toward the fissure (with one 10 mm pivot for both lips the
    lower margin rose 2.5 mm as it went back 5.3 mm, the upper one 2.0 mm with 6.3 mm)."""
    lips = proto_anim.fissures["lips"]
    for au, upper in (("AU28B", False), ("AU28T", True)):
        d = _pose(proto_anim, {au: 1.0}, 1.0) - proto_anim.rest
        m = d[np.unique(lips.vertex[lips.upper == upper])].mean(axis=0)
        assert -m[2] > 4.0 * abs(m[1]), au


def _suck_axis(anim, upper: bool) -> np.ndarray:
    """The lip suck's roll axis point (3,) recovered from its field: each pull is the roll's unit tangent
    ``t`` (normal to the axis and to the vertex's arm from it) plus the lift, so ``t · axis = t · x``."""
    lips = anim.fissures["lips"]
    up = lips.up[lips.upper][0]
    fld = anim.fields[anim.controls.index("orbicularis_oris:" + ("suck_upper" if upper else "suck_lower"))]
    x = anim.rest[fld.index]
    d = fld.pull - x
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lift, sgn = anim.params.lip_suck_lift, (1.0 if upper else -1.0)
    b = sgn * lift * (d @ up)               # d = (t - sgn lift up) / |t - sgn lift up|, |t| = 1
    k = -b + np.sqrt(b * b - lift * lift + 1.0)
    t = k[:, None] * d + sgn * lift * up
    return np.linalg.lstsq(t, np.einsum("ij,ij->i", t, x), rcond=None)[0]


def test_lip_suck_axis_follows_the_lips_prominence(proto_anim, prototype):
    """AU28: the lower lip rolls about an axis a lip's thickness behind labiale inferius, so on a head whose
    lower lip protrudes 3 mm further the axis lies about as much further forward (with an axis set from the
    mouth corners it moved 0.5 mm, and subject 1's everted lower lip went up instead of back: ADR 028's
    seventh pass)."""
    p = prototype
    lm = p.landmarks
    fwd = proto_anim._jaw["fwd"]
    x = p.skin.vertices.copy()
    r = np.linalg.norm(x - x[lm["labiale_inferius"]], axis=1)
    x += 3.0 * np.clip((14.0 - r) / 4.0, 0.0, 1.0)[:, None] * fwd        # the lower lip's 10 mm, faded over 4
    moved = Animator(x, p.skin.faces, p.muscles, p.skull.vertices, p.skull.faces)
    # 3.5 mm: the moved margin also tilts the fissure's up direction a little, and the axis with it (0.5 mm)
    shift = float((_suck_axis(moved, upper=False) - _suck_axis(proto_anim, upper=False)) @ fwd)
    assert 2.5 < shift < 4.0, shift


def test_lip_suck_labiale_offsets_are_the_prototypes(proto_anim, prototype):
    """``_LIP_SUCK_LABIALE_AHEAD_MM`` is a measurement of the prototype (how far its labiale superius /
    inferius lie in front of the mouth's centre along the jaw's forward direction): it must stay the
    prototype's, or the prototype's own lip-suck axis would move."""
    from anatoface.animate.params import _LIP_SUCK_LABIALE_AHEAD_MM

    lips, fwd, x0 = proto_anim.fissures["lips"], proto_anim._jaw["fwd"], prototype.skin.vertices
    ahead = [float((x0[prototype.landmarks[n]] - lips.centre) @ fwd) for n in ("labiale_superius", "labiale_inferius")]
    assert np.allclose(ahead, _LIP_SUCK_LABIALE_AHEAD_MM, atol=1e-3), ahead


def test_frontalis_draws_the_galea_down_as_it_raises_the_brows(proto_anim, prototype):
    """The frontalis arises from the galea aponeurotica, which slides on the skull: its upper end is drawn down
    while the brows go up, so the skin under the hairline rises far less than the brows (with the pull toward
    the attachment everywhere it rose 4.5 mm with the brows' 7.5 mm; 1.7 with 6.7 now)."""
    x0, f = prototype.skin.vertices, prototype.skin.faces
    d = proto_anim.displacement({"frontalis_R": 1.0, "frontalis_L": 1.0})
    for side in ("R", "L"):
        m = prototype.muscles[f"frontalis_{side}"]
        top = np.array([fb.attachment_skin.position(x0, f) for fb in m.fibres]).mean(axis=0)
        brow = np.array([fb.insertion.position(x0, f) for fb in m.fibres]).mean(axis=0)
        i_top = int(np.argmin(np.linalg.norm(x0 - (top + 0.2 * (brow - top)), axis=1)))
        i_brow = int(np.argmin(np.linalg.norm(x0 - brow, axis=1)))
        assert d[i_brow, 1] > 3.0, side
        assert d[i_top, 1] < 0.4 * d[i_brow, 1], side
