"""Given landmarks complemented by the scan's own detection (anatoface.reconstruct.complement, ADR 027)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.params import FlatParams
from anatoface.prototype.ibug68 import ibug68_indices
from anatoface.reconstruct import LandmarkSet, reconstruct
from anatoface.reconstruct.complement import DROP_MM, WARP_BELOW, complement_landmarks
from anatoface.reconstruct.detect import (
    SHADED_FULL_LEVEL,
    SHADED_FULL_LEVEL_WEIGHT,
    SHADED_LEFT_OUT,
    detected_landmark_set,
)
from anatoface.reconstruct.scan import parse_landmarks

FAST = FlatParams(levels="coarse", max_iterations=2)
GIVEN = ("endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L")


def _record(prototype, source="texture", shift=(0.0, 0.0, 0.0)) -> dict:
    """A detect-stage record of every prototype landmark and iBUG-68 point on the prototype, moved by ``shift``."""
    pos = prototype.landmark_positions() + shift
    ib = prototype.skin.vertices[ibug68_indices()] + shift
    return {"status": "detected", "reason": None, "source": source, "views": 5, "seconds": 0.1,
            "landmarks": {n: {"xyz": p.tolist(), "confidence": 0.8, "used": True}
                          for n, p in zip(prototype.landmarks, pos, strict=True)},
            "ibug68": ib.tolist(), "ibug68_confidence": [0.9] * 68}


def _detected(prototype, record) -> LandmarkSet:
    found = {n: np.array(v["xyz"]) for n, v in record["landmarks"].items()}
    return detected_landmark_set(found, record)


def _given(prototype, names=GIVEN) -> LandmarkSet:
    return parse_landmarks(dict(zip(names, prototype.landmark_positions(list(names)), strict=True)),
                           prototype.landmarks)


def test_the_given_points_win_and_the_detected_ones_fill_in(prototype):
    """Given names keep their points (confidence 1, full weight, the warp's); the detector adds the rest at
    their confidence, not warping the rest shape where they pull on the full level (a texture)."""
    rec = _record(prototype, shift=(0.0, 1.0, 0.0))
    merged, info = complement_landmarks(_given(prototype), _detected(prototype, rec), rec, prototype)
    assert merged.names[:5] == GIVEN and set(prototype.landmarks) <= set(merged.names)
    assert any(n.startswith("ibug_") for n in merged.names)  # the detector's lip points too
    np.testing.assert_array_equal(merged.points[:5], prototype.landmark_positions(list(GIVEN)))
    assert merged.sources[:5] == ("given",) * 5 and set(merged.sources[5:]) == {"detected"}
    assert np.all(merged.confidence[:5] == 1.0) and np.all(merged.confidence[5:] < 1.0)
    assert merged.warps[:5].all() and not merged.warps[5:].any() and merged.full_level_weight == 1.0
    assert sorted(info["replaced"]) == sorted(GIVEN) and info["dropped"] == {} and info["alignment"]["mode"] == "none"
    assert info["alignment"]["rms_mm"] == pytest.approx(1.0)
    # a given point holds its own place on a contour: the lids lose the detected eye corners (iBUG 39, 42)
    lid = merged.contours.points["upper_lid_R"]
    assert len(lid) == 3 and not np.any(np.all(np.isclose(lid, rec["ibug68"][39]), axis=1))


def test_shaded_detections_place_the_layout_beside_the_given_points(prototype):
    """Detections on shaded geometry keep the shaded policy's weights in the merged set (ADR 024/026: a
    full-level pull only for the points the surface defines, no outer eye corners), no contours, and those
    without a full-level pull warp the rest shape; the report lists each landmark's source."""
    rec = _record(prototype, source="shading")
    merged, info = complement_landmarks(_given(prototype), _detected(prototype, rec), rec, prototype)
    fw = np.asarray(merged.full_level_weight)
    shaded = [1.0 if n in SHADED_FULL_LEVEL else SHADED_FULL_LEVEL_WEIGHT for n in merged.names[5:]]
    assert fw.shape == (len(merged.names),) and np.all(fw[:5] == 1.0) and np.array_equal(fw[5:], shaded)
    assert not set(SHADED_LEFT_OUT) & set(merged.names[5:])   # ADR 026: the outer eye corners stay out
    # the ones pulling on the full level (ADR 026's points the surface defines) leave the warp to the given ones
    assert merged.contours is None and info["contours"] == []
    np.testing.assert_array_equal(merged.warps, np.r_[np.ones(5, bool), np.asarray(shaded) < WARP_BELOW])
    kept = parse_landmarks(merged, prototype.landmarks | {n: 0 for n in merged.names if n.startswith("ibug_")})
    np.testing.assert_array_equal(kept.full_level_weight, fw)


