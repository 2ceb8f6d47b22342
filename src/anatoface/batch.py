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
import dataclasses
import hashlib
import json
import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
import traceback
import uuid
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

from .errors import AnatofaceError, InputError
from .fsutil import (
    atomic_path,
    check_output_dir,
    remove_stale_temporaries,
    remove_temporaries,
    resolve,
)
from .io._warn import ScanWarning, UnitsWarning
from .io.landmarks import names_its_points
from .io.scans import SCAN_SUFFIXES, scan_stem, scan_suffix
from .io.structured import load_json
from .mesh.threads import single_threaded_queries
from .outputs import check_output_units, read_template, reconstruct_file
from .prototype import load_prototype
from .reconstruct import validate_template

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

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
        Scan units ({'mm', 'cm', 'm'}) or None: the unit the file's header states (``UNITS=``),
        else millimetres with a unit check.
    pictures : bool
        Write ``preview.png``/``anatomy.png`` into each model folder.
    landmark_names : tuple of str or None
        Prototype names for the rows of landmark CSV files without names, in file order.
    template : str or None
        Skin to fit instead of the prototype's.
    data_dir : str or None
        The base-data mirror (``ANATOFACE_DATA``) of the machine that planned the batch; a
        worker without one of its own uses it when that folder exists there too.
    detect : {'auto', 'on', 'off'}
        Without a landmark file: detect the landmarks on the scan (the detect stage of
        :func:`anatoface.reconstruct`; ``'auto'`` falls back to the landmark-free fit and says so in
        the report's ``detection``, ``'on'`` fails the scan instead). With a file of fewer than the
        prototype's 23 landmarks: complement them with detected ones as ``reconstruct -l`` does
        (:mod:`anatoface.reconstruct.complement`, ADR 027: with ``'auto'`` on scans with a texture or
        vertex colours only; a failed detection leaves the file's landmarks alone).
    theme : {'dark', 'print'}
        Colours of the model folder's ``preview.png`` (:data:`anatoface.viewer.preview.THEMES`).
    vmax : float or None
        Top of ``preview.png``'s skin→scan distance colour scale, mm (> 0); one value for every
        scan makes their pictures comparable (``None``: chosen per scan).
    output_units : {'mm', 'cm', 'm', 'scan'}
        Unit of the coordinates in ``skin.ply`` (``'scan'``: :attr:`units`); ``model.npz`` and
        ``report.json`` stay in mm.
    """

    scan: str
    landmarks: str | None
    output: str
    units: str | None = None
    pictures: bool = True
    landmark_names: tuple[str, ...] | None = None
    template: str | None = None
    data_dir: str | None = None
    detect: str = "auto"  # landmark detection, or the complement of a partial file: 'auto', 'on', 'off' (ADR 012, 027)
    theme: str = "dark"
    vmax: float | None = None
    output_units: str = "mm"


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
    landmarks : {'found', 'complemented', 'detected', 'guessed'}
        Whether a landmark file was found beside the scan (``'complemented'``: and its partial set
        completed by detected landmarks), the landmarks were detected on the scan's image (the
        detect stage), or the fit went without any (landmark-free: the pose is searched and the
        landmarks guessed from the fit).
    attempts : int
        Worker processes the scan took (a worker that dies is replaced and the scan retried once).
    skipped : bool
        A rerun found the scan's model complete and its inputs and parameters unchanged.
    redo_reason : str or None
        Why a rerun fitted the scan again (changed inputs, an earlier failure, a missing model).
    fingerprint : str or None
        SHA-256 of the scan's inputs (file contents) and parameters, kept in the journal.
    reused : bool
        Not fitted again: a retry of the scan (its worker died after writing the model, before
        the result came back) found the model this same batch run had written for these inputs.
    """

    scan: str
    ok: bool
    code: str | None
    message: str | None
    seconds: float
    report: dict = field(default_factory=dict)
    earlier_output_kept: bool = False
    warnings: tuple[str, ...] = ()
    landmarks: str = "found"
    attempts: int = 1
    skipped: bool = False
    redo_reason: str | None = None
    fingerprint: str | None = None
    reused: bool = False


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
         template: str | Path | None = None, detect: str = "auto", theme: str = "dark",
         vmax: float | None = None, output_units: str = "mm") -> list[BatchJob]:
    """One job per scan file (folders are searched for scan files), outputs under ``output/<stem>``.

    ``landmark_names`` names the rows of landmark CSV files without names (see :class:`BatchJob`);
    landmark files that name their points (JSON, ``.ljson``, ``.pp``, CSV with a name column) keep
    their names, so one folder can mix both. ``template``: every scan is fitted from this skin
    (:func:`anatoface.outputs.read_template`), checked here once. ``detect``: the detection for
    scans without a landmark file, and the complement of partial ones (:attr:`BatchJob.detect`). ``theme``, ``vmax`` and ``output_units``: the
    pictures and the mesh files' unit of every scan's model folder (:class:`BatchJob`).

    Raises
    ------
    InputError
        An unknown ``theme`` or ``output_units``, a ``vmax`` that is not a positive number, no scans found, two scans with the same stem, ``landmark_names`` while no landmark file is
        a CSV of ``x,y,z`` rows, a ``batch.json`` in ``output`` that is not an earlier summary
        (:func:`check_summary_path`), or a scan's output folder that may not be
        replaced (it holds the scan, or other files: :func:`anatoface.fsutil.check_output_dir`).
    """
    from .viewer.theme import check_theme, check_vmax

    check_theme(theme)
    check_output_units(output_units, scan_units=units)
    vmax = check_vmax(vmax)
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
                             units, pictures, own, tmpl, os.environ.get("ANATOFACE_DATA") or None, detect,
                             theme, vmax, output_units))
    if names is not None and all(j.landmark_names is None for j in jobs):
        raise InputError("--landmark-names (names=) is for landmark CSV files of x,y,z rows and 3D Slicer files "
                         "of generic labels, and no scan here has one (their landmark files name their points, "
                         "or there are none)")
    for job in jobs:  # before any work: a per-scan folder replaces what is there as a whole
        check_output_dir(job.output, kind="model", inputs=[p for p in (job.scan, job.landmarks, job.template) if p])
    return jobs


