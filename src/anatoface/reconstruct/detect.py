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
from ..prototype.ibug68 import FIT_CONTOURS_LEFT_OUT, IBUG68_CONTOURS, N_IBUG68
from .scan import ContourSet, LandmarkSet, scan_arrays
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
    return LandmarkSet(names, np.array([found[n] for n in names], dtype=np.float64), "detected", conf,
                       contours=detected_contours(record)), record


def detected_contours(record: dict) -> ContourSet | None:
    """The detector's iBUG-68 lid, lip, nose-base and brow points as contour constraints, weighed by their
    confidence (points it did not see left out; not the jaw, a silhouette, nor the nose bridge:
    :data:`anatoface.prototype.ibug68.FIT_CONTOURS_LEFT_OUT`).

    On james they bring the held-out inner points (brows out) from 2.58 to 2.40 mm, and on DemoFace
    (shaded geometry) they change nothing (``benchmarks/results_real.md``, ``detected+contours``).

    Parameters
    ----------
    record : dict
        The detect stage's record (``report.json``'s ``detection``): ``ibug68`` (68 points or None, mm) and
        ``ibug68_confidence`` (68,).

    Returns
    -------
    ContourSet or None
        None when no contour has a point with a positive confidence.
    """
    pts = np.array([[np.nan] * 3 if p is None else p for p in record.get("ibug68") or []], dtype=np.float64)
    conf = np.asarray(record.get("ibug68_confidence") or [], dtype=np.float64)
    if pts.shape != (N_IBUG68, 3) or conf.shape != (N_IBUG68,):
        return None
    points, weights = {}, {}
    for name, chain in IBUG68_CONTOURS.items():
        if name in FIT_CONTOURS_LEFT_OUT:
            continue
        ids = np.array([i for i in dict.fromkeys(chain) if np.isfinite(pts[i]).all() and conf[i] > 0], dtype=np.int64)
        if len(ids):
            points[name], weights[name] = pts[ids], np.clip(conf[ids], 0.0, 1.0)
    return ContourSet(points, weights) if points else None
