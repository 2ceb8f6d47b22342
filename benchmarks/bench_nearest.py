"""The skin fit's correspondence searches on james: every query through the k-d tree, or through the tracker (issue 31).

Fits james (``reconstruct`` with ``-l james.ljson``, in this process) and records the skin positions of
every correspondence query of the fit's iterations (:class:`anatoface.pairs.NearestTracker`, one per
level). Then, per level, it replays them two ways, ``--repeat`` times, interleaved:

* **tree**: :func:`anatoface.pairs.nearest_within` on the scan's k-d tree for every query (what the fit
  did before the tracker);
* **tracker**: one :class:`~anatoface.pairs.NearestTracker` per level, as the fit has it.

It prints the median CPU seconds of both (process CPU, all threads: the searches run on every core), the
share of the points the tracker searched in the tree, and whether both gave the same pairs (nearest
scan point of every vertex, and which are within the distance limit).

Run::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_nearest.py --out benchmarks/results_nearest.md
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import Header, emit  # noqa: E402


def capture(data: Path) -> list[tuple[object, object, list[np.ndarray]]]:
    """(tree, params, positions) of each tracker of one james fit, in order."""
    import anatoface.pairs as pairs
    from anatoface.cli import main

    recs: dict[int, tuple[object, object, list[np.ndarray]]] = {}
    orig = pairs.NearestTracker.query

    def query(self, points):
        recs.setdefault(id(self), (self.tree, self, []))[2].append(np.array(points, dtype=np.float64))
        return orig(self, points)

    pairs.NearestTracker.query = query
    try:
        with tempfile.TemporaryDirectory() as tmp:
            scan = data / "scans" / "james"
            try:
                main(["reconstruct", str(scan / "james.obj"), "-l", str(scan / "james.ljson"), "-o",
                      f"{tmp}/out", "-q", "--no-pictures", "--no-layers"])
            except SystemExit as exc:
                if exc.code:
                    raise
    finally:
        pairs.NearestTracker.query = orig
    return list(recs.values())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="replays per way (median)")
    ap.add_argument("--out", default=None, help="markdown results file (default: print)")
    args = ap.parse_args()
    from anatoface.pairs import CorrespondenceParams, NearestTracker, nearest_within

    data = Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))
    header = Header()
    levels = capture(data)
    lines = ["# The skin fit's correspondence searches on james: the k-d tree every query, or the tracker", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_nearest.py --out "
             "benchmarks/results_nearest.md`. The skin positions of every correspondence query of one james fit "
             f"(`-l james.ljson`), replayed {args.repeat} times each way, interleaved; median process CPU "
             "seconds (all threads).", "",
             "| level (vertices) | scan points | queries | tree CPU (s) | tracker CPU (s) | tracker / tree | "
             "points searched by the tracker | same pairs |",
             "|---:|---:|---:|---:|---:|---:|---:|---|"]
    for tree, tracker, xs in levels:
        params = CorrespondenceParams(max_distance_mm=tracker.limit)
        t_tree, t_track, same, searched = [], [], True, 0
        for _ in range(args.repeat):
            c = time.process_time()
            ref = [nearest_within(tree, x, params) for x in xs]
            t_tree.append(time.process_time() - c)
            tr = NearestTracker(tree, params)
            c = time.process_time()
            got = [tr.query(x) for x in xs]
            t_track.append(time.process_time() - c)
            searched = tr.searched
            same &= all(np.array_equal(a[1], b[1]) and np.array_equal(np.isfinite(a[0]), np.isfinite(b[0]))
                        for a, b in zip(ref, got, strict=True))
        a, b = statistics.median(t_tree), statistics.median(t_track)
        total = sum(len(x) for x in xs)
        lines.append(f"| {len(xs[0]):,} | {tree.n:,} | {len(xs)} | {a:.3f} | {b:.3f} | {b / a:.2f} | "
                     f"{searched / total:.0%} | {'yes' if same else 'NO'} |")
    lines += ["", header.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