def _report_meta(folder: str) -> tuple[dict, dict] | None:
    """A model folder's report.json and its ``meta`` record (None where either is missing or unusable)."""
    try:
        report = load_json(Path(folder) / "report.json")
    except (OSError, ValueError):
        return None
    meta = report.get("meta") if isinstance(report, dict) else None
    return (report, meta) if isinstance(meta, dict) else None


def _written_in_run(folder: str, run_id: str, fp: str) -> dict | None:
    """The report of the complete model that batch run ``run_id`` wrote into ``folder`` for fingerprint ``fp``."""
    found = _report_meta(folder) if _has_model(folder) else None
    if found is not None and found[1].get("batch_run") == run_id and found[1].get("batch_fingerprint") == fp:
        return found[0]
    return None


def run_job(job: BatchJob, config: dict | None = None, *, run_id: str | None = None) -> BatchResult:
    """Reconstruct one scan into its output folder; never raises for a bad scan.

    The library's warnings on the way are collected into :attr:`BatchResult.warnings`
    (they are still passed to the ``anatoface`` logger's other handlers).

    ``run_id`` names the batch run (:func:`run_batch` makes one per call) in the model's
    ``report.json``: a retry of the job in the same run (its worker died after writing the model,
    before the result came back) finds that model and returns it (:attr:`BatchResult.reused`)
    instead of fitting the scan twice.
    """
    t0 = time.perf_counter()
    lm = "found" if job.landmarks else "guessed"
    fp = fingerprint(job, config)
    done_before = None if run_id is None else _written_in_run(job.output, run_id, fp)
    if done_before is not None:
        lm = _landmark_outcome(lm, done_before)
        return BatchResult(job.scan, True, None, None, time.perf_counter() - t0, done_before, landmarks=lm,
                           fingerprint=fp, reused=True)
    _use_data_dir(job.data_dir)
    # one scan per worker process and core: a k-d tree query's own threads would only compete with the
    # other workers' scans for the cores (the same answers, less CPU)
    with _collect_warnings() as said, single_threaded_queries():
        try:
            with warnings.catch_warnings():
                # the I/O layer logs these warnings too; on a Dask worker the Python warning would
                # print them a second time, with a source line
                warnings.simplefilter("ignore", ScanWarning)
                warnings.simplefilter("ignore", UnitsWarning)
                rec = reconstruct_file(job.scan, job.landmarks, job.output, units=job.units, config=config,
                                       pictures=job.pictures, landmark_names=job.landmark_names,
                                       template=job.template,
                                       # without a landmark file: the detect stage; with a partial file's set:
                                       # its complement, as reconstruct -l (ADR 027)
                                       detect=job.detect,
                                       meta={"batch_fingerprint": fp, **({"batch_run": run_id} if run_id else {})},
                                       theme=job.theme, vmax=job.vmax, output_units=job.output_units)
            lm = _landmark_outcome(lm, rec.report)
            return BatchResult(job.scan, True, None, None, time.perf_counter() - t0, rec.report,
                               warnings=tuple(said), landmarks=lm, fingerprint=fp)
        except AnatofaceError as exc:
            msg = str(exc)
            if exc.code == "ASSET_UNAVAILABLE":
                msg += f" (on {socket.gethostname()}: every batch worker needs the base data; {_data_fix(job.data_dir)})"
            return BatchResult(job.scan, False, exc.code, msg, time.perf_counter() - t0,
                               earlier_output_kept=_has_model(job.output), warnings=tuple(said), landmarks=lm,
                               fingerprint=fp)
        except Exception as exc:  # a bug, recorded with its traceback so the batch goes on
            log.error("internal error on %s:\n%s", job.scan, traceback.format_exc())
            return BatchResult(job.scan, False, "INTERNAL", f"{type(exc).__name__}: {exc}",
                               time.perf_counter() - t0, earlier_output_kept=_has_model(job.output),
                               warnings=tuple(said), landmarks=lm, fingerprint=fp)


