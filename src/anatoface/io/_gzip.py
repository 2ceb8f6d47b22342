"""Files that may come gzip-compressed (FRGC ``.abs.gz``, VRML ``.wrl.gz``/``.wrz``, ``.x3dz``).

Decompression streams in chunks under :mod:`.limits`: a file that would expand past
``max_input_mib``, or keeps expanding faster than ``max_gzip_ratio`` once past 64 MiB, is
refused before the memory is spent.
"""

from __future__ import annotations

import zlib
from pathlib import Path

from ..errors import InputError
from .limits import GZIP_RATIO_FLOOR, Limits, current_limits

_CHUNK_IN = 1 << 16
_CHUNK_OUT = 1 << 22


def read_bounded(path: Path, limits: Limits | None = None) -> bytes:
    """The bytes of ``path``, refused when the file is larger than ``max_input_mib``.

    Raises
    ------
    InputTooLargeError
        The file is past the limit.
    """
    limits = limits or current_limits()
    size = path.stat().st_size
    if size > limits.max_input_bytes:
        raise limits.too_large(f"{path}: a file of {size / 2**20:.0f} MiB", "max_input_mib")
    return path.read_bytes()


def read_maybe_gzipped(path: Path, limits: Limits | None = None) -> bytes:
    """The bytes of ``path``, decompressed when they start with the gzip magic number.

    Parameters
    ----------
    path : Path
    limits : Limits, optional
        Default :func:`~anatoface.io.limits.current_limits`.

    Raises
    ------
    InputError
        Not a readable gzip stream.
    InputTooLargeError
        The file, or its decompressed data, past ``max_input_mib``, or a decompression bomb
        (past 64 MiB at more than ``max_gzip_ratio`` times the compressed bytes read).

    Examples
    --------
    >>> import gzip, tempfile, os
    >>> p = Path(tempfile.mkdtemp()) / "a.gz"
    >>> _ = p.write_bytes(gzip.compress(b"hello " * 3))
    >>> read_maybe_gzipped(p)
    b'hello hello hello '
    """
    limits = limits or current_limits()
    with open(path, "rb") as fh:
        if fh.read(2) != b"\x1f\x8b":
            return read_bounded(path, limits)
        fh.seek(0)
        return _gunzip(fh, path, limits)


def _gunzip(fh, path: Path, limits: Limits) -> bytes:
    """Every gzip member of ``fh``, decompressed in bounded chunks (zero padding after the last allowed)."""
    cap = limits.max_input_bytes
    out: list[bytes] = []
    total = consumed = 0
    d: zlib._Decompress | None = None
    pending = b""
    try:
        while True:
            if not pending:
                pending = fh.read(_CHUNK_IN)
                consumed += len(pending)
            if d is None:  # between members
                if not pending:
                    break
                if not pending.strip(b"\x00"):
                    pending = b""
                    continue
                d = zlib.decompressobj(wbits=31)
            exhausted = not pending  # the file has ended: only zlib's buffered output is left
            chunk = d.decompress(pending, _CHUNK_OUT)
            pending = d.unconsumed_tail
            if exhausted and not chunk and not d.eof:
                raise InputError(f"{path}: not a readable gzip file (it ends early)")
            total += len(chunk)
            out.append(chunk)
            if total > cap:
                raise limits.too_large(f"{path}: decompresses to more than {cap / 2**20:g} MiB", "max_input_mib")
            if total > GZIP_RATIO_FLOOR and total > limits.max_gzip_ratio * max(consumed, 1):
                raise limits.too_large(f"{path}: a gzip stream expanding more than {limits.max_gzip_ratio:g} times "
                                       "(a decompression bomb?)", "max_gzip_ratio")
            if d.eof:
                pending = d.unused_data  # (unconsumed_tail repeats it)
                d = None
    except zlib.error:
        raise InputError(f"{path}: not a readable gzip file") from None
    return b"".join(out)
