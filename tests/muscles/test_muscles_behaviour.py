"""Per-muscle behaviour fields of the definitions: ``normal_share`` and ``mobile_origin`` (ADR 022, 023)."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.muscles import MuscleSet
from anatoface.muscles.build import build_muscles, load_definitions
from anatoface.muscles.types import Fibre, LinearMuscle, SheetMuscle, SkinAnchor, behaviour_fields
from anatoface.prototype import load_prototype_muscles


def _fibre() -> Fibre:
    a = SkinAnchor(0, np.array([1.0, 0.0, 0.0]))
    return Fibre(np.zeros(3), a, a, np.array([0.0, 0.0, 5.0]))


def test_prototype_definitions_carry_the_behaviour(prototype):
    """The buccinator (deep, on the alveolar processes) keeps its straight pull; the frontalis arises from the
    mobile galea; the mimetic muscles leave both to the animation's defaults."""
    ms = load_prototype_muscles()
    for side in ("R", "L"):
        assert ms[f"buccinator_{side}"].normal_share == 1.0
        assert ms[f"frontalis_{side}"].mobile_origin == 0.4
        assert ms[f"zygomaticus_major_{side}"].normal_share is None
        assert ms[f"platysma_{side}"].mobile_origin == 0.0


def test_behaviour_round_trips_and_old_stored_muscles_take_the_definitions(prototype):
    ms = load_prototype_muscles()
    d = ms.to_dict()
    back = MuscleSet.from_dict(d)
    for a, b in zip(ms, back, strict=True):
        assert getattr(a, "normal_share", None) == getattr(b, "normal_share", None)
        assert getattr(a, "mobile_origin", None) == getattr(b, "mobile_origin", None)
    for m in d["muscles"]:           # as stored before the fields existed
        m.pop("normal_share", None)
        m.pop("mobile_origin", None)
    old = MuscleSet.from_dict(d)
    assert old["buccinator_L"].normal_share == 1.0 and old["frontalis_R"].mobile_origin == 0.4
    assert old["risorius_R"].normal_share is None


def test_transformed_keeps_the_behaviour(prototype):
    ms = load_prototype_muscles().transformed(np.diag([1.1, 1.1, 1.1, 1.0]))
    assert ms["buccinator_R"].normal_share == 1.0 and ms["frontalis_L"].mobile_origin == 0.4


def test_invalid_behaviour():
    fib = _fibre()
    with pytest.raises(InputError, match="normal_share"):
        LinearMuscle("m_R", "R", fib, 30.0, 1.0, 10.0, normal_share=1.5)
    with pytest.raises(InputError, match="mobile_origin"):
        SheetMuscle("s_R", "R", (fib,) * 5, 8.0, 1.0, 10.0, mobile_origin=1.0)
    with pytest.raises(InputError, match="mobile_origin"):
        behaviour_fields("linear", {"name": "x", "mobile_origin": 0.3})
    with pytest.raises(InputError, match="normal_share"):
        behaviour_fields("sheet", {"name": "x", "normal_share": "deep"})
    assert behaviour_fields("sheet", {"name": "x", "mobile_origin": 0.25}) == {"mobile_origin": 0.25}


def test_invalid_behaviour_in_definitions(prototype):
    skin, skull = prototype.skin, prototype.skull
    args = (skin.vertices, skin.faces, prototype.landmarks, skull.vertices, skull.faces)
    with pytest.raises(InputError, match="normal_share"):
        build_muscles(*args, definitions=load_definitions(
            '[[linear]]\nname="x"\nattachment={front=[-40.0,-30.0]}\ninsertion={front=[-25.0,-30.0]}\n'
            'zone_angle_deg=30.0\nfalloff=[0.1,1.0]\nnormal_share=2.0\n'))
