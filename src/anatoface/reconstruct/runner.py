"""The runner: the stages of :func:`reconstruct` in order (landmarks, align, rest shape, fit, finish, measure, layers)."""

from __future__ import annotations

import dataclasses
import logging
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import AnatofaceError, InputError
from ..params import FitParams, FlatParams, ReconstructParams
from ..prototype import load_prototype
from ..skin.fit import Progress, fit_skin
from .align import POOR_POSE, Similarity, align
from .complement import complement_landmarks
from .detect import DetectMode, detect_stage, with_ibug_landmarks
from .finish import finish, relax
from .layers import adapt_layers
from .measure import FitReport, contour_residuals, measure
from .rest_shape import rest_shape
from .result import Reconstruction
from .scan import (
    ContourSet,
    LandmarkSet,
    ScanIndexes,
    contour_set,
    landmark_set,
    landmark_sources,
    parse_landmarks,
    scan_arrays,
)
from .template import template_prototype
from .timer import StageTimer

log = logging.getLogger(__name__)


def reconstruct(scan: Any, landmarks: Mapping[str, Any] | LandmarkSet | None, *,
                params: ReconstructParams | FitParams | None = None, progress: Progress | None = None,
                adapt_layers: bool = True, rng: np.random.Generator | int | None = 0,
                template: np.ndarray | None = None, prototype=None, contours: Mapping[str, Any] | ContourSet | None = None,
                contour_weights: Mapping[str, Any] | None = None, detect: DetectMode = "off",
                detect_params: Any | None = None) -> Reconstruction:
    """Fit the prototype skin to a range scan: detect → align → rest shape → fit → finish → measure → layers.

    Parameters
    ----------
    scan : Scan, (vertices, faces) pair, or (N, 3) array
        The scan in mm: an :class:`anatoface.io.scans.Scan` (``vertices``, ``faces``, optionally
        ``normals``, a texture or colours), a ``(vertices (N, 3), faces (F, 3) or None)`` pair, or a point cloud.
    landmarks : dict of str to (3,) array_like, mm, LandmarkSet, or None
        Scan positions of ≥ 3 of the 23 prototype landmarks (NaN entries skipped), or a
        :class:`LandmarkSet` (source, confidences, contours). ``None``: detected (``detect``), else
        the pose is searched (``AlignParams.pose_search``) and a second fit starts from the first
        one's landmark vertices (``AlignParams.landmark_free_refit``); the scan must be in mm.
    params : ReconstructParams or FitParams, optional
        Every stage's parameters (default ``ReconstructParams()``), or only the spring system's (the
        other stages at their defaults). A flat :class:`anatoface.params.FlatParams` (every stage's
        parameters in one flat set, ADR 011) is grouped by stage, with a ``DeprecationWarning``.
    progress : callable, optional
        ``progress(stage, iteration, cap, info)``; stages ``'detect'``, ``'align'``, the fit's, ``'layers'``.
    adapt_layers : bool
        Adapt the muscle and skull layers to the fitted skin (skipped with a warning on a degenerate fit).
    rng : Generator or int, optional
        Seed for subsampling.
    template : (V, 3) float64, mm, optional
        A skin in the prototype's topology to fit instead (a population's mean from ``anatoface stats``,
        a person's earlier fit), in any frame; its elastic forces hold its layout. ``report['template']``
        says how far it lies from the prototype. Not with the identity prior (``identity_modes``).
    prototype : Prototype, optional
        The layered head to fit (default :func:`anatoface.prototype.load_prototype`).
    contours : dict of str to (P, 3) array_like, mm, or ContourSet, optional
        Scan points on iBUG-68 feature lines: the skin is held across each line, free along it
        (``report['contours']``). Needs ``landmarks``.
    contour_weights : dict of str to (P,) array_like, optional
        Their confidences in [0, 1] (default 1).
    detect : {'off', 'auto', 'on'}
        Without ``landmarks``: the detect stage (:func:`.detect.detect_stage`, the ``anatoface[detect]``
        extra) finds them on the scan's image, with their confidences and the detector's contours.
        On a scan with neither texture nor colours it detects on the shaded geometry (the points then
        place the face's layout, most of them not its detail: :func:`.detect.detected_landmark_set`,
        ADR 024, 026). ``'auto'`` falls
        back to the landmark-free fit (no extra, a texture or colours that cannot be shown, no face;
        said in ``report['detection']``), ``'on'`` raises. ``report['landmark_sources']`` says per landmark
        where it came from. With given ``landmarks`` (a mapping, or a :class:`LandmarkSet` of source
        ``'given'``) fewer than the prototype's: the detection complements them
        (:func:`.complement.complement_landmarks`, ADR 027: the landmarks, lip points and contours they
        lack, the given ones winning; ``report['detection']['complement']`` says what was added and
        dropped); ``'auto'`` keeps the given ones alone where detection fails.
    detect_params : DetectParams, optional

    Returns
    -------
    Reconstruction

    Raises
    ------
    InputError
        Empty scan, NaN points, fewer than 3 or unknown landmarks, landmarks far off the scan, a scale
        implying other units, a bad ``template`` or bad contours.
    DetectionError
        With ``detect='on'``: no face, two faces, no usable texture, or the extra missing.
    FitError
        Degenerate landmarks (``DEGENERATE_INPUT``), no data (``INSUFFICIENT_DATA``), divergence
        (``NON_CONVERGENCE``).

    Examples
    --------
    >>> from anatoface.prototype import load_prototype          # doctest: +SKIP
    >>> p = load_prototype()                                    # doctest: +SKIP
    >>> lm = dict(zip(p.landmarks, p.landmark_positions()))     # doctest: +SKIP
    >>> r = reconstruct((p.skin.vertices, p.skin.faces), lm)    # doctest: +SKIP
    >>> float(abs(r.vertices - p.skin.vertices).max()) < 0.1    # doctest: +SKIP
    True
    """
    return _run(scan, landmarks, params, progress, adapt_layers, rng, template, prototype,
                contour_set(contours, contour_weights, with_landmarks=landmarks is not None), detect, detect_params)


