"""Expression capture (muscle activations from an expressive skin) on a small sheet with two muscle pairs."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "animate"))
from animate_testdata import grid_sheet, sheet_muscles  # noqa: E402

from anatoface.apps.capture import (  # noqa: E402
    CaptureParams,
    align_rigid,
    capture_expression,
    independent_controls,
    response_basis,
)
from anatoface.errors import InputError  # noqa: E402
from anatoface.sides import sided_partner  # noqa: E402


@pytest.fixture(scope="module")
def sheet_animator():
    """A 25 × 25 sheet (2 mm spacing) over a flat skull with a lateral and a vertical muscle pair."""
    from anatoface.animate import Animator

    v, f = grid_sheet(25, 2.0)
    ms = sheet_muscles(v, f, ("zygomaticus_major", "depressor_anguli_oris"))
    return Animator(v, f, ms, v + [0, 0, -6.0], f)


@pytest.fixture(scope="module")
def sheet_basis(sheet_animator):
    return response_basis(sheet_animator, independent_controls(sheet_animator.controls))


def test_known_activations_are_recovered_through_a_rigid_motion(sheet_animator, sheet_basis):
    a_true = {"zygomaticus_major_R": 0.6, "depressor_anguli_oris_L": 0.3}
    target = sheet_animator.pose(a_true)
    R = Rotation.from_euler("xyz", [4, -7, 10], degrees=True).as_matrix()
    cap = capture_expression(sheet_animator, target @ R.T + [5.0, -3.0, 12.0], basis=sheet_basis)
    for k, v in cap.activations.items():
        assert v == pytest.approx(a_true.get(k, 0.0), abs=0.03), (k, cap.activations)
    assert cap.residual_rms_mm < 0.02 * cap.expression_rms_mm
    assert cap.explained > 0.99
    assert list(cap.active()) == ["zygomaticus_major_R", "depressor_anguli_oris_L"]
    # the pose and the aligned target agree, in the neutral model's frame
    assert np.abs(cap.vertices - cap.target).max() < 0.1
    assert cap.history_mm[-1] <= cap.history_mm[0]


def test_no_expression_gives_no_activations(sheet_animator, sheet_basis):
    cap = capture_expression(sheet_animator, sheet_animator.rest.copy(), basis=sheet_basis)
    assert max(cap.activations.values()) < 1e-6
    assert cap.expression_rms_mm == pytest.approx(0.0, abs=1e-9)
    assert cap.explained == 0.0
    assert cap.active() == {}


def test_symmetric_ties_the_partners(sheet_animator, sheet_basis):
    target = sheet_animator.pose({"zygomaticus_major_R": 0.7, "zygomaticus_major_L": 0.3})
    cap = capture_expression(sheet_animator, target, basis=sheet_basis, params=CaptureParams(symmetric=True))
    a = cap.activations
    assert a["zygomaticus_major_R"] == pytest.approx(a["zygomaticus_major_L"], abs=1e-9)
    assert 0.3 < a["zygomaticus_major_R"] < 0.7
    free = capture_expression(sheet_animator, target, basis=sheet_basis)
    assert free.residual_rms_mm < cap.residual_rms_mm  # the asymmetric pose needs two levels


def test_activations_stay_within_their_range(sheet_animator, sheet_basis):
    # an exaggerated expression (twice the full contraction's displacement) saturates at 1
    full = sheet_animator.pose({"zygomaticus_major_R": 1.0})
    target = sheet_animator.rest + 2.0 * (full - sheet_animator.rest)
    cap = capture_expression(sheet_animator, target, basis=sheet_basis, params=CaptureParams(align=False))
    assert all(0.0 <= v <= 1.0 for v in cap.activations.values())
    assert cap.activations["zygomaticus_major_R"] == pytest.approx(1.0, abs=1e-6)
    assert 0.0 < cap.explained < 1.0


@pytest.mark.parametrize("volume_stiffness, tol", [(None, 0.1), (0.0, 0.05)])
def test_layout_noise_along_the_skin_is_weighted_down(sheet_animator, sheet_basis, volume_stiffness, tol):
    """Noise along the surface (where reconstructions differ) hardly moves the activations at a low weight.

    With the soft-tissue volume layer (the default) a stretch of the skin thins the tissue, so the
    muscles' responses and a lateral stretch look more alike: the largest activation error at weight 0.1
    is 0.076 (0.022 without the layer, ``volume_stiffness`` 0; measured).
    """
    if volume_stiffness is not None:
        from anatoface.animate import Animator, AnimParams

        sheet_animator = Animator(sheet_animator.rest, sheet_animator.faces, sheet_animator.muscles,
                                  sheet_animator.skull_vertices, sheet_animator.skull_faces,
                                  params=AnimParams(volume_stiffness=volume_stiffness))
        sheet_basis = response_basis(sheet_animator, independent_controls(sheet_animator.controls))
    a_true = {"zygomaticus_major_R": 0.5, "depressor_anguli_oris_L": 0.4}
    rest = sheet_animator.rest
    target = sheet_animator.pose(a_true)
    # a smooth in-plane sliding (the sheet's normal is z), up to 2 mm, like two fits' layouts: a lateral
    # stretch, which the lateral muscles could mimic
    noise = np.stack([0.08 * rest[:, 0], 0.03 * rest[:, 1], np.zeros(len(rest))], axis=1)
    errs = {}
    for w in (1.0, 0.1):
        cap = capture_expression(sheet_animator, target + noise, basis=sheet_basis,
                                 params=CaptureParams(tangential_weight=w, align=False))
        errs[w] = max(abs(cap.activations[k] - a_true.get(k, 0.0)) for k in cap.activations)
    assert errs[0.1] < 0.5 * errs[1.0]
    assert errs[0.1] < tol


def test_region_limits_the_fit(sheet_animator, sheet_basis):
    target = sheet_animator.pose({"depressor_anguli_oris_R": 0.5})
    region = sheet_animator.rest[:, 1] > 0  # the depressor moves mostly the lower half
    cap = capture_expression(sheet_animator, target, basis=sheet_basis, region=region, params=CaptureParams(align=False))
    assert cap.region.sum() == region.sum()
    assert cap.residual_rms_mm <= cap.expression_rms_mm


@pytest.mark.parametrize("change, msg", [
    (lambda t: t[:-1], "vertices"),
    (lambda t: np.where(np.arange(len(t))[:, None] == 3, np.nan, t), "NaN"),
])
def test_bad_targets(sheet_animator, sheet_basis, change, msg):
    with pytest.raises(InputError, match=msg):
        capture_expression(sheet_animator, change(sheet_animator.rest.copy()), basis=sheet_basis)


def test_bad_region_basis_and_controls(sheet_animator, sheet_basis):
    rest = sheet_animator.rest
    with pytest.raises(InputError, match="region"):
        capture_expression(sheet_animator, rest, basis=sheet_basis, region=np.zeros(len(rest), bool))
    with pytest.raises(InputError, match="basis"):
        capture_expression(sheet_animator, rest, basis=sheet_basis[:, :, :1])
    with pytest.raises(InputError, match="unknown controls"):
        capture_expression(sheet_animator, rest, controls=["orbicularis_oris"])


@pytest.mark.parametrize("kw", [dict(level=0.0), dict(ridge=-1.0), dict(iterations=-1), dict(iterations=2.5),
                                dict(trim=0.0), dict(tol_mm=float("nan")), dict(level=True),
                                dict(tangential_weight=1.5)])
def test_bad_params(kw):
    with pytest.raises(InputError, match="capture parameter"):
        CaptureParams(**kw)


def test_controls_and_partners():
    assert independent_controls(["orbicularis_oris", "orbicularis_oris:inner", "jaw"]) == ["orbicularis_oris:inner",
                                                                                          "jaw"]
    assert sided_partner("platysma_L:lateral") == "platysma_R:lateral"
    assert sided_partner("jaw") is None


@settings(max_examples=40, deadline=None)
@given(angles=st.lists(st.floats(-40, 40), min_size=3, max_size=3),
       shift=st.lists(st.floats(-50, 50), min_size=3, max_size=3),
       seed=st.integers(0, 2 ** 16), moved_share=st.floats(0.0, 0.4))
def test_align_rigid_ignores_a_moved_minority(angles, shift, seed, moved_share):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(300, 3)) * [60, 80, 40]
    R = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
    src = pts @ R.T + shift
    moved = rng.random(len(pts)) < moved_share
    src[moved] += rng.normal(size=(moved.sum(), 3)) * 8.0 + 10.0  # a part that moved (an open jaw)
    out = align_rigid(src, pts, trim=0.5)
    assert np.abs(out[~moved] - pts[~moved]).max() < 1e-6
