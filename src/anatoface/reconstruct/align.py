"""The alignment stage: the prototype placed on the scan (landmark similarity, pose search, rigid ICP)."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..align import (
    IcpResult,
    Similarity,
    pose_score,
    rigid_icp,
    search_pose,
    symmetrise_landmarks,
    umeyama,
)
from ..errors import FitError, InputError
from ..mesh import vertex_normals
from ..mesh.threads import query_workers
from ..params import AlignParams, CorrespondenceParams
from ..sides import sided_partner
from ..skin.correspond import ScanIndex
from .scan import LandmarkSet, ScanIndexes, snap_landmarks, turned

log = logging.getLogger(__name__)

#: landmark RMS (mm) after the similarity above which the landmark names are questioned (a warning),
#: and above which they are refused: correct landmarks on real faces, expressions included, fit the
#: prototype's to a few mm (report.json's landmark_rms_mm: 2.0 mm for DemoFace with MeshMonk's five points,
#: 4.0 mm for `anatoface demo`)
SUSPECT_LANDMARK_RMS_MM = 8.0
BAD_LANDMARK_RMS_MM = 15.0
#: what a landmark-free alignment needs, by whether the pose search ran
_NO_LANDMARKS_HINT = {
    True: "without landmarks no pose of the prototype fits the scan (is it a face scan, in mm or with --units?); "
          "give landmarks",
    False: "without landmarks (and with pose_search off) the scan must already be roughly aligned with the "
           "prototype (mm, y up, facing +z)",
}
#: a pose search whose runner-up (another orientation) scores this close to the best is reported as ambiguous
AMBIGUOUS_POSE = 0.9
#: pose score (share of the prototype's face samples on the scan, :func:`anatoface.align.pose_score`) below
#: which the pose is reported as doubtful: the face scans tried score above it, a flat plate below
#: (tests/test_pipeline.py: test_no_landmarks_on_something_else_warns; the CLI test asks > 0.5 of a face)
POOR_POSE = 0.35
#: voxel size (mm) of the scan view the pose search queries, and its template sample size
POSE_SEARCH_VOXEL_MM = 3.0
POSE_SEARCH_SAMPLES = 400
#: pose-search finalists settled by the alignment ICP (the best-fitting one is kept)
POSE_FINALISTS = 3
#: a scan smaller than this share of its landmarks' extent cannot hold them: other units than the landmarks
_SCAN_SMALLER_THAN_LANDMARKS = 0.3


@dataclass(frozen=True, eq=False)
class Alignment:
    """Outcome of :func:`align`.

    Attributes
    ----------
    transform : Similarity
        Prototype → scan frame.
    landmarks : LandmarkSet
        The landmarks the fit uses (snapped, and symmetrised where asked).
    scan : ScanIndexes
        The scan indexes, with the normals turned outwards where the scan had them inwards.
    info : dict
        ``report["alignment"]`` less its ``scale``: landmark RMS, ICP figures, pose search, ...
    """

    transform: Similarity
    landmarks: LandmarkSet
    scan: ScanIndexes
    info: dict


def face_sample(skin, rng: np.random.Generator, n: int = 3000, *, hidden: np.ndarray | None = None) -> np.ndarray:
    """Up to ``n`` face-region skin vertices off the border (and not ``hidden``), sorted: the rigid fits' sample."""
    keep = skin.face_region & ~skin.boundary
    if hidden is not None:
        keep &= ~hidden
    idx = np.flatnonzero(keep)
    return idx if len(idx) <= n else np.sort(rng.choice(idx, size=n, replace=False))


def unseen(proto, params: CorrespondenceParams) -> np.ndarray | None:
    """Skin vertices no scanner sees, left out of every match with the scan: the nostril linings
    (unless ``params.nostril_data``; ADR 008)."""
    return None if params.nostril_data else proto.nostril_lining


