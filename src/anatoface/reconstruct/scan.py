"""The scan and its landmarks as the stages take them: the scan indexes and the landmark set.

The landmark set is its own stage (:func:`landmark_set`), between reading the scan and the
alignment: landmarks come from the caller (``'given'``), from a detector (``'detected'``), or
from a first fit without landmarks (``'estimated'``), each with a confidence in [0, 1]; a detector
plugs in by passing a :class:`LandmarkSet` to :func:`anatoface.reconstruct`. A landmark set may
carry contours (:class:`ContourSet`: scan points on the lids, lips, nose base and brows; ADR 013),
which the rest-shape stage turns into contour constraints (:mod:`anatoface.skin.contours`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..errors import InputError
from ..mesh import check_mesh
from ..mesh.threads import query_workers
from ..params import AlignParams, CorrespondenceParams
from ..skin.correspond import ScanIndex

#: why contours without landmarks are refused
CONTOURS_NEED_LANDMARKS = "contour constraints need landmarks (the alignment starts from them); pass landmarks too"

#: where a landmark set came from
LandmarkSource = Literal["given", "detected", "guessed", "estimated"]


@dataclass(frozen=True, eq=False)
class ScanIndexes:
    """The scan indexed with every point (final correspondences, report) and voxel-thinned (alignment, fit)."""

    full: ScanIndex
    thinned: ScanIndex

    @classmethod
    def build(cls, scan: Any, params: CorrespondenceParams, rng: np.random.Generator) -> ScanIndexes:
        """Index ``scan`` (see :func:`scan_arrays`), thinned to ``params.scan_thinning_mm``."""
        v, f, n = scan_arrays(scan)
        index = ScanIndex.build(v, f, n, rng=rng)
        return cls(index, index.thinned(params.scan_thinning_mm))

    def turned(self) -> ScanIndexes:
        """Both indexes with the scan's normals reversed."""
        return ScanIndexes(turned(self.full), turned(self.thinned))


def turned(scan: ScanIndex) -> ScanIndex:
    """``scan`` with its normals reversed."""
    return scan if scan.normals is None else dataclasses.replace(scan, normals=-scan.normals)


