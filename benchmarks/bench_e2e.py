"""Whole-process speed: ``anatoface reconstruct`` and ``batch`` end to end, vs a MeshMonk script.

Every figure is the wall time of a fresh process, from start to exit, imports included:

* ``anatoface --help``;
* ``anatoface reconstruct SCAN -l LM -o OUT -q``, with the pictures and the page (the default)
  and with ``--no-pictures``, on the sample scan *james* (its iBUG-68 ``james.ljson``) and on
  1-view virtual scans (:mod:`anatoface.synth`, the cases of ``bench_fit.py``: subject
  ``k // 2`` for even ``k``, 640×480 VIVID-like scanner, landmarks with 1 mm noise);
* a MeshMonk script on the same scan and landmarks in the same run: read the scan and the
  landmarks, align the prototype skin to them (Umeyama on the landmarks both have), run
  ``meshmonk.pyramid_register`` with its defaults, write the fitted PLY
  (``python benchmarks/bench_e2e.py --meshmonk SCAN LM OUT`` is that script);
* ``anatoface batch`` of ``--batch`` 1-view virtual scans with ``--no-pictures`` (local Dask
  cluster, 2 workers), in scans per minute.

Each reconstruct figure is the median of ``--repeat`` runs, after one warm-up run that fills the
skull cache (built once per install) and writes the modules' bytecode, as an installed package has
it (the processes get a ``PYTHONPYCACHEPREFIX`` of their own, and ``PYTHONDONTWRITEBYTECODE``, set on
the development machines, is dropped for them; ``--no-bytecode`` keeps the caller's environment). CPU seconds (user + system of the process and its
children) are given beside the wall time: on a shared machine the wall times are upper bounds.

Run (one line; the virtual scans are written to a temporary folder and removed)::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_e2e.py --out benchmarks/results_e2e.md
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import Header, emit  # noqa: E402

#: the sample scan and its iBUG-68 landmarks
JAMES = ("scans/james/james.obj", "scans/james/james.ljson")


def _data() -> Path:
    return Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))


#: environment of the timed processes (set in :func:`main`; None: the caller's)
ENV: dict[str, str] | None = None


def timed(cmd: list[str], *, timeout: float = 900.0) -> tuple[float, float, int]:
    """(wall s, CPU s of the process and its children, exit code) of one run of ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=timeout,
                       env=ENV)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if r.returncode != 0:
        sys.stderr.write(f"{' '.join(cmd)}: exit {r.returncode}\n{r.stderr[-2000:]}\n")
    return wall, cpu, r.returncode


def median_of(cmd: list[str], repeat: int, cleanup: Path | None = None) -> dict:
    runs = []
    for _ in range(repeat):
        if cleanup is not None:
            shutil.rmtree(cleanup, ignore_errors=True)
        runs.append(timed(cmd))
    ok = all(rc == 0 for _, _, rc in runs)
    return {"wall": statistics.median(w for w, _, _ in runs), "cpu": statistics.median(c for _, c, _ in runs),
            "walls": [w for w, _, _ in runs], "ok": ok}


def write_virtual_scans(folder: Path, ks: list[int], seed: int) -> list[tuple[Path, Path]]:
    """Virtual 1-view scans of ``bench_fit.make_case(k)`` as ``v<k>.ply`` + ``v<k>.json``."""
    from bench_fit import make_case

    from anatoface.io.landmarks import write_landmarks_json
    from anatoface.io.writers import write_ply

    out = []
    for k in ks:
        c = make_case(k, seed=seed, landmark_noise_mm=1.0)
        scan, lm = folder / f"v{k:02d}.ply", folder / f"v{k:02d}.json"
        write_ply(scan, c["points"], c["faces"], normals=c["normals"])
        write_landmarks_json(lm, dict(zip(c["lm_names"], c["lm"], strict=True)))
        out.append((scan, lm))
    return out


# --------------------------------------------------------------------------- the MeshMonk script

def meshmonk_script(scan_path: str, lm_path: str, out_path: str) -> None:
    """Read, align the prototype skin on the landmarks, ``pyramid_register`` (defaults), write."""
    import meshmonk

    from anatoface.align import umeyama
    from anatoface.io import IBUG68_TO_PROTOTYPE, read_scan
    from anatoface.io.landmarks import read_landmarks
    from anatoface.io.writers import write_ply
    from anatoface.mesh import vertex_normals
    from anatoface.prototype import load_prototype

    scan = read_scan(scan_path)
    lms = read_landmarks(lm_path)
    if "ibug_00" in lms:
        lms = {name: lms[f"ibug_{i:02d}"] for name, i in IBUG68_TO_PROTOTYPE.items()}
    proto = load_prototype()
    names = [n for n in lms if n in proto.landmarks]
    tv, tf = proto.skin.vertices, proto.skin.faces
    sim = umeyama(tv[[proto.landmarks[n] for n in names]], np.array([lms[n] for n in names]))
    start = sim.scale * tv @ sim.rotation.T + sim.translation
    meshmonk.set_log_level("error")
    ff = np.hstack([start, vertex_normals(start, tf)]).astype(np.float32)
    tn = scan.normals if scan.normals is not None else vertex_normals(scan.vertices, scan.faces)
    tg = np.hstack([scan.vertices, tn]).astype(np.float32)
    res = meshmonk.pyramid_register(
        floating_features=ff, target_features=tg, floating_faces=tf.astype(np.int32),
        target_faces=scan.faces.astype(np.int32), floating_flags=np.ones(len(ff), np.float32),
        target_flags=np.ones(len(tg), np.float32))
    write_ply(out_path, np.asarray(res.aligned_vertices, dtype=np.float64), tf)


