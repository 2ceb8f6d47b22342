"""The stages of anatoface.reconstruct one at a time: timer, report, landmark set, the runner's arguments."""

from __future__ import annotations

import numpy as np
import pytest

import anatoface
from anatoface.errors import InputError
from anatoface.params import FitParams, FlatParams, ReconstructParams, RestShapeParams
from anatoface.reconstruct import ContourSet, FitReport, LandmarkSet, StageTimer, reconstruct
from anatoface.reconstruct.scan import ScanIndexes, contour_set, landmark_set, parse_landmarks

FAST = FlatParams(levels="coarse", max_iterations=2)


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
                  tissue_depth={"n": 1}, skull={"ok": True}, stages={"index": {}}, seconds=1.5)
    assert list(r.to_dict()) == ["scan_to_model_mm", "landmark_residuals_mm", "landmark_residual_mean_mm", "coverage",
                                 "n_scan_points", "unfolded_triangles", "flipped_triangles", "alignment", "template",
                                 "converged", "stages_at_cap", "tissue_depth", "skull", "stages", "seconds"]
    bare = FitReport({}, {}, None, {}, 0).to_dict()
    assert "template" not in bare and "tissue_depth" not in bare and "unfolded_triangles" not in bare
    assert "skull" not in bare


def test_landmark_set_keeps_its_source_and_confidences(prototype):
    pos = dict(zip(prototype.landmarks, prototype.landmark_positions(), strict=True))
    pos["nasion"] = [np.nan] * 3  # a landmark missing from the scan is dropped, with its confidence
    names = tuple(pos)
    given = LandmarkSet(names, np.array(list(pos.values())), "detected", np.linspace(0.1, 1.0, len(names)))
    lms = parse_landmarks(given, prototype.landmarks)
    assert lms.source == "detected" and "nasion" not in lms.names
    assert np.allclose(lms.confidence, np.delete(given.confidence, names.index("nasion")))
    skin = prototype.skin
    index = ScanIndexes.build((skin.vertices, skin.faces), FlatParams(), np.random.default_rng(0))
    snapped = landmark_set(pos, prototype.landmarks, index.full, FlatParams())
    assert snapped.source == "given" and np.allclose(snapped.confidence, 1.0) and snapped.snapped_mm.max() < 1e-6
    with pytest.raises(InputError, match="at least 3 landmarks"):
        parse_landmarks({"nasion": [0, 0, 0]}, prototype.landmarks)


def test_a_full_level_weight_of_zero_leaves_the_full_level_to_the_data(prototype):
    """LandmarkSet.full_level_weight 0: the landmarks align, warp and pull the coarse level, not the full one
    (the same fit as FitParams.fine_feature_scale 0); carried through parsing; outside [0, 1] refused."""
    skin = prototype.skin
    lm = {n: p + [0.0, 1.5, 0.0] for n, p in zip(prototype.landmarks, prototype.landmark_positions(), strict=True)}
    layout = LandmarkSet(tuple(lm), np.array(list(lm.values())), "detected", full_level_weight=0.0)
    fast = ReconstructParams(spring=FitParams(max_iterations=3))
    a = reconstruct((skin.vertices, skin.faces), layout, params=fast, adapt_layers=False)
    b = reconstruct((skin.vertices, skin.faces), lm, params=fast.replace(fine_feature_scale=0.0),
                    adapt_layers=False)
    c = reconstruct((skin.vertices, skin.faces), lm, params=fast, adapt_layers=False)
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-9)
    assert np.abs(a.vertices - c.vertices).max() > 1e-3
    assert parse_landmarks(layout, prototype.landmarks).full_level_weight == 0.0
    with pytest.raises(InputError, match="full_level_weight"):
        LandmarkSet(tuple(lm), np.array(list(lm.values())), "detected", full_level_weight=1.5)


def test_a_full_level_weight_per_landmark(prototype):
    """LandmarkSet.full_level_weight per landmark: equal weights fit as the one number does; parsing keeps each
    landmark's weight with it when a landmark without a position is left out; a wrong length or range refused."""
    skin = prototype.skin
    lm = {n: p + [0.0, 1.5, 0.0] for n, p in zip(prototype.landmarks, prototype.landmark_positions(), strict=True)}
    pts, k = np.array(list(lm.values())), len(lm)
    fast = ReconstructParams(spring=FitParams(max_iterations=3))
    one = reconstruct((skin.vertices, skin.faces), LandmarkSet(tuple(lm), pts, "detected", full_level_weight=0.0),
                      params=fast, adapt_layers=False)
    per = LandmarkSet(tuple(lm), pts, "detected", full_level_weight=np.zeros(k))
    np.testing.assert_allclose(reconstruct((skin.vertices, skin.faces), per, params=fast,
                                           adapt_layers=False).vertices, one.vertices, atol=1e-12)
    w = np.linspace(0.0, 1.0, k)
    gap = pts.copy()
    gap[2] = np.nan
    parsed = parse_landmarks(LandmarkSet(tuple(lm), gap, "detected", full_level_weight=w), prototype.landmarks)
    assert parsed.names == tuple(n for i, n in enumerate(lm) if i != 2)
    np.testing.assert_array_equal(parsed.full_level_weight, np.delete(w, 2))
    for bad in (np.zeros(k - 1), np.full(k, 1.5), np.full(k, np.nan), "all"):
        with pytest.raises(InputError, match="full_level_weight"):
            LandmarkSet(tuple(lm), pts, "detected", full_level_weight=bad)


