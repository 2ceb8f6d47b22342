"""Detection on a :class:`~anatoface.io.scans.Scan`, and what the pipeline records of it.

:func:`detect_scan` reads what the scan has to show (texture, colours) and runs
:func:`~anatoface.detect.detect_landmarks`; :func:`landmarks_for_fit` decides, for a fit
without given landmarks, whether to detect, and turns a failure into the landmark-free
fit's fallback (or an error when detection was asked for explicitly);
:func:`landmark_sources` says per landmark where it came from for ``report.json``.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any, Literal

import numpy as np

from ..errors import DetectionError, InputError
from ..prototype.landmarks import LANDMARK_NAMES
from .api import Detection, DetectParams, _colour_source, _corner_uv, detect_landmarks
from .landmarker import installed

log = logging.getLogger(__name__)

DetectMode = Literal["auto", "on", "off"]

#: detected landmarks below this confidence are not passed to the fit (they are still reported)
MIN_FIT_CONFIDENCE = 0.2


def _scan_inputs(scan: Any) -> tuple[Any, Any, Any, str | None]:
    """Texture coordinates, texture pixels and colours of a scan, and why its texture cannot be used."""
    if getattr(scan, "faces", None) is None:
        raise InputError("landmark detection renders the scan's surface: it needs faces (got a point cloud)")
    texture, why = None, None
    try:  # a bare (vertices, faces) scan of the API has neither texture nor colours
        texture = scan.texture_array() if hasattr(scan, "texture_array") else None
    except InputError as exc:  # a corrupt or unreadable image file
        why = str(exc)
    uv = getattr(scan, "corner_uv", None)
    uv = uv if uv is not None else getattr(scan, "uv", None)
    if texture is None and why is None and uv is not None:
        why = "the scan has texture coordinates but no texture image (missing file?)"
    return uv, texture, getattr(scan, "colors", None), why


def _shows_colour(scan: Any, uv, texture, colors) -> tuple[bool, str | None]:
    """Whether renders of the scan would show its texture or colours, else why not."""
    f = np.asarray(scan.faces, dtype=np.int64)
    source, *_, reason = _colour_source(len(scan.vertices), len(f), _corner_uv(uv, f, len(scan.vertices)),
                                        texture, colors)
    return source != "shading", reason


def shows_colour(scan: Any) -> bool:
    """Whether the detector would see ``scan``'s texture or vertex colours, not its shaded geometry.

    False for a point cloud, a bare ``(vertices, faces)`` pair, and a texture that cannot be shown
    (missing, black, unreadable).
    """
    try:
        uv, texture, colors, unread = _scan_inputs(scan)
    except InputError:
        return False
    return not unread and _shows_colour(scan, uv, texture, colors)[0]


def detect_scan(scan: Any, *, params: DetectParams = DetectParams()) -> Detection:
    """Detect landmarks on a scan from its texture, its vertex colours, or its shaded geometry.

    Parameters
    ----------
    scan : Scan
        In mm, with faces.
    params : DetectParams

    Returns
    -------
    Detection
        ``reason`` says why a texture was not used (unreadable, missing, black).

    Raises
    ------
    DetectionError, InputError
        As :func:`anatoface.detect.detect_landmarks`; a point cloud is an ``InputError``.
    """
    return _detect_with(scan, *_scan_inputs(scan), params=params)


def _detect_with(scan: Any, uv, texture, colors, why: str | None, *, params: DetectParams) -> Detection:
    """:func:`detect_scan` on the scan's inputs as :func:`_scan_inputs` read them (the texture decoded once)."""
    if why:
        log.warning("%s; rendering its shaded geometry", why)
    det = detect_landmarks(scan.vertices, scan.faces, uv=uv, texture=texture, colors=colors, params=params)
    if why is None or det.reason:
        return det
    return replace(det, reason=f"{why}; rendered its shaded geometry")