def _landmark_outcome(lm: str, report: dict) -> str:
    """:attr:`BatchResult.landmarks` of a fitted scan: ``lm`` (``'found'`` or ``'guessed'``) after its report's
    detection (``'detected'`` for a scan without a landmark file, ``'complemented'`` for a file's partial set)."""
    det = report.get("detection") or {}
    if det.get("status") != "detected":
        return lm
    return "complemented" if lm == "found" else "detected"


def _use_data_dir(data_dir: str | None) -> None:
    """On a worker without ``ANATOFACE_DATA``: the planning machine's mirror ``data_dir``, when it is readable here."""
    if data_dir and not os.environ.get("ANATOFACE_DATA") and Path(data_dir).is_dir():
        os.environ["ANATOFACE_DATA"] = data_dir


def _data_fix(data_dir: str | None) -> str:
    """What to do about a batch worker without the base data (the messages' fix)."""
    return ("set ANATOFACE_DATA in each worker's environment to a copy of the mirror"
            + (f", or make {data_dir} readable there" if data_dir else ""))


def _has_model(folder: str) -> bool:
    try:
        return (Path(folder) / "model.npz").is_file()
    except OSError:
        return False


def _file_digest(path: str | None) -> str | None:
    if not path:
        return None
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


#: the :class:`BatchJob` fields of the model folder's looks, at their defaults (left out of the fingerprint)
_DEFAULT_LOOKS = {f.name: f.default for f in dataclasses.fields(BatchJob)
                  if f.name in ("theme", "vmax", "output_units", "detect")}


def fingerprint(job: BatchJob, config: dict | None = None) -> str:
    """SHA-256 of what a scan's model depends on: the input files' contents and the parameters.

    The scan, landmark and template files are hashed by content (a copy or a ``touch`` does not
    count as a change); the parameters are the fit configuration, units, pictures, landmark
    names, the anatoface version and, when they differ from the defaults, the detection mode, the
    pictures' theme and colour range and the mesh files' unit (so a model folder of earlier defaults is
    kept as it was).
    """
    from . import __version__

    doc = {"scan": _file_digest(job.scan), "landmarks": _file_digest(job.landmarks),
           "template": _file_digest(job.template) if job.template and Path(job.template).is_file() else job.template,
           "units": job.units, "pictures": job.pictures, "landmark_names": job.landmark_names,
           "config": config or {}, "version": __version__}
    looks = {"theme": job.theme, "vmax": job.vmax, "output_units": job.output_units, "detect": job.detect}
    doc.update({k: v for k, v in looks.items() if v != _DEFAULT_LOOKS[k]})
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def read_journal(path: str | Path) -> dict[str, dict]:
    """The rows of an earlier ``batch.json`` by scan path (empty when there is none or it is unusable)."""

    path = Path(path)
    try:
        doc = load_json(path) if path.is_file() else None
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), list):
        return {}
    return {str(r["scan"]): r for r in doc["results"] if isinstance(r, dict) and "scan" in r}