def _run(scan: Any, landmarks, params, progress: Progress | None, adapt_layers: bool, rng, template, prototype,
         cset: ContourSet | None, detect: DetectMode, detect_params: Any | None) -> Reconstruction:
    """:func:`reconstruct`'s stages, its arguments checked and converted."""
    params = stage_params(params)
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    base = prototype if prototype is not None else load_prototype()
    proto, tinfo = (base, None) if template is None else template_prototype(base, template, params.rest_shape)
    timer = StageTimer(progress)
    detection = None
    known = proto.landmarks  # the prototype's own landmarks: those report.json's landmark_sources lists
    if landmarks is None:
        landmarks, detection = detect_stage(scan, detect, detect_params, timer)
        if landmarks is not None:  # the detected lip points name prototype vertices of iBUG-68
            proto = with_ibug_landmarks(proto, landmarks.names)
    elif detect != "off":  # a partial given set completed by the scan's own detection (ADR 027)
        landmarks, detection = _complemented(scan, landmarks, cset, proto, detect, detect_params, timer)
        if detection is not None and detection.get("complement") is not None:
            proto, cset = with_ibug_landmarks(proto, landmarks.names), None  # the contours went into the set
    if landmarks is None and params.align.landmark_free_refit:
        rec = _refit(base, proto, scan, params, progress, adapt_layers, rng, tinfo, timer)
    else:
        rec = fit(base, proto, scan, landmarks, params, progress=progress, layers=adapt_layers, rng=rng,
                  template_info=tinfo, timer=timer, contours=cset)
    if landmarks is None and detection is None:
        return rec
    # where each landmark came from: the landmarks as the fit took them (parsed again; they passed)
    used = parse_landmarks(landmarks, proto.landmarks)
    report = _with_sources(rec.fit_report, used, known, detection)
    return dataclasses.replace(rec, report=report.to_dict(), fit_report=report)