def landmarks_for_fit(scan: Any, *, mode: DetectMode = "auto", params: DetectParams = DetectParams(),
                      fallback: str = "fitting without landmarks (geometric guesses)"
                      ) -> tuple[dict[str, np.ndarray] | None, dict[str, Any]]:
    """Landmarks for a fit that was given none: detected ones, or ``None`` for the landmark-free fit.

    Parameters
    ----------
    scan : Scan
    mode : {'auto', 'on', 'off'}
        ``'auto'``: detect when the extra is installed, on the scan's texture or vertex colours, or on
        its shaded geometry when it has neither (the fit then takes them for the face's layout, most of
        them not for its detail: :func:`anatoface.reconstruct.detect.detected_landmark_set`, ADR 024,
        026); fall back to the
        landmark-free fit (with a warning) when no face is found or the texture or colours cannot be
        shown (missing, black, unreadable). ``'on'``: detect likewise; failures, and a texture that is
        missing, black or unreadable, are errors. ``'off'``: do not detect.
    params : DetectParams
    fallback : str
        What the fit does without the detections, for the log line of a fallback (a fit from a partial
        set of given landmarks goes on from those alone).

    Returns
    -------
    landmarks : dict of str to (3,) float64, or None
        Detected landmarks at or above :data:`MIN_FIT_CONFIDENCE`.
    report : dict
        ``report.json``'s ``detection`` entry: ``status`` (``'detected'``, ``'fell_back'``,
        ``'off'``), ``reason``, and for a detection its points, confidences, source and time.

    Raises
    ------
    DetectionError
        With ``mode='on'``: no face, two faces, or the extra missing.
    """
    if mode not in ("auto", "on", "off"):
        raise InputError(f"`mode` should be 'auto', 'on' or 'off', got {mode!r}")
    if mode == "off":
        return None, {"status": "off", "reason": "detection was turned off"}
    # 'auto' without the extra falls back before paying for mediapipe's slow import
    if mode == "auto" and not installed():
        why = "landmark detection needs the anatoface[detect] extra (mediapipe 0.10.21), not installed"
        log.info("%s; %s", why, fallback)
        return None, {"status": "fell_back", "reason": why, "code": "DETECTOR_UNAVAILABLE"}
    try:
        uv, texture, colors, unread = _scan_inputs(scan)
        colour, reason = _shows_colour(scan, uv, texture, colors)
        why = unread or reason
        if not colour and why:  # a texture or colours meant to be shown: not the shaded geometry in their place
            raise DetectionError(why.removesuffix("; rendered its shaded geometry")
                                 + "; not detected on the shaded geometry in its place", "NO_COLOUR")
        det = _detect_with(scan, uv, texture, colors, unread, params=params)
    except (DetectionError, InputError) as exc:
        if mode == "on":
            raise
        code = getattr(exc, "code", "NO_FACE")
        log.warning("landmark detection: %s; %s", exc, fallback)
        return None, {"status": "fell_back", "reason": str(exc), "code": code}
    lms = det.landmarks(min_confidence=MIN_FIT_CONFIDENCE)
    report = detection_record(det)
    log.info("landmark detection: %d landmarks (%d used) from %d views of the %s in %.1f s",
             len(det.names), len(lms), det.views, det.source, det.seconds)
    if len(lms) < 3:
        if mode == "on":
            raise DetectionError(f"only {len(lms)} landmarks were detected with confidence >= "
                                 f"{MIN_FIT_CONFIDENCE}", "NO_FACE")
        report.update(status="fell_back", reason=f"only {len(lms)} confident landmarks detected")
        return None, report
    return lms, report


def detection_record(det: Detection) -> dict[str, Any]:
    """``report.json``'s ``detection`` entry of a detection: its points, confidences, source and time.

    Landmarks at or above :data:`MIN_FIT_CONFIDENCE` are marked ``used``.
    """
    lms = det.landmarks(min_confidence=MIN_FIT_CONFIDENCE)
    return {
        "status": "detected", "reason": det.reason, "source": det.source, "views": det.views,
        "seconds": round(det.seconds, 3),
        "landmarks": {n: {"xyz": np.round(p, 3).tolist(), "confidence": round(float(c), 3),
                          "used": n in lms}
                      for n, p, c in zip(det.names, det.points, det.confidence, strict=True)},
        "ibug68": [None if not np.isfinite(p).all() else np.round(p, 3).tolist() for p in det.ibug68],
        "ibug68_confidence": np.round(det.ibug68_confidence, 3).tolist(),
    }


def landmark_sources(given: Any, detection: dict[str, Any] | None) -> dict[str, dict[str, Any]]:
    """Where each of the 23 prototype landmarks came from, for ``report.json``.

    Parameters
    ----------
    given : iterable of str or None
        Names the user gave (a landmark file).
    detection : dict or None
        The ``report`` of :func:`landmarks_for_fit`.

    Returns
    -------
    dict of str to dict
        Per landmark ``{"source": 'given' | 'detected' | 'guessed', "confidence": float or None}``;
        ``guessed`` is the fitted skin's landmark vertex (no constraint held it).

    Examples
    --------
    >>> s = landmark_sources(["pronasale"], None)
    >>> s["pronasale"], s["nasion"]
    ({'source': 'given', 'confidence': None}, {'source': 'guessed', 'confidence': None})
    """
    given = set(given or ())
    det = (detection or {}).get("landmarks", {}) if (detection or {}).get("status") == "detected" else {}
    out = {}
    for n in LANDMARK_NAMES:
        if n in given:
            out[n] = {"source": "given", "confidence": None}
        elif n in det and det[n].get("used"):
            out[n] = {"source": "detected", "confidence": det[n]["confidence"]}
        else:
            out[n] = {"source": "guessed", "confidence": None}
    return out
