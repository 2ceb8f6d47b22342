"""The stages of anatoface.reconstruct one at a time: timer, report, landmark set, the runner's arguments."""

from __future__ import annotations

import numpy as np
import pytest

import anatoface
from anatoface.errors import InputError
from anatoface.params import FitParams, ReconstructParams, RestShapeParams, SpringParams
from anatoface.reconstruct import FitReport, LandmarkSet, StageTimer, reconstruct
from anatoface.reconstruct.scan import ScanIndexes, landmark_set, parse_landmarks

FAST = FitParams(levels="coarse", max_iterations=2)


def test_stage_timer_records_stages_in_order_and_tells_progress():
    calls = []
    t = StageTimer(lambda *a: calls.append(a[:3]))
    t.stop("index")
    t.start("align")
    t.stop("align", iterations=3, shown=True)
    t.stop("slide", iterations=2, seconds=0.5, rms_move_mm=0.1)
    assert list(t.stages) == ["index", "align", "slide"]
    assert t.stages["slide"] == {"iterations": 2, "seconds": 0.5, "rms_move_mm": 0.1}
    assert calls == [("align", 0, 1), ("align", 1, 1)]
    assert t.seconds >= sum(s["seconds"] for s in t.stages.values() if s["seconds"] != 0.5)


def test_fit_report_writes_report_json_keys_in_their_order():
    r = FitReport({"median": 0.1}, {}, None, {"skin": 1.0, "face": 1.0}, 10, alignment={"scale": 1.0},
                  folds={"unfolded_triangles": 0, "flipped_triangles": 0}, template={"rms_from_prototype_mm": 1.0},
                  tissue_depth={"n": 1}, stages={"index": {}}, seconds=1.5)
    assert list(r.to_dict()) == ["scan_to_model_mm", "landmark_residuals_mm", "landmark_residual_mean_mm", "coverage",
                                 "n_scan_points", "unfolded_triangles", "flipped_triangles", "alignment", "template",
                                 "converged", "stages_at_cap", "tissue_depth", "stages", "seconds"]
    bare = FitReport({}, {}, None, {}, 0).to_dict()
    assert "template" not in bare and "tissue_depth" not in bare and "unfolded_triangles" not in bare


def test_landmark_set_keeps_its_source_and_confidences(prototype):
    pos = dict(zip(prototype.landmarks, prototype.landmark_positions(), strict=True))
    pos["nasion"] = [np.nan] * 3  # a landmark missing from the scan is dropped, with its confidence
    names = tuple(pos)
    given = LandmarkSet(names, np.array(list(pos.values())), "detected", np.linspace(0.1, 1.0, len(names)))
    lms = parse_landmarks(given, prototype.landmarks)
    assert lms.source == "detected" and "nasion" not in lms.names
    assert np.allclose(lms.confidence, np.delete(given.confidence, names.index("nasion")))
    skin = prototype.skin
    index = ScanIndexes.build((skin.vertices, skin.faces), FitParams(), np.random.default_rng(0))
    snapped = landmark_set(pos, prototype.landmarks, index.full, FitParams())
    assert snapped.source == "given" and np.allclose(snapped.confidence, 1.0) and snapped.snapped_mm.max() < 1e-6
    with pytest.raises(InputError, match="at least 3 landmarks"):
        parse_landmarks({"nasion": [0, 0, 0]}, prototype.landmarks)


def test_runner_takes_grouped_params_a_landmark_set_and_the_prototype(prototype):
    skin = prototype.skin
    lm = dict(zip(prototype.landmarks, prototype.landmark_positions(), strict=True))
    flat = reconstruct((skin.vertices, skin.faces), lm, params=FAST, adapt_layers=False)
    grouped = ReconstructParams(rest_shape=RestShapeParams(levels="coarse"), spring=SpringParams(max_iterations=2))
    detected = LandmarkSet(tuple(lm), np.array(list(lm.values())), "detected")
    r = anatoface.reconstruct((skin.vertices, skin.faces), detected, params=grouped, adapt_layers=False,
                              prototype=prototype)
    assert np.array_equal(r.vertices, flat.vertices)
    assert r.fit_report.to_dict() == r.report and r.prototype is prototype
    assert list(r.stages)[:3] == ["index", "align", "setup"] and list(r.stages)[-1] == "report"
    with pytest.raises(InputError, match="FitParams or a ReconstructParams"):
        reconstruct((skin.vertices, skin.faces), lm, params={"alpha": 1.0})
