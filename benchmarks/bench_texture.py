"""Texture transfer: time and memory of ``anatoface.apps.texture.transfer_texture`` by atlas size,
and of ``transfer_vertex_colors`` (the same scan coloured per vertex) at the default size.

The case is the demo: the sample scan *james* (textured, 68 iBUG landmarks) reconstructed with
the default parameters (skin only; the layers do not matter here), then its texture resampled
into the prototype's UV atlas at several heights (the width is twice the height). Each height
reports the best wall time of ``--repeat`` calls, the peak of memory allocated during one call
(``tracemalloc``; numpy reports its arrays to it) and the share of texels that got a scan colour.
The stages of one call at the default height are timed apart: rasterising the UV triangles,
the closest points on the scan (``MeshClosestPoint.query_clustered``), and everything else.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_texture.py [--out FILE.md]``. Not a test.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
from _timing import best, emit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--heights", default="256,512,1024,2048")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", default=None, help="write the markdown here (default: print)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from PIL import Image

    import anatoface.apps.texture as tx
    import anatoface.mesh.closest as mc
    from anatoface import reconstruct
    from anatoface.io import load_landmarks_for_fit, read_scan
    from anatoface.prototype import load_skin

    data = Path(os.environ.get("ANATOFACE_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    scan = read_scan(data / "scans/james/james.obj")
    rec = reconstruct(scan, load_landmarks_for_fit(data / "scans/james/james.ljson"),
                      adapt_layers=False)
    skin = load_skin()
    image = np.asarray(Image.open(scan.texture).convert("RGB"))

    def run(height: int):
        return tx.transfer_texture(rec.vertices, skin.faces, skin.corner_uv, scan.vertices, scan.faces,
                                   scan.corner_uv, image, height=height)

    rows = []
    for h in (int(x) for x in args.heights.split(",")):
        t = best(lambda h=h: run(h), args.repeat)
        tracemalloc.start()
        res = run(h)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        rows.append((h, res.image.shape[1], t, peak / 2**20, float(res.mask.mean())))
        print(f"height {h}: {t:.2f} s, {peak / 2**20:.0f} MiB", flush=True)

    # the stages of one call at the default height, by wrapping the two kernels
    spent = {"rasterize_uv": 0.0, "query_clustered": 0.0}
    raster, clustered = tx.rasterize_uv, mc.MeshClosestPoint.query_clustered

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[name] += time.perf_counter() - t0
        return wrapper

    tx.rasterize_uv = timed("rasterize_uv", raster)
    mc.MeshClosestPoint.query_clustered = timed("query_clustered", clustered)
    try:
        t0 = time.perf_counter()
        run(1024)
        total = time.perf_counter() - t0
    finally:
        tx.rasterize_uv, mc.MeshClosestPoint.query_clustered = raster, clustered

    # the same scan carrying its colour per vertex instead (the texture sampled at each vertex's UV):
    # a coloured mesh, and the bare coloured points
    vuv = np.zeros((len(scan.vertices), 2))
    vuv[scan.faces.ravel()] = scan.corner_uv.reshape(-1, 2)
    vcol = np.clip(tx._sample_bilinear(image, vuv), 0, 255).astype(np.uint8)
    colour_rows = []
    for label, sf in (("coloured mesh (barycentric colour at the closest surface point)", scan.faces),
                      ("coloured point cloud (inverse-distance mean of the 4 nearest points)", None)):
        def run_c(sf=sf):
            return tx.transfer_vertex_colors(rec.vertices, skin.faces, skin.corner_uv, scan.vertices, vcol, sf,
                                             height=1024)
        t = best(run_c, args.repeat)
        tracemalloc.start()
        res = run_c()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        colour_rows.append((label, t, peak / 2**20, float(res.mask.mean())))
        print(f"{label}: {t:.2f} s", flush=True)

    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    out = ["# Texture transfer by atlas size", "",
           "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_texture.py`  ",
           f"Machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
           f"numpy {np.__version__}; {now}. Best of {args.repeat} call(s) per height.", "",
           f"Case: the sample scan *james* ({len(scan.vertices):,} vertices, {len(scan.faces):,} triangles, "
           f"{image.shape[1]}x{image.shape[0]} texture) reconstructed with the default parameters, its texture "
           "resampled into the prototype's UV atlas (`transfer_texture`, 3 mm distance bound). Peak memory: "
           "allocated during one call (`tracemalloc`), not counting the inputs.", "",
           "| atlas (texels) | texels | time (s) | µs / texel | peak memory (MiB) | texels with scan colour |",
           "|---|---:|---:|---:|---:|---:|"]
    for h, w, t, mib, share in rows:
        out.append(f"| {w}x{h} | {w * h:,} | {t:.2f} | {1e6 * t / (w * h):.2f} | {mib:.0f} | {100 * share:.0f} % |")
    other = total - spent["rasterize_uv"] - spent["query_clustered"]
    out += ["", f"One call at 2048x1024, {total:.2f} s: rasterising the UV triangles "
            f"{spent['rasterize_uv']:.2f} s, closest scan points {spent['query_clustered']:.2f} s, the rest "
            f"(barycentric positions, colour lookup, hole filling) {other:.2f} s.", "",
            "From vertex colours instead (`transfer_vertex_colors`, the same scan with the texture sampled at "
            "each vertex's UV, atlas 2048x1024, best of the same calls):", "",
            "| scan | time (s) | peak memory (MiB) | texels with scan colour |", "|---|---:|---:|---:|",
            *(f"| {label} | {t:.2f} | {mib:.0f} | {100 * share:.0f} % |" for label, t, mib, share in colour_rows)]
    emit(out, args.out)


if __name__ == "__main__":
    main()
