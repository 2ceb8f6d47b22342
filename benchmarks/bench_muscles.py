"""Benchmark and plausibility figures of the prototype muscle layer and its adaptation.

Run::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_muscles.py [--write] [--subjects N]

Measures: building the prototype muscle layer (uncached :func:`build_muscles`),
adapting the muscles alone (:func:`adapt_muscles`) and the whole inner layer
(:func:`adapt_model`: muscles + skull warp + clearance check + depth stats); the
layer's geometry (left/right mirror error of attachments and skin counterparts,
tissue depth at the attachments, the margin by which fibres run under the skin); and
for random ICT-FaceKit identities (neutral + Σ w_i δ_i, w_i ~ N(0, 1), used directly
as the fitted skin) the tissue depths over the face region before and after the skull
adaptation, and the skull vertices that had to be pushed inside the skin.
``--write`` writes ``benchmarks/results_muscles.md``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))

from _timing import Header  # noqa: E402

from anatoface import assets  # noqa: E402
from anatoface.mesh import MeshClosestPoint, vertex_normals  # noqa: E402
from anatoface.muscles import adapt as A  # noqa: E402
from anatoface.muscles.build import build_muscles  # noqa: E402
from anatoface.muscles.clearance import check_skull  # noqa: E402
from anatoface.prototype import load_prototype  # noqa: E402

MIRROR = np.array([-1.0, 1.0, 1.0])


def _fibres(m):
    return [m.fibre] if m.kind == "linear" else list(m.fibres) if m.kind == "sheet" else []


def _best_of(fn, n=3):
    best = np.inf
    out = None
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--subjects", type=int, default=5)
    args = ap.parse_args()
    header = Header()

    proto = load_prototype()
    skin, skull = proto.skin, proto.skull
    v, f = skin.vertices, skin.faces
    t_build, ms = _best_of(lambda: build_muscles(v, f, proto.landmarks, skull.vertices, skull.faces))
    t_adapt_m, _ = _best_of(lambda: A.adapt_muscles(v, v * 1.05, f, ms))
    t_adapt_all, _ = _best_of(lambda: A.adapt_model(proto, v * 1.05), n=2)

    # geometry of the layer
    fibres = [(m, fb) for m in ms for fb in _fibres(m)]
    depth = np.array([np.linalg.norm(fb.tissue_depth) for _, fb in fibres])
    by = {m.name: m for m in ms}
    att_err, cp_err = [], []
    for m in ms:
        if m.name.endswith("_R") and m.kind != "sphincter":
            o = by[m.name[:-2] + "_L"]
            for a, b in zip(_fibres(m), _fibres(o), strict=True):
                att_err.append(np.linalg.norm(a.attachment * MIRROR - b.attachment))
                cp_err.append(np.linalg.norm(a.attachment_skin.position(v, f) * MIRROR - b.attachment_skin.position(v, f)))
    mcp = MeshClosestPoint(v, f)
    vn = vertex_normals(v, f)
    t = np.linspace(0.02, 0.98, 25)
    worst = []
    for _, fb in fibres:
        a, b = fb.attachment, fb.insertion.position(v, f)
        p = a + t[:, None] * (b - a)
        q, d, fi, w = mcp.query(p)
        n = np.einsum("nk,nkj->nj", w, vn[f[fi]])
        worst.append(np.max(np.where(np.einsum("nj,nj->n", p - q, n) >= 0, d, -d)))
    proto_stats = A.tissue_depth_stats(v, f, skull.vertices, skull_faces=skull.faces, mask=skin.face_region)

    deltas = np.load(assets.fetch("ict/ict_identity_modes.npz"))["deltas"]
    rows = []
    for seed in range(1, args.subjects + 1):
        w = np.random.default_rng(seed).normal(size=len(deltas))
        v1 = v + 10.0 * np.einsum("k,kvj->vj", w, deltas[:, :len(v)].astype(np.float64))
        before = A.tissue_depth_stats(v1, f, skull.vertices, skull_faces=skull.faces, mask=skin.face_region)
        # the adapted skull before the clearance correction, to count what it had to repair
        orig = A.enforce_clearance
        A.enforce_clearance = lambda k, kf, s, ff, **kw: (k, check_skull(k, kf, s, ff, **kw))
        try:
            raw = A.adapt_model(proto, v1)
        finally:
            A.enforce_clearance = orig
        n_raw = int(A.skull_outside_skin(raw.skull_vertices, v1, f, clearance_mm=1.0).sum())
        out = A.adapt_model(proto, v1)
        n_out = int(A.skull_outside_skin(out.skull_vertices, v1, f).sum())
        rows.append((seed, before, out.depth_stats, n_raw, n_out))

    lines = [
        "# Muscle layer and its adaptation (anatoface.muscles)",
        "",
        "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_muscles.py --write`  ",
        header.line(),
        "",
        "## Timings (best of 3, 2 for adapt_model)",
        "",
        "| step | seconds |",
        "|---|---|",
        f"| build_muscles (28 muscles, {len(fibres)} fibres) | {t_build:.2f} |",
        f"| adapt_muscles | {t_adapt_m:.3f} |",
        f"| adapt_model (muscles + skull warp + clearance + depth stats) | {t_adapt_all:.2f} |",
        "",
        "## Prototype layer",
        "",
        f"- muscles: {len(ms)} ({len(ms.of_kind('linear'))} linear, {len(ms.of_kind('sheet'))} sheet, "
        f"{len(ms.of_kind('sphincter'))} sphincter), fibres {len(fibres)}",
        f"- tissue depth at attachments: min {depth.min():.1f}, median {np.median(depth):.1f}, max {depth.max():.1f} mm",
        f"- left/right mirror error: attachments median {np.median(att_err):.2f}, max {np.max(att_err):.2f} mm; "
        f"skin counterparts median {np.median(cp_err):.2f}, max {np.max(cp_err):.2f} mm",
        f"- fibres under the skin: largest signed distance of any fibre sample (t in [0.02, 0.98]) "
        f"{np.max(worst):+.2f} mm (negative = inside)",
        f"- face-region tissue depth over the prototype skull: min {proto_stats['min']:.2f}, "
        f"p05 {proto_stats['p05']:.2f}, median {proto_stats['median']:.2f} mm ({proto_stats['n']} skin vertices)",
        "",
        "## ICT identities used as fitted skins (w ~ N(0, 1), seeds 1..N)",
        "",
        "Depth along the inward skin normal over the face region. 'unadapted' = the prototype skull under the new "
        "skin; 'adapted' = after adapt_model. 'push' = skull vertices within 1 mm of (or outside) the skin after "
        "the warp alone, repaired by the clearance push; 'outside' = skull vertices outside the skin at the end "
        "(away from the eye/mouth openings and the neck cut).",
        "",
        "| seed | unadapted min / p05 / median (mm) | adapted min / p05 / median (mm) | push | outside |",
        "|---|---|---|---|---|",
    ]
    for seed, b, a, n_raw, n_out in rows:
        lines.append(f"| {seed} | {b['min']:.2f} / {b['p05']:.2f} / {b['median']:.2f} | "
                     f"{a['min']:.2f} / {a['p05']:.2f} / {a['median']:.2f} | {n_raw} | {n_out} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        Path(__file__).with_name("results_muscles.md").write_text(text)


if __name__ == "__main__":
    main()
