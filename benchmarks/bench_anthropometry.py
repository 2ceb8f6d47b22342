"""Anthropometric measurements from reconstructions vs from the landmarks alone (``anatoface measure``).

The cases of the fit benchmark (``bench_fit.py``: ICT identities with expressions, virtual 1- and
3-view range scans, the 23 landmarks with N(0, σ) noise per coordinate). The ground truth of each of
Farkas' distances and indices (:mod:`anatoface.apps.anthropometry`) is its value on the true
subject's landmark vertices. Each is then measured

``input landmarks``
    on the noisy landmarks themselves (what calipers on the annotation would give);
``rigid``
    on the prototype, similarity-aligned to those landmarks (a no-fit baseline: the prototype's
    proportions at the subject's size);
``anatoface``
    on the reconstruction (``reconstruct`` with all 23 landmarks, skin layer), at the prototype's
    landmark vertices;
``anatoface, visible landmarks``
    on the reconstruction fitted with only the landmarks within 5 mm of a scan point; the others
    are measured where the fit put them.

Error: |measured − true|, mean over the cases, per measurement; distances in mm, indices in
percentage points.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_anthropometry.py            # 8 cases
    ANATOFACE_DATA=../shared/data python benchmarks/bench_anthropometry.py --cases 2 --out -
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

METHODS = ("input landmarks", "rigid", "anatoface", "anatoface, visible landmarks")


def measure_case(case: dict) -> dict[str, dict[str, float]]:
    """Measurements of one case by every method, and the truth (key ``'truth'``)."""
    import peers

    from anatoface.apps.anthropometry import measure, model_landmarks
    from anatoface.prototype import load_prototype

    proto = load_prototype()
    skin = proto.skin
    names = list(case["lm_names"])
    scan = {"points": case["points"], "normals": case["normals"], "faces": case["faces"]}
    out = {"truth": measure(model_landmarks(case["skin_true"], proto.landmarks)),
           "input landmarks": measure(dict(zip(names, case["lm"], strict=True)))}
    fits = {"rigid": peers.fit_rigid, "anatoface": peers.fit_anatoface,
            "anatoface, visible landmarks": peers.fit_anatoface_visible}
    for method, fit in fits.items():
        v, _ = fit(scan, skin.vertices, skin.faces, case["lm_index"], case["lm"], landmark_names=names)
        out[method] = measure(model_landmarks(v, proto.landmarks))
    return out


def main(argv: list[str] | None = None) -> int:
    import bench_fit
    from _timing import Header, emit

    from anatoface.apps.anthropometry import DISTANCES, INDICES, labels

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--landmark-noise", type=float, default=1.0, help="landmark noise σ per coordinate, mm")
    ap.add_argument("--out", default=str(HERE / "results_anthropometry.md"), help="markdown results ('-' to print)")
    args = ap.parse_args(argv)
    header = Header()

    keys = list(labels())
    err = {m: {k: [] for k in keys} for m in METHODS}
    names = []
    for k in range(args.cases):
        case = bench_fit.make_case(k, seed=args.seed, landmark_noise_mm=args.landmark_noise)
        names.append(case["name"])
        got = measure_case(case)
        for m in METHODS:
            for key in keys:
                err[m][key].append(abs(got[m][key] - got["truth"][key]))
        print(f"{case['name']}: " + ", ".join(f"{m} {np.mean([err[m][q][-1] for q in keys[:len(DISTANCES)]]):.2f} mm"
                                               for m in METHODS), flush=True)

    dist_keys = [d.key for d in DISTANCES]
    idx_keys = [i.key for i in INDICES]
    mean = {m: {k: float(np.mean(v)) for k, v in err[m].items()} for m in METHODS}
    lab = labels()
    lines = [
        "# Anthropometric measurements from reconstructions (`anatoface measure`)",
        "",
        f"Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_anthropometry.py --cases {args.cases}"
        f" --seed {args.seed} --landmark-noise {args.landmark_noise}`  ",
        header.line() + "  ",
        f"Cases: those of `bench_fit.py` ({', '.join(names)}); landmarks = truth + N(0, {args.landmark_noise} mm) per "
        "coordinate. Truth: each measurement on the true subject's landmark vertices. Error: |measured − true|, mean "
        "over the cases (distances mm, indices percentage points). See the script's docstring for the methods.",
        "",
        "## Summary",
        "",
        "| method | distances: mean error (mm) | distances: worst measurement (mm) | indices: mean error (points) |",
        "|---|---:|---:|---:|",
    ]
    for m in METHODS:
        worst = max(dist_keys, key=lambda k: mean[m][k])
        lines.append(f"| {m} | {np.mean([mean[m][k] for k in dist_keys]):.2f} | {mean[m][worst]:.2f} ({worst}) | "
                     f"{np.mean([mean[m][k] for k in idx_keys]):.2f} |")
    lines += ["", "## Per measurement (mean error over the cases)", "",
              "| measurement | " + " | ".join(METHODS) + " |", "|---|" + "---:|" * len(METHODS)]
    for k in keys:
        lines.append(f"| {lab[k]} | " + " | ".join(f"{mean[m][k]:.2f}" for m in METHODS) + " |")
    emit(lines, None if args.out == "-" else args.out)
    if args.out != "-":
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
