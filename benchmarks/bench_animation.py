"""Benchmark and plausibility figures of the muscle-driven animation on the prototype.

Run::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_animation.py [--write]

For smile (AU12), brow raise (AU1+2), lip-corner depressor (AU15) and jaw drop (AU26,
the jaw control), the muscle-driven displacement on the prototype is compared with the
ICT-FaceKit expression shapes (light-stage based, ``ict_expression_shapes.npz``):
cosine similarity of the stacked per-vertex displacements over the face region (ICT
0..9408, cm → mm), at the activation level whose RMS amplitude best matches the ICT
shape (levels 0.1, 0.2, ..., 1.0), and the best cosine over all levels. Also: the
left/right asymmetry of the symmetric activations, flipped triangles, and timings of
the set-up, one pose per preset and a 30-frame sequence. ``--write`` writes
``benchmarks/results_animation.md``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from _timing import Header

os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))

from anatoface import assets  # noqa: E402
from anatoface.animate import (  # noqa: E402
    PRESETS,
    Animator,
    AnimParams,
    activations_from_aus,
    mirror_partners,
    preset,
    resolve_controls,
)
from anatoface.mesh import face_areas, flipped_faces  # noqa: E402
from anatoface.prototype import load_prototype  # noqa: E402

MEASURES = {
    "smile AU12": ({"AU12": 1.0}, ("mouthSmile_L", "mouthSmile_R")),
    "brow raise AU1+2": ({"AU1": 1.0, "AU2": 1.0}, ("browInnerUp_L", "browInnerUp_R", "browOuterUp_L", "browOuterUp_R")),
    "lip-corner depressor AU15": ({"AU15": 1.0}, ("mouthFrown_L", "mouthFrown_R")),
    "jaw drop AU26/27 (jaw)": ({"AU27": 1.0}, ("jawOpen",)),
}
LEVELS = np.round(np.arange(0.1, 1.01, 0.1), 2)


def ict_target(names: tuple[str, ...], n: int) -> np.ndarray:
    z = np.load(assets.fetch("ict/ict_expression_shapes.npz"))
    all_names = [str(s) for s in z["names"]]
    return sum(z["deltas"][all_names.index(k), :n].astype(np.float64) for k in names) * 10.0


def measure(anim: Animator, face: np.ndarray, mir: np.ndarray, real: np.ndarray) -> list[dict]:
    rows = []
    for label, (aus, ict_names) in MEASURES.items():
        target = ict_target(ict_names, anim.n_vertices)
        t_rms = np.sqrt((target[face] ** 2).sum(axis=1).mean())
        full = resolve_controls(activations_from_aus(aus), anim.controls)
        x = anim.rest.copy()
        best = None
        per_level = []
        for lv in LEVELS:
            act = {k: v * lv for k, v in full.items()}
            x = anim.solve(act, start=x).vertices
            d = x - anim.rest
            a, b = d[face].ravel(), target[face].ravel()
            cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
            rms = float(np.sqrt((d[face] ** 2).sum(axis=1).mean()))
            per_level.append((lv, cos, rms, d))
        i = int(np.argmin([abs(r - t_rms) for _, _, r, _ in per_level]))
        lv, cos, rms, d = per_level[i]
        best_cos = max(c for _, c, _, _ in per_level)
        asym = np.linalg.norm(d[mir] * [-1, 1, 1] - d, axis=1)
        flips = int(flipped_faces(anim.rest, anim.rest + d, anim.faces)[real].sum())
        best = dict(measure=label, level=lv, cos=cos, best_cos=best_cos, rms=rms, ict_rms=float(t_rms),
                    max_mm=float(np.linalg.norm(d, axis=1).max()),
                    ict_max_mm=float(np.linalg.norm(target, axis=1).max()),
                    asym_max=float(asym.max()), asym_p95=float(np.percentile(asym[face], 95)), flips=flips)
        rows.append(best)
        print(f"{label:28s} level {lv:.1f}  cos {cos:.3f} (best {best_cos:.3f})  rms {rms:.2f}/{t_rms:.2f} mm  "
              f"max {best['max_mm']:.1f}/{best['ict_max_mm']:.1f} mm  asym max {asym.max():.2f} mm  flips {flips}")
    return rows


def timings(anim: Animator, repeats: int = 3) -> dict:
    """Best of ``repeats`` wall times per preset pose and for a 30-frame sequence (the machine is shared)."""
    out = {}
    for name in PRESETS[1:]:
        act = resolve_controls(preset(name), anim.controls)
        best = np.inf
        for _ in range(repeats):
            t = time.perf_counter()
            r = anim.solve(act)
            best = min(best, time.perf_counter() - t)
        out[name] = (best, r.iterations, r.converged, float(np.linalg.norm(r.vertices - anim.rest, axis=1).max()))
        print(f"pose {name:10s} {best:.2f} s  ({r.iterations} Newton iterations, converged {r.converged})")
    act = resolve_controls(preset("happiness"), anim.controls)
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        anim.sequence(act, 30)
        best = min(best, time.perf_counter() - t)
    out["sequence30"] = best
    print(f"30-frame sequence (happiness): {out['sequence30']:.2f} s")
    return out


def symmetric_head_asymmetry(proto) -> dict:
    """Asymmetry on an exactly symmetric head (synthetic skull, mirrored test muscles).

    Separates the solver's symmetry from the authored layers' asymmetry.
    """
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "animate"))
    from animate_testdata import make_test_muscles, synthetic_skull

    sv, sf = proto.skin.vertices, proto.skin.faces
    kv, kf = synthetic_skull(sv, sf)
    anim = Animator(sv, sf, make_test_muscles(sv, sf, kv, kf, proto.landmarks), kv, kf)
    mir = mirror_partners(sv)
    out = {}
    for label, act in {"zygomaticus major pair 0.7": {"zygomaticus_major_R": 0.7, "zygomaticus_major_L": 0.7},
                       "frontalis pair 0.6": {"frontalis_R": 0.6, "frontalis_L": 0.6},
                       "orbicularis oris 0.8": {"orbicularis_oris": 0.8}, "jaw 0.8": {"jaw": 0.8}}.items():
        d = anim.displacement(act)
        asym = np.linalg.norm(d[mir] * [-1, 1, 1] - d, axis=1)
        out[label] = (float(asym.max()), float(np.linalg.norm(d, axis=1).max()))
        print(f"symmetric head, {label}: asymmetry max {asym.max():.3f} mm (max displacement "
              f"{out[label][1]:.1f} mm)")
    return out


def write_md(path: Path, rows: list[dict], times: dict, setup: float, params: AnimParams,
             sym: dict, solve_ms: float, load: tuple, machine: str) -> None:
    lines = [
        "# Animation: plausibility and speed",
        "",
        "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_animation.py --write`",
        machine,
        "",
        "## Muscle-driven expressions vs ICT-FaceKit expression shapes (prototype, face region)",
        "",
        "Cosine similarity of stacked per-vertex displacements over the face region (ICT vertices 0..9408), "
        "at the activation level (0.1 steps) whose RMS amplitude best matches the ICT shape; "
        "`best cos` over all levels. Asymmetry: |mirror(d)(partner) - d| per vertex.",
        "",
        "| measure | level | cos | best cos | RMS mm (ours/ICT) | max mm (ours/ICT) | asym max mm | asym p95 mm | flipped |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['measure']} | {r['level']:.1f} | {r['cos']:.3f} | {r['best_cos']:.3f} | "
                     f"{r['rms']:.2f} / {r['ict_rms']:.2f} | {r['max_mm']:.1f} / {r['ict_max_mm']:.1f} | "
                     f"{r['asym_max']:.2f} | {r['asym_p95']:.2f} | {r['flips']} |")
    lines += ["", "## Symmetry on an exactly symmetric head", "",
              "Synthetic skull (skin offset inward by a symmetric depth field) and mirrored test muscles "
              "(`tests/animate/animate_testdata.py`), so only the solver is measured:", "",
              "| activation | asymmetry max mm | max displacement mm |", "|---|---|---|"]
    for k, (a, m) in sym.items():
        lines.append(f"| {k} | {a:.3f} | {m:.1f} |")
    lines += ["", "## Speed (full 11,248-vertex skin)", "",
              f"Load average while measured: {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on 2 cores; "
              f"one preconditioner solve (3 right-hand sides) took {solve_ms:.0f} ms at that time"
              + (" (the machine was shared: a load average near or above the core count slows every "
                 "solve)." if load[0] > 1.0 else "."), "",
              f"Set-up (fields, tissue anchors, factorisation): {setup:.2f} s. Each time is the best of 3 runs.", "",
              "| solve | seconds | Newton iterations | converged | max displacement mm |", "|---|---|---|---|---|"]
    for k, v in times.items():
        if k == "sequence30":
            continue
        lines.append(f"| pose {k} | {v[0]:.2f} | {v[1]} | {v[2]} | {v[3]:.1f} |")
    lines.append(f"| 30-frame sequence (happiness) | {times['sequence30']:.2f} | | | |")
    lines += ["", f"Parameters: `{params}`", ""]
    path.write_text("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    header = Header()
    proto = load_prototype()
    skull, muscles = proto.skull, proto.muscles
    params = AnimParams()
    t = time.perf_counter()
    anim = Animator(proto.skin.vertices, proto.skin.faces, muscles, skull.vertices, skull.faces, params=params)
    setup = time.perf_counter() - t
    print(f"set-up {setup:.2f} s, {len(anim.controls)} controls")
    face = proto.skin.face_region
    mir = mirror_partners(proto.skin.vertices)
    area = face_areas(proto.skin.vertices, proto.skin.faces)
    real = area > 0.01
    rows = measure(anim, face, mir, real)
    times = timings(anim)
    b = np.random.default_rng(0).normal(size=(anim.n_vertices, 3))
    t = time.perf_counter()
    for _ in range(5):
        anim._solve(b)
    solve_ms = (time.perf_counter() - t) / 5 * 1000
    load = os.getloadavg()
    sym = symmetric_head_asymmetry(proto)
    if args.write:
        write_md(Path(__file__).with_name("results_animation.md"), rows, times, setup, params, sym,
                 solve_ms, load, header.line())


if __name__ == "__main__":
    main()
