"""Every action unit of the muscle-driven animation against ICT-FaceKit, lip/eyelid contact, speed.

Run::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_animation.py --write [--subjects 2]
    ANATOFACE_DATA=../shared/data python benchmarks/bench_animation.py --only AU6,AU7   # a few rows, printed

Every AU of the FACS table with an ICT-FaceKit counterpart (:data:`AU_ICT`) is posed at the levels
0.1, 0.2, ..., 1.0 and its displacement over the face region (ICT vertices 0..9408) compared with the
ICT expression shapes (light-stage based, ``ict_expression_shapes.npz``, cm -> mm): the cosine of the
stacked per-vertex displacements and the amplitude ratio (RMS ours / ICT) at the level whose amplitude
matches best, the best cosine over all levels, the deepest crossing of the lip and eyelid margins
(:mod:`anatoface.prototype.margins`) over all levels, and flipped triangles. The same on the
reconstructions of ``--subjects`` virtual subjects (ICT identities, scanned and reconstructed), against
their own ICT expressions. Also the presets' crossings, the symmetry on an exactly symmetric head and
the timings of the set-up, one pose per preset and a 30-frame sequence. ``--write`` writes
``benchmarks/results_animation.md``. AUs that the FACS table lacks are listed as not modelled.
"""

from __future__ import annotations

import argparse
import os
import sys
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
    facs_table,
    mirror_partners,
    preset,
    resolve_controls,
)
from anatoface.mesh import face_areas, flipped_faces  # noqa: E402
from anatoface.muscles import MuscleSet  # noqa: E402
from anatoface.prototype import load_prototype  # noqa: E402
from anatoface.prototype.margins import find_fissures, fissure_gaps  # noqa: E402

#: every ICT-FaceKit expression shape with a FACS counterpart: (label, AU intensities, ICT shapes summed)
AU_ICT = (
    ("AU1 inner brow raiser", {"AU1": 1.0}, ("browInnerUp_L", "browInnerUp_R")),
    ("AU2 outer brow raiser", {"AU2": 1.0}, ("browOuterUp_L", "browOuterUp_R")),
    ("AU4 brow lowerer", {"AU4": 1.0}, ("browDown_L", "browDown_R")),
    ("AU5 upper lid raiser", {"AU5": 1.0}, ("eyeWide_L", "eyeWide_R")),
    ("AU6 cheek raiser", {"AU6": 1.0}, ("cheekSquint_L", "cheekSquint_R")),
    ("AU7 lid tightener", {"AU7": 1.0}, ("eyeSquint_L", "eyeSquint_R")),
    ("AU9 nose wrinkler", {"AU9": 1.0}, ("noseSneer_L", "noseSneer_R")),
    ("AU10 upper lip raiser", {"AU10": 1.0}, ("mouthUpperUp_L", "mouthUpperUp_R")),
    ("AU12 lip corner puller", {"AU12": 1.0}, ("mouthSmile_L", "mouthSmile_R")),
    ("AU14 dimpler", {"AU14": 1.0}, ("mouthDimple_L", "mouthDimple_R")),
    ("AU15 lip corner depressor", {"AU15": 1.0}, ("mouthFrown_L", "mouthFrown_R")),
    ("AU16 lower lip depressor", {"AU16": 1.0}, ("mouthLowerDown_L", "mouthLowerDown_R")),
    ("AU18 lip pucker", {"AU18": 1.0}, ("mouthPucker",)),
    ("AU20 lip stretcher", {"AU20": 1.0}, ("mouthStretch_L", "mouthStretch_R")),
    ("AU22 lip funneler", {"AU22": 1.0}, ("mouthFunnel",)),
    ("AU24 lip pressor", {"AU24": 1.0}, ("mouthPress_L", "mouthPress_R")),
    ("AU28 lip suck (lower)", {"AU28B": 1.0}, ("mouthRollLower",)),
    ("AU28 lip suck (upper)", {"AU28T": 1.0}, ("mouthRollUpper",)),
    ("AU26/27 jaw drop", {"AU27": 1.0}, ("jawOpen",)),
    ("AU29 jaw thrust", {"AU29": 1.0}, ("jawForward",)),
    ("AU30 jaw sideways (left)", {"AU30L": 1.0}, ("jawLeft",)),
    ("AU30 jaw sideways (right)", {"AU30R": 1.0}, ("jawRight",)),
    ("AU43 eyes closed", {"AU43": 1.0}, ("eyeBlink_L", "eyeBlink_R")),
    ("AU45 blink", {"AU45": 1.0}, ("eyeBlink_L", "eyeBlink_R")),
)
LEVELS = np.round(np.arange(0.1, 1.01, 0.1), 2)
#: targets of the issue (#30): per-AU cosine, mean cosine, amplitude ratio range
COS_MIN, COS_MEAN_MIN, AMP_RANGE = 0.75, 0.85, (0.5, 2.0)


