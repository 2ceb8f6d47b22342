"""Timings of the I/O layer: scan readers, PCA normals, mesh writers.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_io.py [--out benchmarks/results_io.md]``
(prints the results file, or writes it).
Best of ``--repeat`` runs; fixed seed. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import gzip
import os
import struct
import tempfile
import warnings
from pathlib import Path

import numpy as np
from _timing import Header, best, emit
from scipy.spatial import cKDTree


def _write_vrml(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    """One IndexedFaceSet, as scanner software writes it (comma-separated points, -1-ended triangles)."""
    with open(path, "w") as fh:
        fh.write("#VRML V2.0 utf8\nShape { geometry IndexedFaceSet {\n coord Coordinate { point [\n")
        np.savetxt(fh, v, fmt="%.4f", newline=",\n")
        fh.write("] }\n coordIndex [\n")
        np.savetxt(fh, np.column_stack([f, -np.ones(len(f), np.int64)]), fmt="%d", delimiter=", ", newline=",\n")
        fh.write("] } }\n")


def _write_x3d(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    """One IndexedFaceSet in X3D's XML encoding."""
    pts = " ".join(f"{x:.4f}" for x in v.ravel())
    idx = " ".join(f"{a} {b} {c} -1" for a, b, c in f)
    path.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<X3D profile="Interchange" version="3.3"><Scene>'
                    f'<Shape><IndexedFaceSet coordIndex="{idx}"><Coordinate point="{pts}"/></IndexedFaceSet>'
                    f"</Shape></Scene></X3D>\n")


def _range_image():
    """A 640 x 480 range image of an ICT subject in the camera's frame: (H, W, 3) points and the hit mask."""
    from anatoface.synth import cast_rays, ict_subject, orbit_pose

    subj = ict_subject(0)
    v, f = subj.vertices, subj.faces
    cam = orbit_pose(0.0, target=0.5 * (v.min(axis=0) + v.max(axis=0)), distance_mm=1000.0)
    ri = cast_rays(v, f, cam, resolution=(640, 480), fov_deg=25.0)
    hit = ri.face >= 0
    world = cam.position + np.where(hit, ri.depth, 0.0)[..., None] * ri.directions
    return (world - cam.position) @ cam.rotation.T, hit


def _write_abs(path: Path, xyz: np.ndarray, hit: np.ndarray) -> None:
    """FRGC's ASCII layout: the grid size, then the flags and the X, Y and Z of every pixel (-999999: none)."""
    h, w = hit.shape
    rows = [f"{h} rows", f"{w} columns", "pixels (flag X Y Z):", " ".join(map(str, hit.astype(int).ravel()))]
    rows += [" ".join(f"{x:.6f}" for x in np.where(hit, xyz[..., k], -999999.0).ravel()) for k in range(3)]
    data = ("\n".join(rows) + "\n").encode()
    path.write_bytes(gzip.compress(data) if path.suffix == ".gz" else data)


def _write_bnt(path: Path, xyz: np.ndarray, hit: np.ndarray, zmin: float = -1e9) -> None:
    """Bosphorus's binary layout: header, then the X, Y, Z, u, v blocks (little-endian doubles)."""
    h, w = hit.shape
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    blocks = [np.where(hit, xyz[..., k], zmin) for k in range(3)] + [(jj + 0.5) / w, (ii + 0.5) / h]
    head = struct.pack("<HHdH", h, w, zmin, 0) + struct.pack("<I", 5 * h * w)
    path.write_bytes(head + np.concatenate([b.ravel() for b in blocks]).astype("<f8").tobytes())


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
        _write_vrml(t / "n.wrl", s.vertices, s.faces)
        rows.append(("read_scan VRML97 .wrl", f"{len(s.vertices):,} V", best(lambda: read_scan(t / "n.wrl"), args.repeat)))
        _write_x3d(t / "n.x3d", s.vertices, s.faces)
        rows.append(("read_scan X3D .x3d", f"{len(s.vertices):,} V", best(lambda: read_scan(t / "n.x3d"), args.repeat)))
        from anatoface.synth import ict_subject, scan_mesh

        subj = ict_subject(1)
        big = scan_mesh(subj.vertices, subj.faces, views=3, rng=1)
        _write_vrml(t / "big.wrl", big.points, big.faces)
        size_mb = (t / "big.wrl").stat().st_size / 1e6
        rows.append((f"read_scan VRML97 .wrl, a 3-view virtual scan ({size_mb:.0f} MB)",
                     f"{len(big.points):,} V, {len(big.faces):,} F", best(lambda: read_scan(t / "big.wrl"), args.repeat)))
        xyz, hit = _range_image()
        _write_abs(t / "r.abs", xyz, hit)
        _write_abs(t / "r.abs.gz", xyz, hit)
        _write_bnt(t / "r.bnt", xyz, hit)
        n_px = f"640 x 480 px, {int(hit.sum()):,} V"
        for name, fn in [("read_scan FRGC .abs", lambda: read_scan(t / "r.abs")),
                         ("read_scan FRGC .abs.gz", lambda: read_scan(t / "r.abs.gz")),
                         ("read_scan Bosphorus .bnt", lambda: read_scan(t / "r.bnt"))]:
            rows.append((name, n_px, best(fn, args.repeat)))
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
        "The VRML, X3D, FRGC and Bosphorus files are written by this script in the layouts those formats use (the",
        "nefertiti mesh; a 3-view virtual scan of an ICT subject; a 640 × 480 range image of an ICT subject at",
        "1 m, in the camera's frame); their `read_scan` includes the triangulation of the range images and the",
        "normals from the faces.",
    ]
    emit(lines, args.out)

if __name__ == "__main__":
    main()
