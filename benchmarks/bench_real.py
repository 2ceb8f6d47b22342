"""Landmark accuracy on real annotated scans: anatoface vs MeshMonk, per region.

The fit benchmarks measure on virtual scans of ICT identities, the model the prototype comes
from. This one measures on real scans against landmarks placed by hand:

* ``james`` (menpo3d sample scan): 68 manual iBUG-300W points (``james.ljson``, its groups stored
  out of order and read by label by :func:`anatoface.io.read_landmarks`);
* ``DemoFace`` (MeshMonk's real demo scan): 5 manual points (inner eye corners, nose tip, mouth
  corners, in MeshMonk's order).

Inputs (rows)
    ``manual``: the fit is given a subset of the manual points and evaluated on the rest. On james
    the subset is the 11 iBUG points whose definition agrees with a prototype landmark
    (:data:`anatoface.io.landmarks.IBUG68_TO_PROTOTYPE` without iBUG 27, whose bridge point is not
    the nasion's depth), evaluated on the other 57 (41 inner points + 16 jaw-line points, the jaw
    reported apart). On DemoFace (5 points) every point is left out in turn (5 fits on 4 points).
    ``manual+detected``: the same folds as ``manual`` (the same given points, evaluated on the same held-out
    points), the given points complemented by the scan's own detection as ``anatoface reconstruct -l`` does by
    default (:func:`anatoface.reconstruct.complement.complement_landmarks`, ADR 027: ``reconstruct(detect='on')``
    with the given landmarks; the detected prototype landmarks, lip points and contours the given set lacks,
    aligned to the given points on their shared names, the given ones winning). The detector sees the scan only,
    never a manual point; MeshMonk cannot detect, so its ``manual`` rows (the given points alone) are the peer.
    ``manual+contours``: the same subset, plus the even-numbered points of each iBUG contour
    (lids, lips, nose base, brows; not the jaw line, a silhouette) as contour constraints (:mod:`anatoface.skin.contours`:
    they hold the skin across the contour and let it slide along), evaluated on the same held-out set
    (the constraint points are in it: their error along the contour is what is left free).
    ``none``: no landmarks (pose search); evaluated on the same points as ``manual`` (all five on DemoFace).
    ``detected``: the landmarks ``anatoface reconstruct`` fits from :func:`anatoface.detect.scan.detect_scan`
    (:func:`anatoface.reconstruct.detect.detected_landmark_set`): the prototype landmarks at or above
    :data:`anatoface.detect.scan.MIN_FIT_CONFIDENCE`, weighted by their confidence, and the detector's iBUG lip
    points between the corners and the midpoints as point landmarks on the prototype's iBUG-68 vertices (half
    weight); no manual point; evaluated on the same points as ``none``. MeshMonk and the rigid fit get the same
    points. ``detected+contours``: the same plus the detector's iBUG-68 lid, lip, nose-base and brow points
    (``Detection.ibug68``, weighted by ``Detection.ibug68_confidence``; not the jaw or the bridge) as contour
    constraints, as ``anatoface reconstruct`` fits them. The detector's own error (its iBUG-68 points, or on
    DemoFace its prototype landmarks,
    against the manual ones; points it did not see left out) is given too.

Methods
    ``rigid``: landmark similarity only; ``anatoface``: :func:`anatoface.reconstruct` (skin only);
    ``meshmonk``, ``meshmonk_tuned``: MeshMonk's ``pyramid_register`` from the same landmarks and the
    same template (the prototype skin), as in ``bench_fit.py``/``bench_simpop.py``.

Metric
    For each held-out manual point, the distance (mm) from the fitted template's vertex for that
    point (the prototype's iBUG-68 vertex, :mod:`anatoface.prototype.ibug68`; on DemoFace the
    prototype landmark's vertex) to the manual point. Every method fits the same template, so
    MeshMonk's fitted mesh has the same vertices. Regions: brows (eyebrow hair, apart), eyes, nose,
    lips, jaw (a silhouette that depends on the annotator's view, apart).

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_real.py
    ANATOFACE_DATA=../shared/data python benchmarks/bench_real.py --scans james --methods rigid,anatoface --out -
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shlex
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

METHODS = ("rigid", "anatoface", "meshmonk", "meshmonk_tuned")
INPUTS = ("manual", "manual+contours", "manual+detected", "none", "detected", "detected+contours")
SCANS = ("james", "demoface")
#: contours the manual+contours rows leave out: the bridge is no line across which to slide, and the jaw points
#: of a 3D mark-up are a silhouette of the annotator's view (reconstruct_file leaves the jaw out too)
CONTOURS_LEFT_OUT = ("nose_bridge", "jaw")
#: methods run for each input
ALLOWED = {"manual": METHODS, "manual+contours": ("anatoface",), "manual+detected": ("anatoface",),
           "none": ("anatoface",), "detected": METHODS, "detected+contours": ("anatoface",)}
#: inputs whose anatoface fits detect on the scan to complement the given points (``reconstruct(detect='on')``)
COMPLEMENTED = ("manual+detected",)
#: iBUG points the james fit is given (those with a prototype counterpart, but the bridge point 27)
JAMES_GIVEN = (8, 30, 33, 36, 39, 42, 45, 48, 51, 54, 57)
#: DemoFace's five manual points, in the file's order (MeshMonk's template landmark order)
DEMOFACE_NAMES = ("endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L")
#: the report's regions, from the iBUG regions
REGION_OF = {"jaw": "jaw", "brow_R": "brows", "brow_L": "brows", "nose": "nose", "eye_R": "eyes",
             "eye_L": "eyes", "lips_outer": "lips", "lips_inner": "lips"}
REGIONS = ("eyes", "nose", "lips", "brows", "jaw")
_PROTO_REGION = {"endocanthion_R": "eyes", "endocanthion_L": "eyes", "pronasale": "nose", "cheilion_R": "lips",
                 "cheilion_L": "lips"}


def _data() -> Path:
    from anatoface.assets import mirror_dir

    d = mirror_dir()
    if d is None:
        raise SystemExit("set ANATOFACE_DATA to the data mirror (../shared/data)")
    return Path(d)


def _quiet():
    log = logging.getLogger("anatoface")
    level = log.level
    log.setLevel(logging.ERROR)
    return log, level


def load_scans(names) -> list[dict]:
    """Each scan as a dict: points, normals, faces, the scan object, manual points and their evaluation ids."""
    from anatoface.io import read_landmarks, read_scan
    from anatoface.prototype import load_prototype
    from anatoface.prototype.ibug68 import ibug68_indices, region_of

    d = _data()
    proto = load_prototype()
    out = []
    log, level = _quiet()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for name in names:
                if name == "james":
                    scan = read_scan(d / "scans/james/james.obj", units="mm")
                    lm = read_landmarks(d / "scans/james/james.ljson", units="mm")
                    pts = np.stack([lm[f"ibug_{i:02d}"] for i in range(68)])
                    vid = ibug68_indices()
                    labels = [f"ibug_{i:02d}" for i in range(68)]
                    region = [REGION_OF[region_of(i)] for i in range(68)]
                else:
                    scan = read_scan(d / "scans/demoface/DemoFace_10K.obj", units="mm")
                    pts = np.loadtxt(d / "scans/demoface/DemoFaceLandmarks.csv", delimiter=",")
                    vid = np.array([proto.landmarks[n] for n in DEMOFACE_NAMES])
                    labels = list(DEMOFACE_NAMES)
                    region = [_PROTO_REGION[n] for n in DEMOFACE_NAMES]
                out.append(dict(name=name, scan=scan, points=scan.vertices, normals=scan.normals, faces=scan.faces,
                                manual=np.asarray(pts, dtype=np.float64), vertex=np.asarray(vid, dtype=np.int64),
                                labels=labels, region=np.array(region)))
    finally:
        log.setLevel(level)
    return out


def folds(case: dict, inp: str) -> list[tuple[dict[str, np.ndarray], np.ndarray, dict | None]]:
    """Fits to run for one input: (prototype landmarks given, evaluated point ids, contour points or None)."""
    from anatoface.io.landmarks import IBUG68_TO_PROTOTYPE

    n = len(case["manual"])
    if inp in COMPLEMENTED:
        inp = "manual"
    if inp == "none":  # on james the held-out set of the manual rows, to compare like with like
        return [({}, np.setdiff1d(np.arange(68), JAMES_GIVEN) if case["name"] == "james" else np.arange(n), None)]
    if case["name"] == "james":
        name_of = {i: nm for nm, i in IBUG68_TO_PROTOTYPE.items()}
        given = {name_of[i]: case["manual"][i] for i in JAMES_GIVEN}
        rest = np.setdiff1d(np.arange(68), JAMES_GIVEN)
        contours = None
        if inp == "manual+contours":  # evaluated on the points given neither as landmarks nor as contour points
            contours, used = even_contour_points(case["manual"])
            rest = np.setdiff1d(rest, used)
        return [(given, rest, contours)]
    if inp == "manual+contours":
        return []  # five points make no contour
    out = []
    for k in range(n):
        given = {nm: case["manual"][i] for i, nm in enumerate(DEMOFACE_NAMES) if i != k}
        out.append((given, np.array([k]), None))
    return out


def even_contour_points(ibug: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The even-numbered iBUG points of each contour chain (not :data:`CONTOURS_LEFT_OUT`), as contour point sets (mm),
    and the iBUG ids used."""
    from anatoface.prototype.ibug68 import IBUG68_CONTOURS

    out, used = {}, set()
    for name, chain in IBUG68_CONTOURS.items():
        ids = sorted({i for i in chain if i % 2 == 0 and i not in JAMES_GIVEN})
        if len(ids) and name not in CONTOURS_LEFT_OUT:
            out[name] = ibug[ids]
            used |= set(ids)
    return out, np.array(sorted(used), dtype=np.int64)