def _model_fingerprint(folder: str) -> str | None:
    """The ``batch_fingerprint`` a model folder's report.json records (a scan finished just before a kill)."""
    found = _report_meta(folder)
    fp = None if found is None else found[1].get("batch_fingerprint")
    return fp if isinstance(fp, str) else None


def redo_reason(job: BatchJob, fp: str, row: dict | None) -> str | None:
    """Why ``job`` must be fitted (again), or None when its complete model can be kept.

    A model is kept when ``model.npz`` is in its folder and either the journal's row for the
    scan, or the model's own report (written before the journal, so a kill between the two
    loses nothing), records the same fingerprint.
    """
    if not _has_model(job.output):
        return "new scan" if row is None else "its model folder is missing"
    if row is not None and row.get("ok") and row.get("fingerprint") == fp:
        return None
    if _model_fingerprint(job.output) == fp:
        return None
    if row is None:
        return "not in the journal"
    if not row.get("ok"):
        return f"it failed before ({row.get('code')})"
    return "its inputs or parameters changed"


class BatchInterrupted(AnatofaceError):
    """The batch was stopped by SIGTERM or SIGINT (the journal holds every scan finished so far)."""

    code = "INVALID_INPUT"

    def __init__(self, signum: int, done: int, total: int) -> None:
        name = signal.Signals(signum).name
        super().__init__(f"batch stopped by {name} after {done} of {total} scans; rerun the same command to "
                         "resume (finished scans are kept)")
        self.signum = signum


class _Stop(BaseException):
    def __init__(self, signum: int) -> None:
        self.signum = signum


@contextlib.contextmanager
def _stop_on_signals():
    """SIGTERM and SIGINT raise :class:`_Stop` in the main thread (then the old handlers are back)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise _Stop(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _worker_main(job: BatchJob, config: dict | None, watch, out, run_id: str | None = None) -> None:
    """A worker process: one job; it stops at once when the batch's main process is gone."""

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process decides; it sends SIGTERM

    def on_term(signum, frame):
        remove_temporaries()
        os._exit(128 + signum)

    signal.signal(signal.SIGTERM, on_term)

    def watchdog():
        try:
            watch.recv_bytes()  # never sent: returns (EOFError) only when the main process has died
        except (EOFError, OSError):
            pass
        remove_temporaries()
        os._exit(1)

    threading.Thread(target=watchdog, daemon=True).start()
    out.send(run_job(job, config, run_id=run_id))
    out.close()


