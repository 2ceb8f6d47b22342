"""Fitting from a template: a person's later scans from their first model.

``reconstruct(template=...)`` (CLI ``--template``) fits a given skin in the prototype's
topology instead of the prototype. Here the template is a subject's own neutral
reconstruction and the scans are the same subject's expressions: ICT identities (seed
2005, the capture benchmark's subjects and more), each scanned neutral and with each
expression (3 views, the fit benchmark's VIVID-like scanner, every scan with its own
23 landmarks + N(0, 1 mm)). The neutral scan is reconstructed from the prototype; each
expressive scan is reconstructed four ways:

``prototype``
    from the prototype, independently of the neutral model (what ``capture`` took so far);
``neutral model``
    from the subject's neutral reconstruction as the template, landmark warp on (the default);
``neutral model, no warp``
    the same with ``landmark_warp`` off: the template already has the subject's layout, and
    the warp to this scan's noisy landmarks would carry their noise into it;
``neutral model, no warp, no relaxation``
    the same with ``slide_iterations`` 0 as well: the tangential relaxation after the stages
    (ADR 009) lets the skin slide to lower its elastic energy, which helps a rest shape whose
    layout is wrong and can cost one whose layout is already the subject's.

Metrics, over the face region (prototype vertices 0–9408):

expression error
    mean distance between the reconstructed expression (expressive fit minus neutral fit)
    and the true one (expressive minus neutral truth), mm;
share reproduced
    1 − |reconstructed − true expression|² / |true expression|² (1 perfect, 0 no better than
    no expression; below 0 worse), the measure of ``bench_capture.py``;
correspondence error
    of the expressive fit against its true skin, over its data-attached face vertices, mm.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_template.py --out benchmarks/results_template.md
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import Header, emit  # noqa: E402

#: subjects (indices of seed 2005's ICT identities) and the expressions each is scanned with
SUBJECTS = (7, 8, 9, 10)
EXPRESSION_NAMES = ("smile", "jaw open", "brows raised", "frown (mouth)")
VARIANTS = ("prototype", "neutral model", "neutral model, no warp", "neutral model, no warp, no relaxation")


def main(argv: list[str] | None = None) -> int:
    from bench_capture import EXPRESSIONS
    from bench_fit import SCAN

    from anatoface.params import ReconstructParams
    from anatoface.prototype import LANDMARK_NAMES, load_prototype
    from anatoface.reconstruct import reconstruct
    from anatoface.synth import ict_subject, scan_mesh

    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="results markdown file (default: print)")
    ap.add_argument("--subjects", type=int, default=len(SUBJECTS), help=f"how many of {SUBJECTS}")
    ap.add_argument("--seed", type=int, default=2005)
    args = ap.parse_args(argv)
    header = Header()
    proto = load_prototype()
    face = proto.skin.face_region
    flat = ReconstructParams.from_flat
    params = {"prototype": flat({}), "neutral model": flat({}),
              "neutral model, no warp": flat({"landmark_warp": False}),
              "neutral model, no warp, no relaxation": flat({"landmark_warp": False, "slide_iterations": 0})}

    def scan_of(expression: dict, subj: int, k: int):
        s = ict_subject(np.random.default_rng([args.seed, subj]), expression=expression)
        r = np.random.default_rng([args.seed, subj, k])
        scan = scan_mesh(s.vertices, s.faces, views=3, rng=r, **SCAN)
        lm = {n: s.skin_vertices[proto.landmarks[n]] + r.normal(size=3) for n in LANDMARK_NAMES}
        return (scan.points, scan.faces), lm, s.skin_vertices

    rows, seconds = [], {v: [] for v in VARIANTS}
    for subj in SUBJECTS[: args.subjects]:
        scan, lm, n_true = scan_of({}, subj, 0)
        neutral = reconstruct(scan, lm, adapt_layers=False)
        for k, name in enumerate(EXPRESSION_NAMES, start=1):
            scan, lm, e_true = scan_of(dict(EXPRESSIONS)[name], subj, k)
            d_true = (e_true - n_true)[face]
            cells = []
            for variant in VARIANTS:
                t0 = time.perf_counter()
                rec = reconstruct(scan, lm, adapt_layers=False, params=params[variant],
                                  template=None if variant == "prototype" else neutral.vertices)
                seconds[variant].append(time.perf_counter() - t0)
                d = (rec.vertices - neutral.vertices)[face]
                err = np.linalg.norm(d - d_true, axis=1)
                share = 1.0 - np.sum((d - d_true) ** 2, axis=1).mean() / np.sum(d_true ** 2, axis=1).mean()
                seen = face & (rec.status == 1)
                corr = float(np.linalg.norm(rec.vertices - e_true, axis=1)[seen].mean())
                cells.append((float(err.mean()), float(share), corr))
            rms = float(np.sqrt(np.sum(d_true ** 2, axis=1).mean()))
            rows.append((subj, name, rms, cells))
            print(subj, name, " | ".join(f"{v}: {c[0]:.2f} mm, {c[1]:.2f}, {c[2]:.2f} mm"
                                         for v, c in zip(VARIANTS, cells, strict=True)), flush=True)

    head = " | ".join(VARIANTS)
    lines = ["# Fitting from a template: a person's expressions from their neutral model", "",
             f"Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_template.py {shlex.join(argv)}`  ",
             header.line(), "",
             f"ICT identities {', '.join(map(str, SUBJECTS[: args.subjects]))} of seed {args.seed}, each scanned "
             "(3 views, the fit benchmark's VIVID-like scanner) neutral and with each expression, every scan with "
             "its own 23 landmarks + N(0, 1 mm). The neutral scan is fitted from the prototype; each expressive "
             "scan from the prototype (independently), from the subject's neutral model as the template "
             "(`reconstruct(template=...)`, `--template`), from it with the landmark warp off, and with the "
             "tangential relaxation off as well (`slide_iterations` 0). "
             "`expression error`: mean distance between the reconstructed expression (expressive minus neutral "
             "fit) and the true one, face region, mm; `share`: the share of the true expression's squared "
             "displacement reproduced (1 perfect, 0 no better than none, `bench_capture.py`'s measure); "
             "`corr.`: correspondence error of the expressive fit over its observed face vertices, mm.", "",
             f"| subject | expression | expression RMS mm | expression error: {head} | share: {head} "
             f"| corr.: {head} |",
             "|---:|---|---:|" + "---:|" * (3 * len(VARIANTS))]
    for subj, name, rms, cells in rows:
        lines.append(f"| {subj} | {name} | {rms:.2f} | " + " | ".join(f"{c[0]:.2f}" for c in cells) + " | "
                     + " | ".join(f"{c[1]:.2f}" for c in cells) + " | " + " | ".join(f"{c[2]:.2f}" for c in cells)
                     + " |")
    mean = [np.mean([r[3][i] for r in rows], axis=0) for i in range(len(VARIANTS))]
    lines.append("| **mean** | | | " + " | ".join(f"**{m[0]:.2f}**" for m in mean) + " | "
                 + " | ".join(f"**{m[1]:.2f}**" for m in mean) + " | "
                 + " | ".join(f"**{m[2]:.2f}**" for m in mean) + " |")
    lines += ["", "Fit time per expressive scan (s, mean): "
              + ", ".join(f"{v} {np.mean(seconds[v]):.1f}" for v in VARIANTS) + "."]
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
