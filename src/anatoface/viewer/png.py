"""PNG files of the static pictures: unfiltered rows, fast deflate (zlib level 3).

Pillow chooses a filter for every row of a PNG by trying all five (libpng's heuristic), and
that search costs about two thirds of its encoding time; it has no option to skip it.
The pictures are flat-shaded meshes on a plain background, whose repeated pixels deflate
well unfiltered, so :func:`encode_png` writes every row with filter 0 (None) and
compresses with :mod:`zlib` at level 3, in a third of Pillow's time for files of about
the same size (``benchmarks/results_pictures.md``). :mod:`zlib` also releases the GIL
while it compresses, so a picture encoded in one thread leaves the other thread running.
The pixels are the same as Pillow's; only the bytes of the file differ.

Examples
--------
>>> data = encode_png(np.zeros((2, 3, 3), dtype=np.uint8))
>>> data[:8] == PNG_SIGNATURE, len(data) < 100
(True, True)
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_path

#: the eight bytes every PNG file starts with
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: zlib level of the pictures: levels 1-3 use deflate's fast matcher (3 is its best), 4 and up the slower
#: lazy one (smaller files for about twice the time: benchmarks/results_pictures.md)
LEVEL = 3


def _chunk(kind: bytes, data: bytes) -> bytes:
    """One PNG chunk: length, type, data and the CRC-32 of type and data."""
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))


def encode_png(rgb: np.ndarray, *, level: int = LEVEL) -> bytes:
    """An 8-bit RGB image as the bytes of a PNG file (no filter, no interlace, no metadata).

    Parameters
    ----------
    rgb : (H, W, 3) uint8
        Rows from the top.
    level : int
        zlib compression level, 0 (stored) to 9.

    Returns
    -------
    bytes

    Raises
    ------
    InputError
        Not an (H, W, 3) uint8 array of at least one pixel, or a level outside 0-9.
    """
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or a.shape[0] < 1 or a.shape[1] < 1:
        raise InputError(f"`rgb` should be an (H, W, 3) uint8 image, got {a.dtype} of shape {a.shape}")
    if not 0 <= int(level) <= 9:
        raise InputError(f"`level` should be a zlib level in 0-9, got {level}")
    h, w = a.shape[:2]
    rows = np.empty((h, 1 + 3 * w), dtype=np.uint8)
    rows[:, 0] = 0  # filter type None on every row
    rows[:, 1:] = a.reshape(h, 3 * w)
    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)  # 8 bits, truecolour, deflate, adaptive filtering, no interlace
    return (PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(rows.data, int(level)))
            + _chunk(b"IEND", b""))


def write_png(path: str | Path, rgb: np.ndarray, *, level: int = LEVEL) -> Path:
    """Write :func:`encode_png` of ``rgb`` to ``path`` atomically; returns ``path``."""
    path = Path(path)
    data = encode_png(rgb, level=level)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return path
