"""Small helpers shared by the benchmark scripts: timing and writing the results."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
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


def emit_section(text: str, out: str | None, begin: str, end: str) -> None:
    """Put ``text`` (which starts with ``begin`` and ends with ``end``) into the file ``out`` in place of its
    section between those markers, or append it there; print it when ``out`` is None."""
    if not out:
        print(text)
        return
    path = Path(out)
    old = path.read_text() if path.is_file() else ""
    if begin in old and end in old:
        new = old[:old.index(begin)] + text + old[old.index(end) + len(end) + 1:]
    else:
        new = old.rstrip("\n") + "\n\n" + text if old else text
    path.write_text(new)


def load_average() -> float:
    """The 1-min load average (NaN where the platform has none)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _commit() -> str:
    """Short hash of the checkout's HEAD, with ``+`` when its code differs from it (src/, benchmarks/ but for
    the results files, which earlier benchmarks of the same session write)."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "src", "benchmarks",
                                ":(exclude)benchmarks/results_*.md", ":(exclude)benchmarks/README.md"],
                               cwd=root).returncode
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+" if dirty else "")


class Header:
    """The machine line of a results file: started when the benchmark starts, closed at its end.

    It names the machine, the date, the commit measured and the 1-min load average at the
    start and the end (a load near or above the core count means the timings are upper bounds).
    """

    def __init__(self) -> None:
        import numpy

        self.start_load = load_average()
        self.date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        self.commit = _commit()
        self.machine = (f"{os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
                        f"numpy {numpy.__version__}")

    def line(self) -> str:
        """``Machine: ...`` line for the results file (call at the end of the run)."""
        end = load_average()
        cores = os.cpu_count() or 1
        shared = (" The machine was shared: timings are upper bounds."
                  if max(self.start_load, end) >= 0.9 * cores else "")
        return (f"Machine: {self.machine}; {self.date}; commit {self.commit}; 1-min load average "
                f"{self.start_load:.1f} at the start and {end:.1f} at the end, on {cores} cores, the "
                f"benchmark itself included.{shared}")