def align(proto, scan: ScanIndexes, lms: LandmarkSet, params: AlignParams, correspondence: CorrespondenceParams,
          rng: np.random.Generator) -> Alignment:
    """Place ``proto`` on the scan: by the landmarks (Umeyama) refined by ICP, or by a pose search.

    Parameters
    ----------
    proto : Prototype
        The prototype, or a template (:meth:`anatoface.prototype.Prototype.with_template`).
    scan : ScanIndexes
    lms : LandmarkSet
        Snapped landmarks (:func:`anatoface.reconstruct.scan.landmark_set`); empty for none.
    params : AlignParams
    correspondence : CorrespondenceParams
        The ICP's distance limit and robust threshold, and the vertices that take no data.
    rng : Generator

    Raises
    ------
    InputError
        Landmarks in other units or far off the scan, swapped sides, no pose found without landmarks.
    FitError
        The ICP failed from every start.
    """
    skin, fit_index = proto.skin, scan.thinned
    T, info = _landmark_pose(proto, fit_index, lms, params)
    if params.icp or not lms:
        T = _settle(proto, fit_index, lms, T, params, correspondence, rng, info)
    if fit_index.oriented and _normals_point_inward(skin, T, fit_index):
        log.warning("the scan's normals point into the head (its triangles are wound the other way round); "
                    "they were turned outwards for the fit")
        scan = scan.turned()
        info["scan_normals_turned"] = True
    if lms:
        info["landmarks_snapped_mm"] = {nm: float(m) for nm, m in zip(lms.names, lms.snapped_mm, strict=True)}
    if lms and params.landmark_symmetry > 0:
        # noise is independent on the two sides, faces nearly symmetric: part of the asymmetry goes
        sym = symmetrise_landmarks(lms.names, lms.points, T, params.landmark_symmetry)
        sym, _ = snap_landmarks(scan.full, sym, params.snap_landmarks_mm)  # back onto the surface
        info["landmarks_symmetrised_mm"] = {nm: float(m) for nm, m in
                                            zip(lms.names, np.linalg.norm(sym - lms.points, axis=1), strict=True)}
        lms = lms.moved_to(sym)
    return Alignment(T, lms, scan, info)


def _landmark_pose(proto, scan: ScanIndex, lms: LandmarkSet, params: AlignParams) -> tuple[Similarity, dict]:
    """The landmark similarity and its checks (units, sides, landmarks off the scan); identity without landmarks."""
    info: dict[str, Any] = {}
    if not lms:
        info["landmark_rms_mm"] = None
        return Similarity(), info
    names, pts = lms.names, lms.points
    T, info["landmark_rms_mm"] = _landmark_similarity(proto, names, pts)
    d, _ = scan.tree.query(pts, workers=query_workers(len(pts)))
    if not 0.4 < T.scale < 2.5:
        if np.median(d) > params.max_landmark_distance_mm:
            # --units scales both files, so it cannot fix landmarks in other units than the scan
            raise InputError(f"the landmarks imply a scale of {T.scale:.3g} between the prototype (mm) and "
                             "the scan and lie off the scan: the landmark file is probably in other units than "
                             "the scan (--units applies to both files); convert one of them")
        raise InputError(f"the landmarks imply a scale of {T.scale:.3g} between the prototype (mm) and the "
                         "scan; the scan and landmarks are probably in other units (use --units)")
    _check_sides(proto, names, pts, info["landmark_rms_mm"])  # once the units are right
    far = d > params.max_landmark_distance_mm
    if far.any():
        bad = ", ".join(f"{n} ({dd:.0f} mm)" for n, dd, f in zip(names, d, far, strict=True) if f)
        # A few landmarks on parts the scanner missed (a zygion at a grazing angle) are still
        # valid skin positions and keep their feature force; most of them off the scan means
        # the file belongs to another scan, frame or unit.
        if far.sum() * 2 > len(names) or (~far).sum() < 3 or (d > 5 * params.max_landmark_distance_mm).any():
            raise InputError(f"landmarks far off the scan: {bad}; {_units_hint(scan.points, pts)}")
        log.warning("landmarks away from the scan data (kept; the scan may miss that region): %s", bad)
        info["landmarks_off_scan"] = {n: float(dd) for n, dd, f in zip(names, d, far, strict=True) if f}
    return T, info


