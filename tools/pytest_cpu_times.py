"""pytest plugin: CPU seconds of every test phase, for finding where the suite's time goes on a shared machine.

Wall times (``--durations``) scale with the machine's load; CPU seconds (user + system, this process and its
reaped children, :func:`os.times`) do not. Each phase of each test is appended as one line,
``cpu_s<TAB>wall_s<TAB>phase<TAB>nodeid``, to ``$CPUTIME_OUT.<worker>.tsv`` (worker: the pytest-xdist
worker's name, or ``main``), with a last ``total`` line: the process's whole CPU time (imports and collection
included). A session-scoped fixture's cost lands in the set-up of the first test that uses it. Processes a
test starts count once they are reaped (a child killed by its own parent's death does not).

Usage::

    PYTHONPATH=tools CPUTIME_OUT=/tmp/suite python -m pytest -q -p pytest_cpu_times
    python tools/pytest_cpu_times.py /tmp/suite.*.tsv        # CPU s per test file, then the 25 costliest tests
"""

from __future__ import annotations

import collections
import os
import sys
import time
from pathlib import Path

import pytest

_out = None


def _file():
    global _out
    if _out is None:
        base = os.environ.get("CPUTIME_OUT", "pytest-cpu-times")
        _out = open(f"{base}.{os.environ.get('PYTEST_XDIST_WORKER', 'main')}.tsv", "a", buffering=1)
    return _out


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _timed(phase: str, nodeid: str):
    c0, w0 = _cpu(), time.perf_counter()
    yield
    _file().write(f"{_cpu() - c0:.3f}\t{time.perf_counter() - w0:.3f}\t{phase}\t{nodeid}\n")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    yield from _timed("setup", item.nodeid)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    yield from _timed("call", item.nodeid)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item, nextitem):
    yield from _timed("teardown", item.nodeid)


def pytest_sessionfinish(session):
    _file().write(f"{_cpu():.3f}\t0\ttotal\t-\n")


def main(paths: list[str]) -> None:
    """Print CPU s per test file (most first), the processes' totals, and the 25 costliest test phases."""
    per_file: dict[str, float] = collections.Counter()
    tests: dict[str, float] = collections.Counter()
    totals = {}
    for p in paths:
        for line in Path(p).read_text().splitlines():
            cpu, _, phase, nodeid = line.split("\t")
            if phase == "total":
                totals[Path(p).name] = float(cpu)
                continue
            per_file[nodeid.split("::")[0]] += float(cpu)
            tests[nodeid] += float(cpu)
    # under pytest-xdist the controller's ("main") total holds its reaped workers' too
    print(f"tests {sum(per_file.values()):.0f} CPU s; each process in all: "
          + ", ".join(f"{k} {v:.0f}" for k, v in totals.items()))
    for f, s in sorted(per_file.items(), key=lambda kv: -kv[1]):
        print(f"{s:8.1f}  {f}")
    print()
    for t, s in sorted(tests.items(), key=lambda kv: -kv[1])[:25]:
        print(f"{s:8.1f}  {t}")


if __name__ == "__main__":
    main(sys.argv[1:])
