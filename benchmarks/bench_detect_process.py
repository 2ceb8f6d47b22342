"""Whole-process time of a reconstruction with detection: ``anatoface reconstruct james.obj`` without ``-l``.

Tables
    1. Importing the detector in a fresh process (``anatoface.detect.landmarker.available()``, which
       imports mediapipe's face mesh): the lean import of ``landmarker._import_face_mesh`` (only
       ``mediapipe.python.solutions.face_mesh``; the package ``__init__``\\ s, the tasks API and
       matplotlib deferred) against the ordinary ``from mediapipe.python.solutions import face_mesh``.
       Median of ``--repeat`` processes, wall and CPU seconds, after numpy and anatoface are imported.
    2. ``anatoface reconstruct james.obj -o OUT --no-pictures`` (detection on its texture, then the fit
       and the layers): median of ``--repeat`` runs, wall and CPU seconds of the whole process (its
       rusage), and the ``detect`` stage and the total of ``report.json``.

    3. The confidence weights: james fitted (default FitParams, no layers) from its detected
       landmarks as a plain dict (every landmark's feature force at full strength) and as a
       ``LandmarkSet`` with source ``'detected'`` and the detector's confidences, each force
       scaled by its confidence (``reconstruct.rest_shape.weighted``), as the detect stage passes
       them; the fitted skin's iBUG-68 vertices against james' manual points (``bench_detect.py``'s
       measure: 41 inner points, eyebrow hair apart).

It replaces the section it wrote before in ``--out`` (``benchmarks/results_detect.md``, which
``bench_detect.py`` writes), between its marker lines; the rest of the file is left as it was.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_detect_process.py --out benchmarks/results_detect.md
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import Header, emit_section  # noqa: E402

BEGIN = "<!-- bench_detect_process.py: begin -->"
END = "<!-- bench_detect_process.py: end -->"

_IMPORT = """
import time, sys, json
import numpy, anatoface.detect.landmarker as lm
w, c = time.perf_counter(), time.process_time()
if {lean}:
    ok = lm.available()
else:
    from mediapipe.python.solutions import face_mesh
    ok = True
print(json.dumps({{"ok": ok, "wall": time.perf_counter() - w, "cpu": time.process_time() - c,
                  "matplotlib": "matplotlib" in sys.modules}}))
