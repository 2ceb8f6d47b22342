"""The rest-shape stage: the aligned prototype morphed (identity prior) and warped to the landmarks, and its levels.

The levels carry the landmarks' feature forces and, where the landmark set has contours, their
contour constraints (:func:`anatoface.skin.contours.prototype_contours`, ADR 013).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import identity
from ..align import Similarity, landmark_warp
from ..mesh import vertex_normals
from ..params import CorrespondenceParams, FitParams, RestShapeParams
from ..skin.contours import Contours, prototype_contours
from ..skin.correspond import ScanIndex
from ..skin.fit import Level
from ..skin.forces import Features, build_features
from ..skin.model import SkinModel
from .align import Alignment, face_sample, unseen

log = logging.getLogger(__name__)

#: identity prior: face-region vertices in its data term, the cap on its closest-point distance limit
#: (mm; :meth:`CorrespondenceParams.capped`: the skin fit's own limit when smaller), and the matched
#: count below which it warns
IDENTITY_SAMPLES = 3000
IDENTITY_MAX_DISTANCE_MM = 5.0
IDENTITY_MIN_MATCHED = 200


@dataclass(frozen=True, eq=False)
class RestShape:
    """Outcome of :func:`rest_shape`: what the skin fit starts from and is held to.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
        The full level's rest shape (scan frame): aligned, morphed, warped.
    aligned : (V, 3) float64, mm
        The similarity-aligned skin of the fit's prototype (or template).
    landmark_index : (K,) int64
        The landmarks' skin vertices.
    model : SkinModel
        The full level's spring system.
    features : Features or None
        The full level's landmark (feature) forces.
    area_ref : float
        Mean vertex mass of the full level (the data weights' unit).
    eligible : (V,) bool or None
        Vertices that take data (None: all).
    levels : tuple of Level
        What :func:`anatoface.skin.fit_skin` fits, coarse first.
    x0 : (N, 3) float64, mm
        Start of the first level.
    upsample : callable or None
        Coarse → full level positions.
    contours : Contours or None
        The full level's contour constraints (None without contours).
    """

    vertices: np.ndarray
    aligned: np.ndarray
    landmark_index: np.ndarray
    model: SkinModel
    features: Features | None
    area_ref: float
    eligible: np.ndarray | None
    levels: tuple[Level, ...]
    x0: np.ndarray
    upsample: Callable | None
    contours: Contours | None = None


def rest_shape(proto, alignment: Alignment, params: RestShapeParams, spring: FitParams,
               correspondence: CorrespondenceParams, rng: np.random.Generator) -> RestShape:
    """The rest shape of the skin fit and its levels; figures go into ``alignment.info``.

    Parameters
    ----------
    proto : Prototype
        The fit's prototype (or template).
    alignment : Alignment
    params : RestShapeParams
    spring : FitParams
        Density and feature forces of the levels.
    correspondence : CorrespondenceParams
        The identity prior's distance and angle limits; the vertices that take no data.
    rng : Generator
    """
    skin, T, lms = proto.skin, alignment.transform, alignment.landmarks
    lm_idx = np.array([proto.landmarks[nm] for nm in lms.names], dtype=np.int64)
    aligned = rest = T.apply(skin.vertices)
    disp = None
    if params.identity_modes > 0:  # the morphable model's layout for the scan's shape, then the warp
        disp = identity_displacement(proto, T, aligned, alignment.scan.thinned, lm_idx, lms.points, params,
                                     correspondence, rng, alignment.info)
        rest = aligned + disp
    # the face's proportions from its whole surface, before the landmark warp: on request, or with few landmarks
    # where the identity prior does not give them already (both: simulated faces 2.22 mm against 2.14, ADR 027)
    if lms and (params.affine_icp or (params.identity_modes == 0 and len(lms.names) < params.affine_icp_below)):
        d_aff = affine_displacement(rest, skin.faces, alignment.scan.thinned, lm_idx, lms.points,
                                    face_sample(skin, rng, hidden=unseen(proto, correspondence)), params,
                                    correspondence, alignment.info)
        disp = d_aff if disp is None else disp + d_aff
        rest = rest + d_aff
    warp = None
    if params.landmark_warp and lms:
        on = slice(None) if lms.warps is None else np.asarray(lms.warps, dtype=bool)  # LandmarkSet.warps
        warp = landmark_warp(rest[lm_idx[on]], lms.points[on], smoothing=params.landmark_warp_smoothing,
                             falloff_mm=params.landmark_warp_falloff_mm)
        if warp is not None:
            before, rest = rest, warp(rest)
            alignment.info["landmark_warp_max_mm"] = float(np.linalg.norm(rest - before, axis=1).max())
    model = SkinModel.from_mesh(rest, skin.faces, density=spring.density)
    a_ref = float(model.masses.mean())
    feat = None
    if lms:
        f = np.repeat(lm_idx[:, None], 3, axis=1)
        b = np.zeros((len(lm_idx), 3))
        b[:, 0] = 1.0
        # the full level's pull: the landmarks' confidence times their full-level weight (LandmarkSet)
        conf = np.ones(len(lm_idx)) if lms.confidence is None else np.asarray(lms.confidence, dtype=np.float64)
        feat = weighted(build_features(model, f, b, lms.points, lms.names, q_ref=spring.q_ref,
                                       adjacency=skin.adjacency), conf * lms.full_level_weight)
    # the nostril linings take no data (CorrespondenceParams.nostril_data): no scanner sees into a nostril
    hidden = unseen(proto, correspondence)
    eligible = None if hidden is None else ~hidden
    # --- contour constraints (ADR 013): (coarse, full) on the prototype's iBUG-68 contour paths
    ccont = fcont = None
    if lms.contours:
        ccont, fcont = prototype_contours(proto, lms.contours.points, weights=lms.contours.weights,
                                          q_ref=spring.q_ref)
    # ---
    levels, x0, upsample = [], model.rest, None
    if params.levels in ("coarse+full", "coarse"):
        coarse, x0, upsample = _coarse_level(proto, T, disp, warp, model, a_ref, lm_idx, lms, spring, eligible,
                                             ccont)
        levels.append(coarse)
    if params.levels in ("coarse+full", "full"):
        levels.append(Level("full", model, feat, model.masses / a_ref, eligible=eligible, contours=fcont))
    return RestShape(rest, aligned, lm_idx, model, feat, a_ref, eligible, tuple(levels), x0, upsample, fcont)


#: affine ICP: iterations, the cap on its closest-point distance limit (mm; the fit's own when smaller), Huber
#: threshold (mm)
AFFINE_ITERATIONS = 10
AFFINE_MAX_DISTANCE_MM = 10.0
AFFINE_HUBER_MM = 1.0
#: affine ICP: its stretches (singular values) outside this range, or a reflection, leave it out
AFFINE_SCALE_RANGE = (0.7, 1.4)


def affine_displacement(x: np.ndarray, faces: np.ndarray, scan: ScanIndex, lm_idx: np.ndarray, pts: np.ndarray,
                        sample: np.ndarray, params: RestShapeParams, correspondence: CorrespondenceParams,
                        info: dict) -> np.ndarray:
    """The displacement (V, 3) mm of the similarity-aligned skin ``x`` by the affine map that best fits the scan.

    Robust point-to-plane ICP of the face-region ``sample`` of ``x`` to the scan over the 12
    parameters of an affine map ``A x + b``, with the landmarks as point constraints (weight
    ``affine_landmark_weight`` of the data's total) and ``A`` held towards the identity (the
    alignment's similarity) by ``affine_stiffness`` on a face-sized lever (100 mm). The similarity
    leaves the face's own proportions (wider, longer, deeper than the prototype's) to the
    landmark warp, which has only the landmarks to go by and fades away from them; the affine map
    takes them from the whole observed surface, and the warp then does the rest near the landmarks.

    Parameters
    ----------
    x : (V, 3) float64, mm
        The aligned (or morphed) skin, scan frame.
    faces : (F, 3) int64
    scan : ScanIndex
    lm_idx : (K,) int64
        The landmarks' skin vertices.
    pts : (K, 3) float64, mm
        Their scan positions.
    sample : (N,) int64
        Face-region skin vertices that take part.
    params : RestShapeParams
    correspondence : CorrespondenceParams
        Distance (capped at :data:`AFFINE_MAX_DISTANCE_MM`) and angle limits.
    info : dict
        ``info["affine"]``: its figures.

    Returns
    -------
    (V, 3) float64, mm
    """
    t0 = time.perf_counter()
    centre = x[sample].mean(axis=0)
    a, b = np.eye(3), np.zeros(3)
    v = x[sample] - centre
    nrm0 = vertex_normals(x, faces)[sample]
    lv = x[lm_idx] - centre
    pairs = correspondence.capped(AFFINE_MAX_DISTANCE_MM)
    matched, res = 0, float("nan")
    for _ in range(AFFINE_ITERATIONS):
        n, p, vv = _affine_pairs(v @ a.T + b + centre, nrm0 @ np.linalg.inv(a), v, centre, scan, pairs)
        matched = len(vv)
        if matched < 12:
            a, b = np.full((3, 3), np.nan), np.full(3, np.nan)  # nothing to go by: left out below
            break
        a, b, res = _affine_step(n, p, vv, a, b, lv, pts - centre, params)
    finite = bool(np.isfinite(a).all() and np.isfinite(b).all())
    sv = np.linalg.svd(a, compute_uv=False) if finite else np.full(3, np.nan)
    kept = finite and bool(np.linalg.det(a) > 0 and sv.min() >= AFFINE_SCALE_RANGE[0]
                           and sv.max() <= AFFINE_SCALE_RANGE[1])
    if not kept:  # too few matches, or a scan that shows too little of the face to say: keep the similarity
        log.info("affine ICP left out: stretches %s, %d matches", np.round(sv, 3).tolist(), matched)
    disp = (x - centre) @ (a - np.eye(3)).T + b if kept else np.zeros_like(x)
    info["affine"] = {"kept": kept, "matched": matched, "residual_mm": res, "singular_values": [float(s) for s in sv],
                      "max_displacement_mm": float(np.linalg.norm(disp, axis=1).max()),
                      "seconds": time.perf_counter() - t0}
    return disp


def _affine_pairs(y: np.ndarray, n_model: np.ndarray, v: np.ndarray, centre: np.ndarray, scan: ScanIndex,
                  pairs: CorrespondenceParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The affine ICP's matches: scan normals (M, 3), centred scan points (M, 3), centred skin points (M, 3).

    ``y`` (N, 3) mm are the mapped skin points, ``n_model`` (N, 3) their (unnormalised) mapped
    normals, ``v`` (N, 3) mm the unmapped centred skin points; pairs beyond ``pairs``' distance or
    angle (:meth:`ScanIndex.matches`), or (``pairs.reject_boundary``) on the scan's border are dropped.
    """
    ok, jj, n = scan.matches(y, n_model / np.linalg.norm(n_model, axis=1, keepdims=True), pairs)
    if scan.boundary is not None and pairs.reject_boundary:
        ok &= ~scan.boundary[jj]
    return n[ok], scan.points[jj[ok]] - centre, v[ok]


def _affine_step(n: np.ndarray, p: np.ndarray, vv: np.ndarray, a: np.ndarray, b: np.ndarray, lv: np.ndarray,
                 lp: np.ndarray, params: RestShapeParams) -> tuple[np.ndarray, np.ndarray, float]:
    """One Gauss-Newton step of the affine ICP: the new ``A`` (3, 3), ``b`` (3,) mm and the RMS residual, mm.

    Point-to-plane rows of the matches (normals ``n``, scan points ``p``, skin points ``vv``, all
    centred, mm) with Huber weights at the current map ``A``, ``b``; ``A`` held towards the identity
    by ``affine_stiffness`` on a 100 mm lever; the landmarks ``lv`` (K, 3) → ``lp`` (K, 3) (centred, mm)
    as point rows weighted by ``affine_landmark_weight``.
    """
    lever = 100.0  # mm: A's entries are weighed as displacements at this distance
    matched = len(vv)
    r = np.einsum("ij,ij->i", n, vv @ a.T + b - p)
    res = float(np.sqrt(np.mean(r ** 2)))
    w = np.sqrt(np.where(np.abs(r) > AFFINE_HUBER_MM, AFFINE_HUBER_MM / np.maximum(np.abs(r), 1e-12), 1.0)
                / matched)
    # unknowns: A row-major (9), then b (3); a data row is n ⊗ v, then n
    rows = [w[:, None] * np.hstack([(n[:, :, None] * vv[:, None, :]).reshape(-1, 9), n]),
            np.sqrt(params.affine_stiffness) * lever * np.hstack([np.eye(9), np.zeros((9, 3))])]
    rhs = [w * np.einsum("ij,ij->i", n, p), np.sqrt(params.affine_stiffness) * lever * np.eye(3).ravel()]
    if len(lv) and params.affine_landmark_weight > 0:
        wl = np.sqrt(params.affine_landmark_weight / len(lv))
        lrow = np.zeros((3 * len(lv), 12))
        for c in range(3):
            lrow[c::3, 3 * c:3 * c + 3] = lv
            lrow[c::3, 9 + c] = 1.0
        rows.append(wl * lrow)
        rhs.append(wl * lp.ravel())
    sol = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    return sol[:9].reshape(3, 3), sol[9:], res


def _coarse_level(proto, T: Similarity, disp, warp, model: SkinModel, a_ref: float, lm_idx: np.ndarray, lms,
                  spring: FitParams, eligible, contours: Contours | None = None
                  ) -> tuple[Level, np.ndarray, Callable]:
    """The coarse level, moved as the full one (identity displacement of the nearest full vertex, warp)."""
    coarse = proto.coarse
    cv = T.apply(coarse.vertices)
    if disp is not None:  # the displacement of the nearest full-level vertex
        cv = cv + disp[proto.coarse_nearest]
    if warp is not None:
        cv = warp(cv)
    cm = SkinModel.from_mesh(cv, coarse.faces, density=spring.density)
    cfeat = None
    if lms:
        qc = int(max(0, round(spring.q_ref * (model.mean_edge_length / cm.mean_edge_length))))
        cfeat = weighted(build_features(cm, coarse.faces[coarse.fine_face[lm_idx]], coarse.fine_bary[lm_idx],
                                        lms.points, lms.names, q_ref=qc), lms.confidence)
    level = Level("coarse", cm, cfeat, cm.masses / a_ref, tol_scale=cm.mean_edge_length / model.mean_edge_length,
                  eligible=None if eligible is None else eligible[proto.coarse_nearest], contours=contours)
    Tinv = T.inverse()

    def upsample(xc: np.ndarray) -> np.ndarray:
        return T.apply(coarse.upsample(Tinv.apply(xc)))

    return level, cm.rest, upsample


def weighted(feat: Features, confidence: np.ndarray | None) -> Features:
    """``feat`` with each landmark's force scaled by its confidence in [0, 1] (a detector's; given ones are 1).

    The feature force on a vertex is ``strength · min(Σ w, 1)`` towards the weighted mean of its
    landmarks' offsets (:meth:`anatoface.skin.forces.Features.targets`): scaling the weights ``w``
    of landmark k by its confidence scales its pull by it, and where two landmarks share a vertex,
    the surer one moves it more.
    """
    if confidence is None or np.all(np.asarray(confidence) == 1.0):
        return feat
    c = np.clip(np.asarray(confidence, dtype=np.float64), 0.0, 1.0)
    return dataclasses.replace(feat, falloff=feat.falloff * c[feat.landmark])


def identity_displacement(proto, T: Similarity, aligned: np.ndarray, scan: ScanIndex, lm_idx: np.ndarray,
                          pts: np.ndarray, params: RestShapeParams, correspondence: CorrespondenceParams,
                          rng: np.random.Generator, info: dict) -> np.ndarray:
    """The identity prior's displacement of the aligned prototype skin ``aligned`` (scan frame, mm).

    Fits ``params.identity_modes`` ICT identity modes (:func:`anatoface.identity.fit_identity`) over
    a sample of face-region vertices and fades the morph away from the vertices that found the
    scan (:func:`anatoface.identity.fade_from_data`); the fit's figures go into ``info["identity"]``.
    """
    t0 = time.perf_counter()
    skin = proto.skin
    hidden = unseen(proto, correspondence)
    face = np.flatnonzero(skin.face_region if hidden is None else skin.face_region & ~hidden)
    sample = np.sort(rng.choice(face, size=min(len(face), IDENTITY_SAMPLES), replace=False))
    modes = identity.identity_modes(params.identity_modes)  # through the module: tests replace it
    fit = identity.fit_identity(skin.vertices, skin.faces, modes, T, scan, sample, landmark_index=lm_idx, landmarks=pts,
                                data_sigma_mm=params.identity_data_sigma_mm,
                                landmark_sigma_mm=params.identity_landmark_sigma_mm, huber_mm=params.identity_huber_mm,
                                pairs=correspondence.capped(IDENTITY_MAX_DISTANCE_MM))
    disp = identity.fade_from_data(fit.vertices - aligned, skin.vertices, fit.matched_index,
                          params.identity_falloff_mm / T.scale)
    info["identity"] = {"modes": int(params.identity_modes), "rounds": fit.rounds,
                        "residual_mm": fit.residual_mm, "matched": fit.matched,
                        "weights_rms": float(np.sqrt(np.mean(fit.weights ** 2))),
                        "max_displacement_mm": float(np.linalg.norm(disp, axis=1).max()),
                        "seconds": time.perf_counter() - t0}
    if fit.matched < IDENTITY_MIN_MATCHED:
        log.warning("identity prior: only %d face vertices found the scan; the prior rests mostly on the "
                    "landmarks", fit.matched)
    return disp