def detect(case: dict):
    """The detector's :class:`anatoface.detect.Detection` of the scan, or None and a note why not."""
    try:
        from anatoface.detect.scan import detect_scan
    except ImportError:
        return None, "`anatoface.detect` is not importable in this checkout; the detected rows are left out"
    try:
        return detect_scan(case["scan"]), None
    except Exception as exc:  # noqa: BLE001 - a benchmark notes any failure of the stage it does not own
        return None, f"the detector found no face ({type(exc).__name__}: {exc}); the detected rows are left out"


def detected_inputs(det, case: dict) -> dict[str, list]:
    """The folds of the ``detected`` and ``detected+contours`` rows: (landmarks, evaluated ids, contours, weights).

    The landmarks are those ``anatoface reconstruct`` fits (:func:`anatoface.reconstruct.detect.detected_landmark_set`:
    the prototype landmarks at or above the confidence threshold, weighted by their confidence, and the iBUG lip
    points as point landmarks); ``detected+contours`` adds the detector's contours as reconstruct does
    (:func:`anatoface.reconstruct.detect.detected_contours`).
    """
    import dataclasses

    from anatoface.detect.scan import MIN_FIT_CONFIDENCE, detection_record
    from anatoface.reconstruct.detect import detected_landmark_set

    record = detection_record(det)
    lms = detected_landmark_set(det.landmarks(min_confidence=MIN_FIT_CONFIDENCE), record)
    held = np.setdiff1d(np.arange(68), JAMES_GIVEN) if case["name"] == "james" else np.arange(len(case["manual"]))
    return {"detected": [(dataclasses.replace(lms, contours=None), held, None, None)],
            "detected+contours": [(lms, held, None, None)]}


