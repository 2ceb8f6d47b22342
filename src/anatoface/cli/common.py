"""Helpers the command modules share (kept apart so that no command module imports another)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError


def input_files(*paths: str | Path) -> list[Path]:
    """The files a command reads from its model arguments: a folder's files, or the file itself.

    Outputs may not be any of them (:func:`anatoface.fsutil.atomic_files`), so ``-o`` pointing
    into a model folder cannot overwrite its model.npz, skin.ply or pictures.
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += [q for q in p.iterdir() if q.is_file()]
        elif p.exists():
            out.append(p)
    return out


def check_range(value: float, option: str, lo: float, hi: float, *, unit: str = "") -> None:
    """Refuse a number outside ``[lo, hi]`` (or not finite) with a one-line :class:`InputError`."""
    if not (np.isfinite(value) and lo <= value <= hi):
        raise InputError(f"{option} should be from {lo:g} to {hi:g}{unit}, got {value:g}")