def ict_deltas(names: tuple[str, ...], n: int) -> np.ndarray:
    """Sum of the ICT expression shapes ``names`` on the first ``n`` vertices (mm, ICT frame)."""
    z = np.load(assets.fetch("ict/ict_expression_shapes.npz"))
    all_names = [str(s) for s in z["names"]]
    return sum(z["deltas"][all_names.index(k), :n].astype(np.float64) for k in names) * 10.0


def _known(aus: dict) -> bool:
    table = facs_table()["au"]
    return all(k in table for k in aus)


def measure_aus(anim: Animator, face: np.ndarray, real: np.ndarray, fissures: dict, targets: dict,
                *, verbose: bool = True, only: set[str] | None = None) -> list[dict]:
    """Every AU of :data:`AU_ICT` against its ICT displacement ``targets[label]`` (V, 3) mm.

    The pose is solved at every level of :data:`LEVELS` (warm-started from the previous level); the best level
    is the one of highest cosine over the face region, where the amplitude ratio (RMS ours / ICT) is read. The
    interpenetration of a fissure is the deepest crossing of its margins over all levels (0 when they never
    cross), the closure its largest gap at full activation. ``only``: the labels to measure (default all).
    """
    rows = []
    for label, aus, _ in AU_ICT:
        if only is not None and label not in only:
            continue
        if not _known(aus):
            rows.append(dict(measure=label, modelled=False))
            continue
        target = targets[label]
        b = target[face].ravel()
        t_rms = float(np.sqrt((target[face] ** 2).sum(axis=1).mean()))
        full = resolve_controls(activations_from_aus(aus), anim.controls)
        x = anim.rest.copy()
        per_level = []
        cross = {k: 0.0 for k in fissures}
        flips = 0
        t0 = time.process_time()
        for lv in LEVELS:
            act = {k: v * lv for k, v in full.items()}
            x = anim.solve(act, start=x).vertices
            d = x - anim.rest
            a = d[face].ravel()
            na = np.linalg.norm(a)
            cos = float(a @ b / (na * np.linalg.norm(b))) if na > 0 else 0.0
            rms = float(np.sqrt((d[face] ** 2).sum(axis=1).mean()))
            per_level.append((lv, cos, rms))
            for k, fs in fissures.items():
                cross[k] = max(cross[k], float(max(0.0, -fissure_gaps(fs, x).min())))
            flips = max(flips, int(flipped_faces(anim.rest, x, anim.faces)[real].sum()))
        cpu = time.process_time() - t0
        # the best-matching level: the one whose RMS amplitude is closest to ICT's (in ratio)
        i = int(np.argmin([abs(np.log(max(r, 1e-9) / t_rms)) for _, _, r in per_level]))
        lv, cos, rms = per_level[i]
        best_cos = max(c for _, c, _ in per_level)
        gaps = {k: fissure_gaps(fs, x) for k, fs in fissures.items()}
        eyes = [g for k, g in gaps.items() if k.startswith("eye")]
        row = dict(measure=label, modelled=True, level=lv, cos=cos, best_cos=best_cos, amp=rms / t_rms, rms=rms, ict_rms=t_rms,
                   lip_cross=cross.get("lips", float("nan")),
                   eye_cross=max([v for k, v in cross.items() if k.startswith("eye")], default=float("nan")),
                   eye_gap_max=float(max(g.max() for g in eyes)) if eyes else float("nan"),
                   lip_gap_max=float(gaps["lips"].max()) if "lips" in gaps else float("nan"),
                   flips=flips, cpu=cpu)
        rows.append(row)
        if verbose:
            print(f"{label:28s} level {lv:.1f}  cos {cos:.3f} (best {best_cos:.3f})  amp {row['amp']:.2f} ({rms:.2f}/{t_rms:.2f} mm)  "
                  f"cross lips {row['lip_cross']:.2f} eyes {row['eye_cross']:.2f} mm  eye gap at 1.0 "
                  f"{row['eye_gap_max']:.1f} mm  flips {flips}  {cpu:.1f} cpu-s", flush=True)
    return rows