def detector_row(det, case: dict, seconds: float) -> dict:
    """The detector's own error against the manual points (those it saw)."""
    if case["name"] == "james":
        mine = np.asarray(det.ibug68, dtype=np.float64)
    else:
        got = det.landmarks()
        mine = np.stack([got.get(n, np.full(3, np.nan)) for n in DEMOFACE_NAMES])
    e = np.linalg.norm(mine - case["manual"], axis=1)
    seen = np.isfinite(e)
    return {"scan": case["name"], "input": "detected", "method": f"detector ({det.source})", "fits": 1,
            "seconds": seconds, **summarise(e[seen], case["region"][seen]),
            "per_point": {lb: float(v) for lb, v, ok in zip(case["labels"], e, seen, strict=True) if ok}}


def run_fit(method: str, case: dict, given: dict[str, np.ndarray], contours, weights=None, options=None,
            detect: bool = False) -> tuple[np.ndarray, float, float]:
    """Fitted template vertices, wall and CPU seconds (the detection's included with ``detect``: the given
    landmarks complemented by the scan's own, on the scan read with its texture)."""
    import peers

    from anatoface.pipeline import reconstruct
    from anatoface.prototype import load_prototype
    from anatoface.reconstruct.detect import with_ibug_landmarks
    from anatoface.reconstruct.scan import LandmarkSet

    names = list(given.names if isinstance(given, LandmarkSet) else given)
    proto = with_ibug_landmarks(load_prototype(), names)   # the detected lip points name iBUG-68 vertices
    template, faces = proto.skin.vertices, proto.skin.faces
    lm_index = np.array([proto.landmarks[n] for n in names], dtype=np.int64)
    lm = (np.asarray(given.points, dtype=np.float64) if isinstance(given, LandmarkSet)
          else np.array([given[n] for n in names]) if names else np.zeros((0, 3)))
    scan = {"points": case["points"], "normals": case["normals"], "faces": case["faces"]}
    t0, c0 = time.perf_counter(), time.process_time()
    if method == "anatoface":
        from anatoface.params import ReconstructParams

        kw = {"params": ReconstructParams.from_flat(options or {})}
        if contours:
            kw["contours"] = contours
            if weights is not None:
                kw["contour_weights"] = weights
        if detect:
            kw["detect"] = "on"
        rec = reconstruct(case["scan"] if detect else peers._anatoface_scan(scan), given or None,
                          adapt_layers=False, prototype=proto, **kw)
        fitted = rec.vertices
    elif method == "rigid":
        fitted, _ = peers.fit_rigid(scan, template, faces, lm_index, lm)
    else:
        fitted, _ = peers.METHODS[method](scan, template, faces, lm_index, lm)
    return np.asarray(fitted, dtype=np.float64), time.perf_counter() - t0, time.process_time() - c0


