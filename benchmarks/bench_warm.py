"""In-process CPU seconds per reconstruction in a warm process, as a ``batch`` worker runs (issue 31).

Writes 1-view virtual scans (``bench_e2e.write_virtual_scans``: the cases of ``bench_fit.py``), then
in this one process reconstructs the first as a warm-up and the others ``--repeat`` times each with
``reconstruct_file(..., pictures=False)``, as a batch job does: BLAS on one thread and the k-d tree
queries single-threaded (:func:`anatoface.mesh.threads.single_threaded_queries`), the stage timer
reading process CPU seconds instead of wall seconds. Prints the median CPU seconds of the stages
outside the fit's levels (index, align, setup, report, layers), of reading and writing, and of the
whole ``reconstruct_file`` call. Run it under each checkout to compare them (``PYTHONPATH=CHECKOUT/src``).

Run (one line)::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_warm.py --scans 5 --repeat 3
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")        # before numpy is imported: one BLAS thread, as in a worker
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: the report's stages timed here (the fit's coarse and full levels and the slide are the fit's own)
STAGES = ("index", "align", "setup", "report", "layers")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scans", type=int, default=5, help="virtual scans written (the first is the warm-up)")
    ap.add_argument("--repeat", type=int, default=3, help="passes over the timed scans (median over all)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the scans' landmark noise")
    args = ap.parse_args()
    if args.scans < 2:
        ap.error("--scans should be at least 2 (a warm-up and one timed scan)")

    from bench_e2e import write_virtual_scans

    import anatoface
    import anatoface.outputs as outputs
    import anatoface.reconstruct.timer as timer
    from anatoface.mesh.threads import single_threaded_queries

    timer.time = types.SimpleNamespace(perf_counter=time.process_time)   # stage seconds in CPU seconds
    acc: dict[str, list[float]] = {}

    def timed(f, name):
        def g(*a, **k):
            t = time.process_time()
            r = f(*a, **k)
            acc.setdefault(name, []).append(time.process_time() - t)
            return r
        return g

    outputs.write_model_dir = timed(outputs.write_model_dir, "write")
    outputs.read_scan = timed(outputs.read_scan, "read")
    with tempfile.TemporaryDirectory(prefix="anatoface-warm-") as tmp:
        work = Path(tmp)
        scans = write_virtual_scans(work, [2 * i for i in range(args.scans)], args.seed)

        def one(scan: Path, lm: Path) -> None:
            out = work / "out"
            shutil.rmtree(out, ignore_errors=True)
            t = time.process_time()
            with single_threaded_queries():
                rec = outputs.reconstruct_file(scan, lm, out, pictures=False)
            acc.setdefault("reconstruct_file", []).append(time.process_time() - t)
            for k, v in rec.report["stages"].items():
                if k in STAGES:
                    acc.setdefault(k, []).append(v["seconds"])

        one(*scans[0])
        acc.clear()
        for _ in range(args.repeat):
            for scan, lm in scans[1:]:
                one(scan, lm)
    print(json.dumps({"anatoface": str(Path(anatoface.__file__).parent), "scans": len(scans) - 1,
                      "repeat": args.repeat, "median_cpu_s": {k: round(statistics.median(v), 3)
                                                              for k, v in acc.items()}}))


if __name__ == "__main__":
    main()