def test_runner_takes_grouped_params_a_landmark_set_and_the_prototype(prototype):
    skin = prototype.skin
    lm = dict(zip(prototype.landmarks, prototype.landmark_positions(), strict=True))
    flat = reconstruct((skin.vertices, skin.faces), lm, params=FAST, adapt_layers=False)
    grouped = ReconstructParams(rest_shape=RestShapeParams(levels="coarse"), spring=FitParams(max_iterations=2))
    detected = LandmarkSet(tuple(lm), np.array(list(lm.values())), "detected")
    r = anatoface.reconstruct((skin.vertices, skin.faces), detected, params=grouped, adapt_layers=False,
                              prototype=prototype)
    assert np.array_equal(r.vertices, flat.vertices)
    assert r.fit_report.to_dict() == r.report and r.prototype is prototype
    assert list(r.stages)[:3] == ["index", "align", "setup"] and list(r.stages)[-1] == "report"
    with pytest.raises(InputError, match="FitParams or a ReconstructParams"):
        reconstruct((skin.vertices, skin.faces), lm, params={"alpha": 1.0})


def test_contours_are_a_typed_input_of_the_landmark_stage_and_the_report_lists_them(prototype):
    """Contours go with the landmark set into the rest shape's levels (either way in, the same fit);
    ``report['contours']`` comes after the scan measures; contours without landmarks are refused."""
    from anatoface.prototype.ibug68 import ibug68_contour_points, ibug68_indices

    skin = prototype.skin
    lm = dict(zip(prototype.landmarks, prototype.landmark_positions(), strict=True))
    pts = ibug68_contour_points(skin.vertices[ibug68_indices()], skip=("jaw", "nose_bridge"))
    pts["upper_lip_outer"] = pts["upper_lip_outer"] + [0.0, 2.0, 0.0]  # across the lip line
    by_kw = reconstruct((skin.vertices, skin.faces), lm, params=FAST, adapt_layers=False, contours=pts)
    carried = LandmarkSet(tuple(lm), np.array(list(lm.values())), "detected", contours=ContourSet(pts))
    by_set = reconstruct((skin.vertices, skin.faces), carried, params=FAST, adapt_layers=False)
    plain = reconstruct((skin.vertices, skin.faces), lm, params=FAST, adapt_layers=False)
    assert np.array_equal(by_kw.vertices, by_set.vertices) and not np.allclose(by_kw.vertices, plain.vertices)
    assert by_kw.fit_report.contours == by_kw.report["contours"] and set(by_kw.report["contours"]) == set(pts)
    assert "contours" not in plain.report and plain.fit_report.contours is None
    keys = list(by_kw.report)
    assert keys.index("n_scan_points") + 1 == keys.index("contours") < keys.index("alignment")
    index = ScanIndexes.build((skin.vertices, skin.faces), FlatParams(), np.random.default_rng(0))
    with pytest.raises(InputError, match="need landmarks"):
        landmark_set(None, prototype.landmarks, index.full, FlatParams(), contours=ContourSet(pts))
    with pytest.raises(InputError, match="need contour points"):
        contour_set(None, {"jaw": np.ones(17)})
    with pytest.raises(InputError, match="should be a dict"):
        contour_set([[0.0, 0.0, 0.0]])


def test_shape_local_is_a_spring_parameter_with_its_help_and_choices(tmp_path):
    from anatoface.params import help_text, stage_of

    assert stage_of("shape_local") == "spring" and FitParams().shape_local == "linear"
    assert "as-rigid" in help_text(FitParams, "shape_local")
    with pytest.raises(InputError, match="shape_local"):
        FitParams(shape_local="affine")
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[spring]\nshape_local = "rigid"\n')
    assert FlatParams.from_toml(cfg).shape_local == "rigid"
    assert ReconstructParams.from_toml(cfg).spring.shape_local == "rigid"


