"""A disk cache for arrays derived from the prototype alone (computed once per install, not per run).

Each entry is one ``.npz`` file in the user cache (``pooch.os_cache("anatoface")/prototype``, from
:func:`anatoface.assets.cache_dir`, beside the coarse level's and the skull's caches), named by a
hash of everything it was computed from: the bytes of the code that computes it, the input arrays
and the pinned checksums of the assets. Any change computes it again under a new name; the files may be
deleted at any time. A cache that cannot be read or written is skipped with a log line:
the arrays are then computed as without it.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Iterable
from importlib import resources
from pathlib import Path

import numpy as np

from .. import assets
from ..errors import InputError
from ..fsutil import atomic_path

log = logging.getLogger(__name__)

#: bump to invalidate every entry of this cache (a change of the file format)
_FORMAT = b"prototype-cache-1"


def code_bytes(package: str, *names: str) -> bytes:
    """The source bytes of modules (or data files) ``names`` of ``package``, for a cache key."""
    here = resources.files(package)
    return b"".join(here.joinpath(n).read_bytes() for n in names)


def array_bytes(*arrays: np.ndarray) -> bytes:
    """The dtype, shape and contents of arrays, for a cache key."""
    out = []
    for a in arrays:
        a = np.ascontiguousarray(a)
        out += [str(a.dtype).encode(), str(a.shape).encode(), a.tobytes()]
    return b"".join(out)


def cache_dir() -> Path:
    """The folder of the prototype caches (:func:`anatoface.assets.cache_dir` ``/prototype``)."""
    return assets.cache_dir() / "prototype"


def cached_arrays(name: str, key: Iterable[bytes], build: Callable[[], dict[str, np.ndarray]]
                  ) -> dict[str, np.ndarray]:
    """The arrays ``build()`` returns, read from the disk cache when an entry of that key exists.

    Parameters
    ----------
    name : str
        Prefix of the cache file (``<name>-<hash>.npz``).
    key : iterable of bytes
        Everything the arrays depend on (see :func:`code_bytes`, :func:`array_bytes`).
    build : callable
        Computes the arrays (a dict of name to array; no object arrays).

    Returns
    -------
    dict of str to ndarray
    """
    h = hashlib.sha256(_FORMAT)
    for part in key:
        h.update(hashlib.sha256(part).digest())
    path = cache_dir() / f"{name}-{h.hexdigest()[:24]}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, KeyError, ValueError) as exc:  # a broken entry: compute it again
            log.warning("ignoring unreadable prototype cache %s: %s", path, exc)
    arrays = build()
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    except (OSError, InputError) as exc:  # a read-only or blocked cache folder
        log.warning("could not write the prototype cache %s: %s", path, exc)
    return arrays


__all__ = ["array_bytes", "cache_dir", "cached_arrays", "code_bytes"]
