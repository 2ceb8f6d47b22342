"""Timings of the skull placement and the RBF space warp.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_skull.py`` (prints a markdown table).
Best of ``--repeat`` runs (builds: one run each); fixed seed. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import numpy as np
from _timing import best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    from anatoface.mesh.warp import fit_warp
    from anatoface.prototype import load_prototype
    from anatoface.prototype import skull as sk

    load_prototype()
    rows = []
    for res in ("low", "full"):
        sk._cached.cache_clear()
        rows.append((f"load_skull(resolution='{res}', cache=False) (build)", "", best(
            lambda r=res: sk.load_skull(resolution=r, cache=False), 1)))
        sk.load_skull(resolution=res)  # make sure the disk cache exists

        def from_disk(r=res):
            sk._cached.cache_clear()
            sk.load_skull(resolution=r)
        rows.append((f"load_skull(resolution='{res}') from the disk cache", "", best(from_disk, args.repeat)))
    rng = np.random.default_rng(0)
    for k in (100, 500, 2000):
        src = rng.uniform(-80, 80, size=(k, 3))
        tgt = src + rng.normal(scale=2.0, size=src.shape)
        rows.append(("fit_warp biharmonic", f"K={k}", best(lambda s=src, t=tgt: fit_warp(s, t), args.repeat)))
        w = fit_warp(src, tgt)
        pts = rng.uniform(-100, 100, size=(50_000, 3))
        rows.append(("Warp.__call__", f"K={k}, N=50000", best(lambda w=w, p=pts: w(p), args.repeat)))
    print(f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print("\n| operation | size | best time (s) |\n|---|---|---|")
    for name, size, t in rows:
        print(f"| {name} | {size} | {t:.3f} |")


if __name__ == "__main__":
    main()