def test_affine_icp_recovers_an_affine_stretch_of_the_face(prototype):
    from anatoface.params import CorrespondenceParams
    from anatoface.reconstruct.align import face_sample
    from anatoface.reconstruct.rest_shape import affine_displacement
    from anatoface.skin.correspond import ScanIndex

    skin = prototype.skin
    a = np.array([[1.08, 0.02, 0.0], [0.0, 0.95, 0.03], [0.01, 0.0, 1.02]])  # wider, shorter, deeper, a little shear
    b = np.array([1.5, -2.0, 0.5])
    centre = skin.vertices[skin.face_region].mean(axis=0)
    true = (skin.vertices - centre) @ a.T + centre + b
    scan = ScanIndex.build(true, skin.faces)
    lm_idx = np.array(list(prototype.landmarks.values()))
    sample = face_sample(skin, np.random.default_rng(0), hidden=prototype.nostril_lining)
    corr = CorrespondenceParams()
    info = {}
    d = affine_displacement(skin.vertices, skin.faces, scan, lm_idx, true[lm_idx], sample,
                            RestShapeParams(affine_icp=True, affine_stiffness=0.0), corr, info)
    err = np.linalg.norm(skin.vertices + d - true, axis=1)
    assert err[skin.face_region].max() < 0.05 and err.max() < 0.5
    assert np.allclose(sorted(info["affine"]["singular_values"]), sorted(np.linalg.svd(a, compute_uv=False)), atol=1e-3)
    # the stiffness holds the linear part at the identity (the alignment's similarity): then the map
    # is a translation, the same displacement everywhere
    stiff = affine_displacement(skin.vertices, skin.faces, scan, lm_idx, true[lm_idx], sample,
                                RestShapeParams(affine_icp=True, affine_stiffness=1e6, affine_landmark_weight=0.0),
                                corr, {})
    face = skin.face_region
    assert np.ptp(stiff[face], axis=0).max() < 0.1 < np.ptp(d[face], axis=0).max()


def test_affine_icp_is_left_out_where_the_scan_does_not_meet_the_face(prototype):
    from anatoface.params import CorrespondenceParams
    from anatoface.reconstruct.align import face_sample
    from anatoface.reconstruct.rest_shape import affine_displacement
    from anatoface.skin.correspond import ScanIndex

    skin = prototype.skin
    far = skin.vertices + [0.0, 0.0, 500.0]  # nothing within reach
    info = {}
    d = affine_displacement(skin.vertices, skin.faces, ScanIndex.build(far, skin.faces), np.zeros(0, dtype=np.int64),
                            np.zeros((0, 3)), face_sample(skin, np.random.default_rng(0)),
                            RestShapeParams(affine_icp=True), CorrespondenceParams(), info)
    assert not d.any() and info["affine"]["kept"] is False and info["affine"]["matched"] == 0


def test_affine_icp_in_a_reconstruction_reports_its_map(prototype):
    skin = prototype.skin
    centre = skin.vertices[skin.face_region].mean(axis=0)
    stretch = np.diag([1.06, 0.97, 1.0])
    scan = (skin.vertices - centre) @ stretch.T + centre
    lm = dict(zip(prototype.landmarks, scan[list(prototype.landmarks.values())], strict=True))
    r = reconstruct((scan, skin.faces), lm, params=FAST.replace(affine_icp=True), adapt_layers=False)
    aff = r.report["alignment"]["affine"]
    # the similarity takes the mean scale; the affine map the rest of the stretch
    assert aff["kept"] is True and aff["matched"] > 1000
    assert np.ptp(aff["singular_values"]) > 0.05
    off = reconstruct((scan, skin.faces), lm, params=FAST, adapt_layers=False)
    assert "affine" not in off.report["alignment"]
    # fewer landmarks than RestShapeParams.affine_icp_below (12) turn it on by themselves (ADR 027)
    five = {n: lm[n] for n in ("endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L")}
    few = reconstruct((scan, skin.faces), five, params=FAST, adapt_layers=False)
    assert few.report["alignment"]["affine"]["kept"] is True
    none = reconstruct((scan, skin.faces), five, params=FAST.replace(affine_icp_below=0), adapt_layers=False)
    assert "affine" not in none.report["alignment"]


def test_no_function_of_the_reconstruct_package_is_over_80_lines():
    """Issue 31's bound on the stages' size: every function of ``anatoface.reconstruct``, docstring
    included, fits in 80 lines, so each stage reads as one screen."""
    import ast
    import importlib
    from pathlib import Path

    pkg = Path(importlib.import_module("anatoface.reconstruct").__file__).parent
    long = {}
    for path in sorted(pkg.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > 80:
                    long[f"{path.name}:{node.name}"] = n
    assert not long, f"functions over 80 lines: {long}"
