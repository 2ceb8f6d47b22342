"""Paired fresh-process CPU of one ``anatoface`` command: this checkout against a baseline.

On a shared machine the CPU seconds of a whole reconstruction move by a few tenths of a second
from run to run, more than a change to the start of the process gains. Here the two checkouts
run the same command alternately (baseline, this checkout, baseline, ...), each in a fresh
process with its own bytecode (written in a warm-up run of each), and the result is the median
of the per-pair differences besides each checkout's median. Any command works; one that stops
with a user error (exit 2) measures the start of the process (imports, option parsing, checks)::

    git archive 801b9cb src | tar -x -C /tmp/base && \\
    python benchmarks/bench_pairs.py --baseline-src /tmp/base/src --pairs 10 -- \\
        reconstruct missing.obj -l x -o /tmp/out
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run(args: list[str], src: Path, pycache: Path) -> tuple[float, float, int]:
    """CPU (user + system) and wall seconds and the exit status of one fresh ``python -m anatoface`` process."""
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg", PYTHONPYCACHEPREFIX=str(pycache))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "anatoface", *args], env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, wall, r.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-src", type=Path, required=True, help="src folder of the checkout to compare with")
    ap.add_argument("--pairs", type=int, default=8, help="measured pairs (after one warm-up pair)")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="the anatoface arguments (after --)")
    a = ap.parse_args()
    args = a.command[1:] if a.command[:1] == ["--"] else a.command
    trees = {"baseline": a.baseline_src.resolve(), "this checkout": HERE.parent / "src"}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="anatoface-pairs-") as work:
        runs: dict[str, list[tuple[float, float, int]]] = {k: [] for k in trees}
        for i in range(a.pairs + 1):
            for k, src in trees.items():
                r = run(args, src, Path(work) / k.replace(" ", "-"))
                if i:  # the first pair writes the bytecode
                    runs[k].append(r)
    print(f"command: anatoface {' '.join(args)}")
    for k, rs in runs.items():
        print(f"{k}: median CPU {statistics.median(r[0] for r in rs):.3f} s, median wall "
              f"{statistics.median(r[1] for r in rs):.3f} s, exit {sorted({r[2] for r in rs})}; "
              f"CPU runs {', '.join(f'{r[0]:.2f}' for r in rs)}")
    d = [b[0] - n[0] for b, n in zip(runs["baseline"], runs["this checkout"], strict=True)]
    print(f"CPU saved per pair (baseline - this checkout): median {statistics.median(d):.3f} s, "
          f"mean {statistics.mean(d):.3f} s, {sum(x > 0 for x in d)} of {len(d)} pairs positive")
    print(f"1-min load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end (2 cores)")


if __name__ == "__main__":
    main()
