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

from ..errors import InputError
from ..prototype import Prototype
from ..prototype.ibug68 import FIT_CONTOURS_LEFT_OUT, IBUG68_CONTOURS, N_IBUG68, ibug68_indices
from .scan import ContourSet, LandmarkSet, scan_arrays
from .timer import StageTimer

DetectMode = Literal["auto", "on", "off"]

#: iBUG-68 lip points the detected landmarks also carry as point landmarks (named ``ibug_NN``), beside their
#: contour constraints: the outer and inner lip points between the corners and the midpoints (the corners and
#: midpoints 48/51/54/57 are prototype landmarks already; the inner corners 60/64 sit at the mouth corners).
#: mediapipe's lip points are fixed vertices of its face mesh, each at the same place along the lip on every
#: face, so their place along the line carries information that a contour point leaves free: with them the
#: fitted lips come closer to the manual points (``benchmarks/results_real.md``)
LIP_POINTS = (49, 50, 52, 53, 55, 56, 58, 59, 61, 62, 63, 65, 66, 67)
#: their weight relative to a prototype landmark's (times their confidence): the contour holds them across the
#: line at full weight; along it they are half as sure as a landmark of its own definition
LIP_POINT_WEIGHT = 0.5
#: the full-level weight (:attr:`LandmarkSet.full_level_weight`) of landmarks detected on shaded geometry (no
#: texture, no colours), which also carry no contours: rendered relief places the face's layout (the alignment,
#: the rest shape's warp, the coarse level) but its points can lie millimetres off along the surface, where the
#: data do not hold them, so on the full level and in its tangential relaxation the scan's surface decides alone
#: (ADR 024, ``benchmarks/results_detect.md``). Textured and coloured detections keep their full weight, and so
#: do the shaded :data:`SHADED_FULL_LEVEL`
SHADED_FULL_LEVEL_WEIGHT = 0.0
#: landmarks detected on shaded geometry that keep their full pull on the full level (ADR 026): the nasion,
#: glabella and subnasale, which the detector places on the scan's midsagittal profile by their definitions
#: (:mod:`anatoface.detect.profile`), points of the surface's own shape rather than of the face mesh's layout;
#: and the lip midpoints (labiale superius and inferius), on the midline where the lips' relief stands out
#: most. Over six detector settings each, the fit from detected landmarks came closer to the manual points with
#: them held on the full level on james with its texture withheld (41 inner points, by 0.12-0.14 mm), and on
#: DemoFace within 0.02 mm of without (``benchmarks/results_detect.md``)
SHADED_FULL_LEVEL = ("nasion", "glabella", "subnasale", "labiale_superius", "labiale_inferius")
#: landmarks detected on shaded geometry that the fit leaves out (ADR 026): the outer eye corners. Where the
#: lids meet laterally the surface has no pit or crease of its own (ADR 021: refined to the pit they moved
#: away), so on shaded renders the face mesh places them from its learnt layout alone, and the rest shape's
#: warp, which follows every landmark whatever its confidence, bent the eye region after them: without them
#: the fit came closer to the manual points on DemoFace (by 0.10-0.17 mm over its five points, its inner eye
#: corners among them) and on james with its texture withheld (by 0.00-0.03 mm), over six detector settings each
SHADED_LEFT_OUT = ("exocanthion_R", "exocanthion_L")


