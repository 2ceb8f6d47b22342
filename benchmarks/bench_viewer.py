"""Viewer timings: HTML page build, preview.png render, skin-to-scan distance, the landmark picking page.

Usage: ANATOFACE_DATA=../shared/data python benchmarks/bench_viewer.py [MODEL_DIR] [--out FILE]

MODEL_DIR defaults to a prototype-based model of the james scan written to a temp
folder (the prototype skin, 11,248 vertices / 22,288 triangles, aligned by landmarks).
When playwright and a chromium are installed (the ``test`` extra and ``.ci/run``), it also
times headless chromium: its launch, and loading the written page until the viewer
reports ready (software WebGL, no GPU).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import Header, emit
from _timing import best as best_of


def _model_dir() -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "viewer"))
    from viewer_testdata import make_model_dir

    return make_model_dir(Path(tempfile.mkdtemp()) / "james", skull=True)




def _browser_rows(pages: list[tuple[str, Path, str]], repeat: int = 3) -> tuple[list[tuple[str, float]], str]:
    """Headless chromium: its launch, then for each ``(label, page, api)`` the page load until
    ``window[api].ready`` (best of ``repeat``) and, on landmark pages, one pick (ray cast on the scan)."""
    try:
        from playwright.sync_api import sync_playwright

        from anatoface.viewer.browser import CHROMIUM_ARGS, find_chromium
    except ImportError as exc:
        return [], f"browser rows skipped: {exc}"
    exe = find_chromium()
    if exe is None:
        return [], "browser rows skipped: no chromium found"
    rows = []
    with sync_playwright() as p:
        t = time.perf_counter()
        browser = p.chromium.launch(executable_path=str(exe), args=list(CHROMIUM_ARGS))
        rows.append(("headless chromium launch (one run)", time.perf_counter() - t))
        for label, path, api in pages:
            loads, picks = [], []
            for _ in range(repeat):
                page = browser.new_page(viewport={"width": 1200, "height": 760})
                t = time.perf_counter()
                page.goto(path.resolve().as_uri())
                page.wait_for_function(f"window.{api} && window.{api}.ready === true", timeout=300_000)
                loads.append(time.perf_counter() - t)
                if api == "__anatoface_picker":
                    picks.append(page.evaluate("(() => { const t = performance.now(); "
                                               "window.__anatoface_picker.pickAt(0.5, 0.45); "
                                               "return (performance.now() - t) / 1000; })()"))
                page.close()
            rows.append((f"{label}: page load until ready (best of {repeat})", min(loads)))
            if picks:
                rows.append((f"{label}: one landmark pick, ray cast on the scan mesh (best of {repeat})", min(picks)))
        browser.close()
    return rows, f"chromium: {exe}"


def _large_scan():
    """A 3-view virtual range scan of the fit benchmark (case 5: ~480k vertices, ~950k triangles)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_fit import make_case

    from anatoface.viewer.scene import ScanMesh

    c = make_case(5, seed=2005, landmark_noise_mm=1.0)
    return ScanMesh(c["points"], c["faces"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("model_dir", nargs="?", type=Path)
    ap.add_argument("--out", help="write the results file here instead of printing it")
    args = ap.parse_args()
    header = Header()
    from anatoface.mesh import MeshClosestPoint
    from anatoface.model import ModelBundle
    from anatoface.viewer import build_page, build_picker_page, load_scan, render_preview
    from anatoface.viewer.scene import bundle_scan, surface_distance

    d = args.model_dir or _model_dir()
    b = ModelBundle.load(d)
    scan = bundle_scan(b, model_dir=d) or load_scan(b.meta["scan_path"])
    dist = surface_distance(scan.vertices, scan.faces, b.skin_vertices)
    bd = b.replace(extra={**b.extra, "skin_distance": dist})
    b = b.replace(extra={k: v for k, v in b.extra.items() if k != "skin_distance"})  # the "measured" rows
    out = Path(tempfile.mkdtemp())
    kept: dict[str, object] = {}

    def keep(name, fn):
        """``fn`` for timing that also keeps its (last) result, so what is timed is what gets written."""
        def run():
            kept[name] = fn()
        return run

    rows = [
        ("skin-to-scan distance, surface_distance (exact to 20 mm)",
         best_of(lambda: surface_distance(scan.vertices, scan.faces, b.skin_vertices))),
        ("skin-to-scan distance, exact MeshClosestPoint",
         best_of(keep("exact", lambda: MeshClosestPoint(scan.vertices, scan.faces).query(b.skin_vertices)[1]), 1)),
        ("render_preview (distances given)", best_of(lambda: render_preview(bd, out / "p.png"))),
        ("render_preview (distances measured)", best_of(lambda: render_preview(b, out / "p.png", scan=scan))),
        ("build_page (scan read, texture re-encoded)", best_of(keep("page", lambda: build_page(b, model_dir=d)))),
        ("build_picker_page (landmark page of the scan)", best_of(keep("picker", lambda: build_picker_page(scan)))),
    ]
    page = kept["page"]
    page_path = out / "page.html"
    page_path.write_text(page, encoding="utf-8")
    picker_path = out / "picker.html"
    picker_path.write_text(kept["picker"], encoding="utf-8")
    big = _large_scan()
    t = time.perf_counter()
    big_page = build_picker_page(big)
    rows.append((f"build_picker_page of a 3-view virtual scan ({len(big.vertices):,} vertices, "
                 f"{len(big.faces):,} triangles; one run)", time.perf_counter() - t))
    big_path = out / "picker_big.html"
    big_path.write_text(big_page, encoding="utf-8")
    browser, browser_note = _browser_rows([("viewer page", page_path, "__anatoface"),
                                           ("landmark page of the scan", picker_path, "__anatoface_picker"),
                                           ("landmark page of the 3-view scan", big_path, "__anatoface_picker")])
    exact = kept["exact"]
    near = exact <= 20.0
    model = (f"`{d}` (for the demo reconstruction of james: `anatoface demo -o {d} -q` first)" if args.model_dir
             else "a prototype-based model of james (the default)")
    lines = [
        "# Viewer timings (issue 5)",
        "",
        f"Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_viewer.py {shlex.join(sys.argv[1:])}`  ",
        header.line(),
        "",
        f"Model: {model}; {len(b.skin_vertices):,} skin vertices / {len(b.skin_faces):,} triangles; the scan has "
        f"{len(scan.vertices):,} vertices / {len(scan.faces):,} triangles.",
        "",
        "| step | seconds (best of 3) |",
        "|---|---:|",
        *(f"| {name} | {t:.2f} |" for name, t in rows),
        *(f"| {name} | {t:.2f} |" for name, t in browser),
        "",
        f"Page size: {len(page.encode()) / 1e6:.2f} MB (three.js bundle, scan texture as JPEG, base64 meshes); "
        f"landmark page {picker_path.stat().st_size / 1e6:.2f} MB, of the 3-view scan {big_path.stat().st_size / 1e6:.1f} MB.",
        "`surface_distance` is `MeshClosestPoint` bounded at 20 mm: its largest difference to the unbounded exact",
        f"distance on the {near.sum():,} skin vertices within 20 mm of the scan is {np.abs(dist - exact)[near].max():.1e} mm.",
        "`anatoface reconstruct` measures the distance once and stores it in the bundle (`extra['skin_distance']`),",
        "so preview and page reuse it.",
        "",
        f"{browser_note}." if not browser else f"Browser rows: {browser_note}, software WebGL (SwiftShader), no GPU.",
    ]
    emit(lines, args.out)

if __name__ == "__main__":
    main()