"""


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def import_times(lean: bool, repeat: int) -> dict:
    """Median wall and CPU seconds of importing the face mesh in fresh processes."""
    runs = []
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", _IMPORT.format(lean=lean)], capture_output=True, text=True,
                             check=True).stdout
        runs.append(json.loads(out.strip().splitlines()[-1]))
    return {"wall": float(np.median([r["wall"] for r in runs])), "cpu": float(np.median([r["cpu"] for r in runs])),
            "walls": [r["wall"] for r in runs], "matplotlib": runs[0]["matplotlib"]}


def process_times(scan: Path, repeat: int) -> dict:
    """Median wall and CPU seconds of ``anatoface reconstruct SCAN --no-pictures`` processes, and their reports."""
    walls, cpus, detect, total, sources = [], [], [], [], []
    exe = [sys.executable, "-m", "anatoface.cli"] if not _has_cli() else ["anatoface"]
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):
            out = Path(tmp) / f"run{k}"
            c0, w0 = _child_cpu(), time.perf_counter()
            subprocess.run([*exe, "reconstruct", str(scan), "-o", str(out), "--no-pictures", "-q"], check=True,
                           capture_output=True, text=True)
            walls.append(time.perf_counter() - w0)
            cpus.append(_child_cpu() - c0)
            rep = json.loads((out / "report.json").read_text())
            detect.append(rep["stages"]["detect"]["seconds"])
            total.append(rep["seconds"])
            sources.append(sum(v["source"] == "detected" for v in rep["landmark_sources"].values()))
    return {"wall": float(np.median(walls)), "cpu": float(np.median(cpus)), "walls": walls,
            "detect": float(np.median(detect)), "total": float(np.median(total)), "detected": sources[0],
            "status": rep["detection"]["status"]}


def weights_effect() -> list[dict]:
    """james fitted from its detected landmarks without and with their confidences as weights."""
    import bench_detect as bd

    from anatoface.detect.scan import MIN_FIT_CONFIDENCE
    from anatoface.reconstruct import LandmarkSet, reconstruct

    scan, manual = bd.load_james()
    ict = np.asarray(json.loads((bd.DATA / "ict" / "vertex_indices.json").read_text())["idx_to_landmark_verts"],
                     dtype=np.int64)
    det, _, _ = bd.measure_detection(scan)
    keep = det.confidence >= MIN_FIT_CONFIDENCE
    names, pts, conf = tuple(n for n, k in zip(det.names, keep, strict=True) if k), det.points[keep], det.confidence[keep]
    rows = []
    for label, lms in (("unweighted (a dict of the same points)", dict(zip(names, pts, strict=True))),
                       ("weighted by confidence (the detect stage's LandmarkSet)",
                        LandmarkSet(names, pts, "detected", conf))):
        rec = reconstruct(scan, lms, adapt_layers=False)
        rows.append({"label": label, "n": len(names), **bd.ibug_errors(rec.vertices[ict], manual)})
    rows[0]["conf"] = (float(conf.min()), float(np.median(conf)), float(conf.max()))
    return rows


def _has_cli() -> bool:
    from shutil import which

    return which("anatoface") is not None


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="processes per measurement (median)")
    ap.add_argument("--out", default=None, help="results markdown file whose section to replace (default: print)")
    args = ap.parse_args(argv)
    data = Path(os.environ.get("ANATOFACE_DATA", "../shared/data"))
    scan = data / "scans" / "james" / "james.obj"
    if not scan.is_file():
        sys.exit(f"error: {scan} not found (set ANATOFACE_DATA to the data mirror)")
    head = Header()
    lean = import_times(True, args.repeat)
    full = import_times(False, args.repeat)
    proc = process_times(scan, args.repeat)
    weights = weights_effect()
    cmd = "ANATOFACE_DATA=../shared/data python benchmarks/bench_detect_process.py --out benchmarks/results_detect.md"
    lines = [BEGIN, "## Whole process: detection + fit per scan", "", f"Command: `{cmd}`", "",
             f"Median of {args.repeat} fresh processes each; wall and CPU seconds.", "",
             "| importing the detector (face mesh) | wall s | CPU s | imports matplotlib |", "|---|---:|---:|---|",
             f"| ordinary (`from mediapipe.python.solutions import face_mesh`) | {full['wall']:.2f} | "
             f"{full['cpu']:.2f} | {'yes' if full['matplotlib'] else 'no'} |",
             f"| lean (`landmarker._import_face_mesh`, as the detector now imports it) | {lean['wall']:.2f} | "
             f"{lean['cpu']:.2f} | {'yes' if lean['matplotlib'] else 'no'} |", "",
             "| `anatoface reconstruct james.obj -o OUT --no-pictures` | wall s | CPU s | "
             "report: detect stage s | report: total s |", "|---|---:|---:|---:|---:|",
             f"| whole process ({proc['status']}, {proc['detected']} landmarks detected; fit and layers) | "
             f"{proc['wall']:.1f} | {proc['cpu']:.1f} | {proc['detect']:.2f} | {proc['total']:.1f} |", "",
             f"Wall times of the runs: import ordinary {', '.join(f'{w:.2f}' for w in full['walls'])}; lean "
             f"{', '.join(f'{w:.2f}' for w in lean['walls'])}; process {', '.join(f'{w:.1f}' for w in proc['walls'])} s.",
             "", f"Target \"detection plus fit ≤ 3 s per scan\": **{'met' if proc['wall'] <= 3.0 else 'missed'}** "
             f"({proc['wall']:.1f} s wall for the whole process, of which the report's stages, detection "
             f"{proc['detect']:.2f} s included, take {proc['total']:.1f} s; the rest is starting Python, importing "
             "anatoface, reading the scan and its texture and writing the model folder). The lean import takes "
             f"{full['wall'] - lean['wall']:.2f} s off each process that detects.", "",
             "## Confidence weights in the fit (james, detected landmarks only)", "",
             f"{weights[0]['n']} detected landmarks, confidences {weights[0]['conf'][0]:.2f} to "
             f"{weights[0]['conf'][2]:.2f} (median {weights[0]['conf'][1]:.2f}). Fitted iBUG-68 vertices against "
             "james' manual points, mm; default FitParams, no layers.", "",
             "| landmarks | eyes | lips | nose | inner 41 | brows (hair) |", "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| {w['label']} | {w['eyes']:.2f} | {w['lips']:.2f} | {w['nose']:.2f} | {w['inner']:.2f} | "
              f"{w['brows']:.2f} |" for w in weights]
    lines += ["", head.line(), END]
    emit_section("\n".join(lines) + "\n", args.out, BEGIN, END)


if __name__ == "__main__":
    main()
