"""A batch under faults: its main process killed, a worker killed, SIGTERM, a real Dask cluster.

Every process is started by the test and stopped by its own pid. The scans are the prototype
(slightly scaled, shifted) with quick fit settings, so each takes seconds, not minutes.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .procs import alive, descendants, kill_tree, wait_gone, wait_journal

pytestmark = [pytest.mark.slow, pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")]

QUICK = 'levels = "coarse"\nmax_iterations = 3\n'


def _make_scans(d: Path, prototype, n: int) -> Path:
    """``n`` quick scans (the prototype slightly scaled and shifted) with their landmark files and a quick config."""
    from anatoface.io import write_landmarks_json, write_ply

    s = prototype.skin
    for k in range(n):
        v = s.vertices * (1 + 0.01 * k) + [k, -k, 0.5 * k]
        write_ply(d / f"f{k}.ply", v, s.faces)
        write_landmarks_json(d / f"f{k}.json", {n: v[i] for n, i in prototype.landmarks.items()})
    (d / "quick.toml").write_text(QUICK)
    return d


@pytest.fixture(scope="module")
def scans(tmp_path_factory, prototype):
    return _make_scans(tmp_path_factory.mktemp("batch-scans"), prototype, 4)


@pytest.fixture(scope="module")
def eight_scans(tmp_path_factory, prototype):
    """The eight scans of issue 32's cluster test."""
    return _make_scans(tmp_path_factory.mktemp("batch-scans-8"), prototype, 8)


def _batch(scans: Path, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "anatoface", "batch", str(scans), "-o", str(out), "--no-pictures",
           "--config", str(scans / "quick.toml"), *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout_s: float = 600) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        kill_tree(proc.pid)
        raise
    return proc.returncode, err


def _rows(out: Path) -> dict[str, dict]:
    doc = json.loads((out / "batch.json").read_text())
    return {Path(r["scan"]).name: r for r in doc["results"]}


def test_sigkill_of_the_main_process_stops_its_workers_and_a_rerun_resumes(scans, tmp_path):
    out = tmp_path / "out"
    proc = _batch(scans, out, "--scheduler", "processes", "--workers", "2")
    try:
        first = wait_journal(out / "batch.json", ok_at_least=1, timeout_s=400, proc=proc)
        kids = descendants(proc.pid)
        assert kids, "the batch should have worker processes"
        _sigkill_and_check_gone(proc, kids)
    finally:
        kill_tree(proc.pid)
    _check_rerun_resumes(scans, out, first, "--scheduler", "processes", "--workers", "2")


def _sigkill_and_check_gone(proc: subprocess.Popen, kids: set[int]) -> None:
    """SIGKILL the batch's main process; none of ``kids`` may outlive it by more than 5 s."""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    t0 = time.monotonic()
    left = wait_gone(kids, 5.0)
    assert not left, f"processes {left} of the batch outlived its killed main process"
    assert time.monotonic() - t0 <= 5.0


def _check_rerun_resumes(scans: Path, out: Path, first: dict, *options: str) -> None:
    """Rerun the batch: finished scans (in the journal ``first``) kept, the rest fitted, every temp folder gone."""
    done_before = {Path(r["scan"]).name for r in first["results"] if r["ok"]}
    code, err = _finish(_batch(scans, out, *options))
    assert code == 0, err
    rows = _rows(out)
    assert len(rows) == 4 and all(r["ok"] for r in rows.values())
    for name in done_before:
        assert rows[name]["skipped"], f"{name} was fitted again after it completed"
    assert all((out / Path(n).stem / "model.npz").is_file() for n in rows)
    assert not [e.name for e in out.iterdir() if e.name.startswith(".f")], "temp folders left behind"


def test_sigterm_stops_the_workers_and_writes_the_journal(scans, tmp_path):
    out = tmp_path / "out"
    proc = _batch(scans, out, "--scheduler", "processes", "--workers", "2")
    try:
        wait_journal(out / "batch.json", ok_at_least=1, timeout_s=400, proc=proc)
        kids = descendants(proc.pid)
        proc.send_signal(signal.SIGTERM)
        code, err = _finish(proc, 30)
        assert code == 128 + signal.SIGTERM, err
        assert "batch stopped by SIGTERM" in err and "Traceback" not in err
        assert not wait_gone(kids, 5.0)
    finally:
        kill_tree(proc.pid)
    doc = json.loads((out / "batch.json").read_text())
    assert doc["ok"] >= 1 and doc["scans"] == 4 and len(doc["pending"]) == 4 - len(doc["results"])


