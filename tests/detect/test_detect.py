"""Landmark detection on scans: real scans from the data mirror, and every bad input of issue 29."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from anatoface.detect import (
    DetectParams,
    detect_landmarks,
    detect_scan,
    landmark_sources,
    landmarker,
    landmarks_for_fit,
)
from anatoface.detect.mapping import mediapipe_map
from anatoface.errors import DetectionError, InputError
from anatoface.prototype.landmarks import LANDMARK_NAMES

JAMES = Path(os.environ["ANATOFACE_DATA"]) / "scans" / "james"  # set by conftest.py
needs_james = pytest.mark.skipif(not (JAMES / "james.obj").is_file(), reason="james scan not in ANATOFACE_DATA")
needs_detector = pytest.mark.skipif(not landmarker.available(), reason="the anatoface[detect] extra is not installed")
#: iBUG-68 eye and mouth corners (subject's right/left outer and inner eye corners, mouth corners)
CORNERS = [36, 39, 42, 45, 48, 54]


def test_mapping_tables_are_complete():
    m = mediapipe_map()
    assert len(m.ibug68) == 68 and all(1 <= len(g) <= 2 for g in m.ibug68)
    assert set(m.prototype) == set(LANDMARK_NAMES) and all(0 < a <= 1 for a in m.agreement.values())
    used = [i for g in (*m.ibug68, *m.prototype.values(), *m.contours.values()) for i in g]
    assert 0 <= min(used) and max(used) < landmarker.N_POINTS
    # the shared definitions agree: the prototype's eye and mouth corners are iBUG's 36, 39, 42, 45, 48, 54
    for name, i in (("exocanthion_R", 36), ("endocanthion_R", 39), ("endocanthion_L", 42), ("exocanthion_L", 45),
                    ("cheilion_R", 48), ("cheilion_L", 54)):
        assert m.prototype[name] == m.ibug68[i]
    assert {"eyelid_R", "eyelid_L", "lips_outer", "lips_inner"} <= set(m.contours)


def test_params_and_arrays_invalid_input():
    with pytest.raises(InputError, match="views"):
        DetectParams(views=2)
    with pytest.raises(InputError, match="image_size"):
        DetectParams(image_size=16)
    with pytest.raises(InputError, match="inlier_mm"):
        DetectParams(inlier_mm=float("nan"))
    v = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(InputError, match="point cloud"):
        detect_landmarks(v, None)
    with pytest.raises(InputError, match="faces"):
        detect_landmarks(v, np.array([[0, 1, 10]]))
    with pytest.raises(InputError, match="vertices"):
        detect_landmarks(v[:, :2], np.array([[0, 1, 2]]))
    with pytest.raises(InputError, match="uv"):
        detect_landmarks(v, np.array([[0, 1, 2]]), uv=np.zeros((4, 2)), texture=np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match="texture"):
        detect_landmarks(v, np.array([[0, 1, 2]]), uv=np.zeros((10, 2)), texture=np.zeros((4, 4), np.uint8))


@pytest.fixture()
def no_mediapipe(monkeypatch):
    """Imports of mediapipe fail, as without the extra."""
    landmarker._solutions.cache_clear()
    for name in ("mediapipe", "mediapipe.python", "mediapipe.python.solutions"):
        monkeypatch.setitem(sys.modules, name, None)
    yield
    landmarker._solutions.cache_clear()


def test_extra_not_installed_is_a_clear_error_or_the_landmark_free_fit(no_mediapipe, caplog):
    assert not landmarker.available()
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(DetectionError, match=r"anatoface\[detect\]") as e:
        detect_landmarks(v, np.array([[0, 1, 2]]))
    assert e.value.code == "DETECTOR_UNAVAILABLE"

    class Tiny:
        vertices, faces, colors, uv, corner_uv = v, np.array([[0, 1, 2]]), None, None, None

        def texture_array(self):
            return None

    with caplog.at_level("INFO", logger="anatoface"):
        lms, report = landmarks_for_fit(Tiny(), mode="auto")
        landmarks_for_fit(Tiny(), mode="auto", fallback="fitting from the 5 given landmarks alone")
    assert lms is None and report["status"] == "fell_back" and report["code"] == "DETECTOR_UNAVAILABLE"
    said = [r.getMessage() for r in caplog.records]
    assert said[0].endswith("; fitting without landmarks (geometric guesses)"), said
    assert said[1].endswith("; fitting from the 5 given landmarks alone"), said   # the complement path's wording
    with pytest.raises(DetectionError):
        landmarks_for_fit(Tiny(), mode="on")
    assert landmarks_for_fit(Tiny(), mode="off") == (None, {"status": "off", "reason": "detection was turned off"})


def test_landmark_sources():
    report = {"status": "detected", "landmarks": {"pronasale": {"confidence": 0.8, "used": True},
                                                  "gonion_R": {"confidence": 0.1, "used": False}}}
    s = landmark_sources(None, report)
    assert s["pronasale"] == {"source": "detected", "confidence": 0.8}
    assert s["gonion_R"]["source"] == "guessed" and s["nasion"]["source"] == "guessed"
    assert landmark_sources(["nasion"], None)["nasion"]["source"] == "given"
    assert len(s) == len(LANDMARK_NAMES)


# ---------------------------------------------------------------- real scans (mediapipe needed)

@pytest.fixture(scope="module")
def james():
    from anatoface.io import read_landmarks, read_scan

    scan = read_scan(JAMES / "james.obj")
    lm = read_landmarks(JAMES / "james.ljson")
    return scan, np.array([lm[f"ibug_{i:02d}"] for i in range(68)])


def _errors(det_ibug: np.ndarray, manual: np.ndarray) -> np.ndarray:
    return np.linalg.norm(det_ibug - manual, axis=1)


@pytest.mark.slow
@needs_james
@needs_detector
def test_detection_on_james_lands_near_its_manual_ibug_points(james):
    scan, manual = james
    det = detect_scan(scan)
    assert det.source == "texture" and det.reason is None and det.views == 5
    err = _errors(det.ibug68, manual)
    assert err[CORNERS].max() < 4.0, err[CORNERS].round(2)          # measured 1.2-2.9 mm
    assert np.nanmean(err[36:68]) < 2.5                              # eyes and lips, measured 1.9 mm
    # the bridge (27-30) and the subnasale (33) by their definitions on the profile: measured 0.7-2.2 mm
    # (mediapipe's stand-ins for 27-29 and 33 were 6.9-9.6 mm off)
    assert err[[27, 28, 29, 30, 33]].max() < 3.5, err[27:36].round(2)
    lm = det.landmarks()
    assert np.linalg.norm(lm["nasion"] - manual[27]) < 3.5 and np.linalg.norm(lm["subnasale"] - manual[33]) < 3.5
    assert set(det.names) >= {"exocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"}
    assert ((det.confidence > 0) & (det.confidence <= 1)).all()
    # the contours run along the features: the lip loop through both mouth corners
    lips = det.contours["lips_outer"]
    assert np.linalg.norm(lips - manual[48], axis=1).min() < 4 and np.linalg.norm(lips - manual[54], axis=1).min() < 4
    # the face looks along james' +z
    assert det.forward[2] > 0.9


@pytest.mark.slow
@needs_james
@needs_detector
@pytest.mark.parametrize("pose", ["upside_down", "profile"])
def test_a_face_upside_down_or_in_profile_is_found_by_turning_the_views(james, pose):
    scan, manual = james
    rot = np.diag([1.0, -1, -1]) if pose == "upside_down" else np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    det = detect_landmarks(scan.vertices @ rot.T, scan.faces, uv=scan.corner_uv, texture=scan.texture_array())
    err = _errors(det.ibug68 @ rot, manual)
    assert err[CORNERS].max() < 4.5, err[CORNERS].round(2)


@pytest.mark.slow
@needs_james
@needs_detector
def test_black_or_corrupt_texture_renders_the_shaded_geometry(james, tmp_path):
    from dataclasses import replace

    scan, manual = james
    det = detect_landmarks(scan.vertices, scan.faces, uv=scan.corner_uv, texture=np.zeros((32, 32, 3), np.uint8))
    assert det.source == "shading" and "black" in det.reason
    assert np.nanmean(_errors(det.ibug68, manual)[36:68]) < 4.0       # measured 2.7-2.9 mm
    bad = tmp_path / "james.jpg"
    bad.write_bytes(b"\xff\xd8\xff not a jpeg")
    det = detect_scan(replace(scan, texture=bad))
    assert det.source == "shading" and "cannot read texture" in det.reason


@needs_james
@needs_detector
def test_without_colour_the_default_detects_on_shading_and_falls_back_on_a_bad_texture(james, tmp_path):
    from dataclasses import replace

    scan, _ = james
    grey = replace(scan, texture=None, corner_uv=None, uv=None)
    lms, report = landmarks_for_fit(grey, mode="auto")   # neither texture nor colours: the shaded geometry (ADR 024)
    assert report["status"] == "detected" and report["source"] == "shading" and len(lms) >= 3
    lms, report = landmarks_for_fit(replace(grey, colors=np.zeros((len(scan.vertices), 3))), mode="auto")
    assert lms is None and "colours are black" in report["reason"]
    bad = tmp_path / "james.jpg"
    bad.write_bytes(b"\xff\xd8\xff not a jpeg")
    lms, report = landmarks_for_fit(replace(scan, texture=bad), mode="auto")
    assert lms is None and "cannot read texture" in report["reason"]
    with pytest.raises(DetectionError, match="cannot read texture") as e:
        landmarks_for_fit(replace(scan, texture=bad), mode="on")
    assert e.value.code == "NO_COLOUR"
    with pytest.raises(DetectionError, match="no texture image"):
        landmarks_for_fit(replace(scan, texture=None), mode="on")   # the OBJ's texture file is missing


@pytest.mark.slow
@needs_james
@needs_detector
def test_two_faces_in_one_scan(james):
    scan, _ = james
    v = np.vstack([scan.vertices, scan.vertices + [230.0, 0, 0]])
    f = np.vstack([scan.faces, scan.faces + len(scan.vertices)])
    with pytest.raises(DetectionError, match="two faces") as e:
        detect_landmarks(v, f, uv=np.concatenate([scan.corner_uv] * 2), texture=scan.texture_array())
    assert e.value.code == "MULTIPLE_FACES"


@pytest.mark.slow
@needs_detector
def test_no_face_on_a_sphere_or_a_skull(data_dir):
    import trimesh

    from anatoface.io import read_scan

    sphere = trimesh.creation.icosphere(3, radius=100.0)
    with pytest.raises(DetectionError, match="no face") as e:
        detect_landmarks(sphere.vertices, sphere.faces)
    assert e.value.code == "NO_FACE"
    skull = read_scan(data_dir / "skull" / "skull_low_resolution.obj", units="cm")
    with pytest.raises(DetectionError, match="no face"):
        detect_landmarks(skull.vertices * 1.6, skull.faces)   # about 16 mm per file unit (SOURCES.md)


@pytest.mark.slow
@needs_james
@needs_detector
def test_reconstruct_without_landmarks_detects_them_and_reports_their_sources(james, tmp_path):
    import anatoface.cli.reconstruct  # noqa: F401
    from anatoface.cli import app

    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["reconstruct", str(JAMES / "james.obj"), "-o", str(out), "--levels", "coarse",
                                   "--max-iterations", "3", "-q", "--no-layers", "--no-pictures"])
    assert res.exit_code == 0, res.output
    assert "detected on the scan's texture" in res.output
    report = json.loads((out / "report.json").read_text())
    assert report["detection"]["status"] == "detected"
    src = report["landmark_sources"]
    assert src["exocanthion_R"]["source"] == "detected" and 0 < src["exocanthion_R"]["confidence"] <= 1
    assert set(report["landmark_residuals_mm"]) == {n for n, s in src.items() if s["source"] == "detected"}


def test_reconstruct_cli_falls_back_or_exits_2_without_the_extra(prototype, tmp_path, no_mediapipe):
    import anatoface.cli.reconstruct  # noqa: F401
    from anatoface.cli import app
    from anatoface.io import write_ply

    write_ply(tmp_path / "face.ply", prototype.skin.vertices, prototype.skin.faces)
    quick = ["--levels", "coarse", "--max-iterations", "3", "-q", "--no-layers", "--no-pictures"]
    res = CliRunner().invoke(app, ["reconstruct", str(tmp_path / "face.ply"), "--detect", "-o", str(tmp_path / "a"),
                                   *quick])
    assert res.exit_code == 2 and res.output.startswith("error:") and "anatoface[detect]" in res.output, res.output
    assert not (tmp_path / "a").exists()
    res = CliRunner().invoke(app, ["reconstruct", str(tmp_path / "face.ply"), "-o", str(tmp_path / "b"), *quick])
    assert res.exit_code == 0, res.output
    assert "none detected" in res.output
    report = json.loads((tmp_path / "b" / "report.json").read_text())
    assert report["detection"]["status"] == "fell_back"
    assert {s["source"] for s in report["landmark_sources"].values()} == {"guessed"}


@pytest.mark.slow
@needs_james
@needs_detector
def test_landmarks_page_with_detected_points(tmp_path):
    import re

    import anatoface.cli.view  # noqa: F401
    from anatoface.cli import app

    page = tmp_path / "james.html"
    res = CliRunner().invoke(app, ["landmarks", str(JAMES / "james.obj"), "--detect", "-o", str(page)])
    assert res.exit_code == 0, res.output
    assert "23 detected" in " ".join(res.output.split())   # rich wraps the line at long temp paths
    data = json.loads(re.search(r'id="anatoface-data"[^>]*>(.*?)</script>', page.read_text(), re.S).group(1))
    assert len(data["detected"]) == 23 and not data["placed"]


def test_landmarks_page_detect_without_the_extra_exits_2(tmp_path, no_mediapipe, prototype):
    import anatoface.cli.view  # noqa: F401
    from anatoface.cli import app
    from anatoface.io import write_ply

    write_ply(tmp_path / "face.ply", prototype.skin.vertices, prototype.skin.faces)
    res = CliRunner().invoke(app, ["landmarks", str(tmp_path / "face.ply"), "--detect", "-o", str(tmp_path / "p.html")])
    assert res.exit_code == 2 and res.output.startswith("error:"), res.output
    assert not (tmp_path / "p.html").exists()


@pytest.mark.slow
@needs_james
@needs_detector
def test_vertex_colours_are_rendered_when_there_is_no_texture(james):
    from anatoface.detect.shade import sample_image

    scan, manual = james
    uv = np.full((len(scan.vertices), 2), np.nan)
    uv[scan.faces.ravel()] = scan.corner_uv.reshape(-1, 2)   # one uv per vertex (the last corner wins)
    colors = sample_image(scan.texture_array(), uv) / 255.0
    det = detect_landmarks(scan.vertices, scan.faces, colors=colors)
    assert det.source == "colors" and det.reason is None
    assert _errors(det.ibug68, manual)[CORNERS].max() < 4.5


@needs_detector
def test_the_face_mesh_is_imported_without_mediapipes_tasks_api_or_matplotlib():
    """The lean import leaves out what mediapipe's __init__ pulls in, and `import mediapipe` still gets it all."""
    import subprocess

    code = ("import sys; from anatoface.detect import landmarker; assert landmarker.available(); "
            "assert 'matplotlib' not in sys.modules and 'mediapipe.tasks.python' not in sys.modules, 'heavy'; "
            "import mediapipe as mp; assert mp.__version__ == '0.10.21'; "
            "assert mp.solutions.face_mesh is landmarker._solutions(); mp.solutions.drawing_utils; mp.tasks.vision")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]


