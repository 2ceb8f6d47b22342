"""Timings of the skull placement and the RBF space warp; the adapted skull's clearance under the skin.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_skull.py [--out benchmarks/results_skull.md]``
(prints the results file, or writes it). Best of ``--repeat`` runs (builds: one run each); fixed seed.
Also lists the prototype skull's soft-tissue depths against their targets (the table of
``anatoface prototype info``). Not a test: nothing is asserted.

``--clearance`` (``--out benchmarks/results_skull_clearance.md``) measures instead how the adapted
skull lies under the skin (:func:`anatoface.muscles.clearance.check_skull`, ``report.json``'s
``skull``) on every reconstruction of the benchmarks: the virtual ICT scans of ``bench_fit.py``
(``--ict`` cases), the first ``--simpop`` MeshMonk simulated faces scanned as in ``bench_simpop.py``,
and the sample scans james (its 68-point file), DemoFace (its 5 points) and nefertiti (no
landmarks). Per case: the check of the adapted skull, the same check of the warped skull before
the clearance correction, and the layer stage's CPU seconds with and without the correction
(``--compare-src``: also the skull and time of another checkout's layer stage). It needs the data
mirror at ``ANATOFACE_DATA``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from _timing import Header, best, emit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", help="write the results file here instead of printing it")
    ap.add_argument("--clearance", action="store_true", help="the clearance table over the reconstructions instead")
    ap.add_argument("--ict", type=int, default=4, help="virtual ICT cases of bench_fit.py (--clearance)")
    ap.add_argument("--simpop", type=int, default=4, help="MeshMonk simulated faces (--clearance)")
    ap.add_argument("--compare-src", help="(--clearance) the src/ folder of another checkout (e.g. `git archive "
                    "b5889ed src | tar -x -C /tmp/base`, then /tmp/base/src): its layer stage runs on the same fitted "
                    "skins, in a subprocess, and this checkout checks its skull")
    args = ap.parse_args()
    header = Header()
    os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    if args.clearance:
        emit(clearance_results(args, header), args.out)
        return
    from anatoface.mesh.warp import fit_warp
    from anatoface.prototype import load_prototype
    from anatoface.prototype import skull as sk

    load_prototype()
    rows = []
    for res in ("low", "full"):
        sk._cached.cache_clear()
        built = []
        t = best(lambda r=res, b=built: b.append(sk.load_skull(resolution=r, cache=False)), 1)
        n = len(built[0].vertices)
        rows.append((f"load_skull(resolution='{res}', cache=False) (build)", f"{n:,} V", t))
        sk.load_skull(resolution=res)  # make sure the disk cache exists

        def from_disk(r=res):
            sk._cached.cache_clear()
            sk.load_skull(resolution=r)
        rows.append((f"load_skull(resolution='{res}') from the disk cache", f"{n:,} V", best(from_disk, args.repeat)))
    rng = np.random.default_rng(0)
    for k in (100, 500, 2000):
        src = rng.uniform(-80, 80, size=(k, 3))
        tgt = src + rng.normal(scale=2.0, size=src.shape)
        rows.append(("fit_warp biharmonic", f"K={k}", best(lambda s=src, t=tgt: fit_warp(s, t), args.repeat)))
        w = fit_warp(src, tgt)
        pts = rng.uniform(-100, 100, size=(50_000, 3))
        rows.append(("Warp.__call__", f"K={k}, N=50000", best(lambda w=w, p=pts: w(p), args.repeat)))
    sk._cached.cache_clear()
    skull = sk.load_skull(resolution="low")
    depth = sk.depth_report(skull)
    within = sum(abs(r["error_mm"]) <= 1.0 for r in depth)
    lines = [
        "# Skull placement and RBF warp timings (`benchmarks/bench_skull.py`)",
        "",
        "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_skull.py --out benchmarks/results_skull.md`"
        f" (best of {args.repeat}; each build is one run).  ",
        header.line(),
        "",
        "| operation | size | best time (s) |",
        "|---|---|---:|",
        *(f"| {name} | {size} | {t:.3f} |" for name, size, t in rows),
        "",
        "The disk cache lives in `pooch.os_cache(\"anatoface\")/skull/`, keyed by a hash of the skull and",
        "warp code, the mesh/OBJ code it uses, the data files and the asset checksums. `fit_warp` rows: K",
        "random centres in a 160 mm cube moved by 2 mm noise; `Warp.__call__` maps 50,000 points.",
        "",
        "## Soft-tissue depth at the craniometric points (prototype skull, low resolution)",
        "",
        "The same table as `anatoface prototype info` (`--json` for machine-readable rows).",
        "Targets: Rhine & Campbell (1980), adult male, normal build (`src/anatoface/prototype/data/tissue_depth.toml`).",
        "",
        "| point | target mm | achieved mm | error mm |",
        "|---|---:|---:|---:|",
        *(f"| {r['name']} | {r['target_mm']:.1f} | {r['achieved_mm']:.2f} | {r['error_mm']:+.2f} |" for r in depth),
        "",
        f"{within} of {len(depth)} points within 1 mm; minimum skin–skull clearance {skull.min_depth_mm:.2f} mm.",
    ]
    emit(lines, args.out)

def _cases(n_ict: int, n_simpop: int):
    """(name, scan, landmarks, contours) of every reconstruction the clearance table covers."""
    import warnings

    from bench_fit import make_case as ict_case
    from bench_real import DEMOFACE_NAMES
    from bench_simpop import load_faces
    from bench_simpop import make_case as simpop_case

    from anatoface.assets import mirror_dir
    from anatoface.io import read_scan
    from anatoface.io.landmarks import load_landmarks_for_fit
    from anatoface.outputs import ibug68_file_contours

    for k in range(n_ict):
        c = ict_case(k, seed=0, landmark_noise_mm=1.0)
        yield (f"ICT {c['name']}", (c["points"], c["faces"]), {str(n): c["lm"][i] for i, n in enumerate(c["lm_names"])},
               None)
    if n_simpop:
        faces, tri, lms = load_faces(n_simpop)
        for i in range(n_simpop):
            c = simpop_case(i, faces[i], tri, lms[i], views=1, seed=0, noise_mm=1.0)
            yield (c["name"], (c["points"], c["faces"]), {str(n): c["lm"][j] for j, n in enumerate(c["lm_names"])},
                   None)
    d = Path(mirror_dir())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the sample OBJ files name material libraries that are not there
        s = read_scan(d / "scans/james/james.obj")
        lj = d / "scans/james/james.ljson"
        yield "james (68 points)", s, load_landmarks_for_fit(lj, space=s.space), ibug68_file_contours(lj, space=s.space)
        s = read_scan(d / "scans/demoface/DemoFace_10K.obj")
        lm = load_landmarks_for_fit(d / "scans/demoface/DemoFaceLandmarks.csv", names=DEMOFACE_NAMES, space=s.space)
        yield "DemoFace (5 points)", s, lm, None
        yield "nefertiti (no landmarks)", read_scan(d / "scans/nefertiti/nefertiti-lowres.obj"), None, None


def clearance_results(args, header: Header) -> list[str]:
    """The ``--clearance`` results file."""
    import logging
    import sys
    import time

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from anatoface.align import Similarity
    from anatoface.muscles import adapt as A
    from anatoface.muscles.clearance import check_skull
    from anatoface.prototype import load_prototype
    from anatoface.reconstruct import reconstruct
    from anatoface.reconstruct.layers import adapt_layers
    from anatoface.reconstruct.timer import StageTimer

    logging.getLogger("anatoface").setLevel(logging.ERROR)
    proto = load_prototype()

    def layers_cpu(rec) -> tuple[float, dict]:
        """Best CPU seconds of two runs of the layer stage, and what it found."""
        times = []
        for _ in range(2):
            c0 = time.process_time()
            found = adapt_layers(proto, rec.vertices, Similarity.from_matrix(rec.transform), StageTimer())
            times.append(time.process_time() - c0)
        return min(times), found

    rows = []
    for name, scan, lms, contours in _cases(args.ict, args.simpop):
        rec = reconstruct(scan, lms, contours=contours, adapt_layers=False)
        orig = A._enforce_clearance  # the warped skull as it was before the correction: checked, not moved
        A._enforce_clearance = lambda k, kf, s, ff, **kw: (k, check_skull(k, kf, s, ff, **kw), None)
        try:
            raw_s, raw = layers_cpu(rec)
        finally:
            A._enforce_clearance = orig
        after_s, found = layers_cpu(rec)
        other = None
        if args.compare_src:
            other = _compare(args.compare_src, rec)
            other["check"] = check_skull(other.pop("skull"), proto.skull.faces, rec.vertices, proto.skin.faces,
                                         reference_vertices=Similarity.from_matrix(rec.transform).apply(
                                             proto.skull.vertices), skip_skin=A.unjudged_rays(proto),
                                         boneless_skin=proto.ears).to_dict()
        rows.append((name, raw["skull_check"], found["skull_check"], raw_s, after_s, other))

    def cells(c: dict) -> str:
        cl = c["clearance_mm"]
        return (f"{cl['min']:.2f} | {cl['p05']:.2f} | {c['below_min']} | {c['outside']} | {c['rays_leaving']} | "
                f"{c['ray_depth_min_mm']:.2f} | {c['stretched_triangles']} | {c['max_stretch']:.2f}")

    n_ok = sum(r[2]["ok"] for r in rows)
    lines = [
        "# The adapted skull under the skin (`benchmarks/bench_skull.py --clearance`)",
        "",
        "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_skull.py --clearance "
        f"--ict {args.ict} --simpop {args.simpop}"
        + (f" --compare-src {args.compare_src}" if args.compare_src else "")
        + " --out benchmarks/results_skull_clearance.md`.  ",
        header.line(),
        "",
        "Target (issue 30): on every reconstruction the adapted skull lies ≥ 1 mm under the skin wherever it lies",
        "under it, no depth ray leaves through it and no skull triangle is stretched beyond 3× its prototype edge",
        "length. Definitions: `anatoface.muscles.clearance` (a skull vertex is under the skin when its ray along",
        "the nearest skin vertex's outward normal leaves the skin from inside; its clearance is that ray's length;",
        "depth rays are the skin vertices' inward-normal rays, the nostril linings and their rim left out, and the",
        "ears (`Prototype.ears`: cartilage, no bone under it; nor are the skull vertices nearest them judged, and",
        "they drive no skull control point)).",
        "Figures in the scan's mm. *warp*: the warped skull before the clearance correction (checked, not",
        "moved); *adapted*: what `reconstruct` returns (`report.json`'s `skull`).",
        "",
        "| reconstruction | skull | min clearance mm | p05 mm | vertices < 1 mm | outside | rays leaving | "
        "min ray depth mm | stretched | max stretch | ok |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, raw, after, _, _, other in rows:
        lines.append(f"| {name} | warp | {cells(raw)} | {'yes' if raw['ok'] else 'no'} |")
        if other is not None:
            c = other["check"]
            lines.append(f"| | compared code | {cells(c)} | {'yes' if c['ok'] else 'no'} |")
        lines.append(f"| | adapted | {cells(after)} | **{'yes' if after['ok'] else 'no'}** |")
    lines += [
        "",
        f"{n_ok} of {len(rows)} reconstructions meet the target.",
        "",
        "## Layer stage CPU time",
        "",
        "`adapt_layers` (muscles, skull warp, clearance correction and check, depth statistics) on each fitted",
        "skin, best CPU seconds of two runs (shared machine: upper bounds). *without correction*: the same stage with",
        "the correction replaced by the check alone.",
        "",
        "| reconstruction | without correction (s) | with correction (s) |"
        + (" compared code (s) |" if args.compare_src else ""),
        "|---|---:|---:|" + ("---:|" if args.compare_src else ""),
        *(f"| {r[0]} | {r[3]:.2f} | {r[4]:.2f} |" + (f" {r[5]['cpu']:.2f} |" if r[5] else "") for r in rows),
        "",
        f"Mean: {np.mean([r[3] for r in rows]):.2f} s without, {np.mean([r[4] for r in rows]):.2f} s with the correction"
        + (f", {np.mean([r[5]['cpu'] for r in rows]):.2f} s for the compared code" if args.compare_src else "") + ".",
    ]
    if args.compare_src:
        lines += ["", f"*compared code*: the layer stage of the checkout whose src/ is `{args.compare_src}` "
                      "(best of two, in a subprocess, on the same fitted skins), checked by this checkout."]
    return lines


_COMPARE = """
import json, sys, time
import numpy as np
from anatoface.align import Similarity
from anatoface.prototype import load_prototype
from anatoface.reconstruct.layers import adapt_layers
from anatoface.reconstruct.timer import StageTimer
d = np.load(sys.argv[1]); proto = load_prototype(); T = Similarity.from_matrix(d["transform"])
times = []
for _ in range(2):
    c0 = time.process_time(); found = adapt_layers(proto, d["vertices"], T, StageTimer())
    times.append(time.process_time() - c0)
np.savez(sys.argv[2], skull=found["skull_vertices"], cpu=min(times))
"""


def _compare(src: str, rec) -> dict:
    """The layer stage of the code under ``src`` on ``rec``'s fitted skin: its skull and best CPU seconds."""
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        a, b = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(a, vertices=rec.vertices, transform=rec.transform)
        env = {**os.environ, "PYTHONPATH": str(Path(src).resolve())}
        subprocess.run([sys.executable, "-c", _COMPARE, str(a), str(b)], env=env, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        d = np.load(b)
        return {"skull": d["skull"], "cpu": float(d["cpu"])}


if __name__ == "__main__":
    main()
