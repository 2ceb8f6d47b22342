"""Exception types of anatoface.

User mistakes (bad files, bad arrays, too few landmarks) raise :class:`InputError`,
a :class:`ValueError`; numerical failures raise :class:`AnatofaceError` with a code,
after MeshMonk's error codes, so batch runs can record the code per scan and carry on.
The CLI turns any :class:`AnatofaceError` into one line on stderr and exit code 2.
"""

from __future__ import annotations

from typing import Literal

ErrorCode = Literal[
    "INVALID_INPUT",
    "DEGENERATE_INPUT",
    "INSUFFICIENT_DATA",
    "NON_CONVERGENCE",
    "ASSET_UNAVAILABLE",
    "UNSUPPORTED_FORMAT",
    "NO_FACE",
    "MULTIPLE_FACES",
    "DETECTOR_UNAVAILABLE",
    "NO_COLOUR",
    "INPUT_TOO_LARGE",
    "WORKER_LOST",
]


class AnatofaceError(Exception):
    """Base class of every error anatoface raises on purpose.

    Parameters
    ----------
    message : str
        One line saying what went wrong and what to do.
    code : str
        Machine-readable code, one of ``INVALID_INPUT``, ``DEGENERATE_INPUT``,
        ``INSUFFICIENT_DATA``, ``NON_CONVERGENCE``, ``ASSET_UNAVAILABLE``,
        ``UNSUPPORTED_FORMAT``, ``NO_FACE``, ``MULTIPLE_FACES``, ``DETECTOR_UNAVAILABLE``, ``NO_COLOUR``
        (landmark detection, :mod:`anatoface.detect`), ``INPUT_TOO_LARGE`` (a file past a reader's
        limit, :mod:`anatoface.io.limits`), ``WORKER_LOST`` (a batch worker died on the scan).
    """

    code: str = "INVALID_INPUT"

    def __init__(self, message: str, code: ErrorCode | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = code


class InputError(AnatofaceError, ValueError):
    """The caller passed something unusable (file, array, option)."""

    code = "INVALID_INPUT"


class InputTooLargeError(InputError):
    """A file past one of the readers' limits (expanded size, counts, instancing, nesting)."""

    code = "INPUT_TOO_LARGE"


class AssetError(AnatofaceError, RuntimeError):
    """A base asset could not be found, fetched or verified."""

    code = "ASSET_UNAVAILABLE"


class FitError(AnatofaceError, RuntimeError):
    """A numerical procedure failed (degenerate data, divergence)."""

    code = "NON_CONVERGENCE"


class DetectionError(AnatofaceError, RuntimeError):
    """Landmark detection found no usable face (``NO_FACE``), more than one (``MULTIPLE_FACES``),
    the detector is not installed (``DETECTOR_UNAVAILABLE``), or the scan's texture or colours
    cannot be shown (missing, black, unreadable: ``NO_COLOUR``); the pipeline then falls back to the
    landmark-free fit."""

    code = "NO_FACE"