def summarise(err: np.ndarray, region: np.ndarray) -> dict:
    out = {}
    for r in REGIONS:
        m = region == r
        if m.any():
            out[r] = float(err[m].mean())
    inner = (region != "jaw")
    out["inner"] = float(err[inner].mean()) if inner.any() else float("nan")
    out["inner_median"] = float(np.median(err[inner])) if inner.any() else float("nan")
    nb = inner & (region != "brows")
    out["no_brows"] = float(err[nb].mean()) if nb.any() else float("nan")
    out["no_brows_median"] = float(np.median(err[nb])) if nb.any() else float("nan")
    out["n_no_brows"] = int(nb.sum())
    out["n_inner"] = int(inner.sum())
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scans", default=",".join(SCANS), help=f"comma list of {SCANS}")
    ap.add_argument("--methods", default=",".join(METHODS), help=f"comma list of {METHODS}")
    ap.add_argument("--inputs", default=",".join(INPUTS), help=f"comma list of {INPUTS}")
    ap.add_argument("--options", default="{}", help="FlatParams fields for the anatoface fits, as JSON")
    ap.add_argument("--out", default=str(HERE / "results_real.md"), help="markdown results ('-' for none)")
    ap.add_argument("--json", default=None, help="also write the raw rows as JSON to this path")
    ap.add_argument("--note", action="append", default=[], help="free-text note line for the results file")
    args = ap.parse_args(argv)
    scans = [s.strip() for s in args.scans.split(",") if s.strip()]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    inputs = [m.strip() for m in args.inputs.split(",") if m.strip()]
    for what, got, known in (("scans", scans, SCANS), ("methods", methods, METHODS), ("inputs", inputs, INPUTS)):
        bad = sorted(set(got) - set(known))
        if bad:
            ap.error(f"unknown {what} {bad}; choose from {known}")
    os.environ.setdefault("ANATOFACE_DATA", str(HERE.parent.parent / "shared" / "data"))
    from _timing import Header

    header = Header()
    cases = load_scans(scans)
    rows, notes = [], []
    log, level = _quiet()
    try:
        for case in cases:
            detected: dict[str, list] = {}
            if any(i.startswith("detected") for i in inputs):
                t0 = time.process_time()
                det, why = detect(case)
                secs = time.process_time() - t0
                if det is None:
                    notes.append(f"{case['name']}: {why}")
                else:
                    rows.append(detector_row(det, case, secs))
                    detected = detected_inputs(det, case)
            for inp in inputs:
                fl = detected.get(inp, []) if inp.startswith("detected") else [(*f, None) for f in folds(case, inp)]
                if not fl:
                    continue
                for m in methods:
                    if m not in ALLOWED[inp]:
                        continue  # the peers need landmarks; contour constraints are anatoface's
                    errs, ids, secs = [], [], []
                    for given, held, contours, weights in fl:
                        if m != "anatoface" and len(getattr(given, "names", given)) < 3:
                            continue
                        fitted, wall, cpu = run_fit(m, case, given, contours if m == "anatoface" else None,
                                                    weights, options=json.loads(args.options),
                                                    detect=inp in COMPLEMENTED)
                        errs.append(np.linalg.norm(fitted[case["vertex"][held]] - case["manual"][held], axis=1))
                        ids.append(held)
                        secs.append(cpu)
                    if not errs:
                        continue
                    e = np.concatenate(errs)
                    reg = case["region"][np.concatenate(ids)]
                    row = {"scan": case["name"], "input": inp, "method": m, "fits": len(errs),
                           "seconds": float(np.mean(secs)), **summarise(e, reg),
                           "per_point": {case["labels"][i]: float(v) for i, v in
                                         zip(np.concatenate(ids), e, strict=True)}}
                    rows.append(row)
                    print(f"{case['name']:9s} {inp:16s} {m:15s} inner {row['inner']:.2f}  no-brows "
                          f"{row['no_brows']:.2f}  ({len(errs)} fits, {row['seconds']:.1f} CPU s)", flush=True)
    finally:
        log.setLevel(level)
    if args.out != "-":
        meta = {"command": command_line(argv), "machine_line": header.line()}
        out = Path(args.out)
        tmp = out.with_suffix(out.suffix + ".tmp")
        tmp.write_text(render(rows, notes + args.note, meta))
        os.replace(tmp, out)
        print(f"wrote {out}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "notes": notes}, indent=1))
    return 0


def region_of_label(label: str) -> str:
    from anatoface.prototype.ibug68 import region_of

    return REGION_OF[region_of(int(label[5:]))] if label.startswith("ibug_") else _PROTO_REGION[label]


def command_line(argv: list[str]) -> str:
    """The command of the results file: the arguments but ``--json`` and the ``--note`` lines (shown below)."""
    keep, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--json", "--note"):
            skip = True
        elif not a.startswith(("--json=", "--note=")):
            keep.append(a)
    notes = " (and the `--note` lines below)" if any(a == "--note" or a.startswith("--note=") for a in argv) else ""
    return f"`{f'ANATOFACE_DATA=../shared/data python benchmarks/bench_real.py {shlex.join(keep)}'.rstrip()}`{notes}"


def _f(x) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.2f}"


