"""The detect stage: landmarks from the scan's own image when none are given (:mod:`anatoface.detect`).

Between reading the scan and the alignment: with ``detect='auto'`` or ``'on'`` and no landmarks,
:func:`anatoface.detect.landmarks_for_fit` renders the scan and detects its landmarks; they go on as
a :class:`LandmarkSet` with source ``'detected'`` and the detector's confidences, or, where no face
is found or the extra is missing (``'auto'`` only), the fit runs without landmarks and the record
says why. mediapipe is imported only when a detection runs (:mod:`anatoface.detect.landmarker`).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, Literal

import numpy as np

from ..detect import DetectParams
from ..detect.scan import landmarks_for_fit
from ..errors import InputError
from .scan import LandmarkSet, scan_arrays
from .timer import StageTimer

DetectMode = Literal["auto", "on", "off"]


def detect_stage(scan: Any, mode: DetectMode, params: Any | None, timer: StageTimer
                 ) -> tuple[LandmarkSet | None, dict | None]:
    """Detect landmarks on ``scan`` for a fit given none; timed as the ``detect`` stage.

    Parameters
    ----------
    scan : Scan, (vertices, faces) pair, or (N, 3) array
        A :class:`anatoface.io.scans.Scan` shows its texture or vertex colours; a bare mesh only
        its shaded geometry (``'auto'`` then falls back, ``'on'`` detects on it).
    mode : {'auto', 'on', 'off'}
        As :func:`anatoface.detect.landmarks_for_fit`.
    params : DetectParams or None
    timer : StageTimer

    Returns
    -------
    landmarks : LandmarkSet or None
        Source ``'detected'``, with confidences; None for the landmark-free fit.
    record : dict or None
        ``report.json``'s ``detection`` entry; None with ``mode='off'``.

    Raises
    ------
    DetectionError
        With ``mode='on'``: no face, two faces, no usable texture, the extra missing.
    InputError
        An unknown ``mode``; with ``mode='on'``, a point cloud (nothing to render).
    """
    if mode not in ("auto", "on", "off"):
        raise InputError(f"detect should be 'auto', 'on' or 'off', got {mode!r}")
    if mode == "off":
        return None, None
    if not hasattr(scan, "vertices"):
        v, f, _ = scan_arrays(scan)
        scan = SimpleNamespace(vertices=v, faces=f)
    timer.start("detect")
    found, record = landmarks_for_fit(scan, mode=mode, params=params if params is not None else DetectParams())
    timer.stop("detect", shown=True)
    if found is None:
        return None, record
    names = tuple(found)
    conf = np.array([record["landmarks"][n]["confidence"] for n in names], dtype=np.float64)
    return LandmarkSet(names, np.array([found[n] for n in names], dtype=np.float64), "detected", conf), record
