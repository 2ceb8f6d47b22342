"""The post-fit part of a reconstruction (report and layers) in one process: one after the other vs side by side.

``anatoface.reconstruct.runner`` runs the report (skin→scan distances) in a worker thread beside
the layer adaptation. This benchmark runs ``reconstruct`` on james (``-l james.ljson``) and on the
1-view virtual scan v00 of ``bench_e2e.py`` in one process, alternating run by run between that
and a sequential stand-in (the report, then the layers: what main did), and times the part that
changed: wall and CPU seconds (``time.process_time``, all threads) from the report's start to the
layers' end. It checks that both ways give the same skin, skull, muscles and report (timings left out).

Run (one line)::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_postfit.py --repeat 5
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


def _sequential(report, base, fitted, T, timer, layers):
    """main's order: the report, then the layers."""
    from anatoface.reconstruct.layers import adapt_layers

    out = report()
    timer.stop("report")
    return out, (adapt_layers(base, fitted, T, timer) if layers else {})


def _strip(d):
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in ("seconds", "stages")}
    if isinstance(d, list):
        return [_strip(v) for v in d]
    return d


def _same(a, b) -> bool:
    if not np.array_equal(a.vertices, b.vertices):
        return False
    la, lb = a.layers, b.layers
    if set(la) != set(lb) or not np.array_equal(la["skull_vertices"], lb["skull_vertices"]):
        return False
    return repr(_strip(a.report)) == repr(_strip(b.report)) and repr(_strip(la)) == repr(_strip(lb))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per way and scan (median)")
    args = ap.parse_args()
    from bench_fit import make_case

    from anatoface.io import read_scan
    from anatoface.io.landmarks import load_landmarks_for_fit
    from anatoface.reconstruct import reconstruct, runner

    data = Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))
    james = read_scan(data / "scans/james/james.obj")
    c = make_case(0, seed=2005, landmark_noise_mm=1.0)
    cases = {"james": ((james.vertices, james.faces) if james.faces is not None else james.vertices,
                       load_landmarks_for_fit(data / "scans/james/james.ljson")),
             "v00": ((c["points"], c["faces"]), dict(zip(c["lm_names"], c["lm"], strict=True)))}
    concurrent = runner._report_beside_layers
    times: dict = {}

    def timed(fn):
        def wrapper(*a, **k):
            w, p = time.perf_counter(), time.process_time()
            out = fn(*a, **k)
            times["last"] = (time.perf_counter() - w, time.process_time() - p)
            return out
        return wrapper

    print(f"load average at start: {os.getloadavg()[0]:.1f}")
    for name, (scan, lm) in cases.items():
        res = {"sequential": [], "concurrent": []}
        outs = {}
        reconstruct(scan, lm)  # warm-up: caches, first Embree use
        for _ in range(args.repeat):
            for way, fn in (("sequential", _sequential), ("concurrent", concurrent)):
                runner._report_beside_layers = timed(fn)
                r = reconstruct(scan, lm)
                res[way].append(times["last"] + (r.stages["report"]["seconds"], r.stages["layers"]["seconds"]))
                outs[way] = r
        runner._report_beside_layers = concurrent
        same = _same(outs["sequential"], outs["concurrent"])
        for way, ts in res.items():
            print(f"{name} {way}: post-fit wall median {statistics.median(t[0] for t in ts):.3f} s "
                  f"({', '.join(f'{t[0]:.2f}' for t in ts)}), CPU median {statistics.median(t[1] for t in ts):.3f} s; "
                  f"stages: report {statistics.median(t[2] for t in ts):.3f} s, "
                  f"layers {statistics.median(t[3] for t in ts):.3f} s")
        print(f"{name}: outputs identical: {same}")
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
