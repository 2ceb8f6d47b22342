"""Expression capture: muscle activations recovered from expressive faces.

Three parts, on the prototype's muscles (:func:`anatoface.apps.capture.capture_expression`):

self-consistency
    Random sparse activations (3–6 controls at 0.2–0.8) posed on the prototype by its own
    animator and moved by a random rigid motion (±10°, ±10 mm): how well the activations and
    the skin come back.
ICT expression shapes
    ICT-FaceKit blendshapes (another model's expressions, sculpted, not simulated) on the
    prototype skin: the share of each expression's squared displacement over the face region
    that the muscles reproduce (``explained``), and the controls they use.
through the pipeline
    An ICT identity scanned by the virtual scanner (3 views, VIVID-like noise and holes)
    neutral and with expressions, each scan reconstructed (``anatoface.reconstruct`` with
    23 landmarks + 1 mm noise) and the expressive reconstructions captured against the
    neutral one: what the reconstruction noise costs, and whether the controls found agree
    with those found for the same ICT expression on the prototype (cosine of the activation
    vectors).

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_capture.py --out benchmarks/results_capture.md
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import Header, emit  # noqa: E402

#: ICT expressions captured on the prototype (and, the first ones, through the pipeline)
EXPRESSIONS = (
    ("smile", {"mouthSmile_L": 0.6, "mouthSmile_R": 0.6}),
    ("jaw open", {"jawOpen": 0.35}),
    ("brows raised", {"browInnerUp_L": 0.5, "browInnerUp_R": 0.5, "browOuterUp_L": 0.5, "browOuterUp_R": 0.5}),
    ("frown (mouth)", {"mouthFrown_L": 0.6, "mouthFrown_R": 0.6}),
    ("brows down", {"browDown_L": 0.6, "browDown_R": 0.6}),
    ("pucker", {"mouthPucker": 0.6}),
    ("smile + jaw open + brows", {"mouthSmile_L": 0.5, "mouthSmile_R": 0.5, "jawOpen": 0.25, "browInnerUp_L": 0.4,
                                  "browInnerUp_R": 0.4}),
)
PIPELINE_EXPRESSIONS = ("smile", "jaw open", "brows raised", "frown (mouth)")
#: ICT identities (subject indices of the seed) reconstructed neutral and with each pipeline expression
PIPELINE_SUBJECTS = (7, 8)
#: tangential weights compared through the pipeline (the first is the default)
TANGENTIAL_WEIGHTS = (0.1, 1.0, 0.3, 0.0)


def _top(act: dict[str, float], n: int = 4) -> str:
    items = sorted(((k, v) for k, v in act.items() if v > 0.02), key=lambda kv: -kv[1])[:n]
    return ", ".join(f"{k} {v:.2f}" for k, v in items) or "none"


def _animator(skin_v, skin_f, muscles, skull_v, skull_f):
    from anatoface.animate import Animator

    return Animator(skin_v, skin_f, muscles, skull_v, skull_f)


def _vec(act: dict[str, float], names: list[str]) -> np.ndarray:
    return np.array([act.get(n, 0.0) for n in names])


def _pipeline_part(args, proto, face, controls, proto_caps) -> list[str]:
    """Reconstructed neutral/expressive pairs: the true expression reproduced, by tangential weight."""
    from bench_fit import SCAN  # the fit benchmark's VIVID-like scanner

    from anatoface.apps.capture import (
        CaptureParams,
        capture_expression,
        independent_controls,
        response_basis,
    )
    from anatoface.muscles import MuscleSet
    from anatoface.prototype import LANDMARK_NAMES
    from anatoface.reconstruct import reconstruct
    from anatoface.synth import ict_subject, scan_mesh

    def rec(ex, subj, seed):
        s = ict_subject(np.random.default_rng([args.seed, subj]), expression=ex)
        r = np.random.default_rng([args.seed, subj, seed])
        scan = scan_mesh(s.vertices, s.faces, views=3, rng=r, **SCAN)
        lm = {n: s.skin_vertices[proto.landmarks[n]] + r.normal(size=3) for n in LANDMARK_NAMES}
        return reconstruct((scan.points, scan.faces), lm).to_bundle(), s

    def reproduced(x, rest, d_true):
        """Share of the true expression's squared displacement the captured pose reproduces."""
        e = np.sum((x - rest - d_true)[face] ** 2, axis=1).mean()
        return 1.0 - e / np.sum(d_true[face] ** 2, axis=1).mean()

    out = ["## Through the pipeline (reconstructed neutral and expressive scans of ICT identities)", "",
           f"ICT identities {', '.join(map(str, PIPELINE_SUBJECTS))} of seed {args.seed}, each scanned (3 views, "
           "the fit benchmark's VIVID-like scanner) neutral and with each expression, every scan reconstructed "
           "with its 23 landmarks + N(0, 1 mm); each expressive reconstruction captured against the subject's "
           "neutral one. `true expression reproduced`: the share of the true expression's squared displacement "
           "(expressive minus neutral truth, face region) that the captured pose reproduces: 1 is perfect, 0 "
           "is no better than leaving the face neutral, below 0 worse; `reconstructed` is `explained` against "
           "the reconstructed pair, the figure `anatoface capture` prints. `true pair`: the same capture "
           "between the true skins (the reconstruction noise left out). `cos vs prototype`: cosine between the "
           "activations found (default weight) and those for the same ICT expression on the prototype.", ""]
    head = " | ".join(f"w={w:g}" for w in TANGENTIAL_WEIGHTS)
    out += [f"| subject | expression | expression RMS mm | true expression reproduced: {head} | true pair "
            f"| reconstructed (w={TANGENTIAL_WEIGHTS[0]:g}) | cos vs prototype | top controls (w={TANGENTIAL_WEIGHTS[0]:g}) "
            "| s |", "|---:|---|---:|" + "---:|" * len(TANGENTIAL_WEIGHTS) + "---:|---:|---:|---|---:|"]
    per_w = {w: [] for w in TANGENTIAL_WEIGHTS}
    setups = []
    for subj in PIPELINE_SUBJECTS:
        neutral, n_true = rec({}, subj, 0)
        t0 = time.perf_counter()
        an = _animator(neutral.skin_vertices, neutral.skin_faces, MuscleSet.from_dict(neutral.muscles),
                       neutral.skull_vertices, neutral.skull_faces)
        c2 = independent_controls(an.controls)
        b2 = response_basis(an, c2)
        setups.append(time.perf_counter() - t0)
        for i, name in enumerate(PIPELINE_EXPRESSIONS, start=1):
            b, s_true = rec(dict(EXPRESSIONS)[name], subj, i)
            d_true = s_true.skin_vertices - n_true.skin_vertices
            cells, first = [], None
            for w in TANGENTIAL_WEIGHTS:
                cap = capture_expression(an, b.skin_vertices, basis=b2, region=face, controls=c2,
                                         params=CaptureParams(tangential_weight=w))
                q = reproduced(cap.vertices, an.rest, d_true)
                per_w[w].append(q)
                cells.append(f"{q:.2f}")
                if first is None:  # the default weight's capture
                    first = cap
            # the true pair, in the neutral reconstruction's frame (the scans are in the subjects' frame)
            cap_t = capture_expression(an, neutral.skin_vertices + d_true, basis=b2, region=face, controls=c2)
            names = sorted(set(controls) | set(c2))
            u, v = _vec(first.activations, names), _vec(proto_caps[name], names)
            cos = float(u @ v / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-12))
            rms = float(np.sqrt(np.sum(d_true[face] ** 2, axis=1).mean()))
            out.append(f"| {subj} | {name} | {rms:.2f} | {' | '.join(cells)} | "
                       f"{reproduced(cap_t.vertices, an.rest, d_true):.2f} | {first.explained:.2f} | {cos:.2f} | "
                       f"{_top(first.activations)} | {first.seconds:.1f} |")
            print(out[-1], flush=True)
    means = " | ".join(f"{np.mean(per_w[w]):.2f}" for w in TANGENTIAL_WEIGHTS)
    out += ["", f"Mean `true expression reproduced` by weight ({head}): {means}. The neutral reconstruction's "
            f"animator and response basis took {np.mean(setups):.1f} s. Two independent reconstructions of one "
            "face differ by their tangential layout noise (see the skin-fitting benchmark): muscles that "
            "explain it reproduce less of the true expression, which is what the weight guards against. Small "
            "expressions (the mouth frown, under 1 mm RMS) are of the size of that noise.", ""]
    return out


