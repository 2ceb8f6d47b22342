"""CPU seconds of one pose per preset and of a 30-frame sequence on the prototype (single-threaded BLAS).

On a shared machine wall times are upper bounds; CPU seconds are steadier. Run::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 ANATOFACE_DATA=../shared/data python benchmarks/bench_animation_cpu.py

(with ``PYTHONPATH`` pointing at another checkout's ``src`` to time other code the same way).
``--volume-stiffness 0,0.05`` times the solver without and with the soft-tissue volume layer
(``AnimParams.volume_stiffness``), each line with the CPU and wall seconds of every preset's pose
(best of 2) and of a 30-frame happiness sequence, and the layer's total volume change.
``--set cheek_raiser_bulge=0 --set muscle_bulge=0`` measures with one ``AnimParams`` field changed per line
(each ``--set`` a line of its own, after the defaults' line), e.g. to find which term moves the volume.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from anatoface.animate import PRESETS, Animator, AnimParams, preset, resolve_controls
from anatoface.prototype import load_prototype


def timed(fn) -> tuple[float, float, object]:
    """(CPU s, wall s, result) of ``fn()``."""
    c, w = time.process_time(), time.perf_counter()
    out = fn()
    return time.process_time() - c, time.perf_counter() - w, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--volume-stiffness", default=None,
                    help="comma-separated AnimParams.volume_stiffness values to time (mN/mm²; default: the default)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="an AnimParams field changed (a line of its own, after the defaults'); repeatable")
    args = ap.parse_args()
    values = ([float(v) for v in args.volume_stiffness.split(",")] if args.volume_stiffness
              else [AnimParams().volume_stiffness])
    runs = [(f"volume_stiffness {kv:g}", AnimParams(volume_stiffness=kv)) for kv in values]
    for item in args.set:
        key, _, val = item.partition("=")
        if key not in {f.name for f in dataclasses.fields(AnimParams)} or not val:
            ap.error(f"--set {item!r}: expected FIELD=VALUE with an AnimParams field")
        old = getattr(AnimParams(), key)
        new = (val.lower() in ("1", "true")) if isinstance(old, bool) else type(old)(float(val))
        runs.append((f"{key} {new}", dataclasses.replace(AnimParams(), **{key: new})))
    p = load_prototype()
    for label, prm in runs:
        a = Animator(p.skin.vertices, p.skin.faces, p.muscles, p.skull.vertices, p.skull.faces, params=prm)
        out, worst, dv = [], (0.0, 0.0), []
        for name in PRESETS[1:]:
            act = resolve_controls(preset(name), a.controls)
            best = (np.inf, np.inf)
            for _ in range(2):
                cpu, wall, r = timed(lambda a=a, act=act: a.solve(act))
                best = (min(best[0], cpu), min(best[1], wall))
            worst = (max(worst[0], best[0]), max(worst[1], best[1]))
            dv.append(100 * (a.layer_volumes(r.vertices, act).sum() / a._vol0.sum() - 1))
            out.append(f"{name} {best[0]:.2f}/{best[1]:.2f}")
        act = resolve_controls(preset("happiness"), a.controls)
        cpu, wall, _ = timed(lambda a=a, act=act: a.sequence(act, 30))
        print(f"{label}: CPU/wall s per pose (best of 2): {', '.join(out)} | slowest pose "
              f"{worst[0]:.2f}/{worst[1]:.2f} | 30-frame sequence {cpu:.2f}/{wall:.2f} | layer volume change "
              f"per preset {', '.join(f'{v:+.2f}' for v in dv)} %", flush=True)


if __name__ == "__main__":
    main()
