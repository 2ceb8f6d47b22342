"""The pictures of a model folder: ``preview.png``, ``anatomy.png`` and ``view.html``, timed in-process.

Two tables. **Steps**: each picture's function is the median over ``--repeat`` fresh processes
of one call, as ``anatoface reconstruct`` makes it: the first call in a process, so the imports
it needs (PIL, fonts) are counted, then a second, warm call in the same process. **Whole**:
``outputs.write_model_dir`` itself, the folder with and without the pictures, on the
reconstruction the process has just made (``outputs.reconstruct_file``, as the command line
calls it, with ``detect='auto'``): its pictures' cost is the difference, with the second
thread it runs the skin→scan distance and the page in. CPU seconds (``time.process_time``,
every thread of the process) are given beside the wall time: on a shared machine the wall
times are upper bounds.

The scan is james (``scans/james/james.obj`` with its ``james.ljson``) or, with ``--scan v00``,
bench_e2e's 1-view virtual scan v00. The processes write their bytecode in a warm-up run
(``PYTHONPYCACHEPREFIX`` of their own), as an installed package has it.

Run::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_pictures.py --repeat 5 --scan james
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _timing import Header, emit  # noqa: E402

JAMES = ("scans/james/james.obj", "scans/james/james.ljson")

#: the child: read the model and the scan, then time each picture twice (cold, warm)
CHILD = r"""
import json, sys, time
from pathlib import Path
import numpy as np
from anatoface.model import ModelBundle
from anatoface.io import read_scan
from anatoface.viewer.scene import as_scan_mesh
model, scan_path, out = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
bundle = ModelBundle.load(model)
shown = as_scan_mesh(read_scan(scan_path))
res = {}
def clock(name, fn):
    c, w = time.process_time(), time.perf_counter()
    r = fn()
    res.setdefault(name, []).append((time.process_time() - c, time.perf_counter() - w))
    return r
for rnd in range(2):
    # as write_model_dir: measured once, kept in model.npz for the page
    from anatoface.viewer.scene import skin_distance
    dist = clock("skin_distance", lambda: skin_distance(bundle.replace(extra={}), shown))
    bundle = bundle.replace(extra={**bundle.extra, "skin_distance": dist})
    bundle.save(out / "model.npz")
    from anatoface.viewer import render_preview, write_page
    clock("render_preview", lambda: render_preview(bundle, out / "preview.png", scan=shown))
    from anatoface.viewer.anatomy_figure import render_anatomy
    lms = dict(zip(bundle.landmark_names, np.asarray(bundle.landmarks_model), strict=False))
    clock("render_anatomy", lambda: render_anatomy(out / "anatomy.png", bundle.skin_vertices, bundle.skin_faces,
          skull_vertices=bundle.skull_vertices, skull_faces=bundle.skull_faces, muscles=bundle.muscles,
          landmarks=lms, title="reconstruction: skin, adapted skull and muscles"))
    clock("write_page", lambda: write_page(out, out / "view.html", scan=shown))
res["modules"] = [[float(sum(1 for m in sys.modules if m.split('.')[0] == 'matplotlib')), 0.0]]
print(json.dumps(res))
"""


#: the whole call: reconstruct the scan (not timed), then write_model_dir without and with the pictures, twice
CHILD_WHOLE = r"""
import json, sys, time
from pathlib import Path
import anatoface.outputs as O
scan, lm, out = sys.argv[1], sys.argv[2], Path(sys.argv[3])
real, res = O.write_model_dir, {}
def timed(rec, output, **kw):
    for k, (name, pic) in enumerate((("none", False), ("pictures", True)) * 2):
        c, w = time.process_time(), time.perf_counter()
        real(rec, out / f"m{k}", **{**kw, "pictures": pic, "inputs": []})
        res.setdefault(name, []).append((time.process_time() - c, time.perf_counter() - w))
    return Path(output)