def main(argv: list[str] | None = None) -> int:
    from scipy.spatial.transform import Rotation

    from anatoface.apps.capture import (
        CaptureParams,
        capture_expression,
        independent_controls,
        response_basis,
    )
    from anatoface.prototype import load_prototype
    from anatoface.synth import ict_subject

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="results markdown file (default: print)")
    ap.add_argument("--trials", type=int, default=6, help="self-consistency trials")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--no-pipeline", action="store_true", help="skip the part through the pipeline")
    args = ap.parse_args(argv)
    header = Header()
    rng = np.random.default_rng(args.seed)

    proto = load_prototype()
    skin = proto.skin
    face = skin.face_region
    t0 = time.perf_counter()
    anim = _animator(skin.vertices, skin.faces, proto.muscles, proto.skull.vertices, proto.skull.faces)
    setup_s = time.perf_counter() - t0
    controls = independent_controls(anim.controls)
    # targets without reconstruction noise (posed by the model, or blendshapes on the prototype itself):
    # every direction of the residual counts alike, as the capture's documentation advises for them
    EXACT = CaptureParams(tangential_weight=1.0)
    t0 = time.perf_counter()
    basis = response_basis(anim, controls)
    basis_s = time.perf_counter() - t0
    print(f"animator {setup_s:.1f} s, basis of {len(controls)} controls {basis_s:.1f} s", flush=True)

    lines = ["# Expression capture (muscle activations from expressive faces)", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_capture.py --out "
             "benchmarks/results_capture.md`  ", "", "", "",
             f"Prototype animator: {len(controls)} independent controls (muscles, muscle parts, jaw); set-up "
             f"{setup_s:.1f} s; the response basis (one pose solve per control, once per neutral model) "
             f"{basis_s:.1f} s. Residuals and `explained` (share of the expression's squared displacement "
             "reproduced) over the face region (prototype vertices 0–9408); capture times exclude the basis. On the "
             "prototype (the first two parts) the targets carry no reconstruction noise and the capture weighs "
             "every direction of the residual alike (`tangential_weight` 1); through the pipeline the default "
             "(0.1) and other weights are compared.", "",
             "## Self-consistency (expressions the prototype's own muscles made, moved rigidly)", "",
             "| trial | true controls | activation error mean / max | skin RMS residual mm (of expression) "
             "| explained | pose solves | s |", "|---:|---|---:|---:|---:|---:|---:|"]
    errs = []
    for k in range(args.trials):
        a_true = np.zeros(len(controls))
        sel = rng.choice(len(controls), int(rng.integers(3, 7)), replace=False)
        a_true[sel] = rng.uniform(0.2, 0.8, len(sel))
        target = anim.pose(dict(zip(controls, a_true, strict=True)))
        R = Rotation.from_euler("xyz", rng.uniform(-10, 10, 3), degrees=True).as_matrix()
        moved = target @ R.T + rng.uniform(-10, 10, 3)
        cap = capture_expression(anim, moved, basis=basis, region=face, controls=controls, params=EXACT)
        got = _vec(cap.activations, controls)
        e = np.abs(got - a_true)
        errs.append((e.mean(), e.max(), cap.residual_rms_mm, cap.explained))
        truth = ", ".join(f"{controls[i]} {a_true[i]:.2f}" for i in sel)
        lines.append(f"| {k} | {truth} | {e.mean():.3f} / {e.max():.3f} | {cap.residual_rms_mm:.3f} "
                     f"({cap.expression_rms_mm:.2f}) | {cap.explained:.4f} | {cap.iterations + 1} | {cap.seconds:.1f} |")
        print(lines[-1], flush=True)
    m = np.mean(errs, axis=0)
    lines += ["", f"Mean over trials: activation error {m[0]:.3f} (max {np.max([x[1] for x in errs]):.3f}), skin "
              f"RMS residual {m[2]:.3f} mm, explained {m[3]:.4f}. Where the skin comes back but an activation "
              "does not, two controls move the face region alike (a trade the skin cannot tell apart).", ""]

    lines += ["## ICT expression shapes on the prototype", "",
              "| expression (ICT weights) | expression RMS mm | residual RMS mm | explained | top controls | s |",
              "|---|---:|---:|---:|---|---:|"]
    proto_caps = {}
    for name, ex in EXPRESSIONS:
        target = ict_subject(0, n_modes=0, expression=ex).skin_vertices
        cap = capture_expression(anim, target, basis=basis, region=face, controls=controls, params=EXACT)
        proto_caps[name] = cap.activations
        w = ", ".join(f"{k} {v:g}" for k, v in ex.items())
        lines.append(f"| {name} ({w}) | {cap.expression_rms_mm:.2f} | {cap.residual_rms_mm:.2f} | "
                     f"{cap.explained:.2f} | {_top(cap.activations)} | {cap.seconds:.1f} |")
        print(lines[-1], flush=True)
    lines += ["", "The ICT shapes are artist-sculpted blendshapes, not simulations: what the muscles do not "
              "reproduce is partly what Waters-type muscles cannot do (lip roll, the eyelids, which the "
              "prototype has no muscle for) and partly a difference of style; compare the plausibility table "
              "of the animation benchmark.", ""]

    if not args.no_pipeline:
        lines += _pipeline_part(args, proto, face, controls, proto_caps)
    lines[3] = header.line()
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
