"""Tests of anatoface.apps.anthropometry: Farkas' distances and indices."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.apps.anthropometry import (
    DISTANCES,
    INDICES,
    depends_on,
    labels,
    measure,
    model_landmarks,
)
from anatoface.errors import InputError
from anatoface.prototype import LANDMARK_NAMES


def test_every_measurement_uses_prototype_landmarks_and_has_a_label():
    keys = [d.key for d in DISTANCES] + [i.key for i in INDICES]
    assert len(set(keys)) == len(keys) and list(labels()) == keys
    assert all(d.a in LANDMARK_NAMES and d.b in LANDMARK_NAMES and d.a != d.b for d in DISTANCES)
    dist = {d.key for d in DISTANCES}
    assert all(i.numerator in dist and i.denominator in dist for i in INDICES)
    assert all(set(depends_on(k)) <= set(LANDMARK_NAMES) for k in keys)
    with pytest.raises(KeyError):
        depends_on("no_such_measurement")


def test_paired_measurements_are_mirror_images():
    """Each right-side distance has a left one over the mirrored landmarks."""
    from anatoface.prototype.landmarks import MIRROR

    by_key = {d.key: d for d in DISTANCES}
    for key, d in by_key.items():
        if key.endswith("_R"):
            left = by_key[key[:-2] + "_L"]
            assert {MIRROR[d.a], MIRROR[d.b]} == {left.a, left.b}


def test_prototype_measurements_are_adult_sized(prototype):
    """The prototype (an adult ICT head) lies within broad adult ranges (Farkas 1994)."""
    m = measure(model_landmarks(prototype.skin.vertices, prototype.landmarks))
    assert set(m) == set(labels())
    ranges = {"en_en": (25, 45), "ex_ex": (75, 110), "al_al": (28, 48), "ch_ch": (40, 65), "zy_zy": (115, 160),
              "n_gn": (95, 140), "n_sn": (40, 65), "sn_prn": (12, 28), "facial_index": (70, 100),
              "nasal_index": (50, 100)}
    for k, (lo, hi) in ranges.items():
        assert lo < m[k] < hi, (k, m[k])
    assert m["en_ex_R"] == pytest.approx(m["en_ex_L"], rel=0.1)  # a nearly symmetric head


def test_missing_landmarks_leave_their_measurements_out():
    m = measure({"cheilion_R": [-25.0, 0, 0], "cheilion_L": [25.0, 0, 0], "unknown": [0.0, 0, 0]})
    assert m == {"ch_ch": 50.0}
    with pytest.raises(InputError, match="cheilion_L"):
        measure({"cheilion_R": [0.0, 0, 0], "cheilion_L": [np.nan, 0, 0]})
    with pytest.raises(InputError, match="three finite"):
        measure({"cheilion_R": [0.0, 0]})


def test_model_landmarks_refuses_a_skin_too_small():
    with pytest.raises(InputError, match="too few"):
        model_landmarks(np.zeros((10, 3)), {"nasion": 5, "pronasale": 12})


@settings(max_examples=40, deadline=None)
@given(st.floats(0.2, 5.0), st.lists(st.floats(-1, 1), min_size=4, max_size=4),
       st.lists(st.floats(-100, 100), min_size=3, max_size=3))
def test_distances_scale_and_indices_do_not(scale, quat, shift):
    """A similarity scales every distance by its scale and leaves every index unchanged."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(quat) + [0, 0, 0, 1e-3]
    rot = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    rng = np.random.default_rng(0)
    lm = {n: rng.normal(scale=50.0, size=3) for n in LANDMARK_NAMES}
    moved = {n: scale * rot @ p + shift for n, p in lm.items()}
    a, b = measure(lm), measure(moved)
    for d in DISTANCES:
        assert b[d.key] == pytest.approx(scale * a[d.key], rel=1e-9)
    for i in INDICES:
        assert b[i.key] == pytest.approx(a[i.key], rel=1e-9)