O.write_model_dir = timed
O.reconstruct_file(scan, lm, out / "unused", detect="auto")
print(json.dumps(res))
"""


def _medians(runs: list[dict], name: str) -> list[float]:
    """Cold CPU, cold wall, warm CPU, warm wall of ``name``: medians over the runs of the first and second call."""
    return [statistics.median(r[name][k][j] for r in runs) for k in (0, 1) for j in (0, 1)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="fresh processes (median)")
    ap.add_argument("--scan", choices=("james", "v00"), default="james",
                    help="james, or bench_e2e's 1-view virtual scan v00 (seed 0)")
    ap.add_argument("--model", type=Path, default=None,
                    help="the scan's --no-pictures model folder (default: reconstruct it)")
    ap.add_argument("--no-whole", dest="whole", action="store_false",
                    help="skip the write_model_dir table (each of its processes reconstructs the scan)")
    ap.add_argument("--out", default=None, help="markdown results file (default: print)")
    args = ap.parse_args()
    header = Header()
    data = Path(os.environ.get("ANATOFACE_DATA", HERE.parents[1] / "shared" / "data"))
    tmp = Path(tempfile.mkdtemp())
    if args.scan == "james":
        scan, lm = (str(data / p) for p in JAMES)
    else:
        from bench_e2e import write_virtual_scans

        scan, lm = (str(p) for p in write_virtual_scans(tmp, [0], 0)[0])
    env = dict(os.environ)  # bytecode written in the warm-up run, as an installed package has it
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(tmp / "pycache")
    model = args.model
    if model is None:
        model = tmp / "model"
        subprocess.run([sys.executable, "-m", "anatoface", "reconstruct", scan, "-l", lm, "-o", str(model),
                        "--no-pictures", "-q"], check=True, env=env)
    warm = tmp / "warm"  # the pictures' modules' bytecode
    subprocess.run([sys.executable, "-m", "anatoface", "reconstruct", scan, "-l", lm, "-o", str(warm), "-q"],
                   check=True, env=env)
    runs, whole = [], []
    for _ in range(args.repeat):
        out = Path(tempfile.mkdtemp(dir=tmp))
        for f in model.iterdir():  # write_page reads the model folder it writes into
            if f.is_file() and f.suffix in (".npz", ".json", ".ply"):
                shutil.copy(f, out / f.name)
        r = subprocess.run([sys.executable, "-c", CHILD, str(model), scan, str(out)], capture_output=True, text=True,
                           check=True, env=env)
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
        if args.whole:
            wout = Path(tempfile.mkdtemp(dir=tmp))
            r = subprocess.run([sys.executable, "-c", CHILD_WHOLE, scan, lm, str(wout)], capture_output=True,
                               text=True, check=True, env=env)
            whole.append(json.loads(r.stdout.strip().splitlines()[-1]))
    sizes = {n: (out / n).stat().st_size for n in ("preview.png", "anatomy.png", "view.html")}
    names = ["skin_distance", "render_preview", "render_anatomy", "write_page"]
    label = "james" if args.scan == "james" else "the 1-view virtual scan v00"
    lines = ["# The pictures of a model folder, in-process", "",
             f"Command: `ANATOFACE_DATA=... python benchmarks/bench_pictures.py --repeat {args.repeat} "
             f"--scan {args.scan}`", "",
             "Steps: median over fresh processes of the first call (imports included: cold) and of a second call in "
             f"the same process (warm), on {label}'s reconstruction, as `write_model_dir` makes them: the skin→scan "
             "distance measured once, then the three files (one after the other here).", "",
             "| step | cold CPU s | cold wall s | warm CPU s | warm wall s | file |", "|---|---|---|---|---|---|"]
    tot = [0.0] * 4
    for n in names:
        vals = _medians(runs, n)
        tot = [a + b for a, b in zip(tot, vals, strict=True)]
        f = {"skin_distance": "", "render_preview": "preview.png", "render_anatomy": "anatomy.png", "write_page": "view.html"}[n]
        lines.append(f"| {n} | " + " | ".join(f"{x:.2f}" for x in vals) + (f" | {f} {sizes[f] / 1e3:.0f} kB |" if f else " | (in model.npz) |"))
    lines.append("| **all** | " + " | ".join(f"**{x:.2f}**" for x in tot) + " | |")
    if whole:
        lines += ["", "Whole: `write_model_dir` of the reconstruction just made, without the pictures then with them, "
                  "twice in the process (first: cold, second: warm); median over the processes.", "",
                  "| write_model_dir | cold CPU s | cold wall s | warm CPU s | warm wall s |", "|---|---|---|---|---|"]
        none, pics = _medians(whole, "none"), _medians(whole, "pictures")
        cost = [statistics.median(r["pictures"][k][j] - r["none"][k][j] for r in whole) for k in (0, 1) for j in (0, 1)]
        for name, vals in (("pictures=False", none), ("pictures=True", pics), ("**the pictures' cost**", cost)):
            lines.append(f"| {name} | " + " | ".join(f"{x:.2f}" for x in vals) + " |")
    lines += ["", f"matplotlib modules loaded: {int(runs[0]['modules'][0][0])}", "", header.line()]
    emit(lines, args.out)

if __name__ == "__main__":
    main()
