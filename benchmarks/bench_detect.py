"""Landmark detection on real annotated scans: the detector's own error, its time, and a fit from it.

Scans (data mirror): ``james`` (menpo3d, UV texture, 68 manual iBUG points in ``james.ljson``) and
``DemoFace`` (MeshMonk, no texture or colours: shaded geometry, 5 manual points in
``DemoFaceLandmarks.csv``, taken as endocanthion_R/L, pronasale, cheilion_R/L as the tests do).

Tables
    1. Rasteriser: the z-buffer (``anatoface.detect.raster``) against one ray per pixel through
       ``anatoface.mesh.ray.MeshRayCaster`` (the package's own vectorised ray caster; trimesh's ray
       module without embreex is slower still), one 384 x 384 view of james, CPU seconds.
    2. Detection: ``detect_scan`` per scan, error of the detected points (after lifting and fusing)
       against the manual points, per region; james' brows (iBUG 17-26) mark eyebrow hair and
       its jaw (0-16) a 2D silhouette, both reported apart. Time: wall and CPU seconds of a
       detection once the detector is loaded; its one-off start-up is given apart.
    3. Fit from detected landmarks only (``--fit``): ``reconstruct(scan, detected landmarks)`` with
       default FitParams; the fitted skin's iBUG-68 vertices (ICT's Multi-PIE-68 ids,
       ``ict/vertex_indices.json``) against james' manual points, brows excluded; DemoFace's five
       landmark vertices against its five manual points. Also the landmark-free fit (no landmarks),
       same measure. Detection + fit wall time.

``measure_detection`` and ``ibug_errors`` can be imported by a wider real-scan benchmark.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_detect.py --fit --out benchmarks/results_detect.md
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import Header, emit  # noqa: E402

DATA = Path(os.environ.get("ANATOFACE_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
#: iBUG-68 regions (Sagonas et al. 2013); brows and jaw are reported apart
REGIONS = {"eyes": range(36, 48), "lips": range(48, 68), "nose": range(27, 36), "brows": range(17, 27),
           "jaw": range(0, 17)}
INNER = [i for r in ("eyes", "lips", "nose") for i in REGIONS[r]]
CORNERS = [36, 39, 42, 45, 48, 54]
DEMO_NAMES = ("endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L")


def load_james():
    """james: the scan and its 68 manual points in iBUG order, (68, 3) mm."""
    from anatoface.io import read_landmarks, read_scan

    lm = read_landmarks(DATA / "scans" / "james" / "james.ljson")
    return read_scan(DATA / "scans" / "james" / "james.obj"), np.array([lm[f"ibug_{i:02d}"] for i in range(68)])


def load_demoface():
    """DemoFace: the scan and its five manual points by prototype name."""
    from anatoface.io import read_scan

    pts = np.loadtxt(DATA / "scans" / "demoface" / "DemoFaceLandmarks.csv", delimiter=",")
    return read_scan(DATA / "scans" / "demoface" / "DemoFace_10K.obj"), dict(zip(DEMO_NAMES, pts, strict=True))


def ibug_errors(points: np.ndarray, manual: np.ndarray) -> dict[str, float]:
    """Mean distance per iBUG region, the six eye/mouth corners, and the 41 inner points (eyes, lips, nose), mm."""
    e = np.linalg.norm(points - manual, axis=1)
    out = {k: float(np.nanmean(e[list(r)])) for k, r in REGIONS.items()}
    out["corners"] = float(np.nanmean(e[CORNERS]))
    out["inner"] = float(np.nanmean(e[INNER]))
    return out


def measure_detection(scan, params=None):
    """Detect on ``scan``: the Detection, wall and CPU seconds."""
    from anatoface.detect import DetectParams, detect_scan

    t, c = time.perf_counter(), time.process_time()
    det = detect_scan(scan, params=params or DetectParams())
    return det, time.perf_counter() - t, time.process_time() - c


def bench_raster(scan) -> list[str]:
    from anatoface.detect.camera import fit_camera, frame
    from anatoface.detect.raster import rasterize
    from anatoface.mesh.ray import MeshRayCaster

    cam = fit_camera(frame(np.array([0.0, 0, 1]), np.array([0.0, 1, 0])), scan.vertices, 384)
    c = time.process_time()
    for _ in range(3):
        buf = rasterize(scan.vertices, scan.faces, cam)
    t_z = (time.process_time() - c) / 3
    j, i = np.indices((cam.size, cam.size)).reshape(2, -1)
    half = cam.size / 2
    x, y = (i + 0.5 - half) / cam.pixels_per_mm, (half - (j + 0.5)) / cam.pixels_per_mm
    reach = 2.0 * float(np.linalg.norm(scan.vertices - cam.center, axis=1).max())
    o = cam.center + x[:, None] * cam.rotation[0] + y[:, None] * cam.rotation[1] + reach * cam.forward
    c = time.process_time()
    caster = MeshRayCaster(scan.vertices, scan.faces)
    hit, _, face, _ = caster.cast(o, np.tile(-cam.forward, (len(o), 1)))
    t_r = time.process_time() - c
    agree = float((face[hit] == buf.face.ravel()[hit]).mean())
    return ["| method | CPU s per 384² view | pixels on the scan |", "|---|---:|---:|",
            f"| z-buffer (`detect.raster.rasterize`) | {t_z:.3f} | {int(buf.mask.sum())} |",
            f"| ray per pixel (`mesh.ray.MeshRayCaster`, build + cast) | {t_r:.3f} | {int(hit.sum())} |",
            "", f"Same triangle at {agree:.1%} of the pixels both hit (the rest: ties on shared edges)."]


def _fit(scan, det):
    """Fit from a detection as ``anatoface reconstruct`` does (None: the landmark-free fit): the landmarks at or
    above the confidence threshold weighted by their confidence, the iBUG lip points, and the contours."""
    from anatoface.detect.scan import MIN_FIT_CONFIDENCE, detection_record
    from anatoface.pipeline import reconstruct
    from anatoface.prototype import load_prototype
    from anatoface.reconstruct.detect import detected_landmark_set, with_ibug_landmarks

    lms = None if det is None else detected_landmark_set(det.landmarks(min_confidence=MIN_FIT_CONFIDENCE),
                                                         detection_record(det))
    proto = load_prototype() if lms is None else with_ibug_landmarks(load_prototype(), lms.names)
    t = time.perf_counter()
    rec = reconstruct(scan, lms, adapt_layers=False, prototype=proto)
    return rec, time.perf_counter() - t


def _used(det) -> int:
    """Prototype landmarks the fit takes from ``det`` (those at or above the confidence threshold, less any the
    shaded-detection policy leaves out); 0 for none."""
    if det is None:
        return 0
    from anatoface.detect.scan import MIN_FIT_CONFIDENCE, detection_record
    from anatoface.reconstruct.detect import detected_landmark_set

    lms = detected_landmark_set(det.landmarks(min_confidence=MIN_FIT_CONFIDENCE), detection_record(det))
    return sum(not n.startswith("ibug_") for n in lms.names)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit", action="store_true", help="also fit from the detected landmarks (and without any)")
    ap.add_argument("--out", default=None, help="results markdown file (default: print)")
    args = ap.parse_args(argv)
    head = Header()
    from anatoface.detect import landmarker

    james, james_manual = load_james()
    demo, demo_manual = load_demoface()
    lines = ["# Landmark detection on real annotated scans (issue 29)", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_detect.py"
             + (" --fit" if args.fit else "") + " --out benchmarks/results_detect.md`", "",
             "## Rasteriser: z-buffer vs ray casting (james)", ""]
    lines += bench_raster(james)

    # detector start-up (graph and model loading), once per process
    c = time.perf_counter()
    landmarker.face_mesh_points(np.zeros((64, 64, 3), np.uint8))
    startup = time.perf_counter() - c
    from anatoface.prototype import load_prototype

    load_prototype()
    from dataclasses import replace

    grey = replace(james, texture=None, corner_uv=None, uv=None)   # james with its texture withheld
    dets = {}
    for name, scan in (("james", james), ("james, texture withheld", grey), ("DemoFace", demo)):
        measure_detection(scan)                     # warm: the timings below exclude one-off loading
        dets[name] = measure_detection(scan)
    dj, tj, cj = dets["james"]
    dd, td, cd = dets["DemoFace"]
    dg, tg, cg = dets["james, texture withheld"]
    ej = ibug_errors(dj.ibug68, james_manual)
    eg = ibug_errors(dg.ibug68, james_manual)
    lines += ["", "## Detection: the detector's own error after lifting and fusing", "",
              "| scan | rendered | views | wall s | CPU s | eyes | lips | nose | corners (6) | inner 41 "
              "| brows (hair) | jaw (silhouette) |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
              f"| james (68 manual iBUG) | {dj.source} | {dj.views} | {tj:.2f} | {cj:.2f} | {ej['eyes']:.2f} | "
              f"{ej['lips']:.2f} | {ej['nose']:.2f} | {ej['corners']:.2f} | {ej['inner']:.2f} | "
              f"{ej['brows']:.2f} | {ej['jaw']:.2f} |",
              f"| james, texture withheld | {dg.source} | {dg.views} | {tg:.2f} | {cg:.2f} | {eg['eyes']:.2f} | "
              f"{eg['lips']:.2f} | {eg['nose']:.2f} | {eg['corners']:.2f} | {eg['inner']:.2f} | "
              f"{eg['brows']:.2f} | {eg['jaw']:.2f} |"]
    dl = dd.landmarks()
    e5 = {n: float(np.linalg.norm(dl[n] - p)) if n in dl else float("nan") for n, p in demo_manual.items()}
    lines += ["", "| DemoFace (5 manual) | rendered | wall s | CPU s | " + " | ".join(DEMO_NAMES) + " | mean |",
              "|---|---|---:|---:|" + "---:|" * (len(DEMO_NAMES) + 1),
              f"| detected | {dd.source} | {td:.2f} | {cd:.2f} | " + " | ".join(f"{e5[n]:.2f}" for n in DEMO_NAMES)
              + f" | {np.nanmean(list(e5.values())):.2f} |",
              "", f"Errors in mm. Detector start-up (mediapipe graph and models, once per process): {startup:.2f} s "
              "wall; the prototype is loaded before timing (a fit loads it anyway)."]
    if args.fit:
        ict = json.loads((DATA / "ict" / "vertex_indices.json").read_text())["idx_to_landmark_verts"]
        ict = np.asarray(ict, dtype=np.int64)
        lines += ["", "## Fit from detected landmarks only", "",
                  "Default FitParams, no layers; the detected landmarks as `anatoface reconstruct` fits them "
                  "(`reconstruct.detect.detected_landmark_set`: the prototype landmarks at or above the confidence "
                  "threshold, weighted by it; the iBUG lip points as point landmarks at half weight; the lid, lip, "
                  "nose-base and brow contours; detected on shaded geometry, no contours, the outer eye corners left out "
                  "and a full-level pull for the profile's points and the lip midpoints only, ADR 024 and 026). "
                  "`used`: prototype landmarks. james: the fitted skin's iBUG-68 "
                  "vertices vs the manual points; DemoFace: the fitted landmark vertices vs its five manual points. "
                  "Wall s: detection + fit.", "",
                  "| scan | landmarks | used | eyes | lips | nose | inner 41 | brows (hair) | jaw (silhouette) | wall s |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]

        for label, det, t_det in (("detected (texture)", dj, tj), ("detected (shading, texture withheld)", dg, tg),
                                  ("none (landmark-free)", None, 0.0)):
            rec, tf = _fit(james, det)
            e = ibug_errors(rec.vertices[ict], james_manual)
            used = _used(det)
            lines.append(f"| james | {label} | {used} | {e['eyes']:.2f} | {e['lips']:.2f} | "
                         f"{e['nose']:.2f} | {e['inner']:.2f} | {e['brows']:.2f} | {e['jaw']:.2f} | "
                         f"{tf + t_det:.1f} |")
        proto = load_prototype()
        lines += ["", "| scan | landmarks | used | " + " | ".join(DEMO_NAMES) + " | mean | wall s |",
                  "|---|---|---:|" + "---:|" * (len(DEMO_NAMES) + 2)]
        for label, det in (("detected (shading)", dd), ("none (landmark-free)", None)):
            rec, tf = _fit(demo, det)
            e = [float(np.linalg.norm(rec.vertices[proto.landmarks[n]] - demo_manual[n])) for n in DEMO_NAMES]
            used = _used(det)
            lines.append(f"| DemoFace | {label} | {used} | " + " | ".join(f"{x:.2f}" for x in e)
                         + f" | {np.mean(e):.2f} | {tf + (td if det is not None else 0):.1f} |")
    lines += ["", head.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