def _complemented(scan: Any, landmarks, cset: ContourSet | None, proto, mode: DetectMode, detect_params: Any | None,
                  timer: StageTimer) -> tuple[Any, dict | None]:
    """Given ``landmarks`` completed by the detect stage's where they are fewer than the prototype's
    (:func:`.complement.complement_landmarks`): the landmark set and the detection's record (None when
    the given set is complete or not the user's, and with ``mode='auto'`` when the scan has no texture or
    colours to detect on: ``'on'`` completes them from its shaded geometry too)."""
    given = parse_landmarks(landmarks, proto.landmarks)
    if given.source != "given" or set(proto.landmarks) <= set(given.names):
        return landmarks, None
    if mode == "auto" and scan_arrays(scan)[1] is None:  # a point cloud: no surface to render, nothing to add
        return landmarks, None
    scan = _with_texture_loaded(scan)  # decoded once for the colour check and the detection
    if mode == "auto" and not _shows_colour(scan):
        # detections on shaded geometry are further off than a user's points: they completed DemoFace's and
        # the simulated faces' given points for the worse (ADR 027's section on shaded scans); --detect adds them
        log.info("landmarks: %d given; the scan has no texture or colours to detect the others on", len(given.names))
        return landmarks, None
    if cset is not None:
        given = dataclasses.replace(given, contours=cset)
    found, detection = detect_stage(scan, mode, detect_params, timer,
                                    fallback=f"fitting from the {len(given.names)} given landmarks alone")
    if found is None:  # ``complement`` None: the detection was to complement given landmarks, and fell back
        return landmarks, {**detection, "complement": None}
    merged, info = complement_landmarks(given, found, detection, proto)
    log.info("landmarks: %d given, %d detected added (%d dropped)%s", len(given.names), len(info["added"]),
             len(info["dropped"]), f"; detection left out: {info['rejected']}" if "rejected" in info else "")
    return merged, {**detection, "complement": info}


def _with_texture_loaded(scan: Any) -> Any:
    """``scan`` with its texture image decoded (:meth:`anatoface.io.Scan.texture_array`), where it has a file
    not yet read; as it is otherwise, and where the image cannot be read (the detection says why)."""
    if getattr(scan, "texture_image", True) is not None or getattr(scan, "texture", None) is None:
        return scan
    try:
        return dataclasses.replace(scan, texture_image=scan.texture_array())
    except InputError:
        return scan


def _shows_colour(scan: Any) -> bool:
    """Whether the detector would see the scan's texture or colours (:func:`anatoface.detect.scan.shows_colour`)."""
    from ..detect.scan import shows_colour  # (LAZY) detector modules load on use

    return shows_colour(scan)


def _with_sources(report: FitReport, used: LandmarkSet, known: Mapping[str, int],
                  detection: dict | None) -> FitReport:
    """``report`` with the sources of the prototype's landmarks ``known`` and the detect stage's record.

    The fit's other points (the detector's iBUG-68 lip points, ``ibug_NN``) are reported with the
    detection: their residuals move from ``landmark_residuals_mm`` (and its mean) to
    ``detection['lip_point_residuals_mm']``.
    """
    res = report.landmark_residuals_mm
    others = {n: r for n, r in res.items() if n not in known}
    if others:
        res = {n: r for n, r in res.items() if n in known}
        report = report.replace(landmark_residuals_mm=res,
                                landmark_residual_mean_mm=float(np.mean(list(res.values()))) if res else None)
        detection = {**(detection or {}), "lip_point_residuals_mm": others}
    return report.replace(landmark_sources=landmark_sources(used, known), detection=detection)


def stage_params(params: Any) -> ReconstructParams:
    """:func:`reconstruct`'s ``params`` as a :class:`ReconstructParams`.

    Raises
    ------
    InputError
        ``params`` is none of the parameter classes.
    """
    if params is None:
        return ReconstructParams()
    if isinstance(params, ReconstructParams):
        return params
    if isinstance(params, FlatParams):  # before FitParams, which it inherits
        warnings.warn("reconstruct(params=FlatParams(...)) is deprecated: pass a ReconstructParams (one "
                      "parameter class per stage; ReconstructParams.from_flat(p) groups a flat one)",
                      DeprecationWarning, stacklevel=4)
        return ReconstructParams.from_flat(params)
    if isinstance(params, FitParams):
        return ReconstructParams(spring=params)
    raise InputError(f"params should be a FitParams or a ReconstructParams (or a FlatParams, deprecated), "
                     f"got {type(params).__name__}")


