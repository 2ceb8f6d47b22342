"""Exact closest points on a triangle mesh: anatoface's MeshClosestPoint vs trimesh.

MeshClosestPoint is what the layer adaptation, the error colours of the previews and viewer,
and the texture transfer use. The meshes: the sample scan *james* (6.4k vertices, coarse
triangles of a few mm), MeshMonk's DemoFace
(10k vertices, many holes) and the prototype skin (11k vertices, fine). The queries:

* ``near``: points 1 mm (s.d.) around random vertices, like skin vertices near a scan or
  the atlas points of a texture transfer;
* ``box``: uniform in the bounding box, with ``max_distance`` 3 mm (the texture
  transfer's default), exact only up to that distance;
* ``surface``: random points of the surface (area-weighted) moved 0.2 mm (s.d.), like a
  sample of a scan against the mesh fitted to it (the reconstruction report), through
  ``query`` and through ``query(per_point=True, k=24)``, which the report uses.

Every row checks the distances against an exhaustive search on 2,000 of the queries (max
error in the table) and times trimesh's ``proximity.closest_point`` on the same queries
(its rtree-based search; needs the ``rtree`` package, in the ``bench`` extra).

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_closest.py [--out FILE.md]``.
Best of ``--repeat`` runs for anatoface, one run for trimesh (it is slow). Not a test.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import sys
import warnings
from pathlib import Path

import numpy as np
from _timing import best, emit


def _queries(v: np.ndarray, f: np.ndarray, rng: np.random.Generator, n: int
             ) -> dict[str, tuple[np.ndarray, float, np.ndarray | str | None]]:
    """Query points per row: (points, max_distance, how), ``how`` None for ``query``, a label
    array for ``query_clustered``, ``"per_point"`` for ``query(per_point=True, k=24)``."""
    origin = rng.integers(0, len(v), n)
    near = v[origin] + rng.normal(0.0, 1.0, (n, 3))
    box = rng.uniform(v.min(0), v.max(0), (n, 3))
    # the same near points through query_clustered, in clusters of 64 around random vertices
    # (like the texels of one skin triangle in a texture transfer)
    centre = rng.integers(0, len(v), n // 64 + 1)
    label = np.repeat(np.arange(len(centre)), 64)[:n]
    clustered = v[centre[label]] + rng.normal(0.0, 1.0, (n, 3))
    # points of the surface, area-weighted, moved 0.2 mm: a scan sample against its fitted mesh
    from anatoface.mesh import face_areas

    tri = v[f]
    area = face_areas(v, f)
    face = rng.choice(len(f), size=n, p=area / area.sum())
    a, b = rng.random((2, n))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    surface = (tri[face, 0] + a[:, None] * (tri[face, 1] - tri[face, 0]) + b[:, None] * (tri[face, 2] - tri[face, 0])
               + rng.normal(0.0, 0.2, (n, 3)))
    return {"near": (near, np.inf, None), "box": (box, 3.0, None), "near, 64-point clusters": (clustered, np.inf, None),
            "near, 64-point clusters, query_clustered": (clustered, np.inf, label),
            "surface (0.2 mm)": (surface, np.inf, None),
            "surface (0.2 mm), per_point k=24": (surface, np.inf, "per_point")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--queries", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-trimesh", action="store_true")
    ap.add_argument("--out", default=None, help="write the markdown here (default: print)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from anatoface.io import read_scan
    from anatoface.mesh import MeshClosestPoint, exhaustive_distances
    from anatoface.prototype import load_prototype

    data = Path(os.environ.get("ANATOFACE_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    skin = load_prototype().skin
    meshes = {"james": read_scan(data / "scans/james/james.obj"),
              "DemoFace_10K": read_scan(data / "scans/demoface/DemoFace_10K.obj")}
    rng = np.random.default_rng(0)
    rows = []
    cases: list[tuple[str, np.ndarray, np.ndarray, str, np.ndarray, float, np.ndarray | str | None]] = []
    for name, s in meshes.items():
        for q, (pts, md, label) in _queries(s.vertices, s.faces, rng, args.queries).items():
            cases.append((name, s.vertices, s.faces, q, pts, md, label))
    for q, (pts, md, label) in _queries(skin.vertices, skin.faces, rng, args.queries).items():
        cases.append(("prototype skin", skin.vertices, skin.faces, q, pts, md, label))
    for name, v, f, q, pts, md, label in cases:
        t_build = best(lambda v=v, f=f: MeshClosestPoint(v, f), 1)
        m = MeshClosestPoint(v, f)
        if label is None:
            def run(m=m, pts=pts, md=md):
                return m.query(pts, max_distance=md)
        elif isinstance(label, str):
            def run(m=m, pts=pts, md=md):
                return m.query(pts, max_distance=md, k=24, per_point=True)
        else:
            def run(m=m, pts=pts, md=md, label=label):
                return m.query_clustered(pts, label, max_distance=md)
        t = best(run, args.repeat)
        _, d, _, _ = run()
        sub = rng.choice(len(pts), size=min(2000, len(pts)), replace=False)
        ref = exhaustive_distances(v, f, pts[sub])
        exact = ref <= md
        err = float(np.abs(d[sub][exact] - ref[exact]).max()) if exact.any() else 0.0
        t_tm = None
        if not args.no_trimesh and label is None:  # for the clustered and per-point rows: the row above
            import trimesh

            tm = trimesh.Trimesh(v, f, process=False)
            try:
                t_tm = best(lambda tm=tm, pts=pts: trimesh.proximity.closest_point(tm, pts), 1)
            except MemoryError as exc:  # trimesh refuses queries with too many candidate triangles
                t_tm = f"failed ({type(exc).__name__}: too many candidate triangles)"
        rows.append((name, len(v), len(f), q, md, t_build, t, err, t_tm))
        print(f"{name} {q}: {t:.2f} s, trimesh {t_tm}", file=sys.stderr, flush=True)

    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    out = ["# Exact closest points on a mesh (MeshClosestPoint vs trimesh)", "",
           "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_closest.py"
           + (f" --queries {args.queries}" if args.queries != 100_000 else "") + "`  ",
           f"Machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
           f"numpy {np.__version__}; {now}. {args.queries:,} queries per row; anatoface best of {args.repeat}, "
           "trimesh one run.", "",
           "`near`: 1 mm (s.d.) around random vertices; `box`: uniform in the bounding box, exact up to 3 mm "
           "(`max_distance`); `near, 64-point clusters`: 1 mm around random vertices, 64 points per vertex, "
           "through `query` and through `query_clustered` (one candidate search per cluster, as the texture "
           "transfer uses for the texels of each skin triangle); `surface`: random points of the surface "
           "(area-weighted) moved 0.2 mm, through `query` and through `query(per_point=True, k=24)`, as the "
           "reconstruction report measures a scan sample against the fitted skin. Max error: largest distance difference to an "
           "exhaustive search over 2,000 of the queries (those within `max_distance`). trimesh has no distance bound: on `box` it searches "
           "exactly up to any distance, so those rows compare different work.", "",
           "| mesh | vertices | triangles | queries | build (s) | query (s) | µs / point | max error (mm) "
           "| trimesh (s) | speed-up |",
           "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for name, nv, nf, q, md, tb, t, err, ttm in rows:
        label = q if not np.isfinite(md) else f"{q} (≤ {md:g} mm)"
        tm = "—" if ttm is None else (ttm if isinstance(ttm, str) else f"{ttm:.2f}")
        sp = "—" if ttm is None or isinstance(ttm, str) else f"{ttm / t:.1f}×"
        out.append(f"| {name} | {nv:,} | {nf:,} | {label} | {tb:.2f} | {t:.2f} | {1e6 * t / args.queries:.1f} "
                   f"| {err:.1e} | {tm} | {sp} |")
    emit(out, args.out)


if __name__ == "__main__":
    main()
