"""Process helpers for the fault tests: descendants by /proc, waiting for them to end (Linux)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path


def _ppids() -> dict[int, int]:
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()
        if fields[0] != "Z":  # a zombie has ended
            out[int(d.name)] = int(fields[1])
    return out


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (children, their children, ...)."""
    pp = _ppids()
    found, frontier = set(), {pid}
    while frontier:
        kids = {p for p, parent in pp.items() if parent in frontier} - found
        found |= kids
        frontier = kids
    return found


def children(pid: int) -> set[int]:
    """The live direct children of ``pid``."""
    return {p for p, parent in _ppids().items() if parent == pid}


def alive(pids: set[int]) -> set[int]:
    """Those of ``pids`` still running (not ended, not zombies)."""
    live = _ppids()
    return {p for p in pids if p in live}


def wait_gone(pids: set[int], timeout_s: float) -> set[int]:
    """Wait until none of ``pids`` runs; return those still alive at the timeout."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not alive(pids):
            return set()
        time.sleep(0.1)
    return alive(pids)


def wait_journal(path: Path, *, ok_at_least: int, timeout_s: float, proc=None) -> dict:
    """Wait until the batch journal at ``path`` records ``ok_at_least`` finished scans."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the batch ended early (exit {proc.returncode})")
        try:
            doc = json.loads(path.read_text())
            if sum(r["ok"] and not r.get("skipped") for r in doc["results"]) >= ok_at_least:
                return doc
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.2)
    raise AssertionError(f"{path}: fewer than {ok_at_least} scans done after {timeout_s} s")


def kill_tree(pid: int) -> None:
    """SIGKILL ``pid`` and everything below it (test clean-up; by pid only)."""
    for p in descendants(pid) | {pid}:
        try:
            os.kill(p, 9)
        except OSError:
            pass
