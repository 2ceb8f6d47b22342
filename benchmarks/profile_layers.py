"""Where the layer stage's time goes on james: CPU seconds of its parts (issue 31).

Fits james (``-l james.ljson``, in this process, without the layers), runs ``adapt_model`` once to
load the skull and muscles (and factorise the skull warp's system and evaluate the skull's kernel
matrix, cached for the process as a batch worker's first scan caches them), then once more with its parts timed (process CPU seconds, all threads;
a part's time includes the parts it calls): the clearance correction and its measurements
(``_vertex_clearance``: skull vertices' rays on the skin; ``_skin_rays``: skin vertices' rays on the
skull), the ray casts (:meth:`anatoface.mesh.MeshRayCaster.cast`) and inside them the exact test of
rays starting near the surface (``_near_surface``, with the k-d tree of triangle samples it builds),
Embree's scenes and traversal and the numpy caster, the skull warp, the muscles and the depth
statistics. Not a test: nothing is asserted.

Run (``--scan SCAN --landmarks LM`` for another scan, ``--repeat N`` for N timed runs)::

    ANATOFACE_DATA=../shared/data python benchmarks/profile_layers.py
"""

from __future__ import annotations

import collections
import functools
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scan", default=None, help="scan to fit (default: james)")
    ap.add_argument("--landmarks", default=None, help="its landmarks (default: james.ljson)")
    ap.add_argument("--repeat", type=int, default=1, help="timed adapt_model runs (parts summed over them)")
    args = ap.parse_args()
    import anatoface.mesh.ray as ray
    import anatoface.mesh.warp as warp
    import anatoface.muscles.adapt as ad
    import anatoface.muscles.clearance as cl
    from anatoface.align import Similarity
    from anatoface.outputs import reconstruct_file
    from anatoface.prototype import load_prototype

    data = Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))
    with tempfile.TemporaryDirectory() as tmp:
        scan = data / "scans" / "james"
        scan_path = args.scan or scan / "james.obj"
        lm_path = args.landmarks or scan / "james.ljson"
        reconstruct_file(scan_path, lm_path, f"{tmp}/out", pictures=False, layers=False)
        z = np.load(f"{tmp}/out/model.npz")
        T = Similarity.from_matrix(z["transform"])
        fitted = T.inverse().apply(z["skin_vertices"])
    proto = load_prototype()
    ad.adapt_model(proto, fitted, scale=float(T.scale))  # loads the skull, the muscles, the skull basis
    acc: dict[str, list] = collections.defaultdict(lambda: [0, 0.0])

    def timed(label, f):
        @functools.wraps(f)
        def g(*a, **k):
            c = time.process_time()
            try:
                return f(*a, **k)
            finally:
                acc[label][0] += 1
                acc[label][1] += time.process_time() - c
        return g

    for mod, names in ((cl, ("enforce_clearance", "_vertex_clearance", "_skin_rays", "_needs")),
                       (ad, ("adapt_muscles", "_skull_warp_points", "tissue_depth_stats", "_enforce_clearance",
                              "_adapt_skull_checked"))):
        for n in names:
            setattr(mod, n, timed(f"{mod.__name__.rsplit('.', 1)[1]}.{n}", getattr(mod, n)))
    for cls, names in ((ray.MeshRayCaster, ("cast", "_near_surface", "_cast_numpy")),
                       (ray._EmbreeScene, ("__init__", "first"))):
        for n in names:
            setattr(cls, n, timed(f"{cls.__name__}.{n}", getattr(cls, n)))
    tree = ray.MeshRayCaster.tree.func
    ray.MeshRayCaster.tree = functools.cached_property(timed("MeshRayCaster.tree (samples, k-d tree)", tree))
    ray.MeshRayCaster.tree.__set_name__(ray.MeshRayCaster, "tree")
    cl._Smoother.__call__ = timed("_Smoother (factorisation)", cl._Smoother.__call__)
    warp.WarpPoints.warped = timed("WarpPoints.warped (the skull warped)", warp.WarpPoints.warped)
    warp.WarpSystem.fit = timed("WarpSystem.fit (the skull warp's solve)", warp.WarpSystem.fit)
    for n in ("local_similarities", "_ring_pairs"):
        setattr(ad, n, timed(f"adapt.{n}", getattr(ad, n)))
    c, w = time.process_time(), time.perf_counter()
    for _ in range(args.repeat):
        ad.adapt_model(proto, fitted, scale=float(T.scale))
    total, wall = (time.process_time() - c) / args.repeat, (time.perf_counter() - w) / args.repeat
    print(f"adapt_model on {Path(scan_path).name}: {total:.3f} s CPU, {wall:.3f} s wall (mean of {args.repeat}; "
          f"parts summed), load {os.getloadavg()[0]:.1f}")
    print("| part | calls | CPU (s) |\n|---|---:|---:|")
    for k, (n, s) in sorted(acc.items(), key=lambda kv: -kv[1][1]):
        print(f"| {k} | {n} | {s:.3f} |")


if __name__ == "__main__":
    sys.exit(main())
