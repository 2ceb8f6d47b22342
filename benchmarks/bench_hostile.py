"""How quickly, and in how much memory, the readers refuse hostile files (issue 33).

Each case runs in a fresh Python process, which reports its CPU time, wall time and the growth
of its peak resident memory (``ru_maxrss``) over the baseline measured just before the call.
Also: what the strict ASCII PLY check costs on a large honest file.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_hostile.py --out benchmarks/results_reliability.md``
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import _commit  # noqa: E402

sys.path.insert(0, str(HERE.parent / "tests"))

CASE = r"""
import json, resource, sys, time
from pathlib import Path
kind, path = sys.argv[1], Path(sys.argv[2])
from anatoface.io import read_scan, read_landmarks
from anatoface.io.structured import load_json
fn = {"scan": read_scan, "landmarks": read_landmarks, "json": load_json}[kind]
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
c0, w0 = time.process_time(), time.perf_counter()
try:
    fn(path)
    outcome = "read"
except Exception as exc:
    msg = str(exc).split(" (INPUT_TOO_LARGE")[0]
    outcome = f"{type(exc).__name__}: {msg.split(': ', 1)[-1] if msg.startswith(str(path)) else msg}"
cpu, wall = time.process_time() - c0, time.perf_counter() - w0
grow = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024
print(json.dumps({"cpu": cpu, "wall": wall, "mib": grow, "outcome": outcome}))
"""


def run_case(kind: str, path: Path) -> dict:
    r = subprocess.run([sys.executable, "-c", CASE, kind, str(path)], capture_output=True, text=True, timeout=600)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=HERE / "results_reliability.md")
    args = ap.parse_args()
    from reliability.hostile import billion_laughs, deep_json, gzip_bomb, vrml_def_use_bomb

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        cases = [
            ("gzip bomb .wrl.gz, 16 GiB expanded", "scan", gzip_bomb(d / "bomb.wrl.gz", 16 * 1024)),
            ("VRML, 40 levels of DEF/USE doubling", "scan", vrml_def_use_bomb(d / "bomb.wrl", 40)),
            ("X3D, 40 levels of DEF/USE doubling", "scan", vrml_def_use_bomb(d / "bomb.x3d", 40, x3d=True)),
            ("X3D, billion laughs (entities)", "scan", billion_laughs(d / "lol.x3d")),
            ("JSON landmarks, [ x 200,000", "landmarks", _write(d / "deep.json", deep_json(200_000))),
            ("JSON input, [ x 200,000", "json", d / "deep.json"),
        ]
        for name, kind, path in cases:
            r = run_case(kind, path)
            rows.append((name, f"{path.stat().st_size / 1024:,.0f} KiB", r))
        ply = _big_ascii_ply(d / "big.ply", 1_000_000)
        honest = run_case("scan", ply)
        from anatoface.io import _plycheck

        c = _time_check(_plycheck.check_ascii_ply, ply)
    lines = ["# Refusing hostile files (`benchmarks/bench_hostile.py`)", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_hostile.py --out "
             "benchmarks/results_reliability.md`.  ",
             f"Machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}; "
             f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; commit {_commit()}; shared machine "
             "(other jobs running): wall times are upper bounds, CPU seconds the steadier figure.", "",
             "Each case in a fresh process; memory is the growth of its peak resident set over the baseline "
             "just before the read. Limits: `docs/decisions/011-reader-limits.md`.", "",
             "| file | size on disk | outcome | CPU s | wall s | peak memory growth (MiB) |", "|---|---:|---|---:|---:|---:|"]
    for name, size, r in rows:
        lines.append(f"| {name} | {size} | {r['outcome']} | {r['cpu']:.2f} | {r['wall']:.2f} | {r['mib']:.0f} |")
    lines += ["", f"Strict ASCII PLY check on an honest 1,000,000-vertex, 2,000,000-face ASCII PLY: "
              f"read_scan {honest['cpu']:.2f} CPU s in all, of which the count check {c:.2f} CPU s.", ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def _big_ascii_ply(p: Path, n: int) -> Path:
    import numpy as np

    rng = np.random.default_rng(0)
    v = rng.normal(0, 50, (n, 3))
    f = rng.integers(0, n, (2 * n, 3))
    with open(p, "w") as fh:
        fh.write(f"ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
                 f"element face {2 * n}\nproperty list uchar int vertex_indices\nend_header\n")
        np.savetxt(fh, v, fmt="%.3f")
        np.savetxt(fh, np.c_[np.full(len(f), 3), f], fmt="%d")
    return p


def _time_check(fn, path: Path) -> float:
    import time

    t = time.process_time()
    fn(path)
    return time.process_time() - t


if __name__ == "__main__":
    main()
