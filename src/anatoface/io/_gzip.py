"""Files that may come gzip-compressed (FRGC ``.abs.gz``, VRML ``.wrl.gz``/``.wrz``)."""

from __future__ import annotations

import gzip
import zlib
from pathlib import Path

from ..errors import InputError


def read_maybe_gzipped(path: Path) -> bytes:
    """The bytes of ``path``, decompressed when they start with the gzip magic number."""
    raw = path.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error):
            raise InputError(f"{path}: not a readable gzip file") from None
    return raw