def _settle(proto, scan: ScanIndex, lms: LandmarkSet, T: Similarity, params: AlignParams,
            corr: CorrespondenceParams, rng: np.random.Generator, info: dict) -> Similarity:
    """Rigid ICP from ``T`` (or, without landmarks, from the pose search's finalists); the best fit's pose."""
    skin, names = proto.skin, lms.names
    starts, pose = [T], None
    if not names and params.pose_search:
        pose = _PoseSearch.run(skin, scan, rng, hidden=unseen(proto, corr))
        starts = [t for _, t in pose.result.ranked[:POSE_FINALISTS]]
        info["pose_search"] = {"score": pose.result.score, "runner_up": pose.result.runner_up,
                               "candidates": pose.result.candidates}
    idx = face_sample(skin, rng, hidden=unseen(proto, corr))
    anchors = None
    if names and params.icp_landmark_weight > 0:
        anchors = (proto.landmark_positions(list(names)), lms.points, params.icp_landmark_weight)
    src = skin.vertices[idx]
    kw = dict(target_normals=scan.normals, tree=scan.tree, iterations=params.icp_iterations, trim=params.icp_trim,
              huber_mm=corr.huber_mm)

    # without landmarks the pose search's finalists start farther off: pairs from 4x as far at first
    first = corr if names else corr.widened(4.0)

    def settle(T0: Similarity) -> IcpResult:
        res = rigid_icp(src, scan.points, init=T0, pairs=first, scale=False, anchors=anchors, **kw)
        if not names:  # no landmarks to fix the scale: refine it once the pose is right
            res2 = rigid_icp(src, scan.points, init=res.transform, pairs=corr, scale=True, **kw)
            res = IcpResult(res2.transform, res.iterations + res2.iterations, res2.rms_mm, res2.inlier_fraction,
                            res2.converged)
        return res

    settled, failure = [], None
    for T0 in starts:
        try:
            settled.append(settle(T0))
        except FitError as exc:
            failure = exc
    if not settled:
        if not names:
            raise InputError(f"{_NO_LANDMARKS_HINT[params.pose_search]}: {failure}") from None
        raise failure
    res = settled[0]
    if pose is not None:  # the finalists of the pose search, each settled by this ICP: the best fit wins
        scores = [pose.score(r.transform) for r in settled]
        res = settled[int(np.argmax(scores))]
        info["pose_search"]["score"] = float(max(scores))
        pose.warn_if_doubtful(float(max(scores)))
    if not names and res.inlier_fraction < 0.3:
        raise InputError(f"{_NO_LANDMARKS_HINT[params.pose_search]}; rigid ICP found too little overlap")
    info.update(icp_iterations=res.iterations, icp_rms_mm=res.rms_mm, icp_inliers=res.inlier_fraction)
    return res.transform


def _landmark_similarity(proto, names, pts: np.ndarray) -> tuple[Similarity, float]:
    """Similarity from the prototype's landmarks ``names`` to ``pts`` (Umeyama) and its RMS residual (mm)."""
    src = proto.landmark_positions(list(names))
    T = umeyama(src, pts, scale=True)
    return T, float(np.sqrt(np.mean(np.sum((T.apply(src) - pts) ** 2, axis=1))))


def check_sides(proto, names: tuple[str, ...], pts: np.ndarray, rms: float) -> None:
    """Refuse landmarks whose ``_R``/``_L`` names are swapped; warn on a poor landmark fit.

    A rotation cannot map a face onto its mirror image, so swapped sides leave a landmark RMS of
    centimetres after the similarity, and the same points with the sides swapped back fit well.

    Raises
    ------
    InputError
        The landmarks fit the prototype far better with ``_R`` and ``_L`` exchanged, or not at
        all (RMS above :data:`BAD_LANDMARK_RMS_MM`).
    """
    if rms <= SUSPECT_LANDMARK_RMS_MM:
        return
    swapped = tuple(sided_partner(n) or n for n in names)
    if swapped != tuple(names):
        _, rms_sw = _landmark_similarity(proto, swapped, pts)
        if rms_sw < 0.5 * rms and rms_sw <= SUSPECT_LANDMARK_RMS_MM:
            raise InputError(f"the landmarks fit the prototype with _R and _L swapped (RMS {rms:.0f} mm as named, "
                             f"{rms_sw:.0f} mm swapped): _R/_L are the subject's own right/left; fix the names, or, if "
                             "the scan itself is mirrored (one axis reversed, as a left-handed export writes it), "
                             "mirror the scan and its landmarks back")
    if rms > BAD_LANDMARK_RMS_MM:
        raise InputError(f"the landmarks do not match the prototype's (RMS {rms:.0f} mm after the best "
                         "similarity): check that each name labels the right point")
    log.warning("the landmarks fit the prototype poorly (RMS %.0f mm after scaling): check that the names "
                "match the points", rms)


_check_sides = check_sides