def _record(ibug: np.ndarray, conf: np.ndarray) -> dict:
    return {"landmarks": {"pronasale": {"confidence": 0.8}, "cheilion_R": {"confidence": 0.6},
                          "cheilion_L": {"confidence": 0.5}},
            "ibug68": [None if not np.isfinite(p).all() else p.tolist() for p in ibug],
            "ibug68_confidence": conf.tolist()}


def test_detected_landmark_set_carries_the_lip_points_and_their_prototype_vertices(prototype):
    from anatoface.prototype.ibug68 import ibug68_indices
    from anatoface.reconstruct.detect import (
        LIP_POINT_WEIGHT,
        LIP_POINTS,
        detected_landmark_set,
        with_ibug_landmarks,
    )

    rng = np.random.default_rng(3)
    ibug = rng.normal(size=(68, 3)) * 20
    conf = np.full(68, 0.8)
    ibug[LIP_POINTS[0]] = np.nan          # not seen: left out
    conf[LIP_POINTS[1]] = 0.0             # no confidence: left out
    found = {"pronasale": ibug[30], "cheilion_R": ibug[48], "cheilion_L": ibug[54]}
    lms = detected_landmark_set(found, _record(ibug, conf))
    lips = [f"ibug_{k:02d}" for k in LIP_POINTS[2:]]
    assert lms.names == ("pronasale", "cheilion_R", "cheilion_L", *lips) and lms.source == "detected"
    np.testing.assert_allclose(lms.points[3:], ibug[list(LIP_POINTS[2:])])
    np.testing.assert_allclose(lms.confidence, [0.8, 0.6, 0.5] + [LIP_POINT_WEIGHT * 0.8] * len(lips))
    assert lms.contours is not None and "upper_lip_inner" in lms.contours.points
    # the fit's prototype names the lip points' iBUG-68 vertices; the 23 stay as they are
    p = with_ibug_landmarks(prototype, lms.names)
    assert {n: p.landmarks[n] for n in prototype.landmarks} == dict(prototype.landmarks)
    assert [p.landmarks[n] for n in lips] == [int(ibug68_indices()[k]) for k in LIP_POINTS[2:]]
    assert with_ibug_landmarks(prototype, ["pronasale"]) is prototype
    # a template's own coarse level goes with it
    t = prototype.with_template(prototype.skin.vertices + 1.0)
    tp = with_ibug_landmarks(t, lms.names)
    assert tp.coarse is t.coarse and tp.skin is t.skin and "ibug_52" in tp.landmarks
    # a record without iBUG-68 points gives the prototype landmarks alone
    bare = detected_landmark_set(found, {"landmarks": _record(ibug, conf)["landmarks"]})
    assert bare.names == ("pronasale", "cheilion_R", "cheilion_L") and bare.contours is None