def preset_crossings(anim: Animator, fissures: dict, levels=LEVELS) -> dict:
    """Deepest lip and eyelid crossing (mm) of every preset over its activation levels."""
    out = {}
    for name in PRESETS[1:]:
        full = resolve_controls(preset(name), anim.controls)
        x = anim.rest.copy()
        cross = {"lips": 0.0, "eyes": 0.0}
        for lv in levels:
            x = anim.solve({k: v * lv for k, v in full.items()}, start=x).vertices
            for k, fs in fissures.items():
                key = "lips" if k == "lips" else "eyes"
                cross[key] = max(cross[key], float(max(0.0, -fissure_gaps(fs, x).min())))
        out[name] = cross
    return out


def summary(rows: list[dict]) -> str:
    """One line: how many measured AUs reach each target of the issue."""
    m = [r for r in rows if r["modelled"]]
    if not m:
        return "no AU measured"
    cos = np.array([r["cos"] for r in m])
    amp = np.array([r["amp"] for r in m])
    n_cross = sum(r["lip_cross"] > 0 or r["eye_cross"] > 0 for r in m)
    return (f"{len(m)} of {len(rows)} rows modelled; cosine >= {COS_MIN}: {int((cos >= COS_MIN).sum())} of {len(m)}, "
            f"mean cosine {cos.mean():.3f} (target >= {COS_MEAN_MIN}); amplitude in {AMP_RANGE[0]}-{AMP_RANGE[1]}x: "
            f"{int(((amp >= AMP_RANGE[0]) & (amp <= AMP_RANGE[1])).sum())} of {len(m)}; rows with a lip or eyelid "
            f"crossing: {n_cross}; rows with flipped triangles: {sum(r['flips'] > 0 for r in m)}")


