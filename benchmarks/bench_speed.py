"""Whole-process speed of ``anatoface reconstruct`` on james, this checkout against an earlier one.

Runs ``anatoface reconstruct james.obj -o OUT -q`` in fresh processes, four ways: landmarks
detected from the texture (the default) or given (``-l james.ljson``, 68 iBUG points), each with
and without ``--no-pictures``. With ``--baseline-src`` (the ``src`` folder of another checkout,
e.g. from ``git archive``) every command also runs on that code, interleaved run by run with this
checkout's, so that both see the same machine load. Per command it gives the median wall and CPU
seconds (user + system of the process and its children), the median of each stage that
``report.json`` lists, and, against the baseline, the largest difference of the fitted skin and
the adapted skull vertices and of the report's scan-to-model distances (results must not move
beyond 0.01 mm).

Python compiles each module it imports on every run when it may not write bytecode
(``PYTHONDONTWRITEBYTECODE``, set on the development machines); an installed package has
its bytecode. ``--bytecode`` (the default) therefore gives each checkout its own
``PYTHONPYCACHEPREFIX`` and lets Python write it there during a warm-up run; ``--no-bytecode``
measures the development set-up as it is.

Run (one line; the baseline is extracted to a temporary folder)::

    git archive b5889ed src | tar -x -C /tmp/base && \\
    ANATOFACE_DATA=../shared/data python benchmarks/bench_speed.py --baseline-src /tmp/base/src \\
        --out benchmarks/results_speed.md
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import Header, emit  # noqa: E402

JAMES = ("scans/james/james.obj", "scans/james/james.ljson")
#: (label, extra arguments)
MODES = [("detected landmarks, --no-pictures", ["--no-pictures"]),
         ("detected landmarks, pictures", []),
         ("-l james.ljson, --no-pictures", ["-l", "{lm}", "--no-pictures"]),
         ("-l james.ljson, pictures", ["-l", "{lm}"])]


def _data() -> Path:
    return Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))


def run_once(cmd: list[str], env: dict[str, str], out: Path) -> dict:
    """Wall and CPU seconds of one fresh process, and what it wrote (stages, vertices, distances)."""
    shutil.rmtree(out, ignore_errors=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if r.returncode != 0:
        sys.stderr.write(f"{' '.join(cmd)}: exit {r.returncode}\n{r.stderr[-3000:]}\n")
        return {"wall": wall, "cpu": cpu, "ok": False}
    rep = json.loads((out / "report.json").read_text())
    with np.load(out / "model.npz", allow_pickle=False) as z:
        skin, skull = z["skin_vertices"], z["skull_vertices"] if "skull_vertices" in z.files else None
    return {"wall": wall, "cpu": cpu, "ok": True, "skin": skin, "skull": skull,
            "stages": {k: v["seconds"] for k, v in rep.get("stages", {}).items()},
            "s2m": rep.get("scan_to_model_mm", {}), "lm_mean": rep.get("landmark_residual_mean_mm")}


def summary(runs: list[dict]) -> dict:
    ok = [r for r in runs if r["ok"]]
    out = {"ok": len(ok) == len(runs), "walls": [r["wall"] for r in runs],
           "wall": statistics.median(r["wall"] for r in runs), "cpu": statistics.median(r["cpu"] for r in runs)}
    if ok:
        names = list(ok[0]["stages"])
        out["stages"] = {n: statistics.median(r["stages"].get(n, float("nan")) for r in ok) for n in names}
        out["last"] = ok[-1]
    return out


def difference(a: dict, b: dict) -> str:
    """Largest skin / skull vertex difference (mm) and scan-to-model change between two runs' outputs."""
    if "last" not in a or "last" not in b:
        return "n/a"
    x, y = a["last"], b["last"]
    skin = float(np.abs(x["skin"] - y["skin"]).max())
    skull = (float(np.abs(x["skull"] - y["skull"]).max())
             if x["skull"] is not None and y["skull"] is not None else float("nan"))
    keys = [k for k, v in x["s2m"].items() if isinstance(v, float) and isinstance(y["s2m"].get(k), float)]
    s2m = max((abs(x["s2m"][k] - y["s2m"][k]) for k in keys), default=float("nan"))
    return f"skin {skin:.1e}, skull {skull:.1e}, scan-to-model {s2m:.1e}"


def environment(src: Path, pycache: Path | None) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg")
    if pycache is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(pycache)
    return env


