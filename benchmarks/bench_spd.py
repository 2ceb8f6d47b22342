"""The skin fit's implicit solves on james: qdldl or CHOLMOD (cvxopt, the ``fast`` extra) for each level (issue 31).

Fits james (``reconstruct`` with ``-l james.ljson``, in this process; :func:`bench_pcg.capture`) and
records every system the implicit skin solver factorises. Then, per level, it replays them through
:class:`anatoface.skin.spd.SpdFactor` two ways, ``--repeat`` times, interleaved: qdldl
(``backend='qdldl'``: numeric refactorisation, one solve per column) and CHOLMOD (supernodal LLᵀ,
numeric refactorisation, the three columns in one solve; forced on every level here, whatever
:data:`~anatoface.skin.spd.CHOLMOD_MIN_ROWS` says). It prints the median CPU seconds of both (process
CPU, all threads) and the largest difference of the solutions.

Run::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_spd.py --out benchmarks/results_spd.md
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import Header, emit  # noqa: E402
from bench_pcg import capture  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="replays per way (median)")
    ap.add_argument("--out", default=None, help="markdown results file (default: print)")
    args = ap.parse_args()
    import anatoface.skin.spd as spd

    if not spd.cholmod_available():
        sys.exit("bench_spd: CHOLMOD needs cvxopt (pip install 'anatoface[fast]')")
    data = Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))
    header = Header()
    recs = capture(data)
    levels = sorted({r["level"] for r in recs})
    lines = ["# The skin fit's implicit solves on james: qdldl or CHOLMOD", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_spd.py --out "
             "benchmarks/results_spd.md`. The systems of one james fit (`-l james.ljson`), replayed through "
             f"`SpdFactor` {args.repeat} times each way, interleaved: numeric refactorisation and the solve of the "
             "(V, 3) right-hand side; median process CPU seconds (all threads).", "",
             "| level (vertices) | systems | upper entries | qdldl CPU (s) | CHOLMOD CPU (s) | CHOLMOD / qdldl | "
             "largest difference (mm) |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    saved = spd.CHOLMOD_MIN_ROWS
    try:
        spd.CHOLMOD_MIN_ROWS = 0
        for n in levels:
            sys_n = [r for r in recs if r["level"] == n]
            times: dict[str, list[float]] = {"qdldl": [], "auto": []}
            diff = 0.0
            for _ in range(args.repeat):
                out = {}
                for backend in times:
                    f = spd.SpdFactor(context="bench", backend=backend)
                    c = time.process_time()
                    out[backend] = [(f.factor(r["upper"]), f.solve(r["rhs"]))[1] for r in sys_n]
                    times[backend].append(time.process_time() - c)
                diff = max(float(np.abs(a - b).max()) for a, b in zip(out["qdldl"], out["auto"], strict=True))
            q, c = statistics.median(times["qdldl"]), statistics.median(times["auto"])
            lines.append(f"| {n:,} | {len(sys_n)} | {sys_n[0]['upper'].nnz:,} | {q:.3f} | {c:.3f} | {c / q:.2f} | "
                         f"{diff:.1e} |")
    finally:
        spd.CHOLMOD_MIN_ROWS = saved
    lines += ["", header.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
