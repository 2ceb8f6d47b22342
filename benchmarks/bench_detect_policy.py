"""How the fit takes landmarks detected on shaded geometry: the policies compared over several detections.

Scans (data mirror): ``DemoFace`` (no texture: shaded geometry, its 5 manual points) and ``james`` with its
texture withheld (shaded renders, its 41 inner iBUG points, brows and jaw out), as ``bench_detect.py``.
Each scan is detected under the default ``DetectParams`` and five other detector settings (the detection's
own scatter: a policy tuned to one detection of one scan would not hold over the others), and each
detection is fitted (default FitParams, no layers) under four policies:

- ``ADR 024``: every detected landmark, no pull on the full level (``full_level_weight`` 0);
- ``profile + lip midpoints``: the same, but :data:`anatoface.reconstruct.detect.SHADED_FULL_LEVEL` at
  full weight on the full level;
- ``outer corners out``: ADR 024's, without :data:`anatoface.reconstruct.detect.SHADED_LEFT_OUT`;
- ``ADR 026``: both (what ``reconstruct`` does: :func:`anatoface.reconstruct.detect.detected_landmark_set`).

Error: mean distance of the fitted landmark vertices from the manual points, mm. CPU s: one detection
and one fit under the ADR 026 policy (``time.process_time``), default settings.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_detect_policy.py --out benchmarks/results_detect.md
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import Header, emit_section  # noqa: E402
from bench_detect import DATA, DEMO_NAMES, ibug_errors, load_demoface, load_james  # noqa: E402

BEGIN = "<!-- bench_detect_policy.py: begin -->"
END = "<!-- bench_detect_policy.py: end -->"
#: detector settings besides the default (DetectParams fields)
SETTINGS = ({}, {"image_size": 384}, {"image_size": 288}, {"yaw_deg": 25.0}, {"pitch_deg": 16.0},
            {"face_fill": 0.7})
POLICIES = ("ADR 024", "profile + lip midpoints", "outer corners out", "ADR 026")


def policy_set(found: dict, record: dict, policy: str):
    """The LandmarkSet the fit takes from a shaded detection under ``policy``."""
    from anatoface.reconstruct.detect import detected_landmark_set

    if policy in ("ADR 024", "profile + lip midpoints"):
        record = {**record, "source": "colors"}     # every landmark and its contours, full weight: then undone
        lms = detected_landmark_set(found, record)
        full = np.zeros(len(lms.names))
        if policy == "profile + lip midpoints":
            from anatoface.reconstruct.detect import SHADED_FULL_LEVEL

            full = np.array([1.0 if n in SHADED_FULL_LEVEL else 0.0 for n in lms.names])
        return dataclasses.replace(lms, contours=None, full_level_weight=full)
    lms = detected_landmark_set(found, record)
    if policy == "outer corners out":
        return dataclasses.replace(lms, full_level_weight=0.0)
    return lms


def _fit(scan, lms):
    from anatoface.pipeline import reconstruct
    from anatoface.prototype import load_prototype
    from anatoface.reconstruct.detect import with_ibug_landmarks

    c = time.process_time()
    rec = reconstruct(scan, lms, adapt_layers=False, prototype=with_ibug_landmarks(load_prototype(), lms.names))
    return rec, time.process_time() - c


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="results markdown file whose section to replace (default: print)")
    args = ap.parse_args(argv)
    head = Header()
    from anatoface.detect import DetectParams, detect_scan
    from anatoface.detect.scan import MIN_FIT_CONFIDENCE, detection_record
    from anatoface.prototype import load_prototype

    proto = load_prototype()
    james, james_manual = load_james()
    demo, demo_manual = load_demoface()
    grey = dataclasses.replace(james, texture=None, corner_uv=None, uv=None)
    ict = np.asarray(json.loads((DATA / "ict" / "vertex_indices.json").read_text())["idx_to_landmark_verts"],
                     dtype=np.int64)

    def error(name, rec):
        if name == "DemoFace":
            return float(np.mean([np.linalg.norm(rec.vertices[proto.landmarks[n]] - demo_manual[n])
                                  for n in DEMO_NAMES]))
        return ibug_errors(rec.vertices[ict], james_manual)["inner"]

    detect_scan(demo)                                # warm: mediapipe's graph loaded once
    rows, cpu = [], {}
    for name, scan in (("DemoFace", demo), ("james, texture withheld", grey)):
        for setting in SETTINGS:
            c = time.process_time()
            det = detect_scan(scan, params=DetectParams(**setting))
            t_det = time.process_time() - c
            found, record = det.landmarks(min_confidence=MIN_FIT_CONFIDENCE), detection_record(det)
            errs = []
            for policy in POLICIES:
                rec, t_fit = _fit(scan, policy_set(found, record, policy))
                errs.append(error(name, rec))
                if policy == "ADR 026" and not setting:
                    cpu[name] = (t_det, t_fit)
            label = ", ".join(f"{k} {v:g}" for k, v in setting.items()) or "default"
            rows.append((name, label, errs))
            print(name, label, " ".join(f"{e:.3f}" for e in errs), flush=True)
    cmd = "ANATOFACE_DATA=../shared/data python benchmarks/bench_detect_policy.py --out benchmarks/results_detect.md"
    lines = [BEGIN, "## Shaded detections in the fit: policies over six detections (ADR 026)", "",
             f"Command: `{cmd}`", "",
             "Each scan detected under the default `DetectParams` and five other settings, each detection fitted "
             "(default FitParams, no layers) under four policies: `ADR 024` every detected landmark with no pull "
             "on the full level; `profile + lip midpoints` the same but `reconstruct.detect.SHADED_FULL_LEVEL` "
             "(nasion, glabella, subnasale, labiale superius and inferius) at full weight there; `outer corners "
             "out` ADR 024's without `SHADED_LEFT_OUT` (the exocanthia); `ADR 026` both, as `reconstruct` fits "
             "them now. Mean distance of the fitted landmark vertices from the manual points, mm (DemoFace: its "
             "5; james: the 41 inner iBUG points, brows and jaw out).", "",
             "| scan | detector setting | " + " | ".join(POLICIES) + " |", "|---|---|" + "---:|" * len(POLICIES)]
    for name, label, errs in rows:
        best = min(errs)
        lines.append(f"| {name} | {label} | " + " | ".join(f"**{e:.3f}**" if e == best else f"{e:.3f}"
                                                          for e in errs) + " |")
    for name in ("DemoFace", "james, texture withheld"):
        e = np.array([r[2] for r in rows if r[0] == name])
        lines.append(f"| {name} | mean of the six | " + " | ".join(f"{x:.3f}" for x in e.mean(axis=0)) + " |")
    lines += ["", "CPU s, default settings, ADR 026 policy (detection + fit): "
              + "; ".join(f"{n} {a:.2f} + {b:.2f} = {a + b:.2f}" for n, (a, b) in cpu.items()) + ".",
              "", head.line(), END]
    emit_section("\n".join(lines) + "\n", args.out, BEGIN, END)


if __name__ == "__main__":
    main()
