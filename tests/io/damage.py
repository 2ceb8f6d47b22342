"""Damaged copies of valid files for the readers' hypothesis tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.io import read_scan


def damage(data: st.DataObject, raw: bytes, alphabet: bytes | None = None) -> bytes:
    """``raw`` cut at a drawn length (or not), with up to four bytes overwritten (from ``alphabet``, or any)."""
    out = bytearray(raw)
    if data.draw(st.booleans()):
        out = out[:data.draw(st.integers(0, len(out)))]
    for _ in range(data.draw(st.integers(0, 4))):
        if out:
            byte = data.draw(st.sampled_from(alphabet) if alphabet else st.integers(0, 255))
            out[data.draw(st.integers(0, len(out) - 1))] = byte
    return bytes(out)


def read_or_refuse(path) -> None:
    """``read_scan`` of a damaged file gives an InputError or a valid scan, never another exception."""
    try:
        s = read_scan(path, units="mm")
    except InputError:
        return
    assert np.isfinite(s.vertices).all() and len(s.vertices) >= 3
