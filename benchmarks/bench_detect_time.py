"""CPU seconds of one landmark detection (``detect_scan``) on james (texture), james with its texture withheld
(shading) and DemoFace (shading): the median of ``--repeat`` detections after a warm-up one, in this process.

Run it under each checkout to compare (interleaved, so that both see the same load)::

    git archive 4c8f6db src | tar -x -C /tmp/base
    for r in 1 2; do for s in /tmp/base/src src; do
        ANATOFACE_DATA=../shared/data PYTHONPATH=$s python benchmarks/bench_detect_time.py; done; done
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_detect import load_demoface, load_james  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="detections timed per scan (median)")
    ap.add_argument("--fit", action="store_true",
                    help="time detection plus fit instead: the whole reconstruct(scan, None, detect='auto', "
                         "adapt_layers=False) call (issue 29's 'detection plus fit <= 3 s per scan'), CPU and wall "
                         "seconds, median of --repeat after a warm-up call")
    args = ap.parse_args(argv)
    if args.fit:
        return _detect_and_fit(args.repeat)
    import anatoface
    from anatoface.detect import detect_scan

    james, _ = load_james()
    demo, _ = load_demoface()
    grey = replace(james, texture=None, corner_uv=None, uv=None)
    out = {}
    for name, scan in (("james", james), ("james shaded", grey), ("DemoFace", demo)):
        detect_scan(scan)
        ts = []
        for _ in range(args.repeat):
            c = time.process_time()
            detect_scan(scan)
            ts.append(time.process_time() - c)
        out[name] = round(float(np.median(ts)), 3)
    print(Path(anatoface.__file__).parents[1], out, flush=True)


def _detect_and_fit(repeat: int) -> None:
    """Median CPU and wall seconds of detection plus fit (no muscle and skull layers) per scan, in this process."""
    import anatoface
    from anatoface.reconstruct import reconstruct

    james, _ = load_james()
    demo, _ = load_demoface()
    out = {}
    for name, scan in (("james", james), ("DemoFace", demo)):
        reconstruct(scan, None, detect="auto", adapt_layers=False)  # warm-up: imports, the prototype's caches
        cpu, wall = [], []
        for _ in range(repeat):
            c, w = time.process_time(), time.perf_counter()
            reconstruct(scan, None, detect="auto", adapt_layers=False)
            cpu.append(time.process_time() - c)
            wall.append(time.perf_counter() - w)
        out[name] = {"cpu_s": round(float(np.median(cpu)), 2), "wall_s": round(float(np.median(wall)), 2)}
    print(Path(anatoface.__file__).parents[1], out, flush=True)


if __name__ == "__main__":
    main()
