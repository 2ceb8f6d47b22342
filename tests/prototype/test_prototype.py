"""anatoface.prototype.Prototype: a copy with more landmarks."""

import pytest

from anatoface.errors import InputError


def test_with_landmarks_adds_names_and_shares_what_was_computed(prototype):
    tpl = prototype.with_template(prototype.skin.vertices + [1.0, 0.0, 0.0])
    out = tpl.with_landmarks({"extra_point": 7})
    assert out.landmarks == {**tpl.landmarks, "extra_point": 7}
    assert prototype.landmarks == tpl.landmarks  # the originals are left alone
    assert out.skin is tpl.skin and out.coarse is tpl.coarse and out.nostril_lining is tpl.nostril_lining
    assert tpl.with_landmarks({}) is tpl


def test_with_landmarks_invalid_input(prototype):
    with pytest.raises(InputError, match="pronasale already"):
        prototype.with_landmarks({"pronasale": 3})
    with pytest.raises(InputError, match="skin vertices; far do not"):
        prototype.with_landmarks({"far": len(prototype.skin.vertices)})
