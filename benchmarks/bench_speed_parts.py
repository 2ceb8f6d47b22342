"""The parts of a reconstruction that issue 31's speed work changed, timed alone: CPU seconds, old vs new.

Each part runs in a fresh process (so that caches in memory, imports and first uses count as
they do in ``anatoface reconstruct``), through API that both checkouts have, and reports the
process CPU seconds (user + system, all threads) of its timed section:

``imports``       importing what ``reconstruct`` imports (the CLI command, outputs, the stages);
``prototype``     ``load_prototype()``, its nostril linings and the iBUG-68 contour paths;
``embree``        the first Embree ray cast of a process (the skull, 10k rays);
``layers``        the first ``adapt_model`` of a process on an ICT identity (skull and muscles loaded);
``detect``        ``landmarks_for_fit`` on james (texture decoding, renders, the face mesh);
``rasterize``     the six renders of a detection (384 px, and 256 px for the search view);
``normals``       100 ``vertex_normals`` of the skin (the fit makes about 90);
``warp``          ``fit_warp`` with 1,200 centres (the skull warp's size), and warping 5,154 points.

With ``--baseline-src`` every part also runs on that ``src`` folder, interleaved with this
checkout's runs. Median of ``--repeat`` processes per part and checkout. Bytecode is written
to a private ``PYTHONPYCACHEPREFIX`` in a warm-up run, as an installed package has it.

Run (one line)::

    git archive b5889ed src | tar -x -C /tmp/base && \\
    ANATOFACE_DATA=../shared/data python benchmarks/bench_speed_parts.py --baseline-src /tmp/base/src \\
        --out benchmarks/results_speed_parts.md
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

JAMES = "scans/james/james.obj"
PARTS = ("imports", "prototype", "embree", "layers", "detect", "rasterize", "normals", "warp")


def _data() -> Path:
    return Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))


def _cpu() -> float:
    return time.process_time()


def part(name: str) -> float:
    """CPU seconds of part ``name`` in this process."""
    # glibc serves arrays over its mmap threshold (128 kB at start) with fresh mmaps, page faults and all,
    # until a large block has been freed, which raises the threshold: a reconstruction frees large blocks
    # when it reads the scan, a part does not (and one checkout may parse a file where the other reads a
    # cache). Free one 32 MB block first, so that both checkouts time their parts with the allocator a
    # reconstruction has.
    block = np.ones(4_000_000)
    del block
    if name == "imports":
        t = _cpu()
        import anatoface.cli.reconstruct  # noqa: F401
        import anatoface.outputs  # noqa: F401
        import anatoface.reconstruct  # noqa: F401
        return _cpu() - t
    import anatoface.prototype as proto_mod
    if name == "prototype":
        from anatoface.prototype.ibug68 import prototype_contour_paths

        t = _cpu()
        p = proto_mod.load_prototype()
        _ = p.nostril_lining
        prototype_contour_paths()
        return _cpu() - t
    p = proto_mod.load_prototype()
    if name == "embree":
        from anatoface.mesh.ray import MeshRayCaster

        sk = p.skull
        rng = np.random.default_rng(0)
        o = sk.vertices.mean(axis=0) + rng.normal(size=(10_000, 3)) * 20.0
        d = rng.normal(size=(10_000, 3))
        t = _cpu()
        MeshRayCaster(sk.vertices, sk.faces).cast(o, d)
        return _cpu() - t
    if name == "layers":
        from anatoface.muscles.adapt import adapt_model

        _ = p.skull, p.muscles
        v1 = _fitted(p)
        t = _cpu()
        adapt_model(p, v1)
        return _cpu() - t
    if name == "detect":
        from anatoface.detect.scan import landmarks_for_fit
        from anatoface.io import read_scan

        scan = read_scan(_data() / JAMES)
        t = _cpu()
        landmarks_for_fit(scan)
        return _cpu() - t
    if name == "rasterize":
        from anatoface.detect.camera import Camera, frame
        from anatoface.detect.raster import rasterize
        from anatoface.io import read_scan

        scan = read_scan(_data() / JAMES)
        v, f = scan.vertices, scan.faces
        ext = float(np.ptp(v, axis=0).max())
        rng = np.random.default_rng(0)
        cams = []
        for k in range(6):
            fw = np.array([0.0, 0.0, 1.0]) + 0.3 * rng.normal(size=3)
            size = 256 if k == 0 else 384
            cams.append(Camera(frame(fw / np.linalg.norm(fw), np.array([0.0, 1.0, 0.0])), v.mean(axis=0),
                               0.9 * size / ext, size))
        rasterize(v, f, cams[0])
        t = _cpu()
        for cam in cams:
            rasterize(v, f, cam)
        return _cpu() - t
    if name == "normals":
        from anatoface.mesh import vertex_normals

        v, f = p.skin.vertices + 0.01, p.skin.faces
        vertex_normals(v, f)
        t = _cpu()
        for _ in range(100):
            vertex_normals(v, f)
        return _cpu() - t
    if name == "warp":
        from anatoface.mesh.warp import fit_warp

        rng = np.random.default_rng(1)
        s = rng.normal(size=(1200, 3)) * 40.0
        q = rng.normal(size=(5154, 3)) * 50.0
        t = _cpu()
        fit_warp(s, s + rng.normal(size=s.shape), regularization=1e-6)(q)
        return _cpu() - t
    raise SystemExit(f"unknown part {name!r}")


def _fitted(p) -> np.ndarray:
    """A plausible fitted skin in the prototype frame: the prototype under a smooth ICT identity change."""
    from anatoface import assets

    deltas = np.load(assets.fetch("ict/ict_identity_modes.npz"))["deltas"]
    w = np.random.default_rng(3).normal(size=len(deltas))
    n = len(p.skin.vertices)
    return p.skin.vertices + 10.0 * np.einsum("k,kvj->vj", w, deltas[:, :n].astype(np.float64))


def run_part(name: str, src: Path, pycache: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg", PYTHONPYCACHEPREFIX=str(pycache))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--part", name], env=env,
                       capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(f"part {name} on {src}: exit {r.returncode}\n{r.stderr[-2000:]}\n")
        return float("nan")
    return float(json.loads(r.stdout.strip().splitlines()[-1])["cpu"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=PARTS, help=argparse.SUPPRESS)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline-src", type=Path, default=None)
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    if args.part:
        print(json.dumps({"cpu": part(args.part)}))
        return

    from _timing import Header, emit

    header = Header()
    trees = [("new", HERE.parents[0] / "src")]
    if args.baseline_src is not None:
        trees.insert(0, ("old", args.baseline_src.resolve()))
    work = Path(tempfile.mkdtemp(prefix="anatoface-parts-"))
    parts = args.parts.split(",")
    res: dict[tuple[str, str], list[float]] = {}
    for i, (_name, src) in enumerate(trees):  # warm-up: bytecode, and the disk caches each checkout fills
        for pt in parts:
            run_part(pt, src, work / f"pyc-{i}")
    for pt in parts:
        for _ in range(args.repeat):
            for i, (name, src) in enumerate(trees):
                res.setdefault((pt, name), []).append(run_part(pt, src, work / f"pyc-{i}"))
    lines = ["# The parts that issue 31's speed work changed, old against new", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_speed_parts.py "
             f"--repeat {args.repeat}{' --baseline-src BASE/src' if args.baseline_src else ''} "
             "--out benchmarks/results_speed_parts.md` (BASE: `git archive <commit> src | tar -x -C BASE`). "
             "Process CPU seconds (all threads) of each part's timed section, in a fresh process per run, "
             "median of the runs (the runs in brackets); the checkouts run interleaved. The parts are "
             "described in the script's docstring.", "",
             "| part | " + " | ".join(f"{n} CPU (s)" for n, _ in trees) + (" | new / old |" if len(trees) > 1 else " |"),
             "|---|" + "---:|" * len(trees) + ("---:|" if len(trees) > 1 else "")]
    for pt in parts:
        cells, med = [], {}
        for name, _ in trees:
            xs = res[(pt, name)]
            med[name] = statistics.median(xs)
            cells.append(f"{med[name]:.3f} ({', '.join(f'{x:.3f}' for x in xs)})")
        ratio = f" | {med['new'] / med['old']:.2f} |" if len(trees) > 1 and med.get("old") else " |"
        lines.append(f"| {pt} | " + " | ".join(cells) + ratio)
    lines += ["", header.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
