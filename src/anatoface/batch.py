"""Batch reconstruction of many scans on a distributed engine (Dask).

Each scan becomes one task: read scan and landmarks, reconstruct, write its output
folder (atomically). Failures are recorded per scan with the error's code
(``INVALID_INPUT``, ``NON_CONVERGENCE``, ...) and the batch carries on. With no
scheduler address the work runs on a local Dask cluster of single-threaded worker
processes; pass ``scheduler="tcp://host:8786"`` to use an existing cluster spanning
several machines (every worker needs anatoface installed and the scans readable at
the same paths); ``scheduler="processes"`` uses the standard library instead of Dask.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as futures_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import AnatofaceError, InputError
from .fsutil import atomic_path, check_output_dir, resolve
from .io._warn import ScanWarning, UnitsWarning
from .io.landmarks import names_its_points
from .io.scans import SCAN_SUFFIXES, scan_stem, scan_suffix
from .outputs import read_template, reconstruct_file
from .reconstruct import validate_template

log = logging.getLogger(__name__)

LANDMARK_SUFFIXES = (".ljson", ".mrk.json", ".json", ".csv", ".pp", ".fcsv", ".lm3")
#: ``batch.json`` marks itself with this name and version
SUMMARY_FORMAT = "anatoface-batch"
SUMMARY_VERSION = 1



@dataclass(frozen=True)
class BatchJob:
    """One scan to reconstruct.

    Attributes
    ----------
    scan : str
        Scan file path.
    landmarks : str or None
        Landmark file path.
    output : str
        Output folder for this scan.
    units : str or None
        Scan units ({'mm', 'cm', 'm'}) or None for millimetres with a unit check.
    pictures : bool
        Write ``preview.png``/``anatomy.png`` into each model folder.
    landmark_names : tuple of str or None
        Prototype names for the rows of landmark CSV files without names, in file order.
    detect : {'auto', 'on', 'off'}
        Without a landmark file: detect the landmarks on the scan (the detect stage of
        :func:`anatoface.reconstruct`; ``'auto'`` falls back to the landmark-free fit and says so in
        the report's ``detection``, ``'on'`` fails the scan instead).
    """

    scan: str
    landmarks: str | None
    output: str
    units: str | None = None
    pictures: bool = True
    landmark_names: tuple[str, ...] | None = None
    template: str | None = None
    detect: str = "auto"  # landmark detection (issue 29)


@dataclass(frozen=True)
class BatchResult:
    """Outcome of one :class:`BatchJob`.

    Attributes
    ----------
    scan : str
    ok : bool
    code : str or None
        Error code when it failed (``AnatofaceError.code``, or ``INTERNAL`` for a bug).
    message : str or None
    seconds : float
    report : dict
        The reconstruction report (distances, coverage) when it succeeded.
    earlier_output_kept : bool
        It failed, and the scan's output folder still holds the model of an earlier run (a failed
        reconstruction never replaces it); that model is not from this batch.
    warnings : tuple of str
        The library's warnings while this scan was processed (a turned scan, landmarks off the
        scan, a stage at its iteration cap, ...), in the order they came.
    """

    scan: str
    ok: bool
    code: str | None
    message: str | None
    seconds: float
    report: dict = field(default_factory=dict)
    earlier_output_kept: bool = False
    warnings: tuple[str, ...] = ()


_job_local = threading.local()
#: the handler that collects job warnings, installed on the ``anatoface`` logger while any job runs
_job_log_lock = threading.Lock()
_job_log_users = 0


class _JobLog(logging.Handler):
    """Collects the ``anatoface`` warnings of the batch job running in the current thread."""

    def emit(self, record: logging.LogRecord) -> None:
        sink = getattr(_job_local, "sink", None)
        if sink is not None and record.levelno < logging.ERROR:  # errors fail the job: its message
            try:
                sink.append(record.getMessage())
            except Exception:  # pragma: no cover - a malformed log call must not fail the job
                sink.append(str(record.msg))


def in_batch_job() -> bool:
    """Whether the current thread is running a batch job (its warnings go to its :class:`BatchResult`)."""
    return getattr(_job_local, "sink", None) is not None


@contextlib.contextmanager
def _collect_warnings():
    """The ``anatoface`` warnings logged in this thread inside the block, as a list.

    Every job's warnings then reach the caller with the scan they belong to, from worker
    processes too, where they would otherwise print on the worker's stderr without it. The
    collecting handler is on the ``anatoface`` logger only while a job runs (so Python's
    last-resort printing of unhandled warnings is back afterwards); handlers the caller
    configured see every warning as before.
    """
    global _job_log_users
    logger = logging.getLogger("anatoface")
    with _job_log_lock:
        if _job_log_users == 0:
            logger.addHandler(_JobLog(level=logging.WARNING))
        _job_log_users += 1
    sink: list[str] = []
    outer = getattr(_job_local, "sink", None)
    _job_local.sink = sink
    try:
        yield sink
    finally:
        _job_local.sink = outer
        with _job_log_lock:
            _job_log_users -= 1
            if _job_log_users == 0:
                for h in [h for h in logger.handlers if isinstance(h, _JobLog)]:
                    logger.removeHandler(h)


def find_landmarks(scan: Path) -> Path | None:
    """The landmark file beside a scan with the same stem (``.ljson``, ``.mrk.json``, ``.json``, ``.csv``,
    ``.pp``, ``.fcsv``, Bosphorus ``.lm3``)."""
    stem = scan_stem(scan)
    for suf in LANDMARK_SUFFIXES:
        for cand in (scan.with_name(stem + suf), scan.with_name(stem + "_landmarks" + suf),
                     scan.with_name(stem + "Landmarks" + suf)):
            if cand.is_file() and cand != scan:
                return cand
    return None


def plan(scans: Iterable[str | Path], output: str | Path, *, units: str | None = None,
         pictures: bool = True, landmark_names: Sequence[str] | None = None,
         template: str | Path | None = None, detect: str = "auto") -> list[BatchJob]:
    """One job per scan file (folders are searched for scan files), outputs under ``output/<stem>``.

    ``landmark_names`` names the rows of landmark CSV files without names (see :class:`BatchJob`);
    landmark files that name their points (JSON, ``.ljson``, ``.pp``, CSV with a name column) keep
    their names, so one folder can mix both. ``template``: every scan is fitted from this skin
    (:func:`anatoface.outputs.read_template`), checked here once. ``detect``: for the scans
    without a landmark file (:attr:`BatchJob.detect`).

    Raises
    ------
    InputError
        No scans found, two scans with the same stem, ``landmark_names`` while no landmark file is
        a CSV of ``x,y,z`` rows, a ``batch.json`` in ``output`` that is not an earlier summary
        (:func:`check_summary_path`), or a scan's output folder that may not be
        replaced (it holds the scan, or other files: :func:`anatoface.fsutil.check_output_dir`).
    """
    files: list[Path] = []
    for s in scans:
        p = Path(s)
        if p.is_dir():
            files += sorted(q for q in p.iterdir() if scan_suffix(q) in SCAN_SUFFIXES
                            and scan_suffix(q) != ".csv")
        elif p.is_file():
            files.append(p)
        else:
            raise InputError(f"no such scan file or folder: {p}")
    if not files:
        raise InputError("no scan files found")
    stems = [scan_stem(f) for f in files]
    dup = {s for s in stems if stems.count(s) > 1}
    if dup:
        raise InputError(f"several scans share the name(s) {sorted(dup)}; outputs would collide")
    out = Path(output)
    check_summary_path(out / "batch.json")
    tmpl = None
    if template is not None:
        validate_template(read_template(template))
        tmpl = str(resolve(template))
    names = None if landmark_names is None else tuple(landmark_names)
    jobs = []
    for f in files:
        lm = find_landmarks(f)
        # the names are for the CSV files of bare x,y,z rows; files that name their points keep their names
        own = None if lm is None or names_its_points(lm) else names
        jobs.append(BatchJob(str(resolve(f)), None if lm is None else str(resolve(lm)), str(resolve(out / scan_stem(f))),
                             units, pictures, own, tmpl, detect))
    if names is not None and all(j.landmark_names is None for j in jobs):
        raise InputError("--landmark-names (names=) is for landmark CSV files of x,y,z rows and 3D Slicer files "
                         "of generic labels, and no scan here has one (their landmark files name their points, "
                         "or there are none)")
    for job in jobs:  # before any work: a per-scan folder replaces what is there as a whole
        check_output_dir(job.output, kind="model", inputs=[p for p in (job.scan, job.landmarks, job.template) if p])
    return jobs


def run_job(job: BatchJob, config: dict | None = None) -> BatchResult:
    """Reconstruct one scan into its output folder; never raises for a bad scan.

    The library's warnings on the way are collected into :attr:`BatchResult.warnings`
    (they are still passed to the ``anatoface`` logger's other handlers).
    """
    t0 = time.perf_counter()
    with _collect_warnings() as said:
        try:
            with warnings.catch_warnings():
                # the I/O layer logs these warnings too; on a Dask worker the Python warning would
                # print them a second time, with a source line
                warnings.simplefilter("ignore", ScanWarning)
                warnings.simplefilter("ignore", UnitsWarning)
                rec = reconstruct_file(job.scan, job.landmarks, job.output, units=job.units, config=config,
                                       pictures=job.pictures, landmark_names=job.landmark_names,
                                       template=job.template, detect=job.detect)
            return BatchResult(job.scan, True, None, None, time.perf_counter() - t0, rec.report,
                               warnings=tuple(said))
        except AnatofaceError as exc:
            return BatchResult(job.scan, False, exc.code, str(exc), time.perf_counter() - t0,
                               earlier_output_kept=_has_model(job.output), warnings=tuple(said))
        except Exception as exc:  # a bug, recorded with its traceback so the batch goes on
            log.error("internal error on %s:\n%s", job.scan, traceback.format_exc())
            return BatchResult(job.scan, False, "INTERNAL", f"{type(exc).__name__}: {exc}",
                               time.perf_counter() - t0, earlier_output_kept=_has_model(job.output),
                               warnings=tuple(said))


def _has_model(folder: str) -> bool:
    try:
        return (Path(folder) / "model.npz").is_file()
    except OSError:
        return False


def run_batch(jobs: Sequence[BatchJob], *, scheduler: str | None = None, workers: int = 2,
              config: dict | None = None, on_result: Callable[[BatchResult], None] | None = None
              ) -> list[BatchResult]:
    """Run jobs in parallel and return their results in job order.

    Parameters
    ----------
    jobs : sequence of BatchJob
    scheduler : str, optional
        ``None``: a local Dask cluster with ``workers`` single-threaded processes;
        a Dask scheduler address (``tcp://...``) for an existing cluster;
        ``"processes"``: :class:`concurrent.futures.ProcessPoolExecutor` (no Dask);
        ``"serial"``: in this process (debugging).
    workers : int
        Local worker processes.
    config : dict, optional
        Fit parameters (``FitParams`` fields) for every job.
    on_result : callable, optional
        Called as each job finishes (progress reporting).

    Returns
    -------
    list of BatchResult
    """
    if workers < 1:
        raise InputError("`workers` must be at least 1")
    results: dict[int, BatchResult] = {}

    def done(i: int, r: BatchResult) -> None:
        results[i] = r
        if on_result is not None:
            on_result(r)

    if scheduler == "serial":
        for i, j in enumerate(jobs):
            done(i, run_job(j, config))
    elif scheduler == "processes":
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = {ex.submit(run_job, j, config): i for i, j in enumerate(jobs)}
            for f in futures_completed(futs):
                done(futs[f], f.result())
    else:
        try:
            from dask.distributed import Client, LocalCluster, as_completed
        except ImportError as exc:
            raise InputError("Dask is not installed: pip install 'anatoface[batch]', or use "
                             "--scheduler processes") from exc
        cluster = None
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        try:
            futs = client.map(run_job, list(jobs), config=config, pure=False)
            index = {f.key: i for i, f in enumerate(futs)}
            for f in as_completed(futs):
                done(index[f.key], f.result())
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return [results[i] for i in range(len(jobs))]


# --- landmark detection (issue 29)
def detection_outcomes(results: Sequence[BatchResult]) -> tuple[list[str], list[tuple[str, str]]]:
    """The scans whose landmarks were detected, and those where detection fell back, with why.

    Returns
    -------
    detected : list of str
        Scan paths fitted from detected landmarks.
    fell_back : list of (str, str)
        Scan path and reason of each scan fitted without landmarks after detection failed.
    """
    detected, fell_back = [], []
    for r in results:
        det = r.report.get("detection") if r.ok else None
        if det is not None and det.get("status") == "detected":
            detected.append(r.scan)
        elif det is not None:
            fell_back.append((r.scan, str(det.get("reason"))))
    return detected, fell_back
# ---


def summary(results: Sequence[BatchResult]) -> dict[str, Any]:
    """Counts, failures by code and per-scan rows (written as ``batch.json``)."""
    codes: dict[str, int] = {}
    for r in results:
        if not r.ok:
            codes[r.code or "?"] = codes.get(r.code or "?", 0) + 1
    return {"format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, "scans": len(results),
            "ok": sum(r.ok for r in results), "failed_by_code": codes, "results": [r.__dict__ for r in results]}


def check_summary_path(path: str | Path) -> Path:
    """Refuse to write the batch summary over a file that is not an earlier one.

    Raises
    ------
    InputError
        ``path`` exists and is a folder, unreadable, or not a ``batch.json`` that anatoface wrote.
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return path
    try:
        doc = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
    except (OSError, UnicodeDecodeError, ValueError):
        doc = None
    legacy = {"scans", "ok", "failed_by_code", "results"}  # written before the summary had a format name
    if isinstance(doc, dict) and (doc.get("format") == SUMMARY_FORMAT or set(doc) == legacy):
        return path
    raise InputError(f"{path} exists and is not a batch summary anatoface wrote; the batch would overwrite it "
                     "(move it, or choose another -o)")


def write_summary(results: Sequence[BatchResult], path: str | Path) -> Path:
    """Write :func:`summary` as JSON (atomically)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(summary(results), indent=2, default=float))
    return path
