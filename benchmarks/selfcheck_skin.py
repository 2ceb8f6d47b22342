"""Quick accuracy/speed self-check of the skin fit on synthetic ICT subjects.

Each case: a random ICT identity (w_i ~ N(0, 1), 100 modes), scanned by the virtual
range scanner (one or three views, 2 random holes), landmarks = true positions plus
N(0, 1/3 mm²) noise per coordinate (1 mm RMS in 3-D). Prints the correspondence error
over the observed face vertices (face-region vertices whose true position lies within
1 mm of a true scan point), the rigid-alignment error for reference, the median
scan-to-model distance, wall and CPU seconds of ``reconstruct`` and per-stage figures.
The full benchmark with peers is ``benchmarks/bench_fit.py``.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/selfcheck_skin.py [--views 1] [--seeds 1,2,3]
        [--params '{"integrator": "verlet"}'] [--markdown]

``--markdown`` also prints the rows of ``benchmarks/results_skin.md``'s table (and the machine line).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from _timing import Header
from scipy.spatial import cKDTree


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=1)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--params", default="{}", help="JSON dict of parameter overrides (flat names)")
    ap.add_argument("--markdown", action="store_true", help="also print the rows of results_skin.md's table")
    args = ap.parse_args()
    header = Header()

    from anatoface.params import ReconstructParams
    from anatoface.prototype import load_prototype
    from anatoface.reconstruct import reconstruct
    from anatoface.synth.scanner import scan_mesh
    from anatoface.synth.subjects import ict_subject

    proto = load_prototype()
    _ = proto.coarse  # built once per process (not part of the timing)
    params = ReconstructParams.from_flat(json.loads(args.params))
    rows = []
    for seed in [int(s) for s in args.seeds.split(",")]:
        rng = np.random.default_rng(seed)
        subj = ict_subject(rng)
        sc = scan_mesh(subj.vertices, subj.faces, views=args.views, rng=rng, holes=2)
        truth = subj.skin_vertices
        lm = {n: truth[i] + rng.normal(scale=1 / np.sqrt(3), size=3) for n, i in proto.landmarks.items()}
        t, c = time.perf_counter(), time.process_time()
        r = reconstruct((sc.points, sc.faces), lm, params=params, adapt_layers=False)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        d, _ = cKDTree(sc.true_points).query(truth)
        obs = proto.skin.face_region & (d < 1.0)
        err = np.linalg.norm(r.vertices - truth, axis=1)[obs]
        err0 = np.linalg.norm(r.prototype_vertices - truth, axis=1)[obs]
        s2m = r.report["scan_to_model_mm"]["median"]
        rows.append((err0.mean(), err.mean(), np.median(err), np.percentile(err, 95), s2m, wall, cpu, len(sc.points)))
        stages = " ".join(f"{k}:{v['iterations']}it/{v['seconds']:.2f}s" for k, v in r.stages.items())
        print(f"seed {seed}: {len(sc.points)} points, {obs.sum()} observed | rigid {err0.mean():.2f} | "
              f"mean {err.mean():.3f} median {np.median(err):.3f} p95 {np.percentile(err, 95):.3f} mm | "
              f"s2m median {s2m:.3f} mm | {wall:.2f} s wall, {cpu:.2f} s cpu | {stages}", flush=True)
    a = np.array(rows).mean(axis=0)
    print(f"mean over cases: rigid {a[0]:.2f} | mean {a[1]:.3f} median {a[2]:.3f} p95 {a[3]:.3f} | "
          f"s2m {a[4]:.3f} | {a[5]:.2f} s wall, {a[6]:.2f} s cpu | params {args.params}")
    if args.markdown:
        print(f"\n{header.line()}\n")
        for seed, r in zip(args.seeds.split(","), rows, strict=True):
            print(f"| {args.views} | {seed} | {r[7]:,} | {r[0]:.2f} | {r[1]:.2f} | {r[2]:.2f} | {r[3]:.2f} | {r[4]:.3f} "
                  f"| {r[5]:.1f} | {r[6]:.1f} |")
        if len(rows) > 1:
            print(f"| {args.views} | **mean** | | {a[0]:.2f} | **{a[1]:.2f}** | **{a[2]:.2f}** | **{a[3]:.2f}** | "
                  f"**{a[4]:.3f}** | **{a[5]:.1f}** | {a[6]:.1f} |")


if __name__ == "__main__":
    main()
