"""Helpers that the scan readers share: file names of scan formats, coordinate and header checks.

Their own module so that every reader can use them without importing :mod:`anatoface.io.scans`,
which dispatches to the readers (no import cycle inside ``io``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputError

#: largest coordinate magnitude accepted in a file (1e12: a million km in mm), beyond which distances overflow
MAX_COORDINATE = 1e12

#: gzip-compressed forms, read as the format they hold (FRGC distributes ``.abs.gz``)
_GZ_FORMATS = {".abs.gz": ".abs", ".wrl.gz": ".wrl"}


def scan_suffix(path: str | Path) -> str:
    """The scan format of a file name: its lower-case extension (``.abs`` for ``.abs.gz``, ``.wrl`` for ``.wrl.gz``).

    Examples
    --------
    >>> scan_suffix("02463d452.abs.gz"), scan_suffix("F0001_NE00WH_F3D.wrl.gz"), scan_suffix("Face.OBJ")
    ('.abs', '.wrl', '.obj')
    """
    name = Path(path).name.lower()
    for gz, fmt in _GZ_FORMATS.items():
        if name.endswith(gz):
            return fmt
    return Path(name).suffix


def scan_stem(path: str | Path) -> str:
    """A scan file's name without its format extension (``02463d452`` for ``02463d452.abs.gz``).

    Examples
    --------
    >>> scan_stem("/data/02463d452.abs.gz"), scan_stem("face.ply")
    ('02463d452', 'face')
    """
    p = Path(path)
    for gz in _GZ_FORMATS:
        if p.name.lower().endswith(gz):
            return p.name[: -len(gz)]
    return p.stem


def check_coordinates(v: np.ndarray, what: str) -> None:
    """InputError when a finite coordinate of ``v`` exceeds :data:`MAX_COORDINATE` in magnitude."""
    big = float(np.abs(v).max(initial=0.0, where=np.isfinite(v)))
    if big > MAX_COORDINATE:
        raise InputError(f"{what}: a coordinate of {big:.3g}, which no face scan in mm, cm or m has "
                         "(a damaged file, or a no-data value the format does not declare)")


#: 3D Slicer's coordinate-system tag in mesh file headers ("3D Slicer output. SPACE=LPS")
_SPACE_TAG = re.compile(rb"\bSPACE=(RAS|LPS)\b")
#: anatoface's length-unit tag in mesh file headers (PLY ``comment UNITS=m``, OBJ ``# UNITS=m``, VTK title)
_UNITS_TAG = re.compile(rb"\bUNITS=(mm|cm|m)\b")