def render(rows, notes, meta) -> str:
    L = ["# Landmark accuracy on real annotated scans", "",
         f"Command: {meta['command']}  ", meta["machine_line"] + "  ",
         "Scans: james (menpo3d, 68 manual iBUG-300W points), DemoFace (MeshMonk, 5 manual points). Template: the "
         "prototype skin for every method. Error: distance from the fitted template's vertex of each held-out manual "
         "point (the prototype's iBUG-68 vertex; on DemoFace the prototype landmark's) to the manual point, mm, mean "
         "per region. `manual` on james: fitted on 11 iBUG points (jaw 8, nose 30 and 33, eye corners 36/39/42/45, "
         "lips 48/51/54/57), evaluated on the other 57; on DemoFace leave-one-out (5 fits on 4 points). "
         "`manual+contours`: the same plus the even-numbered contour points (lids, lips, nose base, brows) "
         "as contour constraints (slide along, held across), evaluated on the points given neither way. "
         "`manual+detected`: the `manual` folds (same given points, same held-out points), the given points "
         "complemented by the scan's own detection as `anatoface reconstruct -l` does (ADR 027: the detected "
         "landmarks, lip points and contours the given set lacks, aligned to the given points, the given ones "
         "winning; CPU s include the detection); its MeshMonk peer is the `manual` row (MeshMonk cannot detect). "
         "`none`: no "
         "landmarks, evaluated as `manual`. `detected`: the detector's prototype landmarks (confidence >= 0.2, "
         "weighted by it) and its iBUG lip points between the corners and midpoints (point landmarks at half "
         "weight), no manual point, evaluated as `none` (MeshMonk and rigid get the same points); "
         "`detected+contours`: the same plus the detector's iBUG-68 lid, lip, nose-base and brow points as "
         "contour constraints weighted by their confidence, as `anatoface reconstruct` fits them; `detector` rows: "
         "the detector's own points against the manual ones. "
         "Inner = all but the jaw line; brows are eyebrow hair. "
         "Time: CPU seconds per fit (the machine was shared by other jobs: upper bounds).", "",
         "| scan | input | method | fits | eyes | nose | lips | brows | jaw | inner (mean / median) | "
         "inner, no brows (mean / median) | points (no brows) | CPU s |",
         "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        L.append(f"| {r['scan']} | {r['input']} | {r['method']} | {r['fits']} | {_f(r.get('eyes'))} | "
                 f"{_f(r.get('nose'))} | {_f(r.get('lips'))} | {_f(r.get('brows'))} | {_f(r.get('jaw'))} | "
                 f"{_f(r['inner'])} / {_f(r['inner_median'])} | {_f(r['no_brows'])} / {_f(r['no_brows_median'])} | "
                 f"{r['n_no_brows']} | {_f(r['seconds'])} |")
    L.append("")
    by = {(r["scan"], r["input"], r["method"]): r for r in rows}
    ratios = []
    for (scan, inp, m), r in by.items():
        if m != "anatoface" or inp not in ("manual", "manual+detected", "detected", "detected+contours"):
            continue
        for peer in ("meshmonk", "meshmonk_tuned"):
            p = by.get((scan, inp.split("+")[0], peer))  # the peers take the same landmarks, no contours
            if p is not None:
                ratios.append(f"{scan}, {inp}: anatoface / {peer} = {r['no_brows'] / p['no_brows']:.2f} "
                              f"(no brows), {r['inner'] / p['inner']:.2f} (brows included)")
    for (scan, inp, _m), r in by.items():
        if inp != "manual+contours":
            continue
        # like with like: every row's error on the points the contour fit was given nothing about
        keep = [k for k in r["per_point"] if region_of_label(k) not in ("jaw", "brows")]
        line = []
        for key in (("manual", "anatoface"), ("manual+contours", "anatoface"), ("manual", "meshmonk"),
                    ("manual", "meshmonk_tuned")):
            q = by.get((scan, *key))
            if q is not None:
                line.append(f"{key[1]} ({key[0]}) {np.mean([q['per_point'][k] for k in keep]):.2f}")
        ratios.append(f"{scan}, on the {len(keep)} inner points (brows out) given neither as landmarks nor as "
                      f"contour points: " + ", ".join(line) + " mm")
    if ratios:
        L += ["Error ratios (the issue's targets: ≤ 0.7; detected-only ≤ 2.0 mm inner without brows):", ""] + [f"- {x}" for x in ratios] + [""]
    L += [f"- {n}" for n in notes]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
