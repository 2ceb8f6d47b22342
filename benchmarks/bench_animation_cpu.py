"""CPU seconds of one pose per preset and of a 30-frame sequence on the prototype (single-threaded BLAS).

On a shared machine wall times are upper bounds; CPU seconds are steadier. Run::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 ANATOFACE_DATA=../shared/data python benchmarks/bench_animation_cpu.py

(with ``PYTHONPATH`` pointing at another checkout's ``src`` to time other code the same way).
"""

from __future__ import annotations

import time

import numpy as np

from anatoface.animate import PRESETS, Animator, preset, resolve_controls
from anatoface.prototype import load_prototype


def main() -> None:
    p = load_prototype()
    a = Animator(p.skin.vertices, p.skin.faces, p.muscles, p.skull.vertices, p.skull.faces)
    out = []
    for name in PRESETS[1:]:
        act = resolve_controls(preset(name), a.controls)
        best = np.inf
        for _ in range(2):
            t = time.process_time()
            a.solve(act)
            best = min(best, time.process_time() - t)
        out.append(f"{name} {best:.2f}")
    act = resolve_controls(preset("happiness"), a.controls)
    t = time.process_time()
    a.sequence(act, 30)
    print("CPU s per pose (best of 2):", ", ".join(out), f"| 30-frame sequence {time.process_time() - t:.2f}")


if __name__ == "__main__":
    main()