def test_detected_points_inconsistent_with_the_given_set_are_dropped(prototype):
    rec = _record(prototype)
    rec["landmarks"]["gnathion"]["xyz"] = (np.array(rec["landmarks"]["gnathion"]["xyz"]) + [0, -2 * DROP_MM, 0]).tolist()
    merged, info = complement_landmarks(_given(prototype), _detected(prototype, rec), rec, prototype)
    assert "gnathion" not in merged.names and info["dropped"]["gnathion"] == pytest.approx(2 * DROP_MM, abs=0.1)
    # a detection far from the given points as a whole (another face, another frame) adds nothing
    far = _record(prototype, shift=(30.0, 0.0, 0.0))
    alone, info = complement_landmarks(_given(prototype), _detected(prototype, far), far, prototype)
    assert alone.names == GIVEN and "rejected" in info and info["added"] == []


def test_given_contours_win_over_the_detected_ones(prototype):
    rec = _record(prototype)
    mine = {"upper_lip_outer": prototype.skin.vertices[ibug68_indices()[[49, 50, 52]]]}
    from anatoface.reconstruct.scan import ContourSet

    given = _given(prototype)
    given = LandmarkSet(given.names, given.points, contours=ContourSet(mine))
    merged, info = complement_landmarks(given, _detected(prototype, rec), rec, prototype)
    np.testing.assert_array_equal(merged.contours.points["upper_lip_outer"], mine["upper_lip_outer"])
    assert np.all(merged.contours.weights["upper_lip_outer"] == 1.0) and "upper_lip_outer" not in info["contours"]
    assert "lower_lip_outer" in info["contours"]


def test_reconstruct_complements_a_partial_given_set_unless_detection_is_off(prototype, monkeypatch):
    """``detect='auto'`` with fewer than the 23 landmarks runs the detect stage and fits the merged set;
    ``'off'`` and a complete set do not detect."""
    runner = sys.modules["anatoface.reconstruct.runner"]
    rec = _record(prototype, shift=(0.0, 0.5, 0.0))
    calls = []

    def fake_stage(scan, mode, params, timer, **kw):
        calls.append(mode)
        return _detected(prototype, rec), rec

    monkeypatch.setattr(runner, "detect_stage", fake_stage)
    monkeypatch.setattr(runner, "_shows_colour", lambda scan: True)  # as a textured scan would
    skin = prototype.skin
    given = dict(zip(GIVEN, prototype.landmark_positions(list(GIVEN)), strict=True))
    r = reconstruct((skin.vertices, skin.faces), given, params=FAST, adapt_layers=False, detect="auto")
    src = r.report["landmark_sources"]
    assert calls == ["auto"] and {n for n, s in src.items() if s["source"] == "given"} == set(GIVEN)
    assert all(s["source"] == "detected" and s["confidence"] == 0.8 for n, s in src.items() if n not in GIVEN)
    assert sorted(r.report["detection"]["complement"]["replaced"]) == sorted(GIVEN)
    assert "lip_point_residuals_mm" in r.report["detection"]
    off = reconstruct((skin.vertices, skin.faces), given, params=FAST, adapt_layers=False, detect="off")
    full = dict(zip(prototype.landmarks, prototype.landmark_positions(), strict=True))
    reconstruct((skin.vertices, skin.faces), full, params=FAST, adapt_layers=False, detect="auto")
    cloud = reconstruct(skin.vertices, given, params=FAST, adapt_layers=False, detect="auto")  # nothing to render
    assert calls == ["auto"] and "detection" not in off.report and "detection" not in cloud.report
    assert not np.allclose(off.vertices, r.vertices)


def test_auto_leaves_the_given_points_alone_on_a_scan_without_colour(prototype, monkeypatch):
    """Shaded detections do not complete given landmarks by default (ADR 027): ``'auto'`` on a scan without
    texture or colours fits the given points alone, ``'on'`` completes them."""
    runner = sys.modules["anatoface.reconstruct.runner"]
    rec = _record(prototype, source="shading")
    calls = []

    def fake_stage(scan, mode, params, timer, **kw):
        calls.append(mode)
        return _detected(prototype, rec), rec

    monkeypatch.setattr(runner, "detect_stage", fake_stage)
    skin = prototype.skin
    given = dict(zip(GIVEN, prototype.landmark_positions(list(GIVEN)), strict=True))
    auto = reconstruct((skin.vertices, skin.faces), given, params=FAST, adapt_layers=False, detect="auto")
    assert calls == [] and "detection" not in auto.report
    on = reconstruct((skin.vertices, skin.faces), given, params=FAST, adapt_layers=False, detect="on")
    assert calls == ["on"] and on.report["detection"]["complement"] is not None


def test_invalid_input(prototype):
    rec = _record(prototype)
    with pytest.raises(InputError, match="align should be"):
        complement_landmarks(_given(prototype), _detected(prototype, rec), rec, prototype, align="affine")
    with pytest.raises(InputError, match="warps"):
        LandmarkSet(GIVEN[:3], np.zeros((3, 3)), warps=np.ones(2, dtype=bool))
    with pytest.raises(InputError, match="sources"):
        LandmarkSet(GIVEN[:3], np.zeros((3, 3)), sources=("given",))
    with pytest.raises(InputError, match="full_level_weight"):
        LandmarkSet(GIVEN[:3], np.zeros((3, 3)), full_level_weight=np.array([1.0, 2.0, 0.0]))
