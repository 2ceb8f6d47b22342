"""Midline landmarks by their definitions on a scan's profile (:mod:`anatoface.detect.profile`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.detect.profile import PROFILE_NAMES, midsagittal_section, profile_landmarks
from anatoface.errors import InputError

_GUESS = ("endocanthion_R", "endocanthion_L", "pronasale", "labiale_superius", "labiale_inferius")
_MIDLINE = ("glabella", "nasion", "pronasale", "subnasale", "labiale_superius", "labiale_inferius", "sublabiale",
            "pogonion", "gnathion")


def _rotation(a: float, b: float, c: float) -> np.ndarray:
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rz @ ry @ rx


@given(st.floats(-1.0, 1.0), st.floats(-20.0, 20.0), st.floats(0.05, 0.95))
@settings(max_examples=40, deadline=None)
def test_section_points_lie_on_the_plane_and_on_the_crossing_edges(offset, tilt, _):
    # a grid surface z = sin(x) + y/5 cut by the plane x = offset (tilted about y by `tilt` degrees)
    x, y = np.meshgrid(np.linspace(-3, 3, 13), np.linspace(-3, 3, 11))
    v = np.column_stack([x.ravel(), y.ravel(), np.sin(x.ravel()) + y.ravel() / 5])
    i = np.arange(13 * 11).reshape(11, 13)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    f = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    n = np.array([np.cos(np.radians(tilt)), 0.0, np.sin(np.radians(tilt))])
    o = np.array([offset + 0.01, 0.0, 0.0])
    sec = midsagittal_section(v, f, o, n)
    assert len(sec) >= 10
    np.testing.assert_allclose((sec - o) @ n, 0.0, atol=1e-9)
    # every point lies on a mesh edge: between its two end vertices
    span = np.linalg.norm(v[f[:, [0, 1, 2]]] - v[f[:, [1, 2, 0]]], axis=2).max()
    assert np.min(np.linalg.norm(sec[:, None] - v[None], axis=2), axis=1).max() <= span


def test_section_and_profile_invalid_input():
    v = np.array([[-1.0, 0, 0], [1, 0, 0], [0, 1, 1]])
    with pytest.raises(InputError, match="non-zero"):
        midsagittal_section(v, np.array([[0, 1, 2]]), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match="midline points"):
        profile_landmarks(v, np.array([[0, 1, 2]]), axes=np.eye(3), scale=1.0, midline=v[:2], guess={})


@pytest.mark.parametrize("turned", [False, True])
def test_the_prototypes_own_midline_landmarks_are_found_again_on_its_profile(prototype, turned):
    # the rules are those that placed the prototype's landmarks: on the prototype (turned and scaled as a
    # scan would be) they give back its vertices; the subnasale's chord rule gives ICT's iBUG 33 vertex
    from anatoface.prototype.ibug68 import ibug68_indices

    v, lm = prototype.skin.vertices, prototype.landmarks
    rot, s, t = (_rotation(0.3, -0.5, 0.2), 1.15, np.array([5.0, -20, 300])) if turned else (np.eye(3), 1.0, 0.0)
    w = s * v @ rot.T + t
    guess = {n: w[lm[n]] for n in _GUESS}
    # the profile is kept near the midline points (the face mesh's are a few mm apart; here the bridge's iBUG points)
    mid = w[[lm[n] for n in _MIDLINE] + list(ibug68_indices()[27:31])]
    got = profile_landmarks(w, prototype.skin.faces, axes=rot.T, scale=s, midline=mid, guess=guess)
    assert set(got.points) == set(PROFILE_NAMES)
    for n in PROFILE_NAMES:
        np.testing.assert_allclose(got.points[n], w[lm[n]], atol=1e-6, err_msg=n)
    assert lm["subnasale"] == int(ibug68_indices()[33])
    # the front surface between two heights: on the bridge, between the nasion and the nose tip
    y_n, y_p = ((got.points["nasion"] - got.origin) @ rot[:, 1], (got.points["pronasale"] - got.origin) @ rot[:, 1])
    mid = got.at_height(0.5 * (y_n + y_p))
    assert np.isfinite(mid).all()
    assert np.min(np.linalg.norm(w - mid, axis=1)) < 3.0 * s
    assert np.isnan(got.at_height(y_n + 400.0)).all()


def test_without_the_lower_lip_the_upper_profile_points_are_still_placed(prototype):
    # the lower lip is only where the chin's points are looked for: the nasion, glabella, subnasale and nose
    # tip come without it, and the chin's are left out
    from anatoface.prototype.ibug68 import ibug68_indices

    v, lm = prototype.skin.vertices, prototype.landmarks
    guess = {n: v[lm[n]] for n in _GUESS if n != "labiale_inferius"}
    mid = v[[lm[n] for n in _MIDLINE] + list(ibug68_indices()[27:31])]
    got = profile_landmarks(v, prototype.skin.faces, axes=np.eye(3), scale=1.0, midline=mid, guess=guess)
    assert set(got.points) == {"pronasale", "nasion", "glabella", "subnasale"}
    for n in got.points:
        np.testing.assert_allclose(got.points[n], v[lm[n]], atol=1e-6, err_msg=n)
