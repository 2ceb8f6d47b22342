"""Limits of the readers, so that a small hostile file cannot exhaust the machine.

Every reader refuses, with :class:`~anatoface.errors.InputTooLargeError` (code
``INPUT_TOO_LARGE``) and one line, a file that would expand past one of these limits, before
the memory is spent. The defaults are far above any face scan (a 3dMD head is about 10⁵
vertices and 20 MB of text; the largest scans seen are 5·10⁶ points); each can be raised for
a real giant scan by its environment variable:

========================  ==============================  =========  ==========================================
limit                     environment variable            default    what it bounds
========================  ==============================  =========  ==========================================
``max_input_mib``         ``ANATOFACE_MAX_INPUT_MB``      2048       bytes of one input file, after decompression
``max_gzip_ratio``        ``ANATOFACE_MAX_GZIP_RATIO``    200        expanded/compressed ratio past 64 MiB expanded
``max_vertices``          ``ANATOFACE_MAX_VERTICES``      50000000   vertices of a scene, instances expanded
``max_faces``             ``ANATOFACE_MAX_FACES``         100000000  polygon corners of a scene, instances expanded
``max_instances``         ``ANATOFACE_MAX_INSTANCES``     100000     shapes of a scene, ``DEF``/``USE`` expanded
``max_depth``             ``ANATOFACE_MAX_DEPTH``         200        nesting of nodes, XML elements, JSON/TOML
========================  ==============================  =========  ==========================================

The gzip ratio check is what keeps a decompression bomb cheap to refuse: real scans compress
4–10× (text) and at most ~30× (flat range images), a bomb 1000×; past 64 MiB of output a
stream still expanding faster than the ratio allows is refused, so refusing a 16 GiB bomb
costs about 64 MiB and a fraction of a second. See ``docs/decisions`` (the limits ADR).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields

from ..errors import InputError, InputTooLargeError

_ENV = {"max_input_mib": "ANATOFACE_MAX_INPUT_MB", "max_gzip_ratio": "ANATOFACE_MAX_GZIP_RATIO",
        "max_vertices": "ANATOFACE_MAX_VERTICES", "max_faces": "ANATOFACE_MAX_FACES",
        "max_instances": "ANATOFACE_MAX_INSTANCES", "max_depth": "ANATOFACE_MAX_DEPTH"}

#: expanded bytes a gzip stream may reach before its ratio is checked
GZIP_RATIO_FLOOR = 64 * 2**20


@dataclass(frozen=True)
class Limits:
    """The readers' limits (see the module's table).

    Parameters
    ----------
    max_input_mib : float
        MiB of one input file after decompression.
    max_gzip_ratio : float
        Expanded-to-compressed ratio a gzip stream may keep once past 64 MiB of output.
    max_vertices, max_faces, max_instances : int
        Vertices, polygon corners and shapes of a scene with every ``DEF``/``USE`` expanded.
    max_depth : int
        Nesting depth of scene nodes, XML elements and JSON/TOML values.
    """

    max_input_mib: float = 2048.0
    max_gzip_ratio: float = 200.0
    max_vertices: int = 50_000_000
    max_faces: int = 100_000_000
    max_instances: int = 100_000
    max_depth: int = 200

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise InputError(f"limit {f.name} ({_ENV[f.name]}) should be a positive number, got {v!r}")

    @property
    def max_input_bytes(self) -> int:
        """``max_input_mib`` in bytes."""
        return int(self.max_input_mib * 2**20)

    def too_large(self, what: str, name: str) -> InputTooLargeError:
        """The one-line error for ``what`` past the limit ``name``, saying how to raise it."""
        v = getattr(self, name)
        return InputTooLargeError(f"{what} (INPUT_TOO_LARGE: the limit is {_ENV[name]}={v:g}; raise it if the "
                                  "file is genuine)")


def current_limits() -> Limits:
    """The limits in force: the defaults, or the environment variables that override them.

    Raises
    ------
    InputError
        An environment variable that is not a positive number.

    Examples
    --------
    >>> current_limits().max_depth >= 1
    True
    """
    kw: dict[str, float | int] = {}
    for f in fields(Limits):
        raw = os.environ.get(_ENV[f.name], "").strip()
        if not raw:
            continue
        try:
            kw[f.name] = int(raw) if f.type in ("int", int) else float(raw)
        except ValueError:
            raise InputError(f"{_ENV[f.name]}={raw!r} should be a positive number") from None
    return Limits(**kw)


__all__ = ["GZIP_RATIO_FLOOR", "Limits", "current_limits"]