def fit(base, proto, scan: Any, landmarks, params: ReconstructParams, *, progress: Progress | None, layers: bool,
        rng: np.random.Generator, indexes: ScanIndexes | None = None, template_info: dict | None = None,
        timer: StageTimer | None = None, contours: ContourSet | None = None) -> Reconstruction:
    """One fit of ``proto`` (the prototype ``base``, or a template of it) to the scan: every stage in order.

    ``contours`` go with the landmarks (:func:`anatoface.reconstruct.scan.landmark_set`) into the rest
    shape's levels; ``landmarks`` may also be a :class:`LandmarkSet` that carries its own.
    """
    timer = timer if timer is not None else StageTimer(progress)
    indexes = indexes if indexes is not None else ScanIndexes.build(scan, params.correspondence, rng)
    lms = landmark_set(landmarks, proto.landmarks, indexes.full, params.align, contours=contours)
    timer.stop("index")
    timer.start("align")
    al = align(proto, indexes, lms, params.align, params.correspondence, rng)
    timer.stop("align", iterations=int(al.info.get("icp_iterations", 0)), shown=True)
    rest = rest_shape(proto, al, params.rest_shape, params.spring, params.correspondence, rng)
    timer.stop("setup")
    res = fit_skin(list(rest.levels), al.scan.thinned, rest.x0, params=params.spring,
                   correspondence=params.correspondence, upsample=rest.upsample, progress=progress, rng=rng)
    timer.fitted(res)
    x = relax(base, rest, res.vertices, al.scan.thinned, params, timer)
    # the aligned prototype: the reference of the unfolding and of the bundle (a template's own skin may fold
    # a few tiny triangles, as the ICT modes do at the mouth corners and eyelids; the prototype has none)
    reference = rest.aligned if proto.skin is base.skin else al.transform.apply(base.skin.vertices)
    done = finish(rest, x, al.scan.full, proto.skin.faces, proto.skin.adjacency, reference, params.finish,
                  params.correspondence)
    _warn_if_capped(res, params.spring)
    report = measure(al.scan.full, done.vertices, proto.skin, done.status, al.landmarks.names, al.landmarks.points,
                     rest.landmark_index, params.correspondence, rng, folds=done.folds, alignment={"scale": al.transform.scale,
                     **al.info}, template=template_info, converged=bool(res.converged),
                     stages_at_cap=list(res.capped_stages),
                     contours=contour_residuals(rest.contours, rest.model, done.vertices))
    timer.stop("report")
    rec = Reconstruction(done.vertices, proto.skin.faces, done.status, al.transform.matrix, reference,
                         al.landmarks.names, al.landmarks.points, done.vertices[rest.landmark_index]
                         if len(rest.landmark_index) else np.zeros((0, 3)), timer.stages, {}, params.flat(),
                         fit_report=report, prototype=base)
    return _with_layers(rec, base, timer, layers, al.transform)


def _with_layers(rec: Reconstruction, base, timer: StageTimer, layers: bool,
                 transform: Similarity | None = None) -> Reconstruction:
    """``rec`` with the adapted layers (when ``layers``), its stages and its report's total time."""
    T = transform if transform is not None else Similarity.from_matrix(rec.transform)
    found = adapt_layers(base, rec.vertices, T, timer) if layers else {}
    report = rec.fit_report.replace(stages=timer.stages, seconds=timer.seconds)
    if "depth_stats" in found:
        report = report.replace(tissue_depth=found["depth_stats"])
    if found.get("skull_check"):
        report = report.replace(skull=found["skull_check"])
    return dataclasses.replace(rec, stages=timer.stages, report=report.to_dict(), fit_report=report, layers=found)


