"""Batch reconstruction: planning, per-scan error codes, local Dask cluster."""

import dataclasses
import json

import numpy as np
import pytest

from anatoface.batch import BatchJob, find_landmarks, plan, run_batch, summary
from anatoface.errors import InputError
from anatoface.io import write_landmarks_json, write_ply


@pytest.fixture(scope="module")
def scan_folder(tmp_path_factory, prototype):
    """Two small scans (the prototype, shifted and slightly scaled) with landmarks, and one broken scan."""
    d = tmp_path_factory.mktemp("scans")
    s = prototype.skin
    for k, (scale, shift) in enumerate([(1.0, [0, 0, 0]), (1.04, [3.0, -2.0, 1.0])]):
        v = s.vertices * scale + shift
        write_ply(d / f"face{k}.ply", v, s.faces)
        write_landmarks_json(d / f"face{k}.json", {n: v[i] for n, i in prototype.landmarks.items()})
    (d / "broken.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    return d


def test_plan_pairs_landmarks_by_stem(scan_folder, tmp_path):
    jobs = plan([scan_folder], tmp_path / "out")
    names = [j.scan.rsplit("/", 1)[-1] for j in jobs]
    assert names == ["broken.ply", "face0.ply", "face1.ply"]
    assert jobs[1].landmarks.endswith("face0.json") and jobs[0].landmarks is None
    assert find_landmarks(scan_folder / "face1.ply").name == "face1.json"


def test_plan_invalid(tmp_path):
    with pytest.raises(InputError, match="no such"):
        plan([tmp_path / "missing.obj"], tmp_path)
    with pytest.raises(InputError, match="no scan"):
        plan([tmp_path], tmp_path / "o")


@pytest.mark.parametrize("kw, message", [({"theme": "neon"}, "theme"), ({"vmax": 0.0}, "vmax"),
                                         ({"vmax": float("nan")}, "vmax"), ({"output_units": "ft"}, "output_units")])
def test_plan_checks_the_looks_of_the_model_folders(scan_folder, tmp_path, kw, message):
    with pytest.raises(InputError, match=message):
        plan([scan_folder], tmp_path / "out", **kw)


def test_plan_carries_theme_vmax_and_output_units_into_the_jobs_and_their_fingerprints(scan_folder, tmp_path):
    from anatoface.batch import fingerprint

    plain = plan([scan_folder], tmp_path / "out")
    looks = plan([scan_folder], tmp_path / "out", units="cm", theme="print", vmax=1.5, output_units="scan")
    assert {(j.theme, j.vmax, j.output_units) for j in plain} == {("dark", None, "mm")}
    assert {(j.theme, j.vmax, j.output_units) for j in looks} == {("print", 1.5, "scan")}
    # a model folder drawn or written otherwise is redone
    fp = fingerprint(plain[1])
    for change in ({"theme": "print"}, {"vmax": 1.5}, {"output_units": "m"}):
        assert fingerprint(dataclasses.replace(plain[1], **change)) != fp, change


def test_serial_batch_records_error_codes(scan_folder, tmp_path):
    jobs = [j for j in plan([scan_folder], tmp_path / "out", pictures=False) if "face1" in j.scan or "broken" in j.scan]
    res = run_batch(jobs, scheduler="serial")
    by = {r.scan.rsplit("/", 1)[-1]: r for r in res}
    assert not by["broken.ply"].ok and by["broken.ply"].code == "INVALID_INPUT"
    assert by["face1.ply"].ok, by["face1.ply"].message
    out = tmp_path / "out" / "face1"
    assert (out / "model.npz").is_file() and (out / "skin.ply").is_file()
    rep = json.loads((out / "report.json").read_text())
    assert rep["scan_to_model_mm"]["median"] < 0.5
    s = summary(res)
    assert s["ok"] == 1 and s["failed_by_code"] == {"INVALID_INPUT": 1}


def test_dask_local_cluster(scan_folder, tmp_path):
    pytest.importorskip("dask.distributed")
    jobs = [j for j in plan([scan_folder], tmp_path / "out", pictures=False) if "face0" in j.scan]
    res = run_batch(jobs, workers=1, config={})
    assert res[0].ok, res[0].message
    from anatoface.model import ModelBundle

    b = ModelBundle.load(tmp_path / "out" / "face0")
    assert b.skin_vertices.shape == (11248, 3)
    assert np.isfinite(b.skin_vertices).all()


def test_run_batch_invalid():
    with pytest.raises(InputError):
        run_batch([BatchJob("a", None, "b")], workers=0)


def test_landmark_names_for_unnamed_csv_files(prototype, tmp_path):
    names = ["endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"]
    s = prototype.skin
    v = s.vertices + [2.0, 0.0, -1.0]
    write_ply(tmp_path / "mm.ply", v, s.faces)
    np.savetxt(tmp_path / "mm.csv", v[[prototype.landmarks[n] for n in names]], delimiter=",", fmt="%.4f")
    cfg = {"levels": "coarse", "max_iterations": 3}
    unnamed = run_batch(plan([tmp_path / "mm.ply"], tmp_path / "a", pictures=False), scheduler="serial", config=cfg)
    assert not unnamed[0].ok and unnamed[0].code == "INVALID_INPUT" and "does not name" in unnamed[0].message
    jobs = plan([tmp_path / "mm.ply"], tmp_path / "b", pictures=False, landmark_names=names)
    assert jobs[0].landmark_names == tuple(names)
    named = run_batch(jobs, scheduler="serial", config=cfg)
    assert named[0].ok, named[0].message
    from anatoface.model import ModelBundle

    assert list(ModelBundle.load(tmp_path / "b" / "mm").landmark_names) == names


def test_summary_never_overwrites_a_foreign_batch_json(scan_folder, tmp_path):
    """A user's own batch.json in the output folder is refused before any work; earlier summaries are not."""
    from anatoface.batch import check_summary_path, write_summary

    out = tmp_path / "out"
    out.mkdir()
    (out / "batch.json").write_text('{"my": "notes"}')
    with pytest.raises(InputError, match="not a batch summary anatoface wrote"):
        plan([scan_folder], out)
    (out / "batch.json").write_text("not json at all")
    with pytest.raises(InputError, match="not a batch summary"):
        check_summary_path(out / "batch.json")
    (out / "batch.json").unlink()
    (out / "batch.json").mkdir()
    with pytest.raises(InputError, match="not a batch summary"):
        check_summary_path(out / "batch.json")
    (out / "batch.json").rmdir()
    write_summary([], out / "batch.json")
    assert json.loads((out / "batch.json").read_text())["format"] == "anatoface-batch"
    assert check_summary_path(out / "batch.json") == out / "batch.json"
    legacy = {"scans": 0, "ok": 0, "failed_by_code": {}, "results": []}  # before the format name
    (out / "batch.json").write_text(json.dumps(legacy))
    assert len(plan([scan_folder], out)) == 3


def test_failed_rerun_says_the_earlier_model_is_kept(prototype, tmp_path):
    """A scan that fails on a rerun leaves its earlier model folder alone, and its result says so."""
    s = prototype.skin
    write_ply(tmp_path / "face.ply", s.vertices, s.faces)
    write_landmarks_json(tmp_path / "face.json", {n: s.vertices[i] for n, i in prototype.landmarks.items()})
    cfg = {"levels": "coarse", "max_iterations": 3}
    first = run_batch(plan([tmp_path / "face.ply"], tmp_path / "out", pictures=False), scheduler="serial",
                      config=cfg)
    assert first[0].ok and not first[0].earlier_output_kept
    before = (tmp_path / "out" / "face" / "model.npz").read_bytes()
    (tmp_path / "face.json").write_text('{"pronasale": [0, 0, 0]}')  # too few landmarks now
    again = run_batch(plan([tmp_path / "face.ply"], tmp_path / "out", pictures=False), scheduler="serial",
                      config=cfg)
    assert not again[0].ok and again[0].earlier_output_kept
    assert (tmp_path / "out" / "face" / "model.npz").read_bytes() == before
    assert summary(again)["results"][0]["earlier_output_kept"] is True


@pytest.mark.parametrize("scheduler", ["serial", "processes"])
def test_warnings_are_kept_with_their_scan(prototype, tmp_path, scheduler):
    """A fit warning (here: a landmark off the scan) reaches the result of its scan, from a worker process too."""
    s = prototype.skin
    write_ply(tmp_path / "face.ply", s.vertices, s.faces)
    lms = {n: s.vertices[i].copy() for n, i in prototype.landmarks.items()}
    lms["pronasale"] = lms["pronasale"] + [0.0, 0.0, 30.0]  # 30 mm in front of the nose tip
    write_landmarks_json(tmp_path / "face.json", lms)
    write_ply(tmp_path / "quiet.ply", s.vertices, s.faces)
    write_landmarks_json(tmp_path / "quiet.json", {n: s.vertices[i] for n, i in prototype.landmarks.items()})
    cfg = {"levels": "coarse", "max_iterations": 3}
    res = run_batch(plan([tmp_path], tmp_path / "out", pictures=False), scheduler=scheduler, workers=1, config=cfg)
    by = {r.scan.rsplit("/", 1)[-1]: r for r in res}
    assert by["face.ply"].ok and by["quiet.ply"].ok
    assert any("landmarks away from the scan" in w and "pronasale" in w for w in by["face.ply"].warnings)
    assert not any("landmarks away" in w for w in by["quiet.ply"].warnings)
    row = next(r for r in summary(res)["results"] if r["scan"].endswith("face.ply"))
    assert any("pronasale" in w for w in json.loads(json.dumps(row))["warnings"])


def test_job_warnings_still_reach_other_handlers(prototype, tmp_path, caplog):
    """Collecting a job's warnings does not hide them from the caller's own logging."""
    import logging

    s = prototype.skin
    write_ply(tmp_path / "face.ply", s.vertices, s.faces)
    lms = {n: s.vertices[i].copy() for n, i in prototype.landmarks.items()}
    lms["pronasale"] = lms["pronasale"] + [0.0, 0.0, 30.0]
    write_landmarks_json(tmp_path / "face.json", lms)
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        res = run_batch(plan([tmp_path / "face.ply"], tmp_path / "out", pictures=False), scheduler="serial",
                        config={"levels": "coarse", "max_iterations": 3})
    assert res[0].warnings and any("landmarks away" in m for m in caplog.messages)
    # the collecting handler is gone after the batch: the logger is as the caller left it
    from anatoface.batch import _JobLog

    assert not any(isinstance(h, _JobLog) for h in logging.getLogger("anatoface").handlers)


def test_slicer_markups_beside_a_scan_are_found_and_named(prototype, tmp_path):
    """``face.mrk.json`` (or ``.fcsv``) beside ``face.ply`` is its landmark file; generic labels take the names."""
    s = prototype.skin
    names = ["endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"]
    write_ply(tmp_path / "face.ply", s.vertices, s.faces)
    cps = [{"label": f"F-{k + 1}", "position": s.vertices[prototype.landmarks[n]].tolist()}
           for k, n in enumerate(names)]
    (tmp_path / "face.mrk.json").write_text(json.dumps({"markups": [{"type": "Fiducial", "controlPoints": cps}]}))
    jobs = plan([tmp_path], tmp_path / "out", pictures=False, landmark_names=names)
    assert jobs[0].landmarks.endswith("face.mrk.json") and jobs[0].landmark_names == tuple(names)
    res = run_batch(jobs, scheduler="serial", config={"levels": "coarse", "max_iterations": 3})
    assert res[0].ok, res[0].message
    assert res[0].report["landmark_residual_mean_mm"] < 1.0


def test_a_bosphorus_folder_runs_with_its_landmarks(prototype, tmp_path):
    """bsNNN_*.bnt range images with their .png and .lm3 beside them: found, paired and reconstructed."""
    import struct

    from PIL import Image

    from anatoface.io import BOSPHORUS_TO_PROTOTYPE
    from anatoface.synth import cast_rays, orbit_pose

    v, f = prototype.skin.vertices, prototype.skin.faces
    cam = orbit_pose(0.0, target=0.5 * (v.min(axis=0) + v.max(axis=0)), distance_mm=900.0)
    h, w = 200, 160
    ri = cast_rays(v, f, cam, resolution=(w, h), fov_deg=22)
    hit = ri.face >= 0
    xyz = cam.position + np.where(hit, ri.depth, 0)[..., None] * ri.directions  # the head's own frame
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    zmin = -1e9
    blocks = [np.where(hit, xyz[..., k], zmin) for k in range(3)] + [(jj + 0.5) / w, (ii + 0.5) / h]
    name = b"bs001_N_N_0.png"
    head = struct.pack("<HHdH", h, w, zmin, len(name)) + name + struct.pack("<I", 5 * h * w)
    (tmp_path / "bs001_N_N_0.bnt").write_bytes(head + np.concatenate([b.ravel() for b in blocks]).tobytes())
    Image.fromarray(np.full((h, w, 3), 128, np.uint8)).save(tmp_path / "bs001_N_N_0.png")
    rows = ["# 3D landmark coordinates", "", f"{len(BOSPHORUS_TO_PROTOTYPE)} landmarks:"]
    for label, name in BOSPHORUS_TO_PROTOTYPE.items():
        rows += [label, " ".join(f"{c:.3f}" for c in v[prototype.landmarks[name]])]
    (tmp_path / "bs001_N_N_0.lm3").write_text("\n".join(rows) + "\n")
    (job,) = plan([tmp_path], tmp_path / "out", pictures=False)
    assert job.landmarks.endswith("bs001_N_N_0.lm3")
    (res,) = run_batch([job], scheduler="serial", config={"levels": "coarse", "max_iterations": 3})
    assert res.ok, res.message
    rep = json.loads((tmp_path / "out" / "bs001_N_N_0" / "report.json").read_text())
    assert rep["scan_to_model_mm"]["median"] < 0.1 and len(rep["landmark_residuals_mm"]) == 12


def test_a_batch_fits_every_scan_from_the_template(scan_folder, tmp_path, prototype):
    template = tmp_path / "mean.npz"
    np.savez(template, mean=prototype.skin.vertices * 1.02)
    jobs = [j for j in plan([scan_folder], tmp_path / "out", pictures=False, template=template) if "face1" in j.scan]
    assert jobs[0].template == str(template.resolve())
    res = run_batch(jobs, scheduler="serial")
    assert res[0].ok, res[0].message
    assert "template" in json.loads((tmp_path / "out" / "face1" / "report.json").read_text())
    bad = tmp_path / "bad.npz"
    np.savez(bad, mean=prototype.skin.vertices[:10])
    with pytest.raises(InputError, match="template"):
        plan([scan_folder], tmp_path / "out2", template=bad)


def test_detection_outcomes_and_the_detect_mode_of_a_plan(scan_folder, tmp_path):
    from anatoface.batch import BatchResult, detection_outcomes

    jobs = plan([scan_folder], tmp_path / "out", detect="off")
    assert {j.detect for j in jobs} == {"off"}
    assert {j.detect for j in plan([scan_folder], tmp_path / "out")} == {"auto"}
    res = [BatchResult("a.obj", True, None, None, 1.0, {"detection": {"status": "detected"}}),
           BatchResult("b.obj", True, None, None, 1.0, {"detection": {"status": "fell_back", "reason": "no face"}}),
           BatchResult("c.obj", True, None, None, 1.0, {}),
           BatchResult("d.obj", False, "NO_FACE", "no face", 1.0)]
    assert detection_outcomes(res) == (["a.obj"], [("b.obj", "no face")])


def test_a_partial_landmark_file_is_completed_by_detection_as_reconstruct_does(prototype, tmp_path, monkeypatch):
    """``batch`` complements a landmark file of fewer than the 23 landmarks (ADR 027) and says which scans
    it completed and which it fitted from their own points alone; ``detect='off'`` keeps the file as it is."""
    import sys

    from anatoface.batch import detection_outcomes, run_job
    from anatoface.reconstruct.detect import detected_landmark_set

    runner = sys.modules["anatoface.reconstruct.runner"]
    s = prototype.skin
    write_ply(tmp_path / "a.ply", s.vertices, s.faces)
    given = ("endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L")
    write_landmarks_json(tmp_path / "a.json", {n: s.vertices[prototype.landmarks[n]] for n in given})
    found = {n: s.vertices[i] + [0.0, 0.5, 0.0] for n, i in prototype.landmarks.items()}
    record = {"status": "detected", "reason": None, "source": "texture", "views": 5, "seconds": 0.1,
              "landmarks": {n: {"xyz": p.tolist(), "confidence": 0.8, "used": True} for n, p in found.items()},
              "ibug68": [None] * 68, "ibug68_confidence": [0.0] * 68}
    outcome = {"b": (None, {"status": "fell_back", "reason": "no face found"})}
    calls = []

    def fake_stage(scan, mode, params, timer, **kw):
        calls.append((mode, kw.get("fallback")))
        if outcome.get("now"):
            return outcome["now"]
        return detected_landmark_set(found, record), record

    monkeypatch.setattr(runner, "detect_stage", fake_stage)
    monkeypatch.setattr(runner, "_shows_colour", lambda scan: True)  # as a textured scan would
    fast = {"levels": "coarse", "max_iterations": 2}
    job = BatchJob(str(tmp_path / "a.ply"), str(tmp_path / "a.json"), str(tmp_path / "out" / "a"), pictures=False)
    done = run_job(job, fast)
    assert done.ok and done.landmarks == "complemented" and calls[0][0] == "auto"
    assert "given landmarks alone" in calls[0][1]
    assert done.report["detection"]["complement"]["added"]
    outcome["now"] = outcome["b"]
    alone = run_job(dataclasses.replace(job, output=str(tmp_path / "out" / "b")), fast)
    assert alone.ok and alone.landmarks == "found" and alone.report["detection"]["complement"] is None
    assert detection_outcomes([done, alone], complements=True) == ([done.scan], [(alone.scan, "no face found")])
    assert detection_outcomes([done, alone]) == ([], [])  # neither is a scan without a landmark file
    off = run_job(dataclasses.replace(job, output=str(tmp_path / "out" / "c"), detect="off"), fast)
    assert off.ok and off.landmarks == "found" and "detection" not in off.report and len(calls) == 2
