"""Would conjugate gradients on a kept factorisation beat refactorising every implicit step? (issue 31)

Fits james (``reconstruct`` with ``-l james.ljson``, in this process) and records every system the
implicit skin solver factorises (:class:`anatoface.skin.integrate.ImplicitSolver`). Then, per level,
it replays them two ways:

* **refactorise** (what the solver does): qdldl's numeric update of the new matrix and one solve
  per column of the (V, 3) right-hand side;
* **PCG**: keep the factorisation of an earlier matrix and solve the new system by preconditioned
  conjugate gradients with it (all three columns at once, started from the previous step's solution,
  to a relative residual of ``--rtol`` per column), refactorising only when CG needs more than
  ``--max-iter`` iterations.

It prints the iterations CG needed, how many systems were refactorised, the CPU seconds of both
ways over the whole fit (process CPU, all threads) and the largest difference of the PCG solutions
from the direct ones.

Run::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_pcg.py --out benchmarks/results_pcg.md
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import Header, emit  # noqa: E402


def capture(data: Path) -> list[dict]:
    """The implicit systems of one james fit, in order: level, upper triangle, right-hand side."""
    import anatoface.skin.integrate as ig
    from anatoface.cli import main

    recs: list[dict] = []
    orig = ig.ImplicitSolver.solve

    def solve(self, loads, diag, rhs):
        y = orig(self, loads, diag, rhs)
        recs.append({"level": self.model.n_vertices, "upper": self.upper(loads, diag), "rhs": rhs.copy(), "y": y})
        return y

    ig.ImplicitSolver.solve = solve
    try:
        with tempfile.TemporaryDirectory() as tmp:
            scan = data / "scans" / "james"
            try:
                main(["reconstruct", str(scan / "james.obj"), "-l", str(scan / "james.ljson"), "-o",
                      f"{tmp}/out", "-q", "--no-pictures"])
            except SystemExit as exc:
                if exc.code not in (0, None):
                    raise
    finally:
        ig.ImplicitSolver.solve = orig
    return recs


def _columns(f, r: np.ndarray) -> np.ndarray:
    return np.column_stack([f.solve(np.ascontiguousarray(r[:, c])) for c in range(r.shape[1])])


def pcg(a: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, precond, *, rtol: float, max_iter: int
        ) -> tuple[np.ndarray, int, bool]:
    """Preconditioned CG on the columns of ``b`` together; (x, iterations, converged)."""
    x = x0.copy()
    r = b - a @ x
    bn = np.linalg.norm(b, axis=0)
    z = precond(r)
    p = z.copy()
    rz = np.einsum("ij,ij->j", r, z)
    for k in range(max_iter + 1):
        if np.all(np.linalg.norm(r, axis=0) <= rtol * bn):
            return x, k, True
        if k == max_iter:
            break
        ap = a @ p
        alpha = rz / np.einsum("ij,ij->j", p, ap)
        x += alpha * p
        r -= alpha * ap
        z = precond(r)
        rz_new = np.einsum("ij,ij->j", r, z)
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, max_iter, False


def replay(recs: list[dict], *, rtol: float, max_iter: int) -> dict:
    import qdldl

    cpu = time.process_time
    out = {"systems": len(recs), "direct_s": 0.0, "pcg_s": 0.0, "refactorised": 0, "iterations": [],
           "max_diff_mm": 0.0}
    # refactorise every system (the solver's way)
    f, level = None, None
    t0 = cpu()
    for r in recs:
        if r["level"] != level:
            f, level = qdldl.Solver(r["upper"], upper=True), r["level"]
        else:
            f.update(r["upper"], upper=True)
        _columns(f, r["rhs"])
    out["direct_s"] = cpu() - t0
    # PCG on a kept factorisation
    f, level, prev = None, None, None
    t0 = cpu()
    for r in recs:
        if r["level"] != level:
            f, level = qdldl.Solver(r["upper"], upper=True), r["level"]
            out["refactorised"] += 1
            y = _columns(f, r["rhs"])
        else:
            u = r["upper"]
            a = (u + sp.triu(u, k=1).T).tocsr()
            y, k, ok = pcg(a, r["rhs"], prev, lambda z, f=f: _columns(f, z), rtol=rtol, max_iter=max_iter)
            out["iterations"].append(k)
            if not ok:
                f.update(u, upper=True)
                out["refactorised"] += 1
                y = _columns(f, r["rhs"])
        out["max_diff_mm"] = max(out["max_diff_mm"], float(np.abs(y - r["y"]).max()))
        prev = y
    out["pcg_s"] = cpu() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--max-iter", default="4,6,8,10,20", help="comma list of CG iteration caps")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    data = Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))
    header = Header()
    recs = capture(data)
    lines = ["# Implicit skin solves on james: refactorise every step, or PCG on a kept factorisation", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_pcg.py --out "
             "benchmarks/results_pcg.md`. The systems of one james fit (`-l james.ljson`), replayed; CPU "
             f"seconds of the solves alone (process CPU); CG to a relative residual of {args.rtol:g} per column.",
             "", "| CG cap (iterations) | systems | factorised | CG iterations (median, max) | refactorise CPU (s) "
             "| PCG CPU (s) | PCG / refactorise | largest difference (mm) |",
             "|---:|---:|---:|---|---:|---:|---:|---:|"]
    for cap in (int(c) for c in args.max_iter.split(",")):
        r = replay(recs, rtol=args.rtol, max_iter=cap)
        it = r["iterations"]
        lines.append(f"| {cap} | {r['systems']} | {r['refactorised']} | {int(np.median(it))}, {max(it)} | "
                     f"{r['direct_s']:.3f} | {r['pcg_s']:.3f} | {r['pcg_s'] / r['direct_s']:.2f} | "
                     f"{r['max_diff_mm']:.1e} |")
    lines += ["", header.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