def _warn_if_capped(res, params: FitParams) -> None:
    if not res.converged:
        # on noisy or sparse scans this is mostly the noise floor: the residual jitters and more
        # iterations slide the skin along the scan rather than bring it closer (selfcheck_skin seed 3)
        log.warning("the last fit stage (%s) stopped at its iteration cap (%d) before converging (residual %.3f "
                    "mm); on a noisy or sparse scan that is often its noise floor. If preview.png shows the skin "
                    "short of the scan, a larger max_iterations (--max-iterations) lets it settle",
                    res.stages[-1].name, params.max_iterations, res.stages[-1].residual_mm)


#: stages before the first fit of a landmark-free fit: not prefixed ``first-``
_OWN_STAGES = ("detect",)

#: what the report says of the landmarks of a landmark-free fit
_ESTIMATED = "none given: estimated by a first fit without landmarks"


def _refit(base, proto, scan: Any, params: ReconstructParams, progress: Progress | None, layers: bool,
           rng: np.random.Generator, template_info: dict | None, timer: StageTimer | None = None
           ) -> Reconstruction:
    """A fit without landmarks, then :func:`fit` again from the first one's landmark vertices.

    The second fit warps its rest shape to those estimated landmarks, as a fit with landmarks
    does, so the elastic forces keep the layout the first fit found instead of pulling it back
    to the prototype's proportions; it puts no landmark forces on the full level
    (``fine_feature_scale`` 0), so the data alone decide there. The first fit keeps its
    tangential relaxation (it places the landmark vertices better). The report keeps the first
    fit's alignment and stages (``first-…``; an earlier ``detect`` stage keeps its name) and lists
    no landmark residuals. ``timer``: the reconstruction's, if a stage ran before (detection).
    """
    def first_progress(stage: str, it: int, cap: int, info: dict) -> None:
        if progress is not None:
            progress(f"first-{stage}", it, cap, info)

    # its index stage includes indexing the scan both fits query
    first_timer = timer if timer is not None else StageTimer()
    first_timer.progress = first_progress
    indexes = ScanIndexes.build(scan, params.correspondence, rng)
    first = fit(base, proto, scan, None, params, progress=first_progress, layers=False, rng=rng, indexes=indexes,
                template_info=template_info, timer=first_timer)
    first_timer.progress = progress
    pose = first.report["alignment"].get("pose_search")
    if pose is not None and pose["score"] < POOR_POSE:  # warned already: no face to refine
        return _with_layers(first, base, first_timer, layers)
    estimated = LandmarkSet(tuple(proto.landmarks), first.vertices[list(proto.landmarks.values())], "estimated")
    turned = bool(first.report["alignment"].get("scan_normals_turned"))
    try:  # found (and warned about) by the first fit: the second starts from outward normals
        second = fit(base, proto, scan, estimated, params.replace(fine_feature_scale=0.0), progress=progress,
                     layers=layers, rng=rng, indexes=indexes.turned() if turned else indexes,
                     template_info=template_info)
    except AnatofaceError as exc:
        log.warning("the second fit, from the landmarks the first fit estimated, failed (%s); keeping the first", exc)
        return _with_layers(first, base, first_timer, layers)
    drop = ("landmark_rms_mm", "landmarks_snapped_mm", "landmarks_off_scan")
    alignment = {**{k: v for k, v in second.report["alignment"].items() if k not in drop},
                 "landmarks": _ESTIMATED, "first_fit": first.report["alignment"]}
    if turned:
        alignment["scan_normals_turned"] = True
    if pose is not None:
        alignment["pose_search"] = pose
    stages = {**{k if k in _OWN_STAGES else f"first-{k}": v for k, v in first.stages.items()}, **second.stages}
    report = second.fit_report.replace(alignment=alignment, landmark_residuals_mm={}, landmark_residual_mean_mm=None,
                                       stages=stages, seconds=first_timer.seconds)
    return dataclasses.replace(second, landmark_names=(), landmarks_scan=np.zeros((0, 3)),
                               landmarks_model=np.zeros((0, 3)), stages=stages, report=report.to_dict(),
                               fit_report=report)