def _units_hint(scan_points: np.ndarray, landmarks: np.ndarray) -> str:
    """The end of the "landmarks far off the scan" message: what to check, naming the units when the
    scan is far smaller than the landmarks' spread (a scan in m or cm with landmarks in mm; landmarks
    in other units than the prototype already fail the alignment's scale check)."""
    scan_mm = float(np.linalg.norm(np.ptp(scan_points, axis=0)))
    lm_mm = float(np.linalg.norm(np.ptp(landmarks, axis=0)))
    if lm_mm > 0 and scan_mm < _SCAN_SMALLER_THAN_LANDMARKS * lm_mm:
        return (f"the scan is {scan_mm:.3g} across and its landmarks {lm_mm:.3g}, so the scan file is probably in "
                "other units than the landmark file (--units applies to both files); convert one of them")
    return "check the landmark file and units"


def _normals_point_inward(skin, T: Similarity, scan: ScanIndex, *, n: int = 2000, within_mm: float = 5.0) -> bool:
    """Whether most of the scan's normals near the aligned prototype face point opposite to its (outward) normals.

    Compares the normals at the closest scan points of an evenly spaced sample of the prototype's face
    vertices (placed by ``T``, within ``within_mm``); only pairs that clearly agree or clearly disagree
    (more than 60° from perpendicular) count.
    """
    if scan.normals is None:
        return False
    idx = np.flatnonzero(skin.face_region & ~skin.boundary)
    idx = idx[:: max(1, len(idx) // n)]
    x = T.apply(skin.vertices[idx])
    nm = vertex_normals(skin.vertices, skin.faces)[idx] @ T.rotation.T
    d, j = scan.tree.query(x, workers=query_workers(len(x)), distance_upper_bound=within_mm)
    ok = np.isfinite(d)
    if ok.sum() < 50:
        return False
    cos = np.einsum("ij,ij->i", nm[ok], scan.normals[j[ok]])
    return int((cos < -0.5).sum()) > int((cos > 0.5).sum())


@dataclass(frozen=True, eq=False)
class _PoseSearch:
    """A pose search of the prototype on a scan without landmarks, and how to score a pose on it."""

    result: Any
    samples: np.ndarray
    normals: np.ndarray
    view: ScanIndex

    @classmethod
    def run(cls, skin, scan: ScanIndex, rng: np.random.Generator, *,
            hidden: np.ndarray | None = None) -> _PoseSearch:
        """Search the pose (:func:`anatoface.align.search_pose`) on a coarse view of ``scan``
        with a sample of the face vertices that are not ``hidden``."""
        idx = face_sample(skin, rng, n=POSE_SEARCH_SAMPLES, hidden=hidden)
        view = scan.thinned(POSE_SEARCH_VOXEL_MM)
        if view.normals is None:
            view = dataclasses.replace(view, normals=view.normals_at(np.arange(len(view.points))))
        src, src_n = skin.vertices[idx], vertex_normals(skin.vertices, skin.faces)[idx]
        try:
            res = search_pose(src, src_n, view.points, view.normals, tree=view.tree, oriented=view.oriented,
                              extra_starts=(Similarity(),))
            if res.score < POOR_POSE and view.oriented:  # a mesh wound the other way round: normals inwards
                flip = turned(view)
                res2 = search_pose(src, src_n, flip.points, flip.normals, tree=flip.tree, oriented=True,
                                   extra_starts=(Similarity(),))
                if res2.score > res.score:
                    res, view = res2, flip
        except FitError as exc:
            raise InputError(f"{_NO_LANDMARKS_HINT[True]}: {exc}") from None
        return cls(res, src, src_n, view)

    def score(self, T: Similarity) -> float:
        """:func:`anatoface.align.pose_score` of ``T`` on the search's view of the scan."""
        return pose_score(T, self.samples, self.normals, self.view.tree, self.view.normals,
                          oriented=self.view.oriented)

    def warn_if_doubtful(self, score: float) -> None:
        """Warn when the chosen pose fits too little of the face, or another orientation nearly as well."""
        if score < POOR_POSE:
            log.warning("without landmarks the best pose found fits only %.0f%% of the prototype's face to the scan "
                        "(is it a face scan, in mm?); check preview.png, or give landmarks", 100 * score)
        elif self.result.runner_up > AMBIGUOUS_POSE * score:
            log.warning("without landmarks the scan's pose is ambiguous (the chosen orientation fits %.0f%% of "
                        "the face, another %.0f%%); check preview.png, or give landmarks", 100 * score,
                        100 * self.result.runner_up)