def _run_processes(todo: list[tuple[int, BatchJob]], config: dict | None, workers: int, retries: int,
                   done: Callable[[int, BatchResult], None], run_id: str | None = None) -> None:
    """Each job in a fresh worker process (at most ``workers`` at once); a dead worker fails only its job.

    Workers start from a fork server (a clean process, not a copy of this one), so that each one
    holds the only copy of its watch pipe: when this process dies, even by SIGKILL, every
    worker's pipe reaches EOF and the worker exits within a moment.
    """

    methods = mp.get_all_start_methods()
    ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
    queue = list(todo)
    tries: dict[int, int] = {}
    running: dict[Any, tuple[int, BatchJob, Any, Any, Any]] = {}  # sentinel -> (i, job, proc, result conn, watch)
    try:
        while queue or running:
            while queue and len(running) < workers:
                i, job = queue.pop(0)
                tries[i] = tries.get(i, 0) + 1
                watch_r, watch_w = ctx.Pipe(duplex=False)
                res_r, res_w = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_worker_main, args=(job, config, watch_r, res_w, run_id), daemon=False,
                                   name=f"anatoface-batch-{i}")
                proc.start()
                watch_r.close()
                res_w.close()
                running[proc.sentinel] = (i, job, proc, res_r, watch_w)
            ready = wait(list(running), timeout=1.0)
            for sentinel in ready:
                i, job, proc, res_r, watch_w = running.pop(sentinel)
                result = None
                with contextlib.suppress(EOFError, OSError):
                    if res_r.poll():
                        result = res_r.recv()
                proc.join(5)
                res_r.close()
                watch_w.close()
                if isinstance(result, BatchResult):
                    done(i, dataclasses.replace(result, attempts=tries[i]))
                elif tries[i] <= retries:
                    log.warning("%s: its worker process died (%s); retrying it in a new one",
                                Path(job.scan).name, _exit_text(proc.exitcode))
                    queue.append((i, job))
                else:
                    done(i, BatchResult(job.scan, False, "WORKER_LOST",
                                        f"its worker process died ({_exit_text(proc.exitcode)}) "
                                        f"{tries[i]} times; the scan may need more memory than a worker has",
                                        0.0, earlier_output_kept=_has_model(job.output),
                                        landmarks="found" if job.landmarks else "guessed",
                                        attempts=tries[i], fingerprint=fingerprint(job, config)))
    finally:  # stopped (a signal) or failed: no worker outlives the batch
        for _, _, proc, _res, _watch in running.values():
            with contextlib.suppress(OSError):
                proc.terminate()
        for _, _, proc, res_r, watch_w in running.values():
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join(2)
            res_r.close()
            watch_w.close()


def _exit_text(code: int | None) -> str:
    if code is not None and code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


def _data_problem(data_dir: str | None) -> str | None:
    """On a worker: ``None`` when the base data loads there, else why not (one line)."""
    _use_data_dir(data_dir)
    try:
        _ = load_prototype().skull  # skin, landmarks and skull: the assets every reconstruction reads
    except AnatofaceError as exc:
        if exc.code != "ASSET_UNAVAILABLE":
            raise
        return " ".join(str(exc).split())
    return None


def check_workers_data(scheduler: str, data_dir: str | None = None, *, timeout_s: float = 60.0) -> int:
    """Before any work: every worker of the Dask cluster at ``scheduler`` can load the base data.

    Each worker loads the prototype (skin, landmarks, skull) once, as its first scan would (the
    result stays cached there for its scans).

    Parameters
    ----------
    scheduler : str
        The scheduler's address (``tcp://host:8786``).
    data_dir : str, optional
        The mirror the jobs carry (:attr:`BatchJob.data_dir`): a worker without ``ANATOFACE_DATA``
        uses it when that folder exists there.
    timeout_s : float
        Seconds to wait for the scheduler.

    Returns
    -------
    int
        The number of workers checked.

    Raises
    ------
    InputError
        Some worker cannot load the data, or the check fails there (another anatoface version, a
        missing dependency): how many, the first one's address and reason, and the fix.
    OSError
        The scheduler does not answer.
    """
    from dask.distributed import Client

    with Client(scheduler, timeout=timeout_s) as client:
        said = client.run(_data_problem, data_dir, on_error="return")  # a worker's exception is its reason
    said = {w: (" ".join(f"{type(why).__name__}: {why}".split()) if isinstance(why, BaseException) else why)
            for w, why in said.items()}
    bad = sorted((w, why) for w, why in said.items() if why)
    if bad:
        w, why = bad[0]
        raise InputError(f"{len(bad)} of {len(said)} Dask workers cannot load the base data (first: {w}: {why}); "
                         f"every batch worker needs it: {_data_fix(data_dir)}")
    return len(said)


#: Dask settings of the local cluster (:func:`run_batch` without a scheduler), which serves no dashboard:
#: no statistical profiler (each worker would sample its running scan's stack every 10 ms for the
#: dashboard's profile page) and the event loops' health ticks every second instead of every 20 ms
#: (a loop blocked beyond ``distributed.admin.tick.limit``, 3 s, is still warned about)
LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s"}


