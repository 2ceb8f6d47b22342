"""The reconstruction pipeline: scan + landmarks → fitted prototype skin (and later layers).

``reconstruct`` aligns the prototype to the scan (landmark similarity, robust rigid
ICP), fits the skin mass-spring-damper system coarse-to-fine and measures the result.

References
----------
Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based human face reconstruction
using multi-layer deformation. WSCG 2005.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .align import IcpResult, Similarity, landmark_warp, rigid_icp, symmetrise_landmarks, umeyama
from .errors import AnatofaceError, FitError, InputError
from .mesh import MeshClosestPoint, check_mesh, unfold
from .sides import sided_partner
from .skin.correspond import ScanIndex, model_to_scan
from .skin.fit import FitParams, Level, Progress, fit_skin
from .skin.forces import build_features
from .skin.model import SkinModel

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """Result of :func:`reconstruct`.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
        Fitted skin in the scan frame, prototype vertex order.
    faces : (F, 3) int64
        Prototype skin triangles.
    status : (V,) int8
        1 data-attached, 0 interpolated (followed the elastic skin only).
    transform : (4, 4) float64
        Similarity prototype → scan frame.
    prototype_vertices : (V, 3) float64, mm
        The similarity-aligned prototype skin (before the landmark warp and the fit).
    landmark_names : tuple of str
        Landmarks used, in order.
    landmarks_scan : (K, 3) float64, mm
        The scan landmarks the fit used: as given, or moved onto the scan surface where they lay
        within ``FitParams.snap_landmarks_mm`` of it (``report["alignment"]["landmarks_snapped_mm"]``).
    landmarks_model : (K, 3) float64, mm
        Fitted skin's landmark vertices.
    stages : dict
        Per stage: ``{"iterations": int, "seconds": float, ...}``.
    report : dict
        ``scan_to_model_mm`` (median, rms, p95, n over the overlap), ``landmark_residuals_mm``
        (per name), ``coverage`` (share of skin vertices with data, overall and face region),
        ``converged`` (the final fit stage converged before its iteration cap), ``stages_at_cap``
        (the stages that stopped at it: the stiff early ones may, harmlessly), ``seconds``.
    params : FitParams
    layers : dict
        Extra layers added by later pipeline steps (skull, muscles).
    """

    vertices: np.ndarray
    faces: np.ndarray
    status: np.ndarray
    transform: np.ndarray
    prototype_vertices: np.ndarray
    landmark_names: tuple[str, ...]
    landmarks_scan: np.ndarray
    landmarks_model: np.ndarray
    stages: dict
    report: dict
    params: FitParams
    layers: dict = field(default_factory=dict)

    def to_bundle(self, *, meta: Mapping[str, Any] | None = None):
        """The result as a :class:`anatoface.model.ModelBundle`."""
        from . import __version__
        from .model import ModelBundle
        from .prototype import load_prototype

        skin = load_prototype().skin
        m = {"anatoface_version": __version__, "params": self.params.to_dict()}
        if meta:
            m.update(meta)
        kw: dict[str, Any] = {}
        if "skull_vertices" in self.layers:
            kw["skull_vertices"] = self.layers["skull_vertices"]
            kw["skull_faces"] = self.layers.get("skull_faces")
        if "muscles" in self.layers:
            kw["muscles"] = self.layers["muscles"]
            m["muscles_frame"] = "scan"
        return ModelBundle(
            skin_vertices=self.vertices, skin_faces=self.faces, ict_index=skin.ict_index,
            status=self.status.astype(np.int8), transform=self.transform,
            prototype_vertices=self.prototype_vertices, skin_uv=skin.uv,
            landmark_names=list(self.landmark_names), landmarks_scan=self.landmarks_scan,
            landmarks_model=self.landmarks_model, report=self.report, meta=m, **kw)


def _scan_arrays(scan: Any) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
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


def _landmarks(landmarks: Mapping[str, Any] | None, known: Mapping[str, int]
               ) -> tuple[tuple[str, ...], np.ndarray]:
    if landmarks is None:
        return (), np.zeros((0, 3))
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
    return tuple(names), np.asarray(pts)


def _face_sample(skin, rng: np.random.Generator, n: int = 3000, *, hidden: np.ndarray | None = None) -> np.ndarray:
    """Up to ``n`` face-region skin vertices off the border (and not ``hidden``), sorted: the rigid fits' sample."""
    keep = skin.face_region & ~skin.boundary
    if hidden is not None:
        keep &= ~hidden
    idx = np.flatnonzero(keep)
    return idx if len(idx) <= n else np.sort(rng.choice(idx, size=n, replace=False))


def _unseen(proto, params: FitParams) -> np.ndarray | None:
    """Skin vertices no scanner sees, left out of every match with the scan: the nostril linings
    (unless ``params.nostril_data``; ADR 008)."""
    return None if params.nostril_data else proto.nostril_lining