def test_landmarks_detected_on_shaded_geometry_place_the_layout_only():
    """On shaded geometry (ADR 024, 026) the detected points go in without contours, without the outer eye
    corners, and with no pull on the full level but for the profile's points and the lip midpoints; on a
    texture or colours they all keep their contours and full weight."""
    from anatoface.reconstruct.detect import (
        SHADED_FULL_LEVEL,
        SHADED_FULL_LEVEL_WEIGHT,
        SHADED_LEFT_OUT,
        detected_landmark_set,
    )

    rng = np.random.default_rng(4)
    ibug = rng.normal(size=(68, 3)) * 20
    found = {"nasion": ibug[27], "exocanthion_R": ibug[36], "pronasale": ibug[30], "cheilion_R": ibug[48],
             "labiale_superius": ibug[51], "cheilion_L": ibug[54]}
    rec = _record(ibug, np.full(68, 0.8))
    rec["landmarks"].update({n: {"confidence": 0.7} for n in ("nasion", "exocanthion_R", "labiale_superius")})
    for source in ("texture", "colors"):
        lms = detected_landmark_set(found, {**rec, "source": source})
        assert lms.contours is not None and lms.full_level_weight == 1.0 and lms.names[:len(found)] == tuple(found)
    shaded = detected_landmark_set(found, {**rec, "source": "shading"})
    assert shaded.contours is None and "exocanthion_R" in SHADED_LEFT_OUT
    keep = [i for i, n in enumerate(lms.names) if n != "exocanthion_R"]
    assert shaded.names == tuple(lms.names[i] for i in keep)
    np.testing.assert_array_equal(shaded.confidence, lms.confidence[keep])
    assert SHADED_FULL_LEVEL_WEIGHT == 0.0 and {"nasion", "labiale_superius"} <= set(SHADED_FULL_LEVEL)
    np.testing.assert_array_equal(shaded.full_level_weight,
                                  [1.0 if n in ("nasion", "labiale_superius") else 0.0 for n in shaded.names])


