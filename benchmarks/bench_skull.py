"""Timings of the skull placement and the RBF space warp.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_skull.py [--out benchmarks/results_skull.md]``
(prints the results file, or writes it). Best of ``--repeat`` runs (builds: one run each); fixed seed.
Also lists the prototype skull's soft-tissue depths against their targets (the table of
``anatoface prototype info``). Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from _timing import Header, best, emit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", help="write the results file here instead of printing it")
    args = ap.parse_args()
    header = Header()
    os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    from anatoface.mesh.warp import fit_warp
    from anatoface.prototype import load_prototype
    from anatoface.prototype import skull as sk

    load_prototype()
    rows = []
    for res in ("low", "full"):
        sk._cached.cache_clear()
        built = []
        t = best(lambda r=res, b=built: b.append(sk.load_skull(resolution=r, cache=False)), 1)
        n = len(built[0].vertices)
        rows.append((f"load_skull(resolution='{res}', cache=False) (build)", f"{n:,} V", t))
        sk.load_skull(resolution=res)  # make sure the disk cache exists

        def from_disk(r=res):
            sk._cached.cache_clear()
            sk.load_skull(resolution=r)
        rows.append((f"load_skull(resolution='{res}') from the disk cache", f"{n:,} V", best(from_disk, args.repeat)))
    rng = np.random.default_rng(0)
    for k in (100, 500, 2000):
        src = rng.uniform(-80, 80, size=(k, 3))
        tgt = src + rng.normal(scale=2.0, size=src.shape)
        rows.append(("fit_warp biharmonic", f"K={k}", best(lambda s=src, t=tgt: fit_warp(s, t), args.repeat)))
        w = fit_warp(src, tgt)
        pts = rng.uniform(-100, 100, size=(50_000, 3))
        rows.append(("Warp.__call__", f"K={k}, N=50000", best(lambda w=w, p=pts: w(p), args.repeat)))
    sk._cached.cache_clear()
    skull = sk.load_skull(resolution="low")
    depth = sk.depth_report(skull)
    within = sum(abs(r["error_mm"]) <= 1.0 for r in depth)
    lines = [
        "# Skull placement and RBF warp timings (`benchmarks/bench_skull.py`)",
        "",
        "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_skull.py --out benchmarks/results_skull.md`"
        f" (best of {args.repeat}; each build is one run).  ",
        header.line(),
        "",
        "| operation | size | best time (s) |",
        "|---|---|---:|",
        *(f"| {name} | {size} | {t:.3f} |" for name, size, t in rows),
        "",
        "The disk cache lives in `pooch.os_cache(\"anatoface\")/skull/`, keyed by a hash of the skull and",
        "warp code, the mesh/OBJ code it uses, the data files and the asset checksums. `fit_warp` rows: K",
        "random centres in a 160 mm cube moved by 2 mm noise; `Warp.__call__` maps 50,000 points.",
        "",
        "## Soft-tissue depth at the craniometric points (prototype skull, low resolution)",
        "",
        "The same table as `anatoface prototype info` (`--json` for machine-readable rows).",
        "Targets: Rhine & Campbell (1980), adult male, normal build (`src/anatoface/prototype/data/tissue_depth.toml`).",
        "",
        "| point | target mm | achieved mm | error mm |",
        "|---|---:|---:|---:|",
        *(f"| {r['name']} | {r['target_mm']:.1f} | {r['achieved_mm']:.2f} | {r['error_mm']:+.2f} |" for r in depth),
        "",
        f"{within} of {len(depth)} points within 1 mm; minimum skin–skull clearance {skull.min_depth_mm:.2f} mm.",
    ]
    emit(lines, args.out)

if __name__ == "__main__":
    main()