def _normals_point_inward(skin, T: Similarity, scan: ScanIndex, *, n: int = 2000, within_mm: float = 5.0) -> bool:
    """Whether most of the scan's normals near the aligned prototype face point opposite to its (outward) normals.

    Compares the normals at the closest scan points of an evenly spaced sample of the prototype's face
    vertices (placed by ``T``, within ``within_mm``); only pairs that clearly agree or clearly disagree
    (more than 60° from perpendicular) count.
    """
    from .mesh import vertex_normals

    if scan.normals is None:
        return False
    idx = np.flatnonzero(skin.face_region & ~skin.boundary)
    idx = idx[:: max(1, len(idx) // n)]
    x = T.apply(skin.vertices[idx])
    nm = vertex_normals(skin.vertices, skin.faces)[idx] @ T.rotation.T
    d, j = scan.tree.query(x, workers=-1, distance_upper_bound=within_mm)
    ok = np.isfinite(d)
    if ok.sum() < 50:
        return False
    cos = np.einsum("ij,ij->i", nm[ok], scan.normals[j[ok]])
    return int((cos < -0.5).sum()) > int((cos > 0.5).sum())


def _turned(scan: ScanIndex) -> ScanIndex:
    """``scan`` with its normals reversed."""
    return scan if scan.normals is None else dataclasses.replace(scan, normals=-scan.normals)


#: landmark RMS (mm) after the similarity above which the landmark names are questioned (a warning),
#: and above which they are refused: correct landmarks on real faces, expressions included, fit the
#: prototype's to a few mm (report.json's landmark_rms_mm: 2.0 mm for DemoFace with MeshMonk's five points,
#: 4.0 mm for `anatoface demo`)
SUSPECT_LANDMARK_RMS_MM = 8.0
BAD_LANDMARK_RMS_MM = 15.0


def _landmark_similarity(proto, names, pts: np.ndarray) -> tuple[Similarity, float]:
    """Similarity from the prototype's landmarks ``names`` to ``pts`` (Umeyama) and its RMS residual (mm)."""
    src = proto.landmark_positions(list(names))
    T = umeyama(src, pts, scale=True)
    return T, float(np.sqrt(np.mean(np.sum((T.apply(src) - pts) ** 2, axis=1))))


def _check_sides(proto, names: tuple[str, ...], pts: np.ndarray, rms: float) -> None:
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
    d, i = scan.tree.query(pts, workers=-1)
    near = d <= limit_mm
    if not near.any():
        return pts.copy(), moved
    n = scan.normals_at(i[near])
    off = np.einsum("ij,ij->i", pts[near] - scan.points[i[near]], n)
    out = pts.copy()
    out[near] = pts[near] - off[:, None] * n
    moved[near] = np.abs(off)
    return out, moved


#: a scan smaller than this share of its landmarks' extent cannot hold them: other units than the landmarks
_SCAN_SMALLER_THAN_LANDMARKS = 0.3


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


def _align(proto, scan: ScanIndex, names: tuple[str, ...], pts: np.ndarray, params: FitParams,
           rng: np.random.Generator) -> tuple[Similarity, dict]:
    skin = proto.skin
    info: dict[str, Any] = {}
    if names:
        T, info["landmark_rms_mm"] = _landmark_similarity(proto, names, pts)
        d, _ = scan.tree.query(pts, workers=-1)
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
            if (far.sum() * 2 > len(names) or (~far).sum() < 3
                    or (d > 5 * params.max_landmark_distance_mm).any()):
                raise InputError(f"landmarks far off the scan: {bad}; {_units_hint(scan.points, pts)}")
            log.warning("landmarks away from the scan data (kept; the scan may miss that region): %s", bad)
            info["landmarks_off_scan"] = {n: float(dd) for n, dd, f in zip(names, d, far, strict=True) if f}
    else:
        T = Similarity()
        info["landmark_rms_mm"] = None
    starts = [T]
    pose = None
    if not names and params.pose_search:
        pose = _PoseSearch.run(skin, scan, rng, hidden=_unseen(proto, params))
        starts = [t for _, t in pose.result.ranked[:POSE_FINALISTS]]
        info["pose_search"] = {"score": pose.result.score, "runner_up": pose.result.runner_up,
                               "candidates": pose.result.candidates}
    if params.icp or not names:
        idx = _face_sample(skin, rng, hidden=_unseen(proto, params))
        anchors = None
        if names and params.icp_landmark_weight > 0:
            anchors = (proto.landmark_positions(list(names)), pts, params.icp_landmark_weight)
        maxd = params.max_distance_mm if names else 4 * params.max_distance_mm

        def settle(T0: Similarity) -> IcpResult:
            res = rigid_icp(skin.vertices[idx], scan.points, init=T0, target_normals=scan.normals,
                            tree=scan.tree, iterations=params.icp_iterations, trim=params.icp_trim,
                            huber_mm=params.huber_mm, max_distance_mm=maxd, scale=False,
                            anchors=anchors)
            if not names:  # no landmarks to fix the scale: refine it once the pose is right
                res2 = rigid_icp(skin.vertices[idx], scan.points, init=res.transform, target_normals=scan.normals,
                                 tree=scan.tree, iterations=params.icp_iterations, trim=params.icp_trim,
                                 huber_mm=params.huber_mm, max_distance_mm=params.max_distance_mm, scale=True)
                res = IcpResult(res2.transform, res.iterations + res2.iterations, res2.rms_mm,
                                res2.inlier_fraction, res2.converged)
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
        T = res.transform
    return T, info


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
#: identity prior: face-region vertices in its data term, its closest-point distance limit (mm; the
#: skin fit's own ``max_distance_mm`` when smaller), and the matched count below which it warns
IDENTITY_SAMPLES = 3000
IDENTITY_MAX_DISTANCE_MM = 5.0
IDENTITY_MIN_MATCHED = 200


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
        from .align import search_pose
        from .mesh import vertex_normals

        idx = _face_sample(skin, rng, n=POSE_SEARCH_SAMPLES, hidden=hidden)
        view = scan.thinned(POSE_SEARCH_VOXEL_MM)
        if view.normals is None:
            view = dataclasses.replace(view, normals=view.normals_at(np.arange(len(view.points))))
        src, src_n = skin.vertices[idx], vertex_normals(skin.vertices, skin.faces)[idx]
        try:
            res = search_pose(src, src_n, view.points, view.normals, tree=view.tree, oriented=view.oriented,
                              extra_starts=(Similarity(),))
            if res.score < POOR_POSE and view.oriented:  # a mesh wound the other way round: normals inwards
                turned = _turned(view)
                res2 = search_pose(src, src_n, turned.points, turned.normals, tree=turned.tree, oriented=True,
                                   extra_starts=(Similarity(),))
                if res2.score > res.score:
                    res, view = res2, turned
        except FitError as exc:
            raise InputError(f"{_NO_LANDMARKS_HINT[True]}: {exc}") from None
        return cls(res, src, src_n, view)

    def score(self, T: Similarity) -> float:
        """:func:`anatoface.align.pose_score` of ``T`` on the search's view of the scan."""
        from .align import pose_score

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


def _layer_step(proto, x: np.ndarray, T: Similarity, progress: Progress | None, stages: dict, report: dict) -> dict:
    """Adapt the layers to the fitted skin ``x``; records the stage and the tissue depths in ``stages``/``report``."""
    t0 = time.perf_counter()
    if progress is not None:
        progress("layers", 0, 1, {})
    layers = _adapt_layers(proto, x, T)
    if progress is not None:
        progress("layers", 1, 1, {})
    if layers:
        stages["layers"] = {"iterations": 0, "seconds": time.perf_counter() - t0}
        if "depth_stats" in layers:
            report["tissue_depth"] = layers["depth_stats"]
    return layers


def _anchor_full(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = np.repeat(idx[:, None], 3, axis=1)
    b = np.zeros((len(idx), 3))
    b[:, 0] = 1.0
    return f, b


def _adapt_layers(proto, fitted: np.ndarray, T: Similarity) -> dict:
    """Adapt the muscle and skull layers to the fitted skin (:func:`anatoface.muscles.adapt.adapt_model`).

    The adaptation works in the prototype frame: the fitted skin is mapped back with
    ``T⁻¹``; the adapted skull and muscle layer are returned in the scan frame, like the
    skin (``MuscleSet.transformed`` applies the similarity to points, directions and lengths).
    """
    from .muscles import MuscleSet
    from .muscles.adapt import adapt_model

    try:
        out = adapt_model(proto, T.inverse().apply(fitted))
    except AnatofaceError as exc:
        log.warning("layer adaptation skipped: %s", exc)
        return {}
    layers = out.as_dict()
    if layers.get("skull_vertices") is not None:
        layers["skull_vertices"] = T.apply(layers["skull_vertices"])
    if layers.get("muscles") is not None:
        # every layer of the bundle lives in the scan frame, like the fitted skin
        layers["muscles"] = MuscleSet.from_dict(layers["muscles"]).transformed(T.matrix).to_dict()
    return layers


def reconstruct(scan: Any, landmarks: Mapping[str, Any] | None, *, params: FitParams | None = None,
                progress: Progress | None = None, adapt_layers: bool = True,
                rng: np.random.Generator | int | None = 0, template: np.ndarray | None = None,
                contours: Mapping[str, Any] | None = None,
                contour_weights: Mapping[str, Any] | None = None) -> Reconstruction:
    """Fit the prototype skin to a range scan.

    Parameters
    ----------
    scan : Scan, (vertices, faces) pair, or (N, 3) array
        The scan in mm: an :class:`anatoface.io.scans.Scan` (anything with ``vertices``,
        ``faces`` and optionally ``normals``), a ``(vertices (N, 3), faces (F, 3) or None)``
        pair, or a bare point cloud.
    landmarks : dict of str to (3,) array_like, mm, or None
        Scan positions of prototype landmarks (any subset of ≥ 3 of the 23 names;
        entries with NaN are skipped). ``None``: the pose is searched (``FitParams.pose_search``:
        every axis-aligned orientation, multi-start ICP; the report's ``alignment.pose_search``
        scores it), rigid ICP with scale aligns the prototype, and a second fit starts from the
        first one's landmark vertices (``FitParams.landmark_free_refit``); the scan must be in mm.
    params : FitParams, optional
    progress : callable, optional
        ``progress(stage, iteration, cap, info)``; stage ``'align'``, the fit stages and ``'layers'``.
    adapt_layers : bool
        Adapt the muscle and skull layers to the fitted skin (skipped with a warning when
        the adaptation fails on a degenerate fit).
    rng : Generator or int, optional
        Seed for subsampling.
    template : (V, 3) float64, mm, optional
        A skin shape in the prototype's topology and vertex order to fit instead of the
        prototype's own: the mean face of a population (``anatoface stats``), or an earlier
        fit of the same person. Any frame (it is moved rigidly onto the prototype first). The
        fit starts from it and its elastic forces hold its tangential layout, so faces fitted
        from one template share its layout; the muscle and skull layers are still adapted from
        the prototype. ``report['template']`` says how far it lies from the prototype. Not with
        the identity prior (``identity_modes``), which models faces from the prototype's own.
    contours : dict of str to (P, 3) array_like, mm, optional
        Scan points on feature lines, keyed by the iBUG-68 contour names
        (:data:`anatoface.prototype.ibug68.IBUG68_CONTOURS`: ``upper_lid_R``, ``upper_lip_outer``,
        ``jaw``, ...): each holds the skin's contour across the line and lets it slide along it
        (:mod:`anatoface.skin.contours`). Needs ``landmarks``.
    contour_weights : dict of str to (P,) array_like, optional
        Confidence of each contour point in [0, 1] (default 1).

    Returns
    -------
    Reconstruction

    Raises
    ------
    InputError
        Empty scan, NaN points, fewer than 3 landmarks, unknown landmark names,
        landmarks far off the scan (most of them, or all but two; a minority off the scan is
        kept with a warning in ``report['alignment']``), scale implying other units, a
        ``template`` of the wrong shape or size or that is no face in the prototype's topology.
    FitError
        Degenerate landmarks (``DEGENERATE_INPUT``), no data found (``INSUFFICIENT_DATA``),
        divergence (``NON_CONVERGENCE``).

    Examples
    --------
    >>> from anatoface.prototype import load_prototype          # doctest: +SKIP
    >>> p = load_prototype()                                    # doctest: +SKIP
    >>> lm = dict(zip(p.landmarks, p.landmark_positions()))     # doctest: +SKIP
    >>> r = reconstruct((p.skin.vertices, p.skin.faces), lm)    # doctest: +SKIP
    >>> float(abs(r.vertices - p.skin.vertices).max()) < 0.1    # doctest: +SKIP
    True
    """
    params = params if params is not None else FitParams()
    if not isinstance(params, FitParams):
        raise InputError(f"params should be a FitParams, got {type(params).__name__}")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    tmpl = None if template is None else _template(template, params)
    if contours is not None and landmarks is None:
        raise InputError("contour constraints need landmarks (the alignment starts from them); pass landmarks too")
    if landmarks is None and params.landmark_free_refit:
        return _refit_from_first_fit(scan, params, progress, adapt_layers, rng, tmpl)
    return _reconstruct(scan, landmarks, params, progress, adapt_layers, rng, template=tmpl,
                        contours=None if contours is None else (contours, contour_weights))


#: a template further than this from the prototype (RMS over the skin, mm, after a similarity
#: alignment) is taken for another mesh in the same vertex count; the fit benchmark's 12 ICT identities lie
#: 3.5–6.1 mm from it
TEMPLATE_MAX_RMS_MM = 25.0
#: template size (centroid size) relative to the prototype's outside which it is taken for other units
TEMPLATE_SIZE_RANGE = (0.5, 2.0)


@dataclass(frozen=True, eq=False)
class _Template:
    """A checked template: the prototype with the template's skin (prototype frame), and its report."""

    prototype: Any
    info: dict


def validate_template(vertices: Any, params: FitParams | None = None) -> dict:
    """Check a fit template as :func:`reconstruct` does; how far it lies from the prototype.

    Parameters
    ----------
    vertices : (V, 3) array_like, mm
    params : FitParams, optional
        The fit's parameters (the identity prior does not combine with a template).

    Returns
    -------
    dict
        ``rms_from_prototype_mm`` (after a similarity alignment), ``size_to_prototype``,
        ``max_from_prototype_mm`` (after a rigid one): ``report['template']`` of the fit.

    Raises
    ------
    InputError
        Wrong shape, NaN, other units, not a face in the prototype's vertex order.
    """
    return dict(_template(vertices, params if params is not None else FitParams()).info)


def _template(vertices: Any, params: FitParams) -> _Template:
    """Check a user's template and move it rigidly onto the prototype (see :func:`reconstruct`)."""
    from .prototype import load_prototype

    proto = load_prototype()
    ref = proto.skin.vertices
    try:
        t = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("template: not an array of vertex positions") from None
    if t.shape != ref.shape:
        raise InputError(f"template: should have the prototype's {len(ref)} vertices, in its order (shape "
                         f"{ref.shape}), shape is {t.shape}")
    if not np.isfinite(t).all():
        raise InputError(f"template: {int((~np.isfinite(t).all(axis=1)).sum())} vertices are NaN or infinite")
    if params.identity_modes > 0:
        raise InputError("template: the identity prior (identity_modes) models faces from the prototype's own "
                         "shape and does not combine with a template; set identity_modes = 0")
    size = float(np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean()) / np.sqrt(((ref - ref.mean(0)) ** 2).sum(1).mean()))
    if not TEMPLATE_SIZE_RANGE[0] < size < TEMPLATE_SIZE_RANGE[1]:
        raise InputError(f"template: {size:.3g} times the prototype's size; it should be in mm")
    rigid = umeyama(t, ref, scale=False)
    tp = rigid.apply(t)
    sim = umeyama(tp, ref, scale=True)
    rms = float(np.sqrt(np.mean(np.sum((sim.apply(tp) - ref) ** 2, axis=1))))
    if rms > TEMPLATE_MAX_RMS_MM:
        raise InputError(f"template: {rms:.0f} mm RMS from the prototype after alignment; it should be a face in "
                         "the prototype's topology and vertex order (an anatoface skin)")
    info = {"rms_from_prototype_mm": rms, "size_to_prototype": size,
            "max_from_prototype_mm": float(np.linalg.norm(tp - ref, axis=1).max())}
    return _Template(proto.with_template(tp), info)


def _refit_from_first_fit(scan: Any, params: FitParams, progress: Progress | None, adapt_layers: bool,
                          rng: np.random.Generator, template: _Template | None = None) -> Reconstruction:
    """A fit without landmarks, then a second one from the first one's landmark vertices.

    The second fit warps its rest shape to those estimated landmarks, as a fit with landmarks
    does, so the elastic forces keep the layout the first fit found instead of pulling it back
    to the prototype's proportions; it puts no landmark forces on the full level
    (``fine_feature_scale`` 0), so the data alone decide there. The report keeps the first
    fit's alignment and stages (``first-…``) and lists no landmark residuals (there were no
    landmarks to miss).
    """
    from .prototype import load_prototype

    t_all = time.perf_counter()

    def first_progress(stage: str, it: int, cap: int, info: dict) -> None:
        if progress is not None:
            progress(f"first-{stage}", it, cap, info)

    t0 = time.perf_counter()
    indexes = _scan_indexes(scan, params, rng)  # both fits query the same scan
    index_s = time.perf_counter() - t0
    # the first fit keeps its tangential relaxation: it places the landmark vertices the second fit
    # starts from better (without it 2.08 / 5.24 mm against 2.04 / 5.10 mean / p95 on bench_fit's 8
    # cases, method anatoface_no_landmarks, 2026-12-22)
    first = _reconstruct(scan, None, params, first_progress, False, rng, indexes, template=template)
    first.stages["index"]["seconds"] += index_s
    proto = load_prototype()

    def keep_first() -> Reconstruction:
        stages, report = dict(first.stages), dict(first.report)
        layers = {}
        if adapt_layers:
            layers = _layer_step(proto, first.vertices, Similarity.from_matrix(first.transform), progress, stages,
                                 report)
        report["stages"] = stages
        report["seconds"] = time.perf_counter() - t_all
        return dataclasses.replace(first, stages=stages, report=report, layers=layers)

    pose = first.report["alignment"].get("pose_search")
    if pose is not None and pose["score"] < POOR_POSE:  # warned already: no face to refine
        return keep_first()
    estimated = {n: first.vertices[i] for n, i in proto.landmarks.items()}
    turned = bool(first.report["alignment"].get("scan_normals_turned"))
    if turned:  # found (and warned about) by the first fit: the second starts from outward normals
        indexes = (_turned(indexes[0]), _turned(indexes[1]))
    try:
        second = _reconstruct(scan, estimated, params.replace(fine_feature_scale=0.0), progress, adapt_layers, rng,
                              indexes, template=template)
    except AnatofaceError as exc:
        log.warning("the second fit, from the landmarks the first fit estimated, failed (%s); keeping the first", exc)
        return keep_first()
    report = dict(second.report)
    align = {k: v for k, v in second.report["alignment"].items()
             if k not in ("landmark_rms_mm", "landmarks_snapped_mm", "landmarks_off_scan")}
    report["alignment"] = {**align, "landmarks": "none given: estimated by a first fit without landmarks",
                           "first_fit": first.report["alignment"]}
    if turned:
        report["alignment"]["scan_normals_turned"] = True
    if pose is not None:
        report["alignment"]["pose_search"] = pose
    report["landmark_residuals_mm"] = {}
    report["landmark_residual_mean_mm"] = None
    stages = {**{f"first-{k}": v for k, v in first.stages.items()}, **second.stages}
    report["stages"] = stages
    report["seconds"] = time.perf_counter() - t_all
    return dataclasses.replace(second, landmark_names=(), landmarks_scan=np.zeros((0, 3)),
                               landmarks_model=np.zeros((0, 3)), stages=stages, report=report)


def _scan_indexes(scan: Any, params: FitParams, rng: np.random.Generator) -> tuple[ScanIndex, ScanIndex]:
    """The scan indexed with every point (final correspondences, report) and thinned (alignment, fit iterations)."""
    v, f, n = _scan_arrays(scan)
    index = ScanIndex.build(v, f, n, rng=rng)
    return index, index.thinned(params.scan_thinning_mm)


def _reconstruct(scan: Any, landmarks: Mapping[str, Any] | None, params: FitParams, progress: Progress | None,
                 adapt_layers: bool, rng: np.random.Generator,
                 indexes: tuple[ScanIndex, ScanIndex] | None = None, *,
                 template: _Template | None = None, contours: tuple | None = None) -> Reconstruction:
    """:func:`reconstruct` in one fit (with the given landmarks, or none); ``indexes`` from :func:`_scan_indexes`.

    With a ``template`` the fit (alignment, rest shapes, levels) uses the template's skin; the
    prototype's stays the reference of the layers and of ``prototype_vertices``.
    """
    from .prototype import load_prototype

    t_all = time.perf_counter()
    stages: dict[str, dict] = {}

    t0 = time.perf_counter()
    base = load_prototype()
    proto = base if template is None else template.prototype
    skin = proto.skin
    names, pts = _landmarks(landmarks, proto.landmarks)
    index, fit_index = indexes if indexes is not None else _scan_indexes(scan, params, rng)
    pts, snapped = snap_landmarks(index, pts, params.snap_landmarks_mm)
    stages["index"] = {"iterations": 0, "seconds": time.perf_counter() - t0}

    t0 = time.perf_counter()
    if progress is not None:
        progress("align", 0, 1, {})
    T, ainfo = _align(proto, fit_index, names, pts, params, rng)
    if fit_index.oriented and _normals_point_inward(skin, T, fit_index):
        log.warning("the scan's normals point into the head (its triangles are wound the other way round); "
                    "they were turned outwards for the fit")
        index, fit_index = _turned(index), _turned(fit_index)
        ainfo["scan_normals_turned"] = True
    if names:
        ainfo["landmarks_snapped_mm"] = {nm: float(m) for nm, m in zip(names, snapped, strict=True)}
    if names and params.landmark_symmetry > 0:
        # noise is independent on the two sides, faces nearly symmetric: part of the asymmetry goes
        sym = symmetrise_landmarks(names, pts, T, params.landmark_symmetry)
        sym, _ = snap_landmarks(index, sym, params.snap_landmarks_mm)  # back onto the surface
        ainfo["landmarks_symmetrised_mm"] = {nm: float(m) for nm, m in
                                             zip(names, np.linalg.norm(sym - pts, axis=1), strict=True)}
        pts = sym
    stages["align"] = {"iterations": int(ainfo.get("icp_iterations", 0)), "seconds": time.perf_counter() - t0}
    if progress is not None:
        progress("align", 1, 1, {})

    t0 = time.perf_counter()
    lm_idx = np.array([proto.landmarks[nm] for nm in names], dtype=np.int64)
    rest_full = T.apply(skin.vertices)
    aligned = rest_full
    identity_disp = None
    if params.identity_modes > 0:  # the morphable model's layout for the scan's shape, then the warp
        identity_disp = _identity_displacement(proto, T, aligned, fit_index, lm_idx, pts, params, rng, ainfo)
        rest_full = aligned + identity_disp
    warp = None
    if params.landmark_warp and names:
        warp = landmark_warp(rest_full[lm_idx], pts, smoothing=params.landmark_warp_smoothing,
                             falloff_mm=params.landmark_warp_falloff_mm)
        if warp is not None:
            before = rest_full
            rest_full = warp(rest_full)
            ainfo["landmark_warp_max_mm"] = float(np.linalg.norm(rest_full - before, axis=1).max())
    full_model = SkinModel.from_mesh(rest_full, skin.faces, density=params.density)
    a_ref = float(full_model.masses.mean())
    full_feat = None
    if names:
        af, ab = _anchor_full(lm_idx)
        full_feat = build_features(full_model, af, ab, pts, names, q_ref=params.q_ref, adjacency=skin.adjacency)
    ccont = fcont = None
    if contours is not None:  # contour constraints (issue 29): (points, weights) per iBUG-68 contour
        from .skin.contours import prototype_contours

        ccont, fcont = prototype_contours(proto, contours[0], weights=contours[1])
    # the nostril linings take no data (FitParams.nostril_data): no scanner sees into a nostril
    unseen = _unseen(proto, params)
    eligible = None if unseen is None else ~unseen
    levels = []
    upsample: Callable | None = None
    if params.levels in ("coarse+full", "coarse"):
        coarse = proto.coarse
        cv = T.apply(coarse.vertices)
        if identity_disp is not None:  # the displacement of the nearest full-level vertex
            cv = cv + identity_disp[proto.coarse_nearest]
        if warp is not None:
            cv = warp(cv)
        cm = SkinModel.from_mesh(cv, coarse.faces, density=params.density)
        cfeat = None
        if names:
            ratio = full_model.mean_edge_length / cm.mean_edge_length
            qc = int(max(0, round(params.q_ref * ratio)))
            cfeat = build_features(cm, coarse.faces[coarse.fine_face[lm_idx]], coarse.fine_bary[lm_idx], pts,
                                   names, q_ref=qc)
        levels.append(Level("coarse", cm, cfeat, cm.masses / a_ref,
                            tol_scale=cm.mean_edge_length / full_model.mean_edge_length,
                            eligible=None if eligible is None else eligible[proto.coarse_nearest], contours=ccont))
        Tinv = T.inverse()

        def upsample(xc: np.ndarray) -> np.ndarray:
            return T.apply(coarse.upsample(Tinv.apply(xc)))
        x0 = cm.rest
    if params.levels in ("coarse+full", "full"):
        levels.append(Level("full", full_model, full_feat, full_model.masses / a_ref, eligible=eligible,
                            contours=fcont))
        if params.levels == "full":
            x0 = full_model.rest
    stages["setup"] = {"iterations": 0, "seconds": time.perf_counter() - t0}

    res = fit_skin(levels, fit_index, x0, params=params, upsample=upsample, progress=progress, rng=rng)
    for s in res.stages:
        stages[s.name] = {"iterations": s.iterations, "steps": s.steps, "seconds": s.seconds,
                          "converged": s.converged, "residual_mm": s.residual_mm}
    x = res.vertices
    if params.slide_iterations > 0 and params.levels != "coarse":
        x = _slide(base, full_model, x, fit_index, full_feat, eligible, a_ref, params, progress, stages)

    t0 = time.perf_counter()
    nrm = full_model.normals(x)
    corr = model_to_scan(index, x, nrm, max_distance_mm=params.max_distance_mm, max_angle_deg=params.max_angle_deg,
                         huber_mm=params.huber_mm, point_to_plane=params.point_to_plane,
                         reject_boundary=params.reject_boundary, rim_tolerance_mm=params.rim_tolerance_mm,
                         eligible=eligible)
    status = (corr.weight > 0).astype(np.int8)
    if params.fill_unobserved and status.any() and not status.all():
        x = biharmonic_fill(x, rest_full, skin.adjacency, fixed=(status > 0) | np.isin(np.arange(len(x)), lm_idx))
    folds = None
    # the aligned prototype: the reference of the unfolding and of the bundle (a template's own skin may fold
    # a few tiny triangles, as the ICT modes do at the mouth corners and eyelids; the prototype has none, so
    # every model is fold-free whatever its template)
    aligned_prototype = aligned if template is None else T.apply(base.skin.vertices)
    if params.unfold:
        x, n_folds, n_left = unfold(x, aligned_prototype, skin.faces)
        folds = {"unfolded_triangles": n_folds, "flipped_triangles": n_left}
        if n_left:
            log.warning("%d of the %d triangles the fit turned over could not be turned back; they are folded "
                        "in the model", n_left, n_folds)
    report = _report(index, x, skin, status, names, pts, lm_idx, params, rng)
    if fcont is not None:  # contour constraints (issue 29): how far each contour's points stay across it
        across = np.abs(fcont.residual_mm(x, full_model.normals(x)))
        own = fcont.point_contour
        report["contours"] = {nm: {"points": int((own == k).sum()), "across_mm": float(across[own == k].mean())}
                              for k, nm in enumerate(fcont.names)}
    if folds is not None:
        report.update(folds)
    report["alignment"] = {"scale": T.scale, **ainfo}
    if template is not None:
        report["template"] = dict(template.info)
    report["converged"] = bool(res.converged)
    if not res.converged:
        # on noisy or sparse scans this is mostly the noise floor: the residual jitters and more
        # iterations slide the skin along the scan rather than bring it closer (selfcheck_skin seed 3)
        log.warning("the last fit stage (%s) stopped at its iteration cap (%d) before converging (residual %.3f "
                    "mm); on a noisy or sparse scan that is often its noise floor. If preview.png shows the skin "
                    "short of the scan, a larger max_iterations (--max-iterations) lets it settle",
                    res.stages[-1].name, params.max_iterations, res.stages[-1].residual_mm)
    report["stages_at_cap"] = list(res.capped_stages)
    stages["report"] = {"iterations": 0, "seconds": time.perf_counter() - t0}

    layers = _layer_step(base, x, T, progress, stages, report) if adapt_layers else {}
    report["stages"] = stages
    report["seconds"] = time.perf_counter() - t_all
    return Reconstruction(x, skin.faces, status, T.matrix, aligned_prototype, names, pts,
                          x[lm_idx] if len(lm_idx) else np.zeros((0, 3)), stages, report, params, layers)


@functools.lru_cache(maxsize=4)
def _slide_operators(proto, bending: float):
    """The tangential relaxation's basis and regulariser for ``proto`` (topology only: built once)."""
    from .skin.slide import SlideOperators, coarse_basis

    level = proto.slide_level
    basis = coarse_basis(level.faces, level.fine_face, level.fine_bary, len(level.vertices))
    # the fit's uniform graph Laplacian depends on the topology only: the prototype's is every fit's
    return SlideOperators(SkinModel.from_mesh(proto.skin.vertices, proto.skin.faces), basis, bending)


def _slide(proto, model: SkinModel, x: np.ndarray, scan: ScanIndex, features, eligible: np.ndarray | None,
           a_ref: float, params: FitParams, progress: Progress | None, stages: dict) -> np.ndarray:
    """The tangential relaxation after the full-level stages (:func:`anatoface.skin.slide.slide`)."""
    from .skin.slide import slide

    if progress is not None:
        progress("slide", 0, params.slide_iterations, {})
    x, rep = slide(model, x, scan, _slide_operators(proto, params.slide_bending), stiffness=params.slide_stiffness,
                   data_weight=params.alpha / params.h_norm * model.masses / a_ref, features=features,
                   feature_strength=params.beta / params.l_norm * params.fine_feature_scale,
                   iterations=params.slide_iterations, max_distance_mm=params.max_distance_mm,
                   max_angle_deg=params.max_angle_deg, huber_mm=params.huber_mm,
                   reject_boundary=params.reject_boundary, rim_tolerance_mm=params.rim_tolerance_mm,
                   eligible=eligible)
    stages["slide"] = {"iterations": rep.iterations, "seconds": rep.seconds, "max_move_mm": rep.max_move_mm,
                       "rms_move_mm": rep.rms_move_mm}
    if progress is not None:
        progress("slide", rep.iterations, params.slide_iterations, {"move_mm": rep.rms_move_mm})
    return x


def _identity_displacement(proto, T: Similarity, aligned: np.ndarray, scan: ScanIndex, lm_idx: np.ndarray,
                           pts: np.ndarray, params: FitParams, rng: np.random.Generator, ainfo: dict) -> np.ndarray:
    """The identity prior's displacement of the aligned prototype skin ``aligned`` (scan frame, mm).

    Fits ``params.identity_modes`` ICT identity modes (:func:`anatoface.identity.fit_identity`) over
    a sample of face-region vertices and fades the morph away from the vertices that found the
    scan (:func:`anatoface.identity.fade_from_data`); the fit's figures go into ``ainfo["identity"]``.
    """
    from .identity import fade_from_data, fit_identity, identity_modes

    t0 = time.perf_counter()
    skin = proto.skin
    hidden = _unseen(proto, params)
    face = np.flatnonzero(skin.face_region if hidden is None else skin.face_region & ~hidden)
    sample = np.sort(rng.choice(face, size=min(len(face), IDENTITY_SAMPLES), replace=False))
    fit = fit_identity(skin.vertices, skin.faces, identity_modes(params.identity_modes), T, scan, sample,
                       landmark_index=lm_idx, landmarks=pts, data_sigma_mm=params.identity_data_sigma_mm,
                       landmark_sigma_mm=params.identity_landmark_sigma_mm, huber_mm=params.identity_huber_mm,
                       max_distance_mm=min(params.max_distance_mm, IDENTITY_MAX_DISTANCE_MM),
                       max_angle_deg=params.max_angle_deg)
    disp = fade_from_data(fit.vertices - aligned, skin.vertices, fit.matched_index,
                          params.identity_falloff_mm / T.scale)
    ainfo["identity"] = {"modes": int(params.identity_modes), "rounds": fit.rounds,
                         "residual_mm": fit.residual_mm, "matched": fit.matched,
                         "weights_rms": float(np.sqrt(np.mean(fit.weights ** 2))),
                         "max_displacement_mm": float(np.linalg.norm(disp, axis=1).max()),
                         "seconds": time.perf_counter() - t0}
    if fit.matched < IDENTITY_MIN_MATCHED:
        log.warning("identity prior: only %d face vertices found the scan; the prior rests mostly on the "
                    "landmarks", fit.matched)
    return disp


def biharmonic_fill(x: np.ndarray, rest: np.ndarray, adjacency, *, fixed: np.ndarray) -> np.ndarray:
    """Replace the displacement of the free vertices by the smoothest extension of the fixed ones.

    Minimises ``|L d|²`` over the free vertices, ``d = x − rest``, ``L`` the uniform graph
    Laplacian, with ``d`` fixed where ``fixed`` (a sparse biharmonic solve, three right-hand sides).

    Parameters
    ----------
    x, rest : (V, 3) float64, mm
        Fitted and rest (aligned prototype) positions.
    adjacency : sparse (V, V)
        Vertex adjacency.
    fixed : (V,) bool
        Vertices whose fitted position is kept.

    Returns
    -------
    (V, 3) float64
    """
    import scipy.sparse as sp

    from .skin.spd import spd_solve

    n = len(x)
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    deg = np.asarray(a.sum(axis=1)).ravel()
    lap = sp.identity(n, format="csr") - sp.diags(1.0 / np.maximum(deg, 1)) @ a
    q = (lap.T @ lap).tocsr()
    free = ~np.asarray(fixed, dtype=bool)
    if not free.any():
        return x
    d = x - rest
    qff = (q[free][:, free] + sp.identity(int(free.sum()), format="csr") * 1e-10).tocsc()
    rhs = -(q[free][:, ~free] @ d[~free])
    try:  # symmetric positive definite: LDLᵀ with AMD ordering, a few times faster than SuperLU here
        df = spd_solve(qff, rhs, context="filling the unobserved skin")
    except FitError:  # singular (a free component without fixed vertices): keep the fit
        return x
    if not np.isfinite(df).all():
        return x
    out = x.copy()
    out[free] = rest[free] + df
    return out


def _report(index: ScanIndex, x: np.ndarray, skin, status: np.ndarray, names, pts, lm_idx,
            params: FitParams, rng: np.random.Generator) -> dict:
    m = len(index.points)
    pick = rng.choice(m, size=min(m, max(params.scan_samples, 20000)), replace=False)
    q = index.points[pick]
    # exact closest points: the one ring of the nearest vertex can miss the closest face. A sparse
    # sample of points on the surface: the per-point search beats the voxel clusters
    _, d, face, _ = MeshClosestPoint(x, skin.faces).query(q, k=24, max_distance=params.max_distance_mm,
                                                          per_point=True)
    onb = skin.boundary[skin.faces[face]].any(axis=1)
    overlap = (d < params.max_distance_mm) & ~onb
    if index.boundary is not None:
        overlap &= ~index.boundary[pick]
    dd = d[overlap]
    s2m = {"median": float(np.median(dd)) if len(dd) else None,
           "rms": float(np.sqrt(np.mean(dd ** 2))) if len(dd) else None,
           "p95": float(np.percentile(dd, 95)) if len(dd) else None,
           "n": int(len(dd)), "overlap_fraction": float(overlap.mean())}
    lres = {nm: float(np.linalg.norm(x[i] - p)) for nm, i, p in zip(names, lm_idx, pts, strict=True)}
    return {
        "scan_to_model_mm": s2m,
        "landmark_residuals_mm": lres,
        "landmark_residual_mean_mm": float(np.mean(list(lres.values()))) if lres else None,
        "coverage": {"skin": float(status.mean()), "face": float(status[skin.face_region].mean())},
        "n_scan_points": int(m),
    }


__all__ = ["FitParams", "Reconstruction", "reconstruct", "snap_landmarks", "validate_template"]
