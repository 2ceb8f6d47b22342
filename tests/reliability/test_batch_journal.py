"""The batch journal and resume rules, without fitting (fabricated model folders)."""

from __future__ import annotations

import json
import sys

import pytest

from anatoface.batch import BatchJob, fingerprint, read_journal, redo_reason, run_batch
from anatoface.fsutil import remove_stale_temporaries, stale_temporaries


def _job(tmp_path, name="a") -> BatchJob:
    scan = tmp_path / f"{name}.ply"
    if not scan.exists():
        scan.write_text("ply\n")
    return BatchJob(str(scan), None, str(tmp_path / "out" / name))


def _model(job: BatchJob, fp: str | None = None) -> None:
    from pathlib import Path

    d = Path(job.output)
    d.mkdir(parents=True, exist_ok=True)
    (d / "model.npz").write_bytes(b"x")
    (d / "report.json").write_text(json.dumps({"meta": {"batch_fingerprint": fp}}))


def test_fingerprint_follows_contents_and_parameters_not_timestamps(tmp_path):
    job = _job(tmp_path)
    fp = fingerprint(job)
    import os

    os.utime(job.scan, (1, 1))
    assert fingerprint(job) == fp
    assert fingerprint(job, {"max_iterations": 3}) != fp
    with open(job.scan, "a") as fh:
        fh.write("x")
    assert fingerprint(job) != fp


def test_redo_reasons(tmp_path):
    job = _job(tmp_path)
    fp = fingerprint(job)
    assert redo_reason(job, fp, None) == "new scan"
    assert redo_reason(job, fp, {"ok": True, "fingerprint": fp}) == "its model folder is missing"
    _model(job)
    assert redo_reason(job, fp, {"ok": True, "fingerprint": fp}) is None
    assert redo_reason(job, fp, {"ok": False, "code": "NON_CONVERGENCE", "fingerprint": fp}) == \
        "it failed before (NON_CONVERGENCE)"
    assert redo_reason(job, fp, {"ok": True, "fingerprint": "other"}) == "its inputs or parameters changed"
    assert redo_reason(job, fp, None) == "not in the journal"
    _model(job, fp)  # finished just before a kill: the model's report knows, the journal does not
    assert redo_reason(job, fp, None) is None


def test_a_rerun_keeps_complete_models_and_journals_without_dask(tmp_path, monkeypatch):
    jobs = [_job(tmp_path, n) for n in "ab"]
    for j in jobs:
        _model(j, fingerprint(j))
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if Dask were not installed
    notes: list[str] = []
    res = run_batch(jobs, journal=tmp_path / "out" / "batch.json", on_note=notes.append)
    assert all(r.ok and r.skipped for r in res)
    assert any("Dask is not installed" in n for n in notes)
    rows = read_journal(tmp_path / "out" / "batch.json")
    assert set(rows) == {j.scan for j in jobs} and all(r["skipped"] for r in rows.values())


def test_a_second_batch_on_the_same_output_is_refused(tmp_path):
    import fcntl

    from anatoface.errors import InputError

    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".anatoface-batch.lock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        with pytest.raises(InputError, match="another batch is running"):
            run_batch([_job(tmp_path)], scheduler="serial", journal=out / "batch.json")


def test_temp_folders_of_killed_runs_are_recognised_and_removed(tmp_path):
    (tmp_path / ".face-abcd1234").mkdir()
    (tmp_path / ".face-abcd1234" / "model.npz").write_bytes(b"x")
    (tmp_path / ".face-old-zz99yy88").mkdir()
    (tmp_path / ".face-old-zz99yy88" / "x").mkdir()
    (tmp_path / ".face-mine0000").mkdir()
    (tmp_path / ".face-mine0000" / "thesis.tex").write_text("keep")  # not an output's file: left alone
    (tmp_path / ".face-abcd1234x").mkdir()  # not the pattern
    assert stale_temporaries(tmp_path / "face") == []  # fresh: maybe another run's, still writing
    gone = remove_stale_temporaries(tmp_path / "face", min_age_s=0)
    assert sorted(p.name for p in gone) == [".face-abcd1234", ".face-old-zz99yy88"]
    assert (tmp_path / ".face-mine0000").is_dir() and (tmp_path / ".face-abcd1234x").is_dir()


def test_a_worker_without_the_data_is_told_that_workers_need_it(tmp_path, prototype):
    """ASSET_UNAVAILABLE on a worker names the fix: ANATOFACE_DATA in every worker's environment."""
    import os
    import subprocess

    from anatoface.io import write_landmarks_json, write_ply

    s = prototype.skin
    write_ply(tmp_path / "f.ply", s.vertices, s.faces)
    write_landmarks_json(tmp_path / "f.json", {n: s.vertices[i] for n, i in prototype.landmarks.items()})
    code = ("from anatoface.batch import BatchJob, run_job; import sys; "
            f"r = run_job(BatchJob({str(tmp_path / 'f.ply')!r}, {str(tmp_path / 'f.json')!r}, "
            f"{str(tmp_path / 'o')!r}, pictures=False)); print(r.code); print(r.message)")
    (tmp_path / "empty").mkdir()
    env = {**os.environ, "ANATOFACE_DATA": str(tmp_path / "empty")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    code_line, msg = r.stdout.strip().splitlines()[:2]
    assert code_line == "ASSET_UNAVAILABLE", r.stdout + r.stderr
    assert "every batch worker needs the base data" in msg and "ANATOFACE_DATA" in msg


def test_a_retry_in_the_same_run_returns_the_model_that_run_wrote(tmp_path, monkeypatch):
    """A job retried after its worker died with the model written (the result lost): not fitted twice."""
    import anatoface.batch
    from anatoface.batch import run_job

    job = _job(tmp_path)
    fp = fingerprint(job)
    _model(job, fp)
    report = json.loads((tmp_path / "out" / "a" / "report.json").read_text())
    report["meta"]["batch_run"] = "run-1"
    report["scan_to_model_mm"] = {"median": 0.1}
    (tmp_path / "out" / "a" / "report.json").write_text(json.dumps(report))
    calls = []

    def fit(*a, **k):
        calls.append(k["meta"])
        raise anatoface.batch.InputError("fitted")

    monkeypatch.setattr(anatoface.batch, "reconstruct_file", fit)
    r = run_job(job, run_id="run-1")
    assert r.ok and r.reused and not calls and r.report["scan_to_model_mm"] == {"median": 0.1}
    # another run, another fingerprint, or no run id: fitted (here: the fake fit's error)
    for kw, j in (({"run_id": "run-2"}, job), ({}, job), ({"run_id": "run-1"}, BatchJob(job.scan, None, job.output,
                                                                                         units="cm"))):
        r = run_job(j, **kw)
        assert not r.ok and not r.reused and r.message == "fitted", kw
    assert [m.get("batch_run") for m in calls] == ["run-2", None, "run-1"]