def detect_stage(scan: Any, mode: DetectMode, params: Any | None, timer: StageTimer, *,
                 fallback: str = "fitting without landmarks (geometric guesses)"
                 ) -> tuple[LandmarkSet | None, dict | None]:
    """Detect landmarks on ``scan`` for a fit given none; timed as the ``detect`` stage.

    Parameters
    ----------
    scan : Scan, (vertices, faces) pair, or (N, 3) array
        A :class:`anatoface.io.scans.Scan` shows its texture or vertex colours; a bare mesh only
        its shaded geometry (detected on with ``'auto'`` and ``'on'``; :func:`detected_landmark_set`).
    mode : {'auto', 'on', 'off'}
        As :func:`anatoface.detect.landmarks_for_fit`.
    params : DetectParams or None
    timer : StageTimer
    fallback : str
        What the fit does when the detection falls back, for its log line.

    Returns
    -------
    landmarks : LandmarkSet or None
        Source ``'detected'``, with confidences; None for the landmark-free fit.
    record : dict or None
        ``report.json``'s ``detection`` entry (a landmark :func:`detected_landmark_set` leaves out is not
        ``used``); None with ``mode='off'``.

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
    # the detector loads only when a detection runs: a fit from a landmark file never needs it
    from ..detect import DetectParams  # (LAZY) detections only
    from ..detect.scan import landmarks_for_fit  # (LAZY) detections only

    timer.start("detect")
    found, record = landmarks_for_fit(scan, mode=mode, params=params if params is not None else DetectParams(),
                                      fallback=fallback)
    timer.stop("detect", shown=True)
    if found is None:
        return None, record
    lms = detected_landmark_set(found, record)
    for n, entry in record.get("landmarks", {}).items():  # those the policy leaves out are not used
        entry["used"] = bool(entry.get("used")) and n in lms.names
    return lms, record


def detected_landmark_set(found: dict[str, np.ndarray], record: dict) -> LandmarkSet:
    """The detected landmarks as the fit takes them: the prototype landmarks ``found``, the
    :data:`LIP_POINTS` as ``ibug_NN`` point landmarks (weight :data:`LIP_POINT_WEIGHT` times their
    confidence; :func:`with_ibug_landmarks` names their prototype vertices), and
    :func:`detected_contours`. Detected on shaded geometry (``record['source'] == 'shading'``): no
    contours, :data:`SHADED_LEFT_OUT` left out, and :data:`SHADED_FULL_LEVEL_WEIGHT` on the full level
    but for the :data:`SHADED_FULL_LEVEL` (weight 1).

    Parameters
    ----------
    found : dict of str to (3,) float64, mm
        Detected prototype landmarks used by the fit (:func:`anatoface.detect.scan.landmarks_for_fit`).
    record : dict
        The detect stage's record (``report.json``'s ``detection``).

    Returns
    -------
    LandmarkSet
        Source ``'detected'``.
    """
    shaded = record.get("source") == "shading"
    names = [n for n in found if not (shaded and n in SHADED_LEFT_OUT)]
    pts = [np.asarray(found[n], dtype=np.float64) for n in names]
    conf = [float(record["landmarks"][n]["confidence"]) for n in names]
    ib = record.get("ibug68") or []
    ibc = record.get("ibug68_confidence") or []
    if len(ib) == N_IBUG68 and len(ibc) == N_IBUG68:
        for k in LIP_POINTS:
            if ib[k] is not None and np.isfinite(ib[k]).all() and ibc[k] > 0:
                names.append(f"ibug_{k:02d}")
                pts.append(np.asarray(ib[k], dtype=np.float64))
                conf.append(LIP_POINT_WEIGHT * float(np.clip(ibc[k], 0.0, 1.0)))
    full: float | np.ndarray = 1.0
    if shaded:
        full = np.array([1.0 if n in SHADED_FULL_LEVEL else SHADED_FULL_LEVEL_WEIGHT for n in names])
    return LandmarkSet(tuple(names), np.array(pts, dtype=np.float64), "detected", np.array(conf, dtype=np.float64),
                       contours=None if shaded else detected_contours(record), full_level_weight=full)


def with_ibug_landmarks(proto: Prototype, names) -> Prototype:
    """``proto`` with the prototype vertices of the ``ibug_NN`` names among ``names`` as landmarks too.

    The skin and what ``proto`` has cached (a template's coarse level) are shared
    (:meth:`anatoface.prototype.Prototype.with_landmarks`).

    >>> p = with_ibug_landmarks(load_prototype(), ["pronasale", "ibug_49"])   # doctest: +SKIP
    >>> p.landmarks["ibug_49"] == int(ibug68_indices()[49])                  # doctest: +SKIP
    True
    """
    idx = ibug68_indices()
    return proto.with_landmarks({n: int(idx[int(n[5:])]) for n in names
                                 if n.startswith("ibug_") and n not in proto.landmarks})


def detected_contours(record: dict) -> ContourSet | None:
    """The detector's iBUG-68 lid, lip, nose-base and brow points as contour constraints, weighed by their
    confidence (points it did not see left out; not the jaw, a silhouette, nor the nose bridge:
    :data:`anatoface.prototype.ibug68.FIT_CONTOURS_LEFT_OUT`).

    Their effect on the held-out inner points, textured and on shaded geometry, is in
    ``benchmarks/results_real.md`` (``detected+contours``).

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