def _label(label: str, scan: str) -> str:
    """A mode's label for ``scan`` (its landmark file)."""
    return label if scan == "james" else label.replace("james.ljson", f"{scan}.json")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per command and checkout (median)")
    ap.add_argument("--baseline-src", type=Path, default=None, help="src folder of the checkout to compare with")
    ap.add_argument("--bytecode", action=argparse.BooleanOptionalAction, default=True,
                    help="let Python write (and then use) bytecode, as an installed package has it")
    ap.add_argument("--modes", default="0,1,2,3", help="which of the four commands (0-3, comma-separated)")
    ap.add_argument("--scan", choices=("james", "v00"), default="james",
                    help="james, or the 1-view virtual scan v00 of bench_e2e.py (its landmarks for -l)")
    ap.add_argument("--out", default=None, help="markdown results file (default: print)")
    args = ap.parse_args()

    header = Header()
    data = _data()
    scan, lm = data / JAMES[0], data / JAMES[1]
    work = Path(tempfile.mkdtemp(prefix="anatoface-speed-"))
    if args.scan == "v00":
        from bench_e2e import write_virtual_scans

        [(scan, lm)] = write_virtual_scans(work, [0], 2005)
    trees = [("this checkout", HERE.parents[0] / "src")]
    if args.baseline_src is not None:
        trees.append(("baseline", args.baseline_src.resolve()))
    envs = {name: environment(src, work / f"pyc-{i}" if args.bytecode else None)
            for i, (name, src) in enumerate(trees)}
    modes = [MODES[int(i)] for i in args.modes.split(",")]
    results: dict[tuple[str, str], dict] = {}
    try:
        for name, _ in trees:  # warm-up: bytecode and the prototype caches of each checkout
            cmd = [sys.executable, "-m", "anatoface", "reconstruct", str(scan), "-o", str(work / "out"), "-q"]
            run_once(cmd, envs[name], work / "out")
        for label, extra in modes:
            runs: dict[str, list[dict]] = {name: [] for name, _ in trees}
            for _ in range(args.repeat):
                for name, _ in trees:  # interleaved: both checkouts see the same load
                    cmd = [sys.executable, "-m", "anatoface", "reconstruct", str(scan), "-o", str(work / "out"), "-q",
                           *(a.format(lm=lm) for a in extra)]
                    runs[name].append(run_once(cmd, envs[name], work / "out"))
            for name, _ in trees:
                results[(label, name)] = summary(runs[name])
    finally:
        shutil.rmtree(work, ignore_errors=True)

    lines = [f"# Whole-process reconstruct on {args.scan}: this checkout against a baseline", "",
             "Command: `ANATOFACE_DATA=../shared/data python benchmarks/bench_speed.py "
             f"--repeat {args.repeat}{'' if args.scan == 'james' else ' --scan ' + args.scan}{' --baseline-src BASE/src' if args.baseline_src else ''}"
             f"{'' if args.bytecode else ' --no-bytecode'} --out benchmarks/results_speed.md` "
             "(BASE: `git archive <commit> src | tar -x -C BASE`). Fresh process per run "
             f"({'bytecode written in a warm-up run, as an installed package has it' if args.bytecode else 'no bytecode: every module compiled in every run'}); "
             "the two checkouts run interleaved; median of the runs; CPU = user + system seconds of the "
             "process and its children.", "",
             "| command | code | median wall (s) | runs (s) | median CPU (s) | same results as the baseline (max abs difference, mm) |",
             "|---|---|---:|---|---:|---|"]
    for label, _ in modes:
        for name, _ in trees:
            r = results[(label, name)]
            same = difference(r, results[(label, "baseline")]) if name != "baseline" and len(trees) > 1 else ""
            flag = "" if r["ok"] else " (failed)"
            lines.append(f"| reconstruct, {_label(label, args.scan)} | {name}{flag} | {r['wall']:.2f} | "
                         f"{', '.join(f'{w:.2f}' for w in r['walls'])} | {r['cpu']:.2f} | {same} |")
    stage_names = list(dict.fromkeys(n for r in results.values() for n in r.get("stages", {})))
    lines += ["", "Median seconds of each stage in `report.json` (wall time inside the process):", "",
              "| command | code | " + " | ".join(stage_names) + " | sum | rest of the process |",
              "|---|---|" + "---:|" * (len(stage_names) + 2)]
    for label, _ in modes:
        for name, _ in trees:
            r = results[(label, name)]
            st = r.get("stages", {})
            tot = sum(v for v in st.values() if np.isfinite(v))
            lines.append(f"| {_label(label, args.scan)} | {name} | " + " | ".join(f"{st[n]:.2f}" if n in st else "" for n in stage_names)
                         + f" | {tot:.2f} | {r['wall'] - tot:.2f} |")
    lines += ["", "Targets (issues 31 and 29): ≤ 2.0 s with `--no-pictures`, ≤ 2.5 s with the pictures, detection "
              "plus fit ≤ 3 s per scan.", "", header.line()]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