def scan_arrays(scan: Any) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(vertices, faces or None, normals or None) from a Scan object, a (V, F) pair or an (N, 3) array."""
    if hasattr(scan, "vertices"):
        v = scan.vertices
        f = getattr(scan, "faces", None)
        n = getattr(scan, "normals", None)
    elif isinstance(scan, (tuple, list)) and len(scan) == 2 and not np.isscalar(scan[0]) \
            and np.ndim(scan[0]) == 2:
        v, f = scan
        n = None
    else:
        v, f, n = scan, None, None
    try:
        v, f = check_mesh(v, f, name="scan")
    except InputError as exc:
        if "has no vertices" in str(exc):
            raise InputError("scan is empty (no points)") from None
        raise
    if f is not None and len(f) == 0:
        f = None
    if n is not None:
        n = np.asarray(n, dtype=np.float64)
        if n.shape != v.shape or not np.isfinite(n).all():
            n = None
    return v, f, n


@dataclass(frozen=True, eq=False)
class ContourSet:
    """Scan points on feature lines, per iBUG-68 contour, and how far each is trusted.

    Attributes
    ----------
    points : dict of str to (P, 3) float64, mm
        Scan points per contour, keyed by :data:`anatoface.prototype.ibug68.IBUG68_CONTOURS` names
        (``upper_lid_R``, ``upper_lip_outer``, ``jaw``, ...).
    weights : dict of str to (P,) float64, or None
        Confidence of each point in [0, 1] (None, or a contour left out: 1).
    """

    points: Mapping[str, np.ndarray]
    weights: Mapping[str, np.ndarray] | None = None

    def __bool__(self) -> bool:
        return bool(self.points)


def contour_set(points: Mapping[str, Any] | ContourSet | None, weights: Mapping[str, Any] | None = None, *,
                with_landmarks: bool = True) -> ContourSet | None:
    """The contour arguments of :func:`anatoface.reconstruct` as a :class:`ContourSet` (None for none).

    The points and weights are checked where the constraints are built
    (:func:`anatoface.skin.contours.build_contours`: names, shapes, finite, weights in [0, 1]).

    Raises
    ------
    InputError
        ``points`` or ``weights`` not a mapping, weights with a :class:`ContourSet` or without points,
        contours without landmarks (``with_landmarks`` False).
    """
    if points is not None and not with_landmarks:
        raise InputError(CONTOURS_NEED_LANDMARKS)
    if points is None or isinstance(points, ContourSet):
        if weights is not None:
            raise InputError("contour weights need contour points (a dict of contour name -> (P, 3) positions)")
        return points
    if not isinstance(points, Mapping):
        raise InputError("contours should be a dict of contour name -> (P, 3) positions in mm")
    if weights is not None and not isinstance(weights, Mapping):
        raise InputError("contour weights should be a dict of contour name -> (P,) confidences in [0, 1]")
    return ContourSet(dict(points), None if weights is None else dict(weights))


@dataclass(frozen=True, eq=False)
class LandmarkSet:
    """Named scan landmarks, where they came from and how far each is trusted.

    Attributes
    ----------
    names : tuple of str
        Prototype landmark names (empty: no landmarks).
    points : (K, 3) float64, mm
        Scan-frame positions.
    source : {'given', 'detected', 'guessed', 'estimated'}
    confidence : (K,) float64
        Per landmark, in [0, 1] (1 for given ones).
    snapped_mm : (K,) float64, mm
        How far :func:`snap_landmarks` moved each onto the scan.
    contours : ContourSet or None
        Scan points on feature lines that hold the skin across them (none: None).
    full_level_weight : float or (K,) float64
        Their pull on the full level (and in its tangential relaxation) relative to the coarse level's, in
        [0, 1], for all of them or per landmark: 1 for points to be met in detail; 0 for points that place
        the face's layout (the alignment, the rest shape's warp, the coarse level) but not its detail, which
        the scan's surface then decides alone, as for most landmarks detected on shaded geometry
        (:mod:`anatoface.reconstruct.detect`). Per landmark also where a set mixes both
        (given landmarks complemented by shaded detections: :mod:`anatoface.reconstruct.complement`).
    sources : tuple of str, or None
        Per landmark, where it came from (``'given'`` or ``'detected'``) where the set mixes them
        (:func:`anatoface.reconstruct.complement.complement_landmarks`); None: all from ``source``.
    warps : (K,) bool, or None
        The landmarks the rest shape's warp follows (:func:`anatoface.align.landmark_warp`); None: all.
        The warp interpolates its points, so an error of theirs goes into the rest shape whole; points
        that pull on the full level anyway (detections on a texture beside given points) can leave it
        to the given ones (:mod:`anatoface.reconstruct.complement`).
    """

    names: tuple[str, ...] = ()
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    source: LandmarkSource = "given"
    confidence: np.ndarray | None = None
    snapped_mm: np.ndarray | None = None
    contours: ContourSet | None = None
    full_level_weight: float | np.ndarray = 1.0
    sources: tuple[str, ...] | None = None
    warps: np.ndarray | None = None

    def __post_init__(self) -> None:
        w = self.full_level_weight
        if isinstance(w, (int, float)):
            ok = bool(np.isfinite(w) and 0.0 <= w <= 1.0)
        else:
            w = np.asarray(w, dtype=np.float64) if isinstance(w, (np.ndarray, list, tuple)) else None
            ok = (w is not None and w.shape == (len(self.names),) and bool(np.isfinite(w).all())
                  and bool(((w >= 0.0) & (w <= 1.0)).all()))
            if ok:
                object.__setattr__(self, "full_level_weight", w)
        if not ok:
            raise InputError(f"LandmarkSet.full_level_weight should be a number in [0, 1] or one per landmark "
                             f"({len(self.names)}), got {self.full_level_weight!r}")
        if self.sources is not None and len(self.sources) != len(self.names):
            raise InputError(f"LandmarkSet.sources should name one source per landmark ({len(self.names)}), "
                             f"got {len(self.sources)}")
        if self.warps is not None and np.shape(self.warps) != (len(self.names),):
            raise InputError(f"LandmarkSet.warps should be one bool per landmark ({len(self.names)}), "
                             f"got shape {np.shape(self.warps)}")

    def __bool__(self) -> bool:
        return bool(self.names)

    def moved_to(self, points: np.ndarray, **changes: Any) -> LandmarkSet:
        """The same landmarks at ``points``."""
        return dataclasses.replace(self, points=np.asarray(points, dtype=np.float64), **changes)


def parse_landmarks(landmarks: Mapping[str, Any] | LandmarkSet | None, known: Mapping[str, int]) -> LandmarkSet:
    """The landmark argument of :func:`anatoface.reconstruct` checked against the ``known`` names.

    Raises
    ------
    InputError
        Not a mapping, an unknown name, a position that is not 3 numbers, fewer than 3 finite ones.
    """
    if landmarks is None:
        return LandmarkSet()
    source: LandmarkSource = "given"
    conf = contours = sources = warps = None
    full: float | np.ndarray = 1.0
    if isinstance(landmarks, LandmarkSet):
        source, conf, contours = landmarks.source, landmarks.confidence, landmarks.contours
        full, sources, warps = landmarks.full_level_weight, landmarks.sources, landmarks.warps
        landmarks = dict(zip(landmarks.names, landmarks.points, strict=True))
    if not isinstance(landmarks, Mapping):
        raise InputError("landmarks should be a dict of name -> (3,) position in mm")
    names, pts = [], []
    for name, p in landmarks.items():
        if name not in known:
            raise InputError(f"unknown landmark {name!r}; expected names like {', '.join(list(known)[:4])}, ...")
        a = np.asarray(p, dtype=np.float64).reshape(-1)
        if a.shape != (3,):
            raise InputError(f"landmark {name!r} should be 3 coordinates, got shape {np.shape(p)}")
        if not np.isfinite(a).all():
            continue  # a landmark that is not present in the scan
        names.append(name)
        pts.append(a)
    if len(names) < 3:
        raise InputError(f"need at least 3 landmarks with finite positions to align the prototype, got {len(names)}")
    keep = [list(landmarks).index(n) for n in names]
    conf = np.ones(len(names)) if conf is None else np.asarray(conf, dtype=np.float64)[keep]
    if isinstance(full, np.ndarray):
        full = full[keep]
    if sources is not None:
        sources = tuple(sources[k] for k in keep)
    if warps is not None:
        warps = np.asarray(warps, dtype=bool)[keep]
    return LandmarkSet(tuple(names), np.asarray(pts), source, conf, contours=contours, full_level_weight=full,
                       sources=sources, warps=warps)


def landmark_set(landmarks: Mapping[str, Any] | LandmarkSet | None, known: Mapping[str, int], scan: ScanIndex,
                 params: AlignParams, contours: ContourSet | None = None) -> LandmarkSet:
    """The landmark stage: the landmarks checked and snapped onto the scan surface (``params.snap_landmarks_mm``).

    ``contours`` (or a given :class:`LandmarkSet`'s own) go with the landmarks, unsnapped: a contour
    point constrains the skin across its line only. Contours without landmarks are an :class:`InputError`.
    """
    lms = parse_landmarks(landmarks, known)
    if contours is not None:
        lms = dataclasses.replace(lms, contours=contours)
    if lms.contours is not None and not lms:
        raise InputError(CONTOURS_NEED_LANDMARKS)
    pts, snapped = snap_landmarks(scan, lms.points, params.snap_landmarks_mm)
    return lms.moved_to(pts, snapped_mm=snapped)


def landmark_sources(used: LandmarkSet, known: Mapping[str, int]) -> dict[str, dict[str, Any]]:
    """Where each ``known`` landmark of a fit came from, for ``report.json``.

    Parameters
    ----------
    used : LandmarkSet
        The landmarks the fit was given (or detected); empty for a landmark-free fit.
    known : mapping of str
        The prototype's landmark names.

    Returns
    -------
    dict of str to dict
        Per landmark ``{"source": 'given' | 'detected' | 'guessed', "confidence": float or None}``:
        ``guessed`` is the fitted skin's landmark vertex (no constraint held it); a detected one
        carries its confidence, a given one none.

    Examples
    --------
    >>> s = landmark_sources(LandmarkSet(("pronasale",), np.zeros((1, 3)), "detected", np.array([0.8])),
    ...                      {"pronasale": 0, "nasion": 1})
    >>> s["pronasale"], s["nasion"]
    ({'source': 'detected', 'confidence': 0.8}, {'source': 'guessed', 'confidence': None})
    """
    source = used.source if used.source in ("given", "detected") else "guessed"
    each = used.sources if used.sources is not None else (source,) * len(used.names)
    conf = used.confidence if used.confidence is not None else np.ones(len(used.names))
    mine = {n: (s, c) for n, s, c in zip(used.names, each, conf, strict=True)}
    return {n: {"source": mine[n][0], "confidence": None if mine[n][0] == "given" else round(float(mine[n][1]), 3)}
            if n in mine else {"source": "guessed", "confidence": None} for n in known}


def snap_landmarks(scan: ScanIndex, points: np.ndarray, limit_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Landmarks near the scan moved onto its surface: the tangent plane at the nearest scan point.

    Landmarks picked on a scan lie on it already (they hardly move); noisy ones (a detector, another
    scan's annotation) lose the part of their error along the surface normal, which would otherwise
    pull the skin off the scan near them.

    Parameters
    ----------
    scan : ScanIndex
    points : (K, 3) float64, mm
    limit_mm : float, mm
        Landmarks farther than this from the nearest scan point stay where they are (over a hole
        or a region the scanner missed, the nearest surface is not theirs). 0 moves none.

    Returns
    -------
    points : (K, 3) float64, mm
    moved : (K,) float64, mm
        How far each landmark moved (0 for those left alone).

    Examples
    --------
    >>> g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0)), -1).reshape(-1, 2)
    >>> plane = ScanIndex.build(np.c_[g, np.zeros(len(g))])  # a point cloud in z = 0
    >>> p, moved = snap_landmarks(plane, np.array([[5.2, 6.1, 0.8], [5.0, 5.0, 9.0]]), 3.0)
    >>> np.round(p, 6).tolist(), np.round(moved, 6).tolist()
    ([[5.2, 6.1, 0.0], [5.0, 5.0, 9.0]], [0.8, 0.0])
    """
    pts = np.asarray(points, dtype=np.float64)
    moved = np.zeros(len(pts))
    if len(pts) == 0 or not limit_mm > 0:
        return pts.copy(), moved
    d, i = scan.tree.query(pts, workers=query_workers(len(pts)))
    near = d <= limit_mm
    if not near.any():
        return pts.copy(), moved
    n = scan.normals_at(i[near])
    off = np.einsum("ij,ij->i", pts[near] - scan.points[i[near]], n)
    out = pts.copy()
    out[near] = pts[near] - off[:, None] * n
    moved[near] = np.abs(off)
    return out, moved
