"""Inter-subject correspondence on MeshMonk's simulated faces: anatoface vs MeshMonk.

The fit benchmark (``bench_fit.py``) takes its subjects and its ground truth from the ICT
model the prototype comes from. This one uses data from elsewhere: MeshMonk's simulated
population (``meshmonk/simpop/SIMPOP_NN.obj``, 7,160-vertex face masks in one vertex order,
so vertex ``t`` of every face is the same anatomical point). Each face is scanned by the
virtual range scanner (same settings as ``bench_fit.py``: 640×480, noise 0.1–0.3 mm along
the ray, grazing dropout, 4 random holes; one front view by default). Landmarks: MeshMonk's
own five template points (inner eye corners, nose tip, mouth corners), carried to every face
through the shared vertex order (barycentric coordinates on the template), plus Gaussian
noise (σ = 1 mm per coordinate). Every method fits the same template (the prototype skin,
a whole head: the face masks leave the rest of it unobserved) to every scan with the same
five landmarks. ``anatoface_detect``: the five complemented by the scan's own detection
(``reconstruct(detect='on')``, ADR 027, as ``anatoface reconstruct -l --detect`` does; the virtual scans have
no texture, so the detector sees their shaded geometry, which the default ``'auto'`` leaves out beside given
points); on a scan where it finds no face, the five alone (the results say on how many it found one).

Metric: transfer error
    A fit maps each face into the prototype's vertex order. Take the first face as the
    reference: a SIMPOP vertex ``t`` is located on the reference's fit (closest point:
    triangle and barycentric coordinates), the same barycentric point is taken on face
    ``j``'s fit, and its distance to the true ``S_j[t]`` is the error. Over the vertices
    ``t`` that both scans observed (true position within 1.5 mm of a scan point); mean /
    median / 95th percentile over the vertices
    of each pair, then averaged over the pairs (reference, j), mm. It adds the errors of two
    fits, so it is larger than a single fit's correspondence error.
    ``rigid`` (similarity from the five landmarks) is the no-fit baseline: how far the
    simulated faces differ.
wall time
    Of the fitting call, in a fresh subprocess per (face, method) (``bench_fit.py``'s worker).

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_simpop.py               # 8 faces
    ANATOFACE_DATA=../shared/data python benchmarks/bench_simpop.py --faces 3 --methods rigid,anatoface --out -
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shlex
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import Header  # noqa: E402

METHODS = ("rigid", "anatoface", "anatoface_detect", "anatoface_identity", "anatoface_cohort", "meshmonk",
           "meshmonk_tuned")
#: fitted after the others, from what they gave (``anatoface_cohort``: the mean of the anatoface fits)
SECOND_PASS = ("anatoface_cohort",)
#: MeshMonk's TemplateLandmarks.csv rows, in file order (see README: landmarks)
FIVE = ("endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L")


def _data() -> Path:
    from anatoface.assets import mirror_dir

    d = mirror_dir()
    if d is None:
        raise SystemExit("set ANATOFACE_DATA to the data mirror (../shared/data): the simulated faces are not fetched")
    return Path(d)


def load_faces(n: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """The first ``n`` simulated faces (vertices, mm), their shared triangles and the 5 true landmarks per face."""
    import warnings

    from anatoface.io import read_scan
    from anatoface.mesh import MeshClosestPoint

    d = _data() / "meshmonk"
    log = logging.getLogger("anatoface")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the OBJ files name material libraries that are not there
            template = read_scan(d / "Template.obj")
            faces_v = [read_scan(d / "simpop" / f"SIMPOP_{i:02d}.obj").vertices for i in range(1, n + 1)]
    finally:
        log.setLevel(level)
    tri = template.faces
    lm_t = np.loadtxt(d / "TemplateLandmarks.csv", delimiter=",")
    _, _, fi, bary = MeshClosestPoint(template.vertices, tri).query(lm_t)
    lms = np.stack([np.einsum("kj,kji->ki", bary, v[tri[fi]]) for v in faces_v])
    return faces_v, tri, lms


def make_case(i: int, v: np.ndarray, tri: np.ndarray, lm_true: np.ndarray, *, views: int, seed: int,
              noise_mm: float) -> dict:
    from bench_fit import SCAN

    from anatoface.prototype import load_prototype
    from anatoface.synth import scan_mesh

    rng = np.random.default_rng([seed, i, views])
    scan = scan_mesh(v, tri, views=views, rng=rng, **SCAN)
    proto = load_prototype()
    case = dict(name=f"SIMPOP_{i + 1:02d}-{views}v", points=scan.points, normals=scan.normals, faces=scan.faces,
                lm=lm_true + noise_mm * rng.standard_normal(lm_true.shape), lm_true=lm_true,
                lm_index=np.array([proto.landmarks[n] for n in FIVE]), lm_names=np.array(FIVE), truth=v)
    case["observed"] = observed(case)
    return case


def _save(case: dict, path: Path) -> None:
    np.savez(path, points=case["points"], normals=case["normals"], faces=case["faces"], lm=case["lm"],
             lm_true=case["lm_true"], lm_index=case["lm_index"], lm_names=case["lm_names"])


def observed(case: dict, mm: float = 1.5) -> np.ndarray:
    """(T,) bool: SIMPOP vertices whose true position lies within ``mm`` of a scan point (``case['observed']``
    when :func:`make_case` stored it)."""
    if "observed" in case:
        return case["observed"]
    d, _ = cKDTree(case["points"]).query(case["truth"], distance_upper_bound=mm, workers=-1)
    return np.isfinite(d)


def transfer_errors(ref: dict, other: dict, fit_ref: np.ndarray, fit_other: np.ndarray,
                    faces: np.ndarray, *, search=None) -> np.ndarray:
    """Errors (mm) of carrying the reference's SIMPOP vertices to ``other`` through the two fits.

    Every vertex both scans observed is located at its closest point on the reference fit
    (however far: a fit that misses the surface pays for it in the error). ``search``: a
    :class:`anatoface.mesh.MeshClosestPoint` of the reference fit, shared by its pairs.
    """
    from anatoface.mesh import MeshClosestPoint

    keep = observed(ref) & observed(other)
    search = search if search is not None else MeshClosestPoint(fit_ref, faces)
    _, _, fi, bary = search.query(ref["truth"][keep])
    pred = np.einsum("kj,kji->ki", bary, fit_other[faces[fi]])
    return np.linalg.norm(pred - other["truth"][keep], axis=1)


def detection_errors(case: dict) -> dict:
    """The detector on a case's scan (shaded geometry, as ``anatoface_detect`` runs it): found or not, the five
    landmarks' errors against their true positions (mm, NaN where not detected) and its CPU seconds."""
    import time

    from anatoface.detect import detect_landmarks
    from anatoface.errors import DetectionError

    c = time.process_time()
    try:
        det = detect_landmarks(case["points"], case["faces"])
    except DetectionError as e:
        return {"found": False, "errors": [float("nan")] * len(FIVE), "cpu_s": time.process_time() - c,
                "why": str(e)}
    cpu = time.process_time() - c
    at = dict(zip(det.names, det.points, strict=True))
    err = [float(np.linalg.norm(at[n] - case["lm_true"][k])) if n in at else float("nan") for k, n in enumerate(FIVE)]
    return {"found": True, "errors": err, "cpu_s": cpu}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=8, help="simulated faces used (SIMPOP_01..NN; the first is the reference)")
    ap.add_argument("--views", type=int, default=1, choices=(1, 2, 3))
    ap.add_argument("--methods", default=",".join(METHODS), help=f"comma list of {METHODS}")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--landmark-noise", type=float, default=1.0, help="landmark noise σ per coordinate, mm")
    ap.add_argument("--timeout", type=float, default=1200.0, help="seconds per (face, method)")
    ap.add_argument("--out", default=str(HERE / "results_simpop.md"), help="markdown results ('-' for none)")
    ap.add_argument("--json", default=None, help="also write the raw rows as JSON to this path")
    ap.add_argument("--options", default="{}", help="FlatParams fields for the anatoface methods, as JSON")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = sorted(set(methods) - set(METHODS))
    if bad:
        ap.error(f"unknown methods {bad}; choose from {METHODS}")
    if args.faces < 2:
        ap.error("--faces needs at least 2 (a reference and one other face)")
    if "anatoface_cohort" in methods and "anatoface" not in methods:
        ap.error("anatoface_cohort refits from the mean of the anatoface fits: add anatoface to --methods")
    os.environ.setdefault("ANATOFACE_DATA", str(HERE.parent.parent / "shared" / "data"))
    from bench_fit import run_method

    from anatoface.prototype import load_prototype

    faces = load_prototype().skin.faces
    header = Header()  # at the start: the commit the workers run, the load before them
    verts, tri, lms = load_faces(args.faces)
    cases, fits, times = [], {m: [] for m in methods}, {m: [] for m in methods}
    detected: list[bool] = []  # per face, anatoface_detect's detection complemented the five
    detections: list[dict] = []  # per face, the detector's own error (with anatoface_detect)
    with tempfile.TemporaryDirectory(prefix="bench_simpop_") as tmp:
        for i, (v, lm) in enumerate(zip(verts, lms, strict=True)):
            case = make_case(i, v, tri, lm, views=args.views, seed=args.seed, noise_mm=args.landmark_noise)
            cases.append(case)
            path = Path(tmp) / f"face{i}.npz"
            _save(case, path)
            line = [f"{case['name']}: {len(case['points']):,} points, {int(case['observed'].sum()):,} observed vertices"]
            for m in methods:
                if m in SECOND_PASS:
                    continue
                r = run_method(m, path, json.loads(args.options) if m.startswith("anatoface") else {}, args.timeout)
                if "error" in r:
                    raise SystemExit(f"{m} failed on {case['name']}: {r['error']}")
                fits[m].append(r["fitted"])
                times[m].append(r["seconds"])
                line.append(f"{m} {r['seconds']:.1f} s")
                if m == "anatoface_detect":  # did the detector find a face to complement the five?
                    det = ((r.get("info") or {}).get("report") or {}).get("detection") or {}
                    detected.append(det.get("status") == "detected" and "rejected" not in (det.get("complement") or {}))
                    detections.append(detection_errors(case))
                    line.append(f"detector {np.nanmean(detections[-1]['errors']):.2f} mm "
                                f"{detections[-1]['cpu_s']:.2f} CPU s")
            print("  ".join(line), flush=True)
        if "anatoface_cohort" in methods:
            # the groupwise step: the cohort's mean face (generalised Procrustes of its anatoface fits on the
            # face region, as `anatoface stats` does by default; size kept) becomes the template, and every
            # face is fitted again from it
            from anatoface.apps.stats import procrustes_align

            _, mean = procrustes_align(np.stack(fits["anatoface"]), scale=True,
                                       region=load_prototype().skin.face_region)
            mean_path = Path(tmp) / "cohort_mean.npy"
            np.save(mean_path, mean)
            for i, case in enumerate(cases):
                r = run_method("anatoface_cohort", Path(tmp) / f"face{i}.npz", {"template_skin": str(mean_path)},
                               args.timeout)
                if "error" in r:
                    raise SystemExit(f"anatoface_cohort failed on {case['name']}: {r['error']}")
                fits["anatoface_cohort"].append(r["fitted"])
                times["anatoface_cohort"].append(r["seconds"])
                print(f"{case['name']}: anatoface_cohort {r['seconds']:.1f} s", flush=True)
    from anatoface.mesh import MeshClosestPoint

    rows = []
    for m in methods:
        ref_search = MeshClosestPoint(fits[m][0], faces)
        for j in range(1, len(cases)):
            e = transfer_errors(cases[0], cases[j], fits[m][0], fits[m][j], faces, search=ref_search)
            rows.append({"method": m, "pair": f"{cases[0]['name']} → {cases[j]['name']}", "n": int(len(e)),
                         "mean": float(e.mean()), "median": float(np.median(e)), "p95": float(np.percentile(e, 95))})
    summary = {}
    for m in methods:
        rr = [r for r in rows if r["method"] == m]
        summary[m] = {k: float(np.mean([r[k] for r in rr])) for k in ("mean", "median", "p95")}
        summary[m].update(seconds=float(np.mean(times[m])), seconds_max=float(np.max(times[m])),
                          n=float(np.mean([r["n"] for r in rr])))
    if "anatoface_detect" in methods:
        print(f"anatoface_detect: detection complemented the five on {sum(detected)} of {len(detected)} scans")
        found = [d for d in detections if d["found"]]
        if found:
            print(f"detector: face found on {len(found)} of {len(detections)} scans; five-point error "
                  f"{np.nanmean([d['errors'] for d in found]):.2f} mm; {np.mean([d['cpu_s'] for d in detections]):.2f} "
                  "CPU s per scan")
    print("\ntransfer error (mean over pairs)")
    for m, s in summary.items():
        print(f"  {m:15s} mean {s['mean']:.2f}  median {s['median']:.2f}  p95 {s['p95']:.2f}  {s['seconds']:.1f} s")
    if args.out != "-":
        meta = {"command": "ANATOFACE_DATA=../shared/data python benchmarks/bench_simpop.py " + shlex.join(argv),
                "machine_line": header.line()}
        out = Path(args.out)
        tmp_out = out.with_suffix(out.suffix + ".tmp")
        tmp_out.write_text(render(cases, rows, summary, methods, args, meta, detected, detections))
        os.replace(tmp_out, out)
        print(f"wrote {out}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "summary": summary}, indent=1))
    return 0


def render(cases, rows, summary, methods, args, meta, detected=(), detections=()) -> str:
    L = ["# Inter-subject correspondence on MeshMonk's simulated faces", "",
         f"Command: `{meta['command']}`  ",
         meta["machine_line"] + "  ",
         f"Faces: SIMPOP_01–{len(cases):02d} (MeshMonk, Apache-2.0; 7,160-vertex face masks in one vertex order), "
         f"{args.views}-view virtual scans (`bench_fit.py`'s scanner settings); landmarks: MeshMonk's five template "
         f"points carried to each face, + N(0, {args.landmark_noise} mm) per coordinate; template: the prototype "
         "skin for every method"
         + (", except `anatoface_cohort`: every face fitted again from the mean of the `anatoface` fits "
            "(generalised Procrustes on the face region, as `anatoface stats` by default, size kept; "
            "`reconstruct(template=...)`, `anatoface batch --template`), "
            "its time that of the second fit alone" if "anatoface_cohort" in methods else "") + ".  ",
         "Transfer error: a SIMPOP vertex located on the first face's fit and read off at the same barycentric point "
         "of another face's fit, against its true position there; over the vertices both scans observed; mean, "
         "median and p95 per pair, averaged over the pairs (mm). It adds two fits' errors. Time: wall time of one "
         "fit (s), mean / max over the faces.", "",
         "| method | pairs | vertices per pair | mean | median | p95 | time (s) |",
         "|---|---:|---:|---:|---:|---:|---:|"]
    for m in methods:
        s = summary[m]
        L.append(f"| {m} | {len(cases) - 1} | {s['n']:,.0f} | {s['mean']:.2f} | {s['median']:.2f} | {s['p95']:.2f} | "
                 f"{s['seconds']:.1f} / {s['seconds_max']:.1f} |")
    if "anatoface" in summary:
        a = summary["anatoface"]
        ratios = [f"{m}: error ratio {a['mean'] / summary[m]['mean']:.2f} (p95 {a['p95'] / summary[m]['p95']:.2f})"
                  + (f", speed-up {summary[m]['seconds'] / a['seconds']:.1f}×" if m not in ("rigid", *SECOND_PASS)
                     else "")
                  for m in methods if m != "anatoface"]
        if ratios:
            L += ["", "anatoface vs " + "; ".join(ratios) + "."]
    if "anatoface_detect" in methods:
        L += ["", f"`anatoface_detect`: the detector found a face to complement the five landmarks on "
                  f"{sum(detected)} of {len(detected)} scans (the others fitted from the five alone)."]
    if detections:
        L += ["", "The detector itself on the scans (`detect_landmarks` on the scan's shaded geometry, in the benchmark's "
              "process; error of the five detected landmarks against their true positions, before the landmark "
              "noise, mm; CPU s of one detection):", "",
              "| scan | found | " + " | ".join(FIVE) + " | mean | CPU s |", "|---|---|" + "---:|" * (len(FIVE) + 2)]
        for c, d in zip(cases, detections, strict=True):
            e = d["errors"]
            L.append(f"| {c['name']} | {'yes' if d['found'] else 'no'} | " + " | ".join(f"{x:.2f}" for x in e)
                     + f" | {np.nanmean(e) if d['found'] else float('nan'):.2f} | {d['cpu_s']:.2f} |")
        found = [d for d in detections if d["found"]]
        if found:
            E = np.array([d["errors"] for d in found])
            L.append(f"| mean ({len(found)} found) | | " + " | ".join(f"{x:.2f}" for x in np.nanmean(E, axis=0))
                     + f" | {np.nanmean(E):.2f} | {np.mean([d['cpu_s'] for d in detections]):.2f} |")
    L += ["", "## Per pair", "", "| method | pair | vertices | mean | median | p95 |", "|---|---|---:|---:|---:|---:|"]
    L += [f"| {r['method']} | {r['pair']} | {r['n']:,} | {r['mean']:.2f} | {r['median']:.2f} | {r['p95']:.2f} |"
          for r in rows]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
