"""Landmarks with the subject's right and left swapped are refused before any fitting."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.params import FlatParams
from anatoface.reconstruct import reconstruct
from anatoface.reconstruct.align import check_sides as _check_sides
from anatoface.sides import sided_partner


def _swap(name: str) -> str:
    """The landmark name of the other side (midline names unchanged), as the side check swaps them."""
    return sided_partner(name) or name


def test_swap_side():
    assert _swap("cheilion_R") == "cheilion_L"
    assert _swap("zygion_L") == "zygion_R"
    assert _swap("pronasale") == "pronasale"


def _swapped(prototype, shift=(3.0, -2.0, 5.0)):
    skin = prototype.skin
    v = skin.vertices + np.asarray(shift)
    lms = {_swap(n): v[i] for n, i in prototype.landmarks.items()}
    return v, lms


def test_reconstruct_refuses_swapped_sides(prototype):
    v, lms = _swapped(prototype)
    with pytest.raises(InputError, match="_R and _L swapped"):
        reconstruct((v, prototype.skin.faces), lms, params=FlatParams(max_iterations=2, levels="coarse"),
                    adapt_layers=False)


def test_five_swapped_points_are_refused_too(prototype):
    five = ["endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"]
    v = prototype.skin.vertices
    pts = np.array([v[prototype.landmarks[_swap(n)]] for n in five])
    with pytest.raises(InputError, match="swapped"):
        _check_sides(prototype, tuple(five), pts, rms=30.0)


def test_correct_sides_pass_and_a_poor_fit_only_warns(prototype, caplog):
    names = tuple(prototype.landmarks)
    v = prototype.skin.vertices
    pts = np.array([v[prototype.landmarks[n]] for n in names])
    _check_sides(prototype, names, pts, rms=2.0)  # a good fit: nothing to say
    rng = np.random.default_rng(0)
    noisy = pts + rng.normal(0, 6.0, pts.shape)  # poor, but not mirrored
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        _check_sides(prototype, names, noisy, rms=10.0)
    assert "poorly" in caplog.text
    with pytest.raises(InputError, match="do not match"):
        _check_sides(prototype, names, pts + rng.normal(0, 20.0, pts.shape), rms=30.0)
