"""A batch of N scans whose main process is SIGKILLed at K random moments and rerun each time (issue 33).

Counts, after the final run: the models, the scans fitted more than once after they had completed
(a refit replaces the model folder, so its ``model.npz`` gets a new inode), and the slowest exit of
the killed batch's worker processes after the kill.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_batch_kills.py --scans 12 --kills 3
--out benchmarks/results_batch_kills.md``
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import _commit  # noqa: E402

sys.path.insert(0, str(HERE.parent / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scans", type=int, default=12)
    ap.add_argument("--kills", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=HERE / "results_batch_kills.md")
    args = ap.parse_args()
    from reliability.procs import descendants, kill_tree, wait_gone

    from anatoface.io import write_landmarks_json, write_ply
    from anatoface.prototype import load_prototype

    rng = random.Random(args.seed)
    p = load_prototype()
    s = p.skin
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "scans"
        d.mkdir()
        for k in range(args.scans):
            v = s.vertices * (1 + 0.005 * k) + [k, -k, 0.5 * k]
            write_ply(d / f"f{k:02d}.ply", v, s.faces)
            write_landmarks_json(d / f"f{k:02d}.json", {n: v[i] for n, i in p.landmarks.items()})
        (Path(tmp) / "quick.toml").write_text('levels = "coarse"\nmax_iterations = 3\n')
        out = Path(tmp) / "out"
        cmd = [sys.executable, "-m", "anatoface", "batch", str(d), "-o", str(out), "--no-pictures",
               "--config", str(Path(tmp) / "quick.toml"), "--scheduler", "processes", "--workers", str(args.workers)]
        inodes: dict[str, set[int]] = {}
        exits: list[float] = []
        runs = []
        t_all = time.perf_counter()

        def observe() -> None:
            for m in out.glob("f*/model.npz"):
                inodes.setdefault(m.parent.name, set()).add(m.stat().st_ino)

        for k in range(args.kills + 1):
            last = k == args.kills  # only the last run's messages are read (a full pipe would stall the others)
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE if last else subprocess.DEVNULL,
                                    text=True)
            t0 = time.perf_counter()
            if k < args.kills:
                delay = rng.uniform(8, 40)
                end = time.perf_counter() + delay
                while time.perf_counter() < end and proc.poll() is None:
                    observe()
                    time.sleep(0.2)
                kids = descendants(proc.pid)
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
                tk = time.perf_counter()
                left = wait_gone(kids, 30)
                exits.append(time.perf_counter() - tk)
                kill_tree(proc.pid)
                runs.append(f"run {k + 1}: SIGKILL after {delay:.1f} s; {len(kids)} processes below it, "
                            f"{'all gone' if not left else f'{len(left)} still alive'} "
                            f"{exits[-1]:.2f} s after the kill")
            else:
                _, err = proc.communicate(timeout=3600)
                runs.append(f"run {k + 1}: to the end in {time.perf_counter() - t0:.0f} s, exit {proc.returncode}")
            observe()
        doc = json.loads((out / "batch.json").read_text())
        models = sorted(m.parent.name for m in out.glob("f*/model.npz"))
        twice = sorted(n for n, ino in inodes.items() if len(ino) > 1)
        temps = sorted(e.name for e in out.iterdir() if e.name.startswith(".f"))
        total = time.perf_counter() - t_all
    lines = [f"# A batch killed {args.kills} times (`benchmarks/bench_batch_kills.py`)", "",
             f"Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_batch_kills.py --scans {args.scans} "
             f"--kills {args.kills} --workers {args.workers} --seed {args.seed} --out benchmarks/results_batch_kills.md`.  ",
             f"Machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}; "
             f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; commit {_commit()}; shared machine "
             "(other jobs running): times are upper bounds.", "",
             f"{args.scans} scans (the prototype, scaled and shifted; quick fit settings), `--scheduler processes "
             f"--workers {args.workers}`, the main process SIGKILLed at {args.kills} random moments (8–40 s into a "
             "run) and the same command rerun each time.", "",
             *[f"- {r}" for r in runs], "",
             "| models at the end | scans in batch.json, ok | fitted again after completing | slowest worker exit after "
             "a kill (s) | temp folders left | total wall (s) |", "|---:|---:|---:|---:|---:|---:|",
             f"| {len(models)} of {args.scans} | {doc['ok']} of {doc['scans']} | {len(twice)} {twice or ''} | "
             f"{max(exits) if exits else 0:.2f} | {len(temps)} | {total:.0f} |", ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
