"""Warnings of the I/O layer: logged and raised as :mod:`warnings` pointing at the caller."""

from __future__ import annotations

import logging
import sys
import warnings
from pathlib import Path

log = logging.getLogger("anatoface.io")


class UnitsWarning(UserWarning):
    """The size of a scan or landmark set suggests units other than those assumed."""


class ScanWarning(UserWarning):
    """A file was read, but something in it was dropped or ignored."""


def _stacklevel() -> int:
    """Stack level of the first frame outside ``anatoface.io`` (so warnings point at the caller)."""
    here = str(Path(__file__).parent)
    level, frame = 1, sys._getframe(1)
    while frame is not None and frame.f_code.co_filename.startswith(here):
        level += 1
        frame = frame.f_back
    return level


def warn(msg: str, category: type[Warning] = ScanWarning) -> None:
    """Log ``msg`` at WARNING level and emit it as a ``category`` warning."""
    log.warning(msg)
    warnings.warn(msg, category, stacklevel=_stacklevel())
