"""Timings of the I/O layer: scan readers, PCA normals, mesh writers.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_io.py [--out benchmarks/results_io.md]``
(prints the results file, or writes it).
Best of ``--repeat`` runs; fixed seed. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
from _timing import Header, best, emit
from scipy.spatial import cKDTree


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", help="write the results file here instead of printing it")
    args = ap.parse_args()
    header = Header()
    warnings.simplefilter("ignore")
    from anatoface.io import (
        estimate_normals,
        read_landmarks,
        read_scan,
        write_glb,
        write_obj,
        write_ply,
        write_vtk,
    )

    data = Path(os.environ.get("ANATOFACE_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    rows: list[tuple[str, str, float]] = []
    for key in ("scans/james/james.obj", "scans/demoface/DemoFace_10K.obj", "scans/nefertiti/nefertiti-lowres.obj"):
        s = read_scan(data / key)
        rows.append((f"read_scan {Path(key).name}", f"{len(s.vertices):,} V", best(lambda k=key: read_scan(data / k), args.repeat)))
    rows.append(("read_landmarks james.ljson", "68 pts",
                 best(lambda: read_landmarks(data / "scans/james/james.ljson"), args.repeat)))
    rng = np.random.default_rng(0)
    for n in (100_000, 1_000_000):
        # a noisy half-sphere "face" of radius 100 mm
        d = rng.normal(size=(n, 3))
        d[:, 2] = np.abs(d[:, 2])
        p = 100 * d / np.linalg.norm(d, axis=1, keepdims=True) + rng.normal(scale=0.2, size=(n, 3))
        rows.append(("estimate_normals k=16 (half-sphere cloud)", f"{n:,} pts", best(lambda p=p: estimate_normals(p), 1)))
        rows.append(("  of which: cKDTree build + k=16 query (workers=-1)", f"{n:,} pts",
                     best(lambda p=p: cKDTree(p).query(p, k=16, workers=-1), 1)))
    s = read_scan(data / "scans/nefertiti/nefertiti-lowres.obj")
    morphs = {f"t{i}": rng.normal(size=s.vertices.shape) for i in range(10)}
    anim = {"times": np.linspace(0, 2, 60), "weights": rng.random((60, 10))}
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for name, fn in [
            ("write_ply binary", lambda: write_ply(t / "a.ply", s.vertices, s.faces)),
            ("write_ply ascii", lambda: write_ply(t / "b.ply", s.vertices, s.faces, binary=False)),
            ("write_obj", lambda: write_obj(t / "c.obj", s.vertices, s.faces)),
            ("write_glb", lambda: write_glb(t / "d.glb", s.vertices, s.faces)),
            ("write_glb 10 targets + 60-key anim", lambda: write_glb(t / "e.glb", s.vertices, s.faces,
                                                                    morph_targets=morphs, animation=anim)),
            ("read_scan binary PLY", lambda: read_scan(t / "a.ply")),
            ("write_vtk binary", lambda: write_vtk(t / "f.vtk", s.vertices, s.faces)),
            ("write_vtk ascii", lambda: write_vtk(t / "g.vtk", s.vertices, s.faces, binary=False)),
            ("read_scan binary VTK", lambda: read_scan(t / "f.vtk")),
            ("read_scan ascii VTK", lambda: read_scan(t / "g.vtk")),
        ]:
            rows.append((name, f"{len(s.vertices):,} V", best(fn, args.repeat)))
    lines = [
        "# I/O layer timings (`benchmarks/bench_io.py`)",
        "",
        "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_io.py --out benchmarks/results_io.md`"
        f" (best of {args.repeat}; the point-cloud rows one run each).  ",
        header.line(),
        "",
        "| operation | size | best time (s) |",
        "|---|---|---:|",
        *(f"| {name} | {size} | {sec:.3f} |" for name, size, sec in rows),
        "",
        "`read_scan` of an OBJ includes its MTL and the UV corners; `write_obj` writes `%.17g` (exact round trip);",
        "the binary PLY and the VTK files read back are those of the `write_ply binary` and `write_vtk` rows",
        "(normals from the faces, as neither has any). The `of which` rows time the",
        "neighbour search that `estimate_normals` makes, on its own, so the rest is the covariances and the",
        "batched 3×3 `eigh`.",
    ]
    emit(lines, args.out)

if __name__ == "__main__":
    main()