def test_the_detect_stage_marks_what_the_shaded_policy_leaves_out_as_not_used(monkeypatch):
    """The outer eye corners detected on shaded geometry are left out of the fit (ADR 026): the record says so."""
    import anatoface.detect.scan as detect_scan
    import anatoface.reconstruct.detect as stage
    from anatoface.reconstruct.timer import StageTimer

    rng = np.random.default_rng(5)
    ibug = rng.normal(size=(68, 3)) * 20
    found = {"exocanthion_R": ibug[36], "pronasale": ibug[30], "cheilion_R": ibug[48], "cheilion_L": ibug[54]}
    for source, used in (("shading", False), ("texture", True)):
        rec = _record(ibug, np.full(68, 0.8))
        rec["landmarks"]["exocanthion_R"] = {"confidence": 0.7}
        rec = {**rec, "source": source, "landmarks": {n: {**e, "used": True} for n, e in rec["landmarks"].items()}}
        # the stage imports the detector on first use (anatoface.detect.scan): patch it there
        monkeypatch.setattr(detect_scan, "landmarks_for_fit", lambda scan, mode, params, rec=rec, **kw: (dict(found), rec))
        lms, record = stage.detect_stage((np.zeros((3, 3)), np.array([[0, 1, 2]])), "on", None, StageTimer())
        assert ("exocanthion_R" in lms.names) is used and record["landmarks"]["exocanthion_R"]["used"] is used
        assert record["landmarks"]["pronasale"]["used"] is True