# --------------------------------------------------------------------------- the benchmark

def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (median)")
    ap.add_argument("--virtual", type=int, default=1, help="1-view virtual scans timed one by one")
    ap.add_argument("--batch", type=int, default=16, help="1-view virtual scans in the batch run (0: none)")
    ap.add_argument("--workers", type=int, default=2, help="batch --workers")
    ap.add_argument("--no-meshmonk", action="store_true", help="skip the MeshMonk script")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--bytecode", action=argparse.BooleanOptionalAction, default=True,
                    help="write the bytecode in a warm-up run, as an installed package has it (default)")
    ap.add_argument("--out", default=None, help="markdown results file (default: print)")
    ap.add_argument("--meshmonk", nargs=3, metavar=("SCAN", "LM", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.meshmonk:
        meshmonk_script(*args.meshmonk)
        return

    header = Header()
    cli = [sys.executable, "-m", "anatoface"]
    data = _data()
    work = Path(tempfile.mkdtemp(prefix="anatoface-e2e-"))
    global ENV
    if args.bytecode:
        ENV = dict(os.environ)
        ENV.pop("PYTHONDONTWRITEBYTECODE", None)
        ENV["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
    rows: list[tuple[str, str, dict]] = []
    try:
        ks = [2 * i for i in range(max(args.virtual, args.batch))]
        scans = write_virtual_scans(work, ks, args.seed)
        cases = [("james", data / JAMES[0], data / JAMES[1])]
        cases += [(f"virtual {p.stem} (1 view)", p, lm) for p, lm in scans[:args.virtual]]
        out = work / "out"
        timed([*cli, "reconstruct", str(scans[0][0]), "-l", str(scans[0][1]), "-o", str(out), "-q",
               "--no-pictures"])  # warm-up: the skull cache and the bytecode
        if args.bytecode:  # the pictures' modules and the MeshMonk script's too
            timed([*cli, "reconstruct", str(scans[0][0]), "-l", str(scans[0][1]), "-o", str(out), "-q"])
            shutil.rmtree(out, ignore_errors=True)
        helped = median_of([*cli, "--help"], max(args.repeat, 5))
        rows.append(("`anatoface --help`", "", helped))
        for name, scan, lm in cases:
            base = [*cli, "reconstruct", str(scan), "-l", str(lm), "-o", str(out), "-q"]
            rows.append((name, "reconstruct", median_of(base, args.repeat, out)))
            rows.append((name, "reconstruct --no-pictures", median_of([*base, "--no-pictures"], args.repeat, out)))
            if name == "james":  # its 68 iBUG points map to fewer than the 23 landmarks: -l detects the rest too
                rows.append((name, "reconstruct --no-pictures --no-detect",
                             median_of([*base, "--no-pictures", "--no-detect"], args.repeat, out)))
            if not args.no_meshmonk:
                mm = [sys.executable, str(Path(__file__).resolve()), "--meshmonk", str(scan), str(lm),
                      str(work / "meshmonk.ply")]
                rows.append((name, "MeshMonk script", median_of(mm, args.repeat)))
        batch = None
        if args.batch:
            folder = work / "batch-in"
            folder.mkdir()
            for p, lm in scans[:args.batch]:
                os.link(p, folder / p.name)
                os.link(lm, folder / lm.name)
            wall, cpu, rc = timed([*cli, "batch", str(folder), "-o", str(work / "batch-out"), "--no-pictures",
                                   "--workers", str(args.workers)], timeout=3600)
            batch = {"n": args.batch, "wall": wall, "cpu": cpu, "ok": rc == 0, "per_min": 60.0 * args.batch / wall}
    finally:
        shutil.rmtree(work, ignore_errors=True)

    lines = ["# End to end: whole-process time of the command line vs a MeshMonk script", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_e2e.py "
             f"--repeat {args.repeat} --virtual {args.virtual} --batch {args.batch}{'' if args.bytecode else ' --no-bytecode'} "
             "--out benchmarks/results_e2e.md`. "
             "Fresh process per run, imports included"
             f"{' (bytecode written in a warm-up run, as an installed package has it)' if args.bytecode else ' (no bytecode: every module compiled in every run)'}; "
             "median of the runs (the single walls in brackets); "
             "CPU = user + system seconds of the process and its children.", "",
             "| scan | command | median wall (s) | runs (s) | median CPU (s) | vs MeshMonk (wall) |",
             "|---|---|---:|---|---:|---:|"]
    mm_wall = {name: r["wall"] for name, what, r in rows if what == "MeshMonk script"}
    for name, what, r in rows:
        ratio = f"{mm_wall[name] / r['wall']:.1f}×" if name in mm_wall and what != "MeshMonk script" else ""
        flag = "" if r["ok"] else " (failed)"
        lines.append(f"| {name} | {what or '-'}{flag} | {r['wall']:.2f} | "
                     f"{', '.join(f'{w:.2f}' for w in r['walls'])} | {r['cpu']:.2f} | {ratio} |")
    if batch is not None:
        lines += ["", f"`anatoface batch` of {batch['n']} 1-view virtual scans, `--no-pictures`, "
                  f"{args.workers} local Dask workers: {batch['wall']:.1f} s wall, {batch['cpu']:.1f} s CPU, "
                  f"**{batch['per_min']:.1f} scans per minute**{'' if batch['ok'] else ' (some scans failed)'}."]
    lines += ["", "Targets (issue 31): reconstruct median ≤ 2.5 s with pictures and ≤ 2.0 s without, ≥ 8× faster "
              "than the MeshMonk script, `--help` ≤ 0.5 s, batch ≥ 25 scans per minute on 2 cores.", "",
              header.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