def au_table(rows: list[dict]) -> list[str]:
    lines = ["| action unit (ICT shapes) | best level | cos | best cos | amplitude ours/ICT (RMS mm) "
             "| lip crossing mm | eyelid crossing mm | eyelid gap at 1.0, max mm | flipped | cpu s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    icts = {label: names for label, _, names in AU_ICT}
    for r in rows:
        name = f"{r['measure']} ({', '.join(icts[r['measure']])})"
        if not r["modelled"]:
            lines.append(f"| {name} | not in the FACS table | | | | | | | | |")
            continue
        lines.append(f"| {name} | {r['level']:.1f} | {r['cos']:.3f} | {r['best_cos']:.3f} | {r['amp']:.2f} ({r['rms']:.2f} / "
                     f"{r['ict_rms']:.2f}) | {r['lip_cross']:.2f} | {r['eye_cross']:.2f} | {r['eye_gap_max']:.1f} | "
                     f"{r['flips']} | {r['cpu']:.1f} |")
    return lines


def subject_models(n: int, seed: int, *, true_skin: bool = False) -> list[tuple[str, object, object]]:
    """``n`` virtual subjects (ICT identities, scanned with 3 views, reconstructed with 23 landmarks + 1 mm noise):
    (label, model bundle, the true neutral subject).

    ``true_skin``: no scan and no fit; the layers are adapted (the layer stage,
    :func:`anatoface.reconstruct.layers.adapt_layers`) to the subject's true neutral skin, which is in the
    prototype's topology and frame, so the reconstruction's own error is taken out of the comparison.
    """
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_fit import SCAN  # the fit benchmark's VIVID-like scanner

    from anatoface import reconstruct
    from anatoface.prototype import LANDMARK_NAMES
    from anatoface.synth import ict_subject, scan_mesh

    proto = load_prototype()
    out = []
    for subj in range(n):
        s = ict_subject(np.random.default_rng([seed, subj]))
        if true_skin:
            from types import SimpleNamespace

            from anatoface.align import Similarity
            from anatoface.reconstruct.layers import adapt_layers
            from anatoface.reconstruct.timer import StageTimer

            lay = adapt_layers(proto, s.skin_vertices, Similarity(), StageTimer())
            b = SimpleNamespace(skin_vertices=s.skin_vertices, skin_faces=proto.skin.faces, muscles=lay["muscles"],
                                skull_vertices=lay["skull_vertices"], skull_faces=lay["skull_faces"])
            out.append((f"subject {subj} (seed {seed}), true skin", b, s))
            continue
        r = np.random.default_rng([seed, subj, 0])
        scan = scan_mesh(s.vertices, s.faces, views=3, rng=r, **SCAN)
        lm = {k: s.skin_vertices[proto.landmarks[k]] + r.normal(size=3) for k in LANDMARK_NAMES}
        t = time.perf_counter()
        out.append((f"subject {subj} (seed {seed})", reconstruct((scan.points, scan.faces), lm).to_bundle(), s))
        print(f"reconstructed subject {subj} in {time.perf_counter() - t:.0f} s", flush=True)
    return out


def subject_targets(seed: int, subj: int) -> dict:
    """Per AU row, the subject's true ICT expression displacement (expressive minus neutral skin, mm)."""
    from anatoface.synth import ict_subject

    neutral = ict_subject(np.random.default_rng([seed, subj])).skin_vertices
    out = {}
    for label, _, names in AU_ICT:
        ex = ict_subject(np.random.default_rng([seed, subj]), expression={k: 1.0 for k in names}).skin_vertices
        out[label] = ex - neutral
    return out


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


def write_md(path: Path, title: str, rows: list[dict], subj_rows: list[tuple[str, list[dict]]], crossings: dict, times: dict,
             setup: float, params: AnimParams, sym: dict, solve_ms: float, load: tuple, machine: str,
             command: str) -> None:
    lines = [
        "# Animation: every action unit vs ICT-FaceKit, contact, symmetry and speed",
        "",
        *([title, ""] if title else []),
        f"Command: `{command}`",
        machine,
        "",
        "## Every action unit with an ICT-FaceKit counterpart (prototype, face region)",
        "",
        "Each AU of the FACS table (`prototype/data/facs.toml`) is posed at levels 0.1, 0.2, ..., 1.0; its skin "
        "displacement over the face region (ICT vertices 0..9408) is compared with the sum of its ICT-FaceKit "
        "expression shapes (cm -> mm). `best level`: the level whose RMS displacement best matches ICT's (in "
        "ratio), where `cos` (of the stacked per-vertex displacements) and `amplitude` (RMS ours / ICT's) are read; "
        "`best cos`: the highest cosine over all levels. `crossing`: the deepest crossing "
        "of the lip margins (the mouth opening's boundary loop, split at its corners) and of the eyelid margins "
        "(the eye openings' loops, split at the canthi) over all levels: how far one margin passed the other along "
        "the fissure's rest up direction (`anatoface.prototype.margins`); 0 = never crossed. `eyelid gap at 1.0`: "
        "the largest gap between the eyelid margins at full activation (13.7 mm at rest; a closed eye is near 0). "
        "`flipped`: most triangles turned over at any level. `cpu s`: CPU seconds for the 10 levels (shared "
        "machine).",
        "",
        f"Targets (issue 30): every cosine >= {COS_MIN}, mean >= {COS_MEAN_MIN}, amplitude {AMP_RANGE[0]}-"
        f"{AMP_RANGE[1]}x, no crossing.",
        "",
    ]
    lines += au_table(rows)
    lines += ["", "Summary: " + summary(rows) + ".", ""]
    for label, srows in subj_rows:
        lines += [f"### {label}: reconstruction of a virtual subject", "",
                  "An ICT identity scanned by the virtual scanner (3 views, the fit benchmark's VIVID-like noise and "
                  "holes), reconstructed (`anatoface.reconstruct`, 23 landmarks + N(0, 1 mm)); its animator compared "
                  "with the subject's own ICT expression (expressive minus neutral truth).", ""]
        lines += au_table(srows)
        lines += ["", "Summary: " + summary(srows) + ".", ""]
    lines += ["## Lip and eyelid crossings of the presets (prototype)", "",
              "Deepest crossing over the levels 0.1 ... 1.0 of each preset (mm; 0 = the margins never crossed).", "",
              "| preset | lips | eyelids |", "|---|---|---|"]
    for k, c in crossings.items():
        lines.append(f"| {k} | {c['lips']:.2f} | {c['eyes']:.2f} |")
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
    ap.add_argument("--write", action="store_true", help="write benchmarks/results_animation.md")
    ap.add_argument("--subjects", type=int, default=2, help="virtual subjects reconstructed and measured")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_animation.md")),
                    help="results file of --write")
    ap.add_argument("--title", default="", help="a note under the results' title (e.g. which code was measured)")
    ap.add_argument("--volume-stiffness", type=float, default=None,
                    help="AnimParams.volume_stiffness (mN/mm²) instead of its default: the soft-tissue volume layer")
    ap.add_argument("--only", default="", help="measure only these rows on the prototype, by their AU "
                    "(comma-separated, e.g. AU6,AU28: both lip-suck rows), print them and stop; not with --write")
    ap.add_argument("--true-skin", action="store_true", help="adapt the subjects' layers to their true neutral "
                    "skins instead of reconstructing them (the reconstruction's error taken out); not with --write")
    args = ap.parse_args()
    only = None
    if args.only:
        if args.write:
            ap.error("--only measures a few rows: it cannot --write the results file")
        keys = {k.strip() for k in args.only.split(",") if k.strip()}
        rows = [r for r in AU_ICT if r[0].split()[0] in keys]
        if not rows:
            ap.error(f"--only {args.only!r} matches no row (rows: {', '.join(sorted({r[0].split()[0] for r in AU_ICT}))})")
        only = {r[0] for r in rows}
    if args.true_skin and args.write:
        ap.error("--true-skin is a diagnosis: it cannot --write the results file")
    command = ("ANATOFACE_DATA=../shared/data python benchmarks/bench_animation.py --write"
               + (f" --subjects {args.subjects}" if args.subjects != 2 else "")
               + (f" --volume-stiffness {args.volume_stiffness:g}" if args.volume_stiffness is not None else ""))
    header = Header()
    proto = load_prototype()
    skull, muscles = proto.skull, proto.muscles
    params = AnimParams() if args.volume_stiffness is None else AnimParams(volume_stiffness=args.volume_stiffness)
    t = time.perf_counter()
    anim = Animator(proto.skin.vertices, proto.skin.faces, muscles, skull.vertices, skull.faces, params=params)
    setup = time.perf_counter() - t
    print(f"set-up {setup:.2f} s, {len(anim.controls)} controls")
    face = proto.skin.face_region
    real = face_areas(proto.skin.vertices, proto.skin.faces) > 0.01
    fissures = find_fissures(proto.skin.vertices, proto.skin.faces, proto.landmarks)
    targets = {label: ict_deltas(names, anim.n_vertices) for label, _, names in AU_ICT}
    rows = measure_aus(anim, face, real, fissures, targets, only=only)
    print(summary(rows))
    if only is not None:
        return
    crossings = preset_crossings(anim, fissures)
    print("preset crossings", crossings)
    subj_rows = []
    for subj, (label, b, _) in enumerate(subject_models(args.subjects, args.seed, true_skin=args.true_skin)):
        sa = Animator(b.skin_vertices, b.skin_faces, MuscleSet.from_dict(b.muscles), b.skull_vertices,
                      b.skull_faces, params=params)
        sfis = find_fissures(b.skin_vertices, b.skin_faces, proto.landmarks)
        sreal = face_areas(b.skin_vertices, b.skin_faces) > 0.01
        srows = measure_aus(sa, face, sreal, sfis, subject_targets(args.seed, subj))
        print(label, summary(srows))
        subj_rows.append((label, srows))
    times = timings(anim)
    b = np.random.default_rng(0).normal(size=(anim.n_vertices, 3))
    t = time.perf_counter()
    for _ in range(5):
        anim._solve(b)
    solve_ms = (time.perf_counter() - t) / 5 * 1000
    load = os.getloadavg()
    sym = symmetric_head_asymmetry(proto)
    if args.write:
        write_md(Path(args.out), args.title, rows, subj_rows, crossings, times, setup, params,
                 sym, solve_ms, load, header.line(), command)


if __name__ == "__main__":
    main()