def test_a_killed_worker_costs_only_a_retry(scans, tmp_path):
    out = tmp_path / "out"
    proc = _batch(scans, out, "--scheduler", "processes", "--workers", "1")
    try:
        victim = None
        end = time.monotonic() + 120
        while victim is None and time.monotonic() < end:  # a worker, one second into its scan
            workers = sorted(_workers(proc.pid))
            if not workers:
                time.sleep(0.1)
                continue
            time.sleep(1.0)  # a quick scan takes a few seconds in its own process (imports included)
            try:
                os.kill(workers[0], signal.SIGKILL)
                victim = workers[0]
            except ProcessLookupError:  # it finished first: take the next one
                pass
        assert victim is not None
        code, err = _finish(proc)
    finally:
        kill_tree(proc.pid)
    assert code == 0, err
    rows = _rows(out)
    assert all(r["ok"] for r in rows.values())
    assert sorted(r["attempts"] for r in rows.values()) == [1, 1, 1, 2]
    assert "retrying it in a new one" in err


def _workers(main: int) -> set[int]:
    """The batch's worker processes: the children of its fork server (whose command line they share)."""
    from .procs import children

    servers = [p for p in children(main) if b"forkserver" in _cmdline(p)]
    return set().union(*(children(s) for s in servers)) if servers else set()


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: a `dask worker --preload`: wraps ``anatoface.batch.run_job`` (which the batch's tasks name) to log each
#: job it finishes, and whether it fitted the scan or kept the model this batch had already written
COUNT_FITS = """
import json, os
import anatoface.batch as batch
_run_job = getattr(batch.run_job, "__wrapped__", batch.run_job)  # Dask imports a preload more than once
def run_job(job, config=None, **kw):
    r = _run_job(job, config, **kw)
    with open(os.environ["FITS_LOG"], "a") as fh:
        fh.write(json.dumps({"scan": job.scan, "pid": os.getpid(), "reused": r.reused,
                             "fitted": r.ok and not r.skipped and not r.reused}) + "\\n")
    return r
run_job.__wrapped__ = _run_job
batch.run_job = run_job
"""


def rows_paths(scans: Path) -> list[Path]:
    return sorted(p.resolve() for p in scans.glob("f*.ply"))


def test_a_real_dask_cluster_survives_a_dead_worker(eight_scans, tmp_path):
    """Eight scans on a `dask scheduler` with two `dask worker`s on 127.0.0.1, one killed mid-run: all eight
    models, each scan in the journal once and complete, and none fitted to the end twice (each worker
    logs every fit it finishes through a preload that wraps ``run_job``)."""
    scans = eight_scans
    pytest.importorskip("dask.distributed")
    port = _free_port()
    fits = tmp_path / "fits.log"
    preload = tmp_path / "count_fits.py"
    preload.write_text(COUNT_FITS)
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "3", "FITS_LOG": str(fits)}
    env.pop("ANATOFACE_DATA", None)  # the workers get the data mirror from the jobs (BatchJob.data_dir)
    procs: list[subprocess.Popen] = []
    try:
        sched = subprocess.Popen(["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--dashboard-address", ":0", "--no-show"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        procs.append(sched)
        addr = f"tcp://127.0.0.1:{port}"
        for k in range(2):
            procs.append(subprocess.Popen(["dask", "worker", addr, "--nthreads", "1", "--nworkers", "1",
                                           "--no-dashboard", "--name", f"w{k}", "--preload", str(preload)],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        from dask.distributed import Client

        with Client(addr, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
        out = tmp_path / "out"
        batch = _batch(scans, out, "--scheduler", addr)
        procs.append(batch)
        wait_journal(out / "batch.json", ok_at_least=1, timeout_s=400, proc=batch)
        kill_tree(procs[1].pid)  # one of the two workers dies mid-run
        code, err = _finish(batch)
        assert code == 0, err
        rows = _rows(out)
        assert len(rows) == 8 and all(r["ok"] for r in rows.values())
        assert all((out / Path(n).stem / "model.npz").is_file() for n in rows)
        doc = json.loads((out / "batch.json").read_text())
        assert doc["scans"] == 8 and not doc.get("pending")
        finished = [json.loads(ln) for ln in fits.read_text().splitlines()]
        fitted = collections.Counter(f["scan"] for f in finished if f["fitted"])
        assert max(fitted.values()) == 1, finished  # no scan fitted to the end twice
        # every scan fitted, or (its worker killed between writing the model and logging) its model reused
        done = set(fitted) | {f["scan"] for f in finished if f["reused"]}
        assert done == {str(p) for p in rows_paths(scans)}, finished
    finally:
        for p in reversed(procs):
            kill_tree(p.pid)
            p.wait(10)


def test_a_cluster_worker_without_the_data_is_one_line_and_exit_2_before_any_work(scans, tmp_path):
    """A `dask worker` whose ANATOFACE_DATA is an empty folder: `batch --scheduler` stops before it
    creates the output folder, in one line that names the worker and the fix."""
    pytest.importorskip("dask.distributed")
    port = _free_port()
    (tmp_path / "empty").mkdir()
    env = {**os.environ, "ANATOFACE_DATA": str(tmp_path / "empty")}
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen(["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--dashboard-address", ":0", "--no-show"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        addr = f"tcp://127.0.0.1:{port}"
        procs.append(subprocess.Popen(["dask", "worker", addr, "--nthreads", "1", "--nworkers", "1",
                                       "--no-dashboard", "--name", "nodata"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        from dask.distributed import Client

        with Client(addr, timeout=60) as c:
            c.wait_for_workers(1, timeout=120)
        out = tmp_path / "out"
        code, err = _finish(_batch(scans, out, "--scheduler", addr), timeout_s=300)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
        assert "1 of 1 Dask workers cannot load the base data" in lines[0] and "ANATOFACE_DATA" in lines[0], err
        assert not out.exists()
    finally:
        for p in reversed(procs):
            kill_tree(p.pid)
            p.wait(10)


# --- the default scheduler: a local Dask cluster (LocalCluster) started by the batch itself
def _default_batch_running(scans: Path, out: Path) -> tuple[subprocess.Popen, dict, set[int]]:
    """``anatoface batch`` with no ``--scheduler``, once its journal records a finished scan.

    Returns the process, that journal, and every process below it then (the cluster's workers).
    """
    pytest.importorskip("dask.distributed")
    proc = _batch(scans, out, "--workers", "2")
    first = wait_journal(out / "batch.json", ok_at_least=1, timeout_s=400, proc=proc)
    kids = descendants(proc.pid)
    assert kids, "the local Dask cluster should have worker processes"
    return proc, first, kids


def test_default_scheduler_sigkill_leaves_no_process_and_a_rerun_resumes(scans, tmp_path):
    out = tmp_path / "out"
    proc, first, kids = _default_batch_running(scans, out)
    try:
        _sigkill_and_check_gone(proc, kids)
    finally:
        kill_tree(proc.pid)
        for p in alive(kids):
            kill_tree(p)
    json.loads((out / "batch.json").read_text())  # still valid JSON after the kill
    _check_rerun_resumes(scans, out, first, "--workers", "2")


def test_default_scheduler_sigterm_stops_the_cluster_and_writes_the_journal(scans, tmp_path):
    out = tmp_path / "out"
    proc, _, kids = _default_batch_running(scans, out)
    try:
        proc.send_signal(signal.SIGTERM)
        code, err = _finish(proc, 30)
        assert code == 128 + signal.SIGTERM, err
        assert "batch stopped by SIGTERM" in err and "Traceback" not in err
        assert not wait_gone(kids, 5.0)
    finally:
        kill_tree(proc.pid)
        for p in alive(kids):
            kill_tree(p)
    doc = json.loads((out / "batch.json").read_text())
    assert doc["ok"] >= 1 and doc["scans"] == 4 and len(doc["pending"]) == 4 - len(doc["results"])
