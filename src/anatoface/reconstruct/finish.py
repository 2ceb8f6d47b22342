"""The finishing stage: tangential relaxation, the unobserved skin filled, fold-overs turned back."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import FitError
from ..mesh import unfold
from ..params import CorrespondenceParams, FinishParams, ReconstructParams
from ..skin.correspond import ScanIndex, model_to_scan
from ..skin.layout import layout
from ..skin.model import SkinModel
from ..skin.slide import SlideOperators, coarse_basis, slide
from ..skin.spd import spd_solve
from .rest_shape import RestShape
from .timer import StageTimer

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Finished:
    """Outcome of :func:`finish`.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
        The finished skin (scan frame).
    status : (V,) int8
        1 data-attached, 0 interpolated.
    folds : dict or None
        ``unfolded_triangles`` and ``flipped_triangles`` (None when ``unfold`` is off).
    """

    vertices: np.ndarray
    status: np.ndarray
    folds: dict | None


def relax(base, rest: RestShape, x: np.ndarray, scan: ScanIndex, params: ReconstructParams,
          timer: StageTimer) -> np.ndarray:
    """The tangential relaxation after the full-level stages (:func:`anatoface.skin.slide.slide`; stage ``slide``),
    then, when ``params.finish.layout`` is on, the tangential layout (:func:`anatoface.skin.layout.layout`; stage
    ``layout``).

    ``base`` is the prototype whose slide level and topology the relaxation uses (a template
    shares them). Reads ``params.finish`` and the spring system's data and feature strengths
    (``params.spring``), the levels (``params.rest_shape``) and the correspondences.
    """
    fin = params.finish
    if params.rest_shape.levels == "coarse":
        return x
    if fin.slide_iterations > 0:
        x = _slide(base, rest, x, scan, params, timer)
    if fin.layout != "off":
        x = _layout(base, rest, x, scan, fin, params.correspondence, timer)
    return x


def _layout(base, rest: RestShape, x: np.ndarray, scan: ScanIndex, fin: FinishParams,
            pairs: CorrespondenceParams, timer: StageTimer) -> np.ndarray:
    """The tangential layout (:func:`anatoface.skin.layout.layout`); stage ``layout``."""
    template = rest.aligned if fin.layout_template == "aligned" else rest.vertices
    model = SkinModel.from_mesh(template, rest.model.faces)
    feats = rest.features
    anchor = targets = None
    if feats is not None and len(feats.names):
        anchor, targets = feats.anchor, feats.scan_points
    basis = None if fin.layout_basis == "full" else slide_operators(base, 0.0, fin.layout_basis).basis
    x, rep = layout(model, x, scan, mode=fin.layout, iterations=fin.layout_iterations,
                    normal_weight=fin.layout_normal_weight, anchor=anchor, targets=targets,
                    landmark_weight=fin.layout_landmark_weight, correspondence=pairs, eligible=rest.eligible,
                    basis=basis, mirror=mirror_map(base) if fin.layout_symmetry > 0 else None,
                    symmetry_weight=fin.layout_symmetry)
    timer.stop("layout", iterations=rep.iterations, seconds=rep.seconds, max_move_mm=rep.max_move_mm,
               rms_move_mm=rep.rms_move_mm)
    return x


@functools.lru_cache(maxsize=4)
def mirror_map(proto, tolerance_mm: float = 0.5) -> np.ndarray:
    """Each skin vertex's mirror partner across the prototype's midsagittal plane x = 0 (its own frame), (V,) int64.

    -1 outside the face region and where no vertex lies within ``tolerance_mm`` of the mirror image
    or the pairing is not mutual (the ICT-derived skin is symmetric vertex for vertex).
    """
    v = proto.skin.vertices
    d, j = cKDTree(v).query(v * [-1.0, 1.0, 1.0])
    m = np.where(d <= tolerance_mm, j, -1)
    ok = (m >= 0) & proto.skin.face_region
    ok &= np.where(m >= 0, m[np.maximum(m, 0)] == np.arange(len(v)), False)
    ok &= np.where(m >= 0, ok[np.maximum(m, 0)], False)
    return np.where(ok, m, -1).astype(np.int64)


def _slide(base, rest: RestShape, x: np.ndarray, scan: ScanIndex, params: ReconstructParams,
           timer: StageTimer) -> np.ndarray:
    """The tangential relaxation; stage ``slide``.

    A fit from few landmarks (at least one, fewer than ``slide_bending_below``) relaxes with the
    bending weight ``slide_bending_few`` and projects the skin onto the scan last; any other with
    ``slide_bending`` and ``slide_project``.
    """
    fin, spring, pairs = params.finish, params.spring, params.correspondence
    model = rest.model
    few = 0 < len(rest.landmark_index) < fin.slide_bending_below
    bending = fin.slide_bending_few if few else fin.slide_bending
    if timer.progress is not None:
        timer.progress("slide", 0, fin.slide_iterations, {})
    x, rep = slide(model, x, scan, slide_operators(base, bending, fin.slide_basis),
                   stiffness=fin.slide_stiffness,
                   data_weight=spring.alpha / spring.h_norm * model.masses / rest.area_ref, features=rest.features,
                   feature_strength=spring.beta / spring.l_norm * spring.fine_feature_scale,
                   iterations=fin.slide_iterations, correspondence=pairs, eligible=rest.eligible,
                   project=fin.slide_project or few)
    timer.stop("slide", iterations=rep.iterations, seconds=rep.seconds, max_move_mm=rep.max_move_mm,
               rms_move_mm=rep.rms_move_mm, bending=float(bending))
    if timer.progress is not None:
        timer.progress("slide", rep.iterations, fin.slide_iterations, {"move_mm": rep.rms_move_mm})
    return x


@functools.lru_cache(maxsize=4)
def slide_operators(proto, bending: float, basis: str = "slide") -> SlideOperators:
    """The tangential relaxation's basis (``proto``'s slide level or its coarse level) and regulariser (topology
    only: built once)."""
    level = proto.coarse if basis == "coarse" else proto.slide_level
    u = coarse_basis(level.faces, level.fine_face, level.fine_bary, len(level.vertices))
    # the fit's uniform graph Laplacian depends on the topology only: the prototype's is every fit's
    return SlideOperators(SkinModel.from_mesh(proto.skin.vertices, proto.skin.faces), u, bending)


def finish(rest: RestShape, x: np.ndarray, scan: ScanIndex, faces: np.ndarray, adjacency, reference: np.ndarray,
           params: FinishParams, correspondence: CorrespondenceParams) -> Finished:
    """Which vertices found the scan, the others filled smoothly, fold-overs turned back.

    Parameters
    ----------
    rest : RestShape
    x : (V, 3) float64, mm
        The fitted (and relaxed, :func:`relax`) skin.
    scan : ScanIndex
        Every scan point.
    faces : (F, 3) int64
    adjacency : sparse (V, V)
    reference : (V, 3) float64, mm
        The aligned prototype, whose triangle orientations the unfolding restores.
    params : FinishParams
    correspondence : CorrespondenceParams
    """
    corr = model_to_scan(scan, x, rest.model.normals(x), params=correspondence, eligible=rest.eligible)
    status = (corr.weight > 0).astype(np.int8)
    if params.fill_unobserved and status.any() and not status.all():
        fixed = (status > 0) | np.isin(np.arange(len(x)), rest.landmark_index)
        x = biharmonic_fill(x, rest.vertices, adjacency, fixed=fixed)
    folds = None
    if params.unfold:
        x, n_folds, n_left = unfold(x, reference, faces)
        folds = {"unfolded_triangles": n_folds, "flipped_triangles": n_left}
        if n_left:
            log.warning("%d of the %d triangles the fit turned over could not be turned back; they are folded "
                        "in the model", n_left, n_folds)
    return Finished(x, status, folds)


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
