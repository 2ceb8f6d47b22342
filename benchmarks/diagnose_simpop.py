"""Where the transfer error of ``bench_simpop.py`` lies: normal vs tangential, by region, by distance to the landmarks.

Same faces, scans, landmarks and metric as ``bench_simpop.py`` (its functions), but the fits run
in this process (no per-fit subprocess: the times are not the benchmark's) and are cached, so
that the decomposition can be redone without refitting. For every pair (reference, face j) and
every SIMPOP vertex both scans observed, the transfer error vector ``e = pred − S_j[t]`` is split
along the true surface normal of face j at ``t`` (normal part ``|e·n|``) and across it
(tangential part ``|e − (e·n) n|``), and the vertices are grouped

- by region: the nearest of the prototype's 23 landmarks, located through the reference face's
  ``anatoface`` fit (closest point on it → its nearest prototype vertex), grouped into eyes,
  nose, mouth, chin, forehead, cheeks and the jaw/side; plus the mask border (SIMPOP vertices
  within :data:`BORDER_MM` of the simulated mask's open boundary, on the reference face),
  which overrides the others;
- by distance (reference face, mm) to the nearest of the five landmarks.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/diagnose_simpop.py --methods anatoface,meshmonk_tuned \\
        --out benchmarks/results_simpop_diagnosis.md
    ANATOFACE_DATA=../shared/data python benchmarks/diagnose_simpop.py --landmark-noise 0 --out -   # diagnostic

``--options`` passes FlatParams fields to the anatoface fits (as ``bench_simpop.py``); ``--cache``
keeps the fits (default ``/tmp/diagnose_simpop``), keyed by method, options, noise and seed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import Header  # noqa: E402

#: SIMPOP vertices this close (mm, reference face) to the mask's open boundary are the "border" region
BORDER_MM = 10.0
#: the prototype landmarks of each region (nearest landmark decides)
REGIONS = {
    "eyes": ("endocanthion_R", "endocanthion_L", "exocanthion_R", "exocanthion_L", "orbitale_R", "orbitale_L"),
    "nose": ("nasion", "pronasale", "subnasale", "alare_R", "alare_L"),
    "mouth": ("labiale_superius", "labiale_inferius", "cheilion_R", "cheilion_L"),
    "chin": ("sublabiale", "pogonion", "gnathion"),
    "forehead": ("glabella",),
    "cheeks": ("zygion_R", "zygion_L"),
    "jaw/side": ("gonion_R", "gonion_L"),
}
DIST_BINS = (0.0, 15.0, 30.0, 50.0, np.inf)


def _key(method: str, options: dict, noise: float, seed: int, faces: int) -> str:
    blob = json.dumps([method, options, noise, seed, faces], sort_keys=True)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def fit_all(method: str, cases: list[dict], options: dict, cache: Path, noise: float, seed: int) -> list[np.ndarray]:
    """The fitted skins of ``cases`` by ``method`` (``peers.METHODS``), from the cache when there."""
    import peers

    from anatoface.prototype import load_prototype

    path = cache / f"{method}-{_key(method, options, noise, seed, len(cases))}.npz"
    if path.is_file():
        return list(np.load(path)["fits"])
    skin = load_prototype().skin
    fits, cpu = [], []
    for case in cases:
        kw = dict(options) if method.startswith("anatoface") else {}
        if method.startswith("anatoface"):
            kw["landmark_names"] = [str(n) for n in case["lm_names"]]
        scan = {"points": case["points"], "normals": case["normals"], "faces": case["faces"]}
        c0 = time.process_time()
        v, _ = peers.METHODS[method](scan, skin.vertices, skin.faces, case["lm_index"], case["lm"], **kw)
        cpu.append(time.process_time() - c0)
        fits.append(np.asarray(v, dtype=np.float64))
        print(f"  {method} {case['name']}: {cpu[-1]:.1f} CPU s", flush=True)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, fits=np.stack(fits), cpu=np.array(cpu))
    return fits


def labels(cases: list[dict], tri: np.ndarray, ref_fit: np.ndarray, lm5_ref: np.ndarray
           ) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Per SIMPOP vertex: region index, the region names, distance (mm) to the nearest of the five landmarks."""
    from anatoface.mesh import MeshClosestPoint, boundary_vertices
    from anatoface.prototype import load_prototype

    proto = load_prototype()
    truth = cases[0]["truth"]
    _, _, fi, bary = MeshClosestPoint(ref_fit, proto.skin.faces).query(truth)
    corner = proto.skin.faces[fi][np.arange(len(fi)), np.argmax(bary, axis=1)]  # nearest prototype vertex
    names = list(REGIONS)
    lm_names = [n for r in REGIONS.values() for n in r]
    lm_region = np.array([i for i, r in enumerate(REGIONS.values()) for _ in r])
    lm_pos = proto.skin.vertices[[proto.landmarks[n] for n in lm_names]]
    _, near = cKDTree(lm_pos).query(proto.skin.vertices[corner])
    region = lm_region[near]
    border = boundary_vertices(tri, len(truth))
    d_border, _ = cKDTree(truth[border]).query(truth)
    names.append("mask border")
    region = np.where(d_border <= BORDER_MM, len(names) - 1, region)
    d_lm = np.linalg.norm(truth[:, None, :] - lm5_ref[None], axis=2).min(axis=1)
    return region, names, d_lm


