"""Hand-written kernels vs the libraries that do the same job: speed and identical results.

Each row times the package's kernel and the library's on the same inputs (CPU seconds of
this process, best of ``--repeat``; building the search structure included, as one query
batch of a reconstruction pays it) and compares their answers:

* **rays** — :class:`anatoface.mesh.ray.MeshRayCaster`, numpy backend vs Embree
  (``trimesh.ray.ray_pyembree``, the ``fast`` extra): the rays of the layer adaptation (every
  prototype skin vertex along its inward normal onto the prototype skull, 40 mm, as
  ``tissue_depth_stats`` casts them) and rays from 250 mm around the head at the skin;
* **closest points** — :class:`anatoface.mesh.MeshClosestPoint` vs point-cloud-utils'
  ``closest_points_on_mesh`` (libigl's AABB tree) for the prototype skull's vertices and
  points 1 mm around the skin against the skin (what the skull push-inside queries), and the
  pairwise kernel :func:`anatoface.mesh.point_triangle_closest` vs
  ``trimesh.triangles.closest_point``;
* **warp** — :func:`anatoface.mesh.warp.fit_warp` (biharmonic, affine, smoothing: the skull
  warp of the layer adaptation) vs ``scipy.interpolate.RBFInterpolator`` (``linear`` kernel,
  degree 1, the same smoothing), fitted on 1,500 points of a head-sized box and evaluated on
  the prototype skull;
* **conjugate gradients** — ``animate.Animator._pcg`` (before it was replaced) as a plain loop
  vs ``scipy.sparse.linalg.cg``, on a (V, 3) graph-Laplacian system of the prototype skin
  with a Jacobi preconditioner.

Run: ``ANATOFACE_DATA=../shared/data python benchmarks/bench_kernels.py --out benchmarks/results_kernels.md``.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import Header, emit  # noqa: E402


def cpu_best(fn, repeat: int):
    """(best CPU seconds of ``repeat`` calls, the last result)."""
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


def rays(rows: list, repeat: int, proto, skull) -> None:
    from anatoface.mesh import vertex_normals
    from anatoface.mesh.ray import MeshRayCaster, embree_available

    if not embree_available():
        rows.append("| rays | embreex not installed: skipped | | | | |")
        return
    import trimesh.ray.ray_pyembree  # noqa: F401  (its import is paid once per process, by the scan reader too)

    sv, sf = proto.skin.vertices, proto.skin.faces
    inward = -vertex_normals(sv, sf)
    rng = np.random.default_rng(0)
    d_out = rng.normal(size=(20000, 3))
    d_out /= np.linalg.norm(d_out, axis=1, keepdims=True)
    centre = sv.mean(axis=0)
    cases = [("skin vertices → skull, inward normals, 40 mm", skull.vertices, skull.faces, sv, inward, 40.0),
             ("20k rays from 250 mm around the head → skin", sv, sf, centre + 250 * d_out, -d_out, None)]
    for name, mv, mf, o, d, md in cases:
        res = {}
        for b in ("numpy", "embree"):
            res[b] = cpu_best(lambda b=b, mv=mv, mf=mf, o=o, d=d, md=md:
                              MeshRayCaster(mv, mf, backend=b).cast(o, d, max_distance=md), repeat)
        (tn, a), (te, e) = res["numpy"], res["embree"]
        both = a[0] & e[0]
        dt = float(np.abs(a[1][both] - e[1][both]).max(initial=0.0))
        dw = float(np.abs(a[3][both] - e[3][both]).max(initial=0.0))
        rows.append(f"| rays | {name} ({len(o):,} rays, {len(mf):,} triangles) | {tn:.3f} | {te:.3f} | "
                    f"{tn / te:.0f}× | hits differ: {int((a[0] != e[0]).sum())}, triangles differ: "
                    f"{int((a[2] != e[2])[both].sum())}, max Δt {dt:.1e} mm, max Δbary {dw:.1e} |")


def closest(rows: list, repeat: int, proto, skull) -> None:
    from anatoface.mesh import MeshClosestPoint, point_triangle_closest

    sv, sf = proto.skin.vertices, proto.skin.faces
    rng = np.random.default_rng(1)
    near = sv[rng.integers(0, len(sv), 20000)] + rng.normal(scale=1.0, size=(20000, 3))
    have_pcu = importlib.util.find_spec("point_cloud_utils") is not None
    for name, q in (("prototype skull vertices → skin", skull.vertices), ("20k points 1 mm around the skin → skin", near)):
        tm, (_, dm, fm, _) = cpu_best(lambda q=q: MeshClosestPoint(sv, sf).query(q), repeat)
        if not have_pcu:
            rows.append(f"| closest | {name} | {tm:.3f} | point-cloud-utils not installed | | |")
            continue
        import point_cloud_utils as pcu

        tp, (dp, fp, _) = cpu_best(lambda q=q: pcu.closest_points_on_mesh(q, sv, sf), repeat)
        rows.append(f"| closest | {name} ({len(q):,} points, {len(sf):,} triangles) | {tm:.3f} | {tp:.3f} | "
                    f"{tm / tp:.1f}× | max Δdistance {np.abs(dm - dp).max():.1e} mm, triangles differ: "
                    f"{int((fm != fp).sum())} |")
    import trimesh

    n = 200_000
    tri = sv[sf[rng.integers(0, len(sf), n)]]
    p = tri.mean(axis=1) + rng.normal(scale=2.0, size=(n, 3))
    ta, (qa, _) = cpu_best(lambda: point_triangle_closest(p, tri[:, 0], tri[:, 1], tri[:, 2]), repeat)
    tt, qt = cpu_best(lambda: trimesh.triangles.closest_point(tri, p), repeat)
    rows.append(f"| closest | point_triangle_closest vs trimesh.triangles.closest_point ({n:,} pairs) | {ta:.3f} | "
                f"{tt:.3f} | {ta / tt:.1f}× | max Δpoint {np.abs(qa - qt).max():.1e} mm |")


def warp(rows: list, repeat: int, skull) -> None:
    from scipy.interpolate import RBFInterpolator

    from anatoface.mesh.warp import fit_warp

    rng = np.random.default_rng(2)
    src = rng.uniform([-80, -120, -100], [80, 100, 100], size=(1500, 3))
    dst = src + rng.normal(scale=2.0, size=src.shape) + 0.02 * src
    lam = 1e-3

    def ours():
        w = fit_warp(src, dst, kernel="biharmonic", regularization=lam, affine=True)
        return w(skull.vertices)

    scale = float(np.sqrt(((src - src.mean(axis=0)) ** 2).sum(axis=1).mean()))

    def scipys():
        f = RBFInterpolator(src, dst - src, kernel="linear", degree=1, smoothing=lam * scale)
        return skull.vertices + f(skull.vertices)

    to, a = cpu_best(ours, repeat)
    ts, b = cpu_best(scipys, repeat)
    rows.append(f"| warp | fit_warp vs RBFInterpolator (1,500 centres, {len(skull.vertices):,} points) | {to:.3f} | "
                f"{ts:.3f} | {to / ts:.1f}× | max Δposition {np.abs(a - b).max():.1e} mm |")


def _loop_pcg(op, b, rtol, maxiter, solve):
    """The hand-written loop ``Animator._pcg`` was (kept here to compare with)."""
    x = np.zeros_like(b)
    r = b.copy()
    z = solve(r)
    pdir = z.copy()
    rz = float(np.einsum("ij,ij->", r, z))
    b0 = np.sqrt(float(np.einsum("ij,ij->", b, b)))
    for k in range(1, maxiter + 1):
        q = op(pdir)
        alpha = rz / float(np.einsum("ij,ij->", pdir, q))
        x += alpha * pdir
        r -= alpha * q
        if np.sqrt(float(np.einsum("ij,ij->", r, r))) < rtol * b0:
            return x, k
        z = solve(r)
        rz_new = float(np.einsum("ij,ij->", r, z))
        pdir = z + (rz_new / rz) * pdir
        rz = rz_new
    return x, maxiter


def cg(rows: list, repeat: int, proto) -> None:
    import scipy.sparse as sp

    from anatoface.animate import Animator
    from anatoface.mesh import adjacency

    sv, sf = proto.skin.vertices, proto.skin.faces
    a = adjacency(sf, len(sv)).astype(np.float64)
    lap = (sp.diags(np.asarray(a.sum(axis=1)).ravel() + 0.05) - a).tocsr()
    inv_diag = 1.0 / lap.diagonal()
    b = np.random.default_rng(3).normal(size=(len(sv), 3))

    def op(x):
        return lap @ x

    def solve(r):
        return inv_diag[:, None] * r

    tl, (xl, kl) = cpu_best(lambda: _loop_pcg(op, b, 1e-8, 2000, solve), repeat)
    ts, (xs, ks) = cpu_best(lambda: Animator._pcg(None, op, b, 1e-8, 2000, solve), repeat)
    rel = float(np.abs(xl - xs).max() / np.abs(xl).max())
    rows.append(f"| cg | loop vs scipy.sparse.linalg.cg (graph Laplacian, {len(sv):,}×3, Jacobi, rtol 1e-8) | "
                f"{tl:.3f} | {ts:.3f} | {tl / ts:.1f}× | iterations {kl} vs {ks}, max relative Δx {rel:.1e} |")


#: what the package does with each kernel, from these measurements
DECISIONS = """What the package uses, from these measurements:

- **Rays: Embree when installed** (`pip install anatoface[fast]`: embreex, about 45 MB installed), the numpy
  k-d-tree caster otherwise. Embree picks the triangle; the hit is recomputed on it in float64, and rays
  Embree's float32 leaves in doubt (near an edge or a distance bound) go through numpy, so the hits are
  the same. One ray caster (`mesh.ray.MeshRayCaster`) and one Möller–Trumbore kernel
  (`mesh.ray.ray_triangle_intersect`), which the skull builder and the virtual scanner also use now.
- **Closest points: the package's `MeshClosestPoint` stays the only backend for now.** point-cloud-utils
  (libigl's AABB tree, a ~46 MB install) is 4–7× faster with the same distances, but breaks ties at shared
  edges and vertices on other triangles (the rows above), and callers read the triangle index (the
  skull builder's skin-side test, for one): adopting it needs each caller checked. The pairwise kernel `point_triangle_closest` stays: it is faster than
  `trimesh.triangles.closest_point`, with the same points.
- **Warp: `fit_warp` stays, with an LU solve** (it used LAPACK's symmetric-indefinite `sysv`, 3× slower
  on this system). `RBFInterpolator` gives the same warp to 1e-11 mm and is faster still, but keeps its
  coefficients private, and the skull cache and the model store the warp as centres, weights and affine
  part: moving to it means storing the interpolator's inputs instead.
- **Conjugate gradients: `scipy.sparse.linalg.cg`** in `Animator._pcg` (same iterations, same solution to
  1e-15; the same speed).
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None, help="markdown results file (default: print)")
    args = ap.parse_args()
    header = Header()
    from anatoface.prototype import load_prototype

    proto = load_prototype()
    skull = proto.skull
    rows: list[str] = []
    rays(rows, args.repeat, proto, skull)
    closest(rows, args.repeat, proto, skull)
    warp(rows, args.repeat, skull)
    cg(rows, args.repeat, proto)
    lines = ["# Kernels: the package's own vs the libraries'", "",
             f"Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_kernels.py --repeat {args.repeat} "
             "--out benchmarks/results_kernels.md`. CPU seconds of this process, best of the repeats, building "
             "the search structures included; 'speed-up' is the package's kernel time over the library's.", "",
             "| kernel | case | package (s CPU) | library (s CPU) | speed-up | same results? |",
             "|---|---|---:|---:|---:|---|", *rows, "", DECISIONS, header.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
