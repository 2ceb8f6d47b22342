"""Given landmarks complemented by the scan's own detection (issue 29, ADR 027).

A user who gives part of the landmark set (five points clicked in a viewer, the eleven of an old
mark-up) leaves the rest of the face to the prototype's proportions. Where the detect extra is
installed, the detector finds the other landmarks, the iBUG-68 lip points and the feature contours on
the scan's own image (:func:`anatoface.reconstruct.detect.detect_stage`); :func:`complement_landmarks`
adds those the user did not give, at their detected confidence (shaded detections as ADRs 024 and 026
fit them: a pull on the full level only for the points the surface defines, no contours; the runner
asks for shaded detections only with ``detect='on'``, see ADR 027's amendment), the given ones always
winning:

1. the detected points stay where the detector put them, on the scan: bringing them onto the given
   points first by the similarity (or rigid motion, or translation) that maps their shared names onto
   the given ones (``align=``) made every held-out error larger (ADR 027: james 1.69 mm unaligned against
   1.81 translated, 1.86 rigid, 1.95 similarity; DemoFace 2.10 against 2.35, 2.53, 2.52): a detector's
   error on one point says little about its error on another;
2. a given name replaces its detected counterpart, and the detected contour points at the iBUG-68
   points the given names stand for are left out (the given point holds them);
3. the rest shape's warp follows the given points and the detected ones that place the layout only
   (shaded detections, ADR 024); detections that also pull on the full level are held there, softly, by
   their confidence, but leave the warp, which interpolates its points (an error of theirs would go into
   the rest shape whole), to the given ones (:attr:`LandmarkSet.warps`);
4. detected points inconsistent with the given set are dropped: those farther than :data:`DROP_MM`
   from where the prototype, aligned to the given points, puts them; and the whole detection when its
   shared points disagree with the given ones by more than :data:`REJECT_RMS_MM` RMS or imply another
   size (:data:`SCALE_RANGE`).

The given set's own contours (an iBUG-68 file's) win over the detected ones of the same name.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np

from ..align import Similarity, umeyama
from ..errors import FitError, InputError
from ..io.landmarks import IBUG68_TO_PROTOTYPE
from ..prototype import Prototype
from .detect import detected_contours, with_ibug_landmarks
from .scan import ContourSet, LandmarkSet

#: how the detection is brought onto the given points (on their shared names)
AlignMode = Literal["similarity", "rigid", "translation", "none"]

#: detected points farther than this (mm) from where the prototype, similarity-aligned to the given
#: points, puts them are dropped: a face's own proportions move its landmarks a few mm from the
#: prototype's (the rigid rows of ``benchmarks/results_real.md``: 3–4 mm mean), a detector's gross
#: misses (a wrong lid, the other side's corner) more
DROP_MM = 12.0
#: the detection is left out whole when its shared points, once aligned, lie this far (RMS, mm) from
#: the given ones: another face, another frame, or a mark-up the detector does not share
REJECT_RMS_MM = 8.0
#: ... or when the alignment's scale lies outside this range (another unit, another face)
SCALE_RANGE = (0.8, 1.25)
#: detected points whose full-level weight is below this warp the rest shape beside the given ones (those that
#: place the layout only, ADR 024); the others pull on both levels but leave the warp to the given points
WARP_BELOW = 0.5


def complement_landmarks(given: LandmarkSet, detected: LandmarkSet, record: dict[str, Any], proto: Prototype, *,
                         align: AlignMode = "none", drop_mm: float = DROP_MM
                         ) -> tuple[LandmarkSet, dict[str, Any]]:
    """``given`` landmarks completed by the ``detected`` ones they lack (the given ones winning).

    Parameters
    ----------
    given : LandmarkSet
        The user's landmarks (parsed: :func:`anatoface.reconstruct.scan.parse_landmarks`), scan frame,
        mm, with their own contours if any.
    detected : LandmarkSet
        The detect stage's (:func:`anatoface.reconstruct.detect.detected_landmark_set`): prototype
        landmarks, ``ibug_NN`` lip points, contours (none on shaded geometry), confidences and full-level
        weight.
    record : dict
        The detect stage's record (``report.json``'s ``detection``): its iBUG-68 points, to rebuild
        the contours without the points the given names stand for.
    proto : Prototype
        The fit's prototype: where it puts each landmark, for the consistency check.
    align : {'none', 'similarity', 'rigid', 'translation'}
        How the detection is brought onto the given points on their shared names (a similarity or
        rigid motion needs three; with one or two a translation, with none nothing); ``'none'`` (the
        default, measured best) leaves it where it is, its RMS offset from the given points still checked.
    drop_mm : float, mm
        Detected points farther than this from the prototype's prediction are dropped (:data:`DROP_MM`).

    Returns
    -------
    landmarks : LandmarkSet
        Source ``'given'``, its ``sources`` per landmark (``'given'`` / ``'detected'``), confidence 1
        and full-level weight 1 for the given ones, the detected ones' for the others; the contours: the
        given set's, and the detected ones of other names (moved as the points); ``warps`` marks the
        points the rest shape's warp follows.
    info : dict
        For ``report.json``'s ``detection['complement']``: ``added``, ``replaced`` (given names the
        detector also found), ``dropped`` (name → offset from the prediction, mm), ``contours``
        (detected contours added), ``alignment`` (mode, shared points, RMS mm, scale) and, when the
        detection was left out whole, ``rejected`` (why).

    Examples
    --------
    >>> p = load_prototype()                                                          # doctest: +SKIP
    >>> names = ("pronasale", "cheilion_R", "cheilion_L", "endocanthion_R")           # doctest: +SKIP
    >>> g = LandmarkSet(names, p.landmark_positions(names))                            # doctest: +SKIP
    >>> d = LandmarkSet(tuple(p.landmarks), p.landmark_positions() + 1.0, "detected")  # doctest: +SKIP
    >>> merged, info = complement_landmarks(g, d, {}, p)                              # doctest: +SKIP
    >>> len(merged.names), info["replaced"] == list(names)                            # doctest: +SKIP
    (23, True)
    """
    gpos = dict(zip(given.names, given.points, strict=True))
    shared = [n for n in detected.names if n in gpos]
    T, align_info = _alignment(detected, shared, gpos, align)
    info: dict[str, Any] = {"added": [], "replaced": shared, "dropped": {}, "contours": [], "alignment": align_info}
    why = _rejected(align_info)
    if why is not None:
        info["rejected"] = why
        return dataclasses.replace(given, sources=("given",) * len(given.names)), info
    conf = np.ones(len(detected.names)) if detected.confidence is None else np.asarray(detected.confidence)
    fw = np.broadcast_to(np.asarray(detected.full_level_weight, dtype=np.float64), (len(detected.names),))
    names, pts = list(given.names), [np.asarray(given.points, dtype=np.float64)]
    cw, fws = [np.ones(len(given.names)) if given.confidence is None else np.asarray(given.confidence)], \
        [np.broadcast_to(np.asarray(given.full_level_weight, dtype=np.float64), (len(given.names),))]
    moved = T.apply(np.asarray(detected.points, dtype=np.float64)) if len(detected.names) else np.zeros((0, 3))
    keep, info["dropped"] = _kept(given, detected, moved, proto, drop_mm)
    names += [n for n, k in zip(detected.names, keep, strict=True) if k]
    info["added"] = names[len(given.names):]
    pts.append(moved[keep])
    cw.append(conf[keep])
    fws.append(fw[keep])
    contours = _contours(given, detected, record, T, info)
    sources = ("given",) * len(given.names) + ("detected",) * int(keep.sum())
    w = np.concatenate(fws)
    # the warp follows the given points and the detected ones that place the layout only (shaded: no pull on
    # the full level); detections that pull on the full level are held there, softly, by their confidence
    warps = np.concatenate([np.ones(len(given.names), dtype=bool), fw[keep] < WARP_BELOW])
    return LandmarkSet(tuple(names), np.concatenate(pts), "given", np.concatenate(cw), contours=contours,
                       full_level_weight=float(w[0]) if np.all(w == w[0]) else w, sources=sources,
                       warps=None if warps.all() else warps), info


def _kept(given: LandmarkSet, detected: LandmarkSet, moved: np.ndarray, proto: Prototype, drop_mm: float
          ) -> tuple[np.ndarray, dict[str, float]]:
    """Which detected points complement the given ones, and which were dropped.

    A detected point is kept when the given set lacks its name and it lies within ``drop_mm`` of where
    the prototype, similarity-aligned to the given points, puts it (every one of them when the given
    points are too few or collinear to align to).

    Parameters
    ----------
    given, detected : LandmarkSet
    moved : (D, 3) float
        The detected points as brought onto the given ones (:func:`_alignment`), mm.
    proto : Prototype
    drop_mm : float, mm

    Returns
    -------
    keep : (D,) bool
    dropped : dict
        Name → offset from the prototype's prediction (mm, two decimals) of each point dropped.
    """
    gnames = set(given.names)
    keep = np.array([n not in gnames for n in detected.names], dtype=bool)
    ext = with_ibug_landmarks(proto, detected.names)
    try:  # where the prototype, aligned to the given points, puts the detected ones
        P = umeyama(ext.landmark_positions(list(given.names)), given.points, scale=True)
    except FitError:  # (nearly) collinear given points: nothing to check against
        return keep, {}
    if not keep.any():
        return keep, {}
    off = np.linalg.norm(moved - P.apply(ext.landmark_positions(list(detected.names))), axis=1)
    far = keep & (off > drop_mm)
    dropped = {n: round(float(o), 2) for n, o, f in zip(detected.names, off, far, strict=True) if f}
    return keep & ~far, dropped


def _alignment(detected: LandmarkSet, shared: list[str], gpos: dict[str, np.ndarray], mode: AlignMode
               ) -> tuple[Similarity, dict[str, Any]]:
    """The motion of the detection onto the given points on their ``shared`` names, and its figures."""
    if mode not in ("similarity", "rigid", "translation", "none"):
        raise InputError(f"align should be 'similarity', 'rigid', 'translation' or 'none', got {mode!r}")
    src = np.array([detected.points[detected.names.index(n)] for n in shared], dtype=np.float64).reshape(-1, 3)
    dst = np.array([gpos[n] for n in shared], dtype=np.float64).reshape(-1, 3)
    used = mode if len(shared) >= 3 or mode in ("translation", "none") else "translation"
    T = Similarity()
    if len(shared) and used in ("similarity", "rigid"):
        try:
            T = umeyama(src, dst, scale=used == "similarity")
        except FitError:  # the shared points are (nearly) collinear: a translation
            used = "translation"
    if len(shared) and used == "translation":
        T = Similarity(translation=(dst - src).mean(axis=0))
    res = np.linalg.norm(T.apply(src) - dst, axis=1) if len(shared) else np.zeros(0)
    return T, {"mode": used if len(shared) else "none", "shared": len(shared),
               "rms_mm": round(float(np.sqrt(np.mean(res ** 2))), 3) if len(res) else None,
               "scale": round(float(T.scale), 4)}


def _rejected(a: dict[str, Any]) -> str | None:
    """Why the detection disagrees with the given points as a whole, or None."""
    if a["rms_mm"] is not None and a["shared"] >= 3 and a["rms_mm"] > REJECT_RMS_MM:
        return (f"the detected points lie {a['rms_mm']:.1f} mm RMS from the given ones on their {a['shared']} "
                f"shared names (> {REJECT_RMS_MM:g})")
    if not SCALE_RANGE[0] <= a["scale"] <= SCALE_RANGE[1]:
        return f"the detection implies a scale of {a['scale']:.3g} against the given points"
    return None


def _contours(given: LandmarkSet, detected: LandmarkSet, record: dict[str, Any], T: Similarity,
              info: dict[str, Any]) -> ContourSet | None:
    """The given contours, and the detected ones of other names without the given names' iBUG-68 points."""
    mine = dict(given.contours.points) if given.contours else {}
    wmine = dict(given.contours.weights or {}) if given.contours else {}
    det = None
    if detected.contours:
        ids = [IBUG68_TO_PROTOTYPE[n] for n in given.names if n in IBUG68_TO_PROTOTYPE]
        conf = list(record.get("ibug68_confidence") or [])
        if ids and len(conf) == 68:  # a given point holds its own place on the contour
            conf = [0.0 if i in ids else c for i, c in enumerate(conf)]
            det = detected_contours({**record, "ibug68_confidence": conf})
        else:
            det = detected.contours
    if det:
        for name, p in det.points.items():
            if name in mine:
                continue
            mine[name] = T.apply(np.asarray(p, dtype=np.float64))
            if det.weights is not None and name in det.weights:
                wmine[name] = np.asarray(det.weights[name], dtype=np.float64)
            info["contours"].append(name)
    if not mine:
        return None
    if given.contours and given.contours.weights is None:  # the given ones at weight 1, the detected at theirs
        wmine.update({n: np.ones(len(mine[n])) for n in mine if n not in wmine})
    return ContourSet(mine, wmine or None)