def decompose(cases, tri, fits, region, d_lm) -> dict:
    """Pooled (over pairs) per-vertex transfer errors and their normal / tangential parts, with their groups."""
    from bench_simpop import observed, transfer_errors  # noqa: F401  (same metric)

    from anatoface.mesh import MeshClosestPoint, vertex_normals
    from anatoface.prototype import load_prototype

    faces = load_prototype().skin.faces
    search = MeshClosestPoint(fits[0], faces)
    out = {k: [] for k in ("err", "nrm", "tan", "region", "dist", "pair")}
    for j in range(1, len(cases)):
        keep = observed(cases[0]) & observed(cases[j])
        _, _, fi, bary = search.query(cases[0]["truth"][keep])
        pred = np.einsum("kj,kji->ki", bary, fits[j][faces[fi]])
        e = pred - cases[j]["truth"][keep]
        n = vertex_normals(cases[j]["truth"], tri)[keep]
        en = np.einsum("ij,ij->i", e, n)
        out["err"].append(np.linalg.norm(e, axis=1))
        out["nrm"].append(np.abs(en))
        out["tan"].append(np.linalg.norm(e - en[:, None] * n, axis=1))
        out["region"].append(region[keep])
        out["dist"].append(d_lm[keep])
        out["pair"].append(np.full(int(keep.sum()), j))
    return {k: np.concatenate(v) for k, v in out.items()}


def table(dec: dict[str, dict], names: list[str]) -> list[str]:
    methods = list(dec)
    L = ["| group | share of vertices | " + " | ".join(f"{m}: mean / normal / tangential" for m in methods) + " |",
         "|---|---:|" + "---:|" * len(methods)]

    def row(label, sel_fn):
        d0 = dec[methods[0]]
        sel0 = sel_fn(d0)
        cells = []
        for m in methods:
            d = dec[m]
            s = sel_fn(d)
            cells.append(f"{d['err'][s].mean():.2f} / {d['nrm'][s].mean():.2f} / {d['tan'][s].mean():.2f}"
                         if s.any() else "–")
        return f"| {label} | {100 * sel0.mean():.0f}% | " + " | ".join(cells) + " |"

    L.append(row("all", lambda d: np.ones(len(d["err"]), dtype=bool)))
    for i, nm in enumerate(names):
        L.append(row(nm, lambda d, i=i: d["region"] == i))
    for lo, hi in zip(DIST_BINS[:-1], DIST_BINS[1:], strict=True):
        lab = f"{lo:.0f}–{hi:.0f} mm from a landmark" if np.isfinite(hi) else f"> {lo:.0f} mm from a landmark"
        L.append(row(lab, lambda d, lo=lo, hi=hi: (d["dist"] >= lo) & (d["dist"] < hi)))
    return L


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=8)
    ap.add_argument("--methods", default="anatoface,meshmonk_tuned")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--landmark-noise", default="1.0",
                    help="landmark noise σ per coordinate, mm; a comma list gives one table per value (0: diagnostic)")
    ap.add_argument("--options", default="{}", help="FlatParams fields for the anatoface fits, as JSON")
    ap.add_argument("--cache", default="/tmp/diagnose_simpop", help="folder of cached fits")
    ap.add_argument("--out", default="-", help="markdown results ('-': print only)")
    args = ap.parse_args(argv)
    os.environ.setdefault("ANATOFACE_DATA", str(HERE.parent.parent / "shared" / "data"))
    from bench_simpop import load_faces, make_case

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    options = json.loads(args.options)
    noises = [float(n) for n in args.landmark_noise.split(",") if n.strip()]
    header = Header()
    verts, tri, lms = load_faces(args.faces)
    L = ["# Where the simulated faces' transfer error lies", "",
         f"Command: `ANATOFACE_DATA=../shared/data python benchmarks/diagnose_simpop.py {shlex.join(argv)}`  ",
         header.line() + "  ",
         f"Faces, scans, landmarks and metric as `bench_simpop.py --faces {args.faces}`; anatoface options "
         f"{json.dumps(options)}. Per vertex and pair, the transfer error (mm) and its parts along the true normal "
         "of the other face and across it (tangential), pooled over the pairs (so the 'all' row is the "
         "vertex-weighted mean, within a few hundredths of the benchmark's mean of pair means). Regions: nearest "
         "of the 23 prototype landmarks (through the reference face's anatoface fit); mask border: within "
         f"{BORDER_MM:.0f} mm of the simulated mask's open edge. Distance: to the nearest of the five landmarks on "
         "the reference face."]
    region = names = d_lm = None
    for noise in noises:
        cases = [make_case(i, v, tri, lm, views=1, seed=args.seed, noise_mm=noise)
                 for i, (v, lm) in enumerate(zip(verts, lms, strict=True))]
        fits = {m: fit_all(m, cases, options if m.startswith("anatoface") else {}, Path(args.cache), noise,
                           args.seed) for m in methods}
        if region is None:  # the groups of the first noise level's reference fit, for every table
            ref_method = "anatoface" if "anatoface" in fits else methods[0]
            region, names, d_lm = labels(cases, tri, fits[ref_method][0], lms[0])
        dec = {m: decompose(cases, tri, fits[m], region, d_lm) for m in methods}
        L += ["", f"## Landmark noise σ = {noise:g} mm per coordinate", ""]
        L += table(dec, names)
    text = "\n".join(L) + "\n"
    print(text)
    if args.out != "-":
        out = Path(args.out)
        tmp = out.with_suffix(out.suffix + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, out)
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