def _run_dask(todo: list[tuple[int, BatchJob]], config: dict | None, scheduler: str | None, workers: int,
              done: Callable[[int, BatchResult], None], note: Callable[[str], None],
              run_id: str | None = None) -> None:
    import dask
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        # the cluster's worker processes exit when this process dies, even by SIGKILL: Dask spawns each
        # with a pipe only this process holds and exits it at EOF (tests/reliability/test_batch_faults.py).
        # The settings reach the workers: each nanny hands its config to the worker process it starts
        with dask.config.set(LOCAL_CLUSTER_CONFIG):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
        link = getattr(client, "dashboard_link", None)
        if link and "status" in str(link):
            note(f"Dask dashboard: {link}")
    try:
        jobs = [j for _, j in todo]
        futs = client.map(run_job, jobs, config=config, run_id=run_id, pure=False)
        index = {f.key: k for k, f in enumerate(futs)}
        for f in as_completed(futs):
            k = index[f.key]
            i, job = todo[k]
            try:
                r = f.result()
            except Exception as exc:  # KilledWorker: the scheduler lost workers on this task (it retried it)
                r = BatchResult(job.scan, False, "WORKER_LOST", f"the Dask workers running it died "
                                f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})", 0.0,
                                earlier_output_kept=_has_model(job.output),
                                landmarks="found" if job.landmarks else "guessed",
                                fingerprint=fingerprint(job, config))
            done(i, r)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_batch(jobs: Sequence[BatchJob], *, scheduler: str | None = None, workers: int = 2,
              config: dict | None = None, on_result: Callable[[BatchResult], None] | None = None,
              journal: str | Path | None = None, retries: int = 1,
              on_note: Callable[[str], None] | None = None) -> list[BatchResult]:
    """Run jobs in parallel and return their results in job order; resumable, and safe under kills.

    Parameters
    ----------
    jobs : sequence of BatchJob
    scheduler : str, optional
        ``None``: a local Dask cluster with ``workers`` single-threaded processes (local
        processes, with a note, when Dask is not installed); a Dask scheduler address
        (``tcp://...``) for an existing cluster; ``"processes"``: one fresh local process per
        scan (no Dask); ``"serial"``: in this process (debugging).
    workers : int
        Local worker processes.
    config : dict, optional
        Fit parameters by their flat names (:class:`anatoface.params.FlatParams` fields) for every job.
    on_result : callable, optional
        Called as each job finishes, or is kept from an earlier run (progress reporting).
    journal : path, optional
        The batch's ``batch.json``: read first (scans whose model is complete and whose inputs
        and parameters are unchanged are kept, :func:`redo_reason`), then rewritten
        atomically as each scan finishes, so that a kill at any moment leaves it true.
    retries : int
        How many times a scan whose worker process died is tried again (``"processes"``; Dask
        retries by its own ``allowed-failures``).
    on_note : callable, optional
        Called with one-line notes (no Dask, the dashboard address).

    Returns
    -------
    list of BatchResult

    Raises
    ------
    BatchInterrupted
        SIGTERM or SIGINT: the workers are stopped and the journal written first.
    """
    if workers < 1:
        raise InputError("`workers` must be at least 1")
    note = on_note or (lambda text: log.warning("%s", text))
    results: dict[int, BatchResult] = {}
    run_id = uuid.uuid4().hex  # in each model's report.json: a retry in this run finds its model, not refits it
    prior = read_journal(journal) if journal is not None else {}
    lock = _lock(journal) if journal is not None else contextlib.nullcontext()

    def write() -> None:
        if journal is not None:
            pending = [j.scan for i, j in enumerate(jobs) if i not in results]
            write_summary([results[i] for i in sorted(results)], journal, pending=pending)

    def done(i: int, r: BatchResult) -> None:
        if i in reasons and not r.skipped:
            r = dataclasses.replace(r, redo_reason=reasons[i])
        results[i] = r
        write()
        if on_result is not None:
            on_result(r)

    with lock, _stop_on_signals():
        try:

            todo: list[tuple[int, BatchJob]] = []
            reasons: dict[int, str] = {}
            for i, j in enumerate(jobs):
                remove_stale_temporaries(j.output, min_age_s=0)  # a killed run's, beside this scan's model
                fp = fingerprint(j, config)
                why = redo_reason(j, fp, prior.get(j.scan)) if journal is not None else "new scan"
                if why is None:
                    row = prior.get(j.scan) or {}
                    done(i, BatchResult(j.scan, True, None, None, 0.0, row.get("report") or {},
                                        landmarks=row.get("landmarks", "found" if j.landmarks else "guessed"),
                                        skipped=True, fingerprint=fp))
                else:
                    reasons[i] = why
                    todo.append((i, j))
            write()
            if scheduler is None:
                try:
                    import dask.distributed  # noqa: F401
                except ImportError:
                    note(f"Dask is not installed: running on {workers} local processes "
                         "(pip install 'anatoface[batch]' for Dask)")
                    scheduler = "processes"
            if scheduler == "serial":
                for i, j in todo:
                    done(i, run_job(j, config))
            elif scheduler == "processes":
                _run_processes(todo, config, workers, retries, done, run_id)
            elif todo:
                _run_dask(todo, config, scheduler, workers, done, note, run_id)
        except _Stop as stop:
            write()
            raise BatchInterrupted(stop.signum, len(results), len(jobs)) from None
    return [results[i] for i in range(len(jobs))]


