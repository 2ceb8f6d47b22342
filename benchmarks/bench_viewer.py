"""Viewer timings: HTML page build, preview.png render, skin-to-scan distance.

Usage: ANATOFACE_DATA=../shared/data python benchmarks/bench_viewer.py [MODEL_DIR]

MODEL_DIR defaults to a prototype-based model of the james scan written to a temp
folder (the prototype skin, 11,248 vertices / 22,288 triangles, aligned by landmarks).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
from _timing import best as best_of


def _model_dir() -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "viewer"))
    from viewer_testdata import make_model_dir

    return make_model_dir(Path(tempfile.mkdtemp()) / "james", skull=True)




def main() -> None:
    from anatoface.mesh import MeshClosestPoint
    from anatoface.model import ModelBundle
    from anatoface.viewer import build_page, load_scan, render_preview
    from anatoface.viewer.scene import bundle_scan, surface_distance

    d = Path(sys.argv[1]) if len(sys.argv) > 1 else _model_dir()
    b = ModelBundle.load(d)
    scan = bundle_scan(b, model_dir=d) or load_scan(b.meta["scan_path"])
    dist = surface_distance(scan.vertices, scan.faces, b.skin_vertices)
    bd = b.replace(extra={**b.extra, "skin_distance": dist})
    b = b.replace(extra={k: v for k, v in b.extra.items() if k != "skin_distance"})  # the "measured" rows
    out = Path(tempfile.mkdtemp())
    rows = [
        ("skin-to-scan distance, surface_distance (exact to 20 mm)",
         best_of(lambda: surface_distance(scan.vertices, scan.faces, b.skin_vertices))),
        ("skin-to-scan distance, exact MeshClosestPoint",
         best_of(lambda: MeshClosestPoint(scan.vertices, scan.faces).query(b.skin_vertices), 1)),
        ("render_preview (distances given)", best_of(lambda: render_preview(bd, out / "p.png"))),
        ("render_preview (distances measured)", best_of(lambda: render_preview(b, out / "p.png", scan=scan))),
        ("build_page (scan read, texture re-encoded)", best_of(lambda: build_page(b, model_dir=d))),
    ]
    page = build_page(b, model_dir=d)
    print(f"model: {len(b.skin_vertices):,} skin vertices, {len(b.skin_faces):,} triangles; "
          f"scan {len(scan.vertices):,} vertices, {len(scan.faces):,} triangles")
    print("| step | seconds (best of 3) |\n|---|---|")
    for name, t in rows:
        print(f"| {name} | {t:.2f} |")
    exact = MeshClosestPoint(scan.vertices, scan.faces).query(b.skin_vertices)[1]
    near = exact <= 20.0
    print(f"\npage size: {len(page.encode()) / 1e6:.2f} MB; max |distance error| of surface_distance vs exact "
          f"where within 20 mm ({near.sum():,} vertices): {np.abs(dist - exact)[near].max():.2e} mm")


if __name__ == "__main__":
    main()
