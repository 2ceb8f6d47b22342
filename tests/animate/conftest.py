"""Fixtures for the animation tests (helpers in ``animate_testdata``)."""

from __future__ import annotations

import pytest
from animate_testdata import make_test_muscles, synthetic_skull


@pytest.fixture(scope="session")
def synth_head(prototype):
    """(skin_v, skin_f, skull_v, skull_f, muscles) on the prototype skin, all symmetric."""
    sv, sf = prototype.skin.vertices, prototype.skin.faces
    kv, kf = synthetic_skull(sv, sf)
    return sv, sf, kv, kf, make_test_muscles(sv, sf, kv, kf, prototype.landmarks)


@pytest.fixture(scope="session")
def synth_animator(synth_head, prototype):
    from anatoface.animate import Animator

    sv, sf, kv, kf, ms = synth_head
    return Animator(sv, sf, ms, kv, kf, landmarks=prototype.landmarks)