@contextlib.contextmanager
def _lock(journal: str | Path):
    """One batch at a time on an output folder (an advisory lock, released when the process dies)."""
    path = Path(journal).parent / ".anatoface-batch.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    fh = open(path, "a+")  # noqa: SIM115 - held for the whole batch
    try:
        try:
            if fcntl is not None:  # (not on Windows: no lock there)
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(f"another batch is running on {path.parent} (it holds {path.name})") from None
        yield
    finally:
        fh.close()


# --- landmark detection (ADR 012): which scans were fitted from detected landmarks
def detection_outcomes(results: Sequence[BatchResult], *, complements: bool = False
                       ) -> tuple[list[str], list[tuple[str, str]]]:
    """The scans whose landmarks were detected, and those where detection fell back, with why.

    Parameters
    ----------
    results : sequence of BatchResult
    complements : bool
        False: the scans without a landmark file (detected, or fitted landmark-free after the
        detection failed). True: those whose landmark file had a partial set (complemented by
        detected landmarks, or fitted from the file's alone after the detection failed).

    Returns
    -------
    detected : list of str
        Scan paths fitted from detected landmarks (``complements``: from the file's and detected ones).
    fell_back : list of (str, str)
        Scan path and reason of each scan whose detection failed.
    """
    detected, fell_back = [], []
    for r in results:
        det = r.report.get("detection") if r.ok else None
        if det is not None and ("complement" in det) != complements:  # None where a complement fell back
            continue
        if det is not None and det.get("status") == "detected":
            detected.append(r.scan)
        elif det is not None:
            fell_back.append((r.scan, str(det.get("reason"))))
    return detected, fell_back
# ---


def summary(results: Sequence[BatchResult], *, pending: Sequence[str] = ()) -> dict[str, Any]:
    """Counts, failures by code and per-scan rows (written as ``batch.json``); ``pending``: scans not done yet."""
    codes: dict[str, int] = {}
    for r in results:
        if not r.ok:
            codes[r.code or "?"] = codes.get(r.code or "?", 0) + 1
    return {"format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, "scans": len(results) + len(pending),
            "ok": sum(r.ok for r in results), "failed_by_code": codes, "pending": list(pending),
            "results": [r.__dict__ for r in results]}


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

        doc = load_json(path) if path.is_file() else None
    except (OSError, ValueError):
        doc = None
    legacy = {"scans", "ok", "failed_by_code", "results"}  # written before the summary had a format name
    if isinstance(doc, dict) and (doc.get("format") == SUMMARY_FORMAT or set(doc) == legacy):
        return path
    raise InputError(f"{path} exists and is not a batch summary anatoface wrote; the batch would overwrite it "
                     "(move it, or choose another -o)")


def write_summary(results: Sequence[BatchResult], path: str | Path, *, pending: Sequence[str] = ()) -> Path:
    """Write :func:`summary` as JSON (atomically: a kill leaves the previous version or this one)."""

    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(summary(results, pending=pending), indent=2, default=float))
    return path
