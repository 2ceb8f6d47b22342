"""Small helpers shared by the benchmark scripts: timing and writing the results."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path


def best(fn: Callable[[], object], repeat: int = 3) -> float:
    """Best wall time (s) of ``repeat`` calls of ``fn``."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def emit(lines: Sequence[str], out: str | None) -> None:
    """Write the markdown ``lines`` to the file ``out``, or print them when ``out`` is None."""
    text = "\n".join(lines) + "\n"
    if out:
        Path(out).write_text(text)
    else:
        print(text)
