"""Correspondence pairs: their rules (:class:`CorrespondenceParams`) and the one search under their distance limit.

Every stage that pairs points under the reconstruction's correspondence distance limit (the rigid
ICP of :mod:`anatoface.align`, the identity prior, the affine rest shape, the skin fit's
:mod:`anatoface.skin.correspond`, the report's overlap) searches through :func:`nearest_within`,
with a :class:`CorrespondenceParams`. A stage that needs another limit derives it from the
reconstruction's own (:meth:`CorrespondenceParams.widened`, :meth:`CorrespondenceParams.capped`),
so that ``--max-distance-mm`` reaches all of them. The pose search of a scan without landmarks
(:func:`anatoface.align.search_pose`, :func:`anatoface.align.pose_score`) and the check of a
scan's normals against the aligned prototype score poses with distances of their own, which do not
follow that limit. The class is defined here, low in the layers, so that :mod:`anatoface.align`
can take it; :mod:`anatoface.params` composes it with the other stages' parameters and
re-exports it.

Examples
--------
>>> tree = cKDTree(np.array([[0.0, 0.0, 0.0]]))
>>> d, j = nearest_within(tree, np.array([[3.0, 0.0, 0.0], [30.0, 0.0, 0.0]]), CorrespondenceParams())
>>> d.tolist(), j.tolist()
([3.0, inf], [0, 1])
>>> nearest_within(tree, np.array([[30.0, 0.0, 0.0]]), CorrespondenceParams().widened(4.0))[0].tolist()
[30.0]
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .mesh.closest import MeshClosestPoint
from .mesh.threads import THREADED_QUERY_MIN, query_workers
from .paramspec import param, validate


@dataclass(frozen=True)
class CorrespondenceParams:
    """How the skin finds the scan: which pairs count and how much."""

    max_distance_mm: float = param(10.0, unit="mm", gt=0, help="Data pairs farther apart are rejected.")
    max_angle_deg: float = param(60.0, unit="degrees", gt=0, le=180,
                                 help="Data pairs whose normals differ by more are rejected.")
    huber_mm: float = param(1.0, unit="mm", gt=0, help="Robust (Huber) threshold of the data residual.")
    point_to_plane: bool = param(True, help="Pull towards the scan's tangent plane (sliding allowed) instead of the "
                                            "point.")
    reject_boundary: bool = param(True, help="Reject data pairs on scan hole rims and borders (mesh scans only).")
    rim_tolerance_mm: float = param(
        0.0, unit="mm", ge=0,
        help="Keep a rim pair whose skin vertex lies within this distance of the rim point along the scan's "
             "tangent plane, its weight ramping to 0 over it. 0 rejects every rim pair.")
    nostril_data: bool = param(False, help="Let the prototype's nostril linings take data (no scanner sees into a "
                                           "nostril, so they are left out by default).")
    bidirectional: float = param(0.0, ge=0, help="Weight (relative to alpha) of the scan-to-model data term; 0 "
                                                 "disables it.")
    scan_thinning_mm: float = param(
        0.8, unit="mm", ge=0,
        help="The alignment and the fit iterations query a voxel-thinned view of the scan (one point per voxel of "
             "this size, hole rims kept); the final correspondences and the report use every point. 0 disables.")
    scan_samples: int = param(20000, ge=1, help="Scan points used for the scan-to-model term and for the report.")

    def __post_init__(self) -> None:
        validate(self)

    def widened(self, factor: float) -> CorrespondenceParams:
        """The same rules with the distance limit multiplied by ``factor`` (> 0).

        Examples
        --------
        >>> CorrespondenceParams().widened(4.0).distance_text()
        '40.0 mm'
        """
        return dataclasses.replace(self, max_distance_mm=self.max_distance_mm * factor)

    def capped(self, limit_mm: float) -> CorrespondenceParams:
        """The same rules with the distance limit at most ``limit_mm`` (mm, > 0).

        Examples
        --------
        >>> CorrespondenceParams().capped(5.0).distance_text(), CorrespondenceParams().capped(50.0).distance_text()
        ('5.0 mm', '10.0 mm')
        """
        return dataclasses.replace(self, max_distance_mm=min(self.max_distance_mm, limit_mm))

    def distance_text(self) -> str:
        """The distance limit as a message states it.

        Examples
        --------
        >>> CorrespondenceParams().distance_text()
        '10.0 mm'
        """
        return f"{self.max_distance_mm} mm"


def nearest_within(index: cKDTree | MeshClosestPoint, points: np.ndarray, params: CorrespondenceParams,
                   **options: Any) -> tuple[np.ndarray, np.ndarray]:
    """The nearest point (k-d tree) or closest surface point (mesh) of each of ``points`` closer than the limit.

    The one place the correspondence distance limit (``params``', a :class:`CorrespondenceParams`,
    or one derived from the reconstruction's by :meth:`~CorrespondenceParams.widened` or
    :meth:`~CorrespondenceParams.capped`) is applied. A point exactly at the limit is not found.

    Parameters
    ----------
    index : cKDTree or MeshClosestPoint
        A tree over the points to pair with, or a mesh to find the closest surface points on.
    points : (N, 3) float64, mm
    params : CorrespondenceParams
        Only its distance limit counts here.
    **options
        Passed to the index's ``query`` (e.g. ``k`` and ``per_point`` of
        :meth:`anatoface.mesh.MeshClosestPoint.query`).

    Returns
    -------
    d : (N,) float64, mm
        Distance to the nearest point (or to the closest point of the surface); ``inf`` where
        none lies closer than the limit.
    j : (N,) int64
        Its index: of the tree's point (``index.n`` where none), or of the mesh's triangle
        (meaningless where none).
    """
    limit = params.max_distance_mm
    if isinstance(index, MeshClosestPoint):
        _, d, face, _ = index.query(points, max_distance=limit, **options)
        return np.where(d < limit, d, np.inf), face
    return index.query(points, workers=query_workers(len(points)), distance_upper_bound=limit, **options)


class NearestTracker:
    """:func:`nearest_within` on a k-d tree for points that move a little between queries: the same
    answer, the tree searched again only for the points that may have changed their nearest point.

    A query after which no point moves far is a *reference*: the two nearest tree points of each
    point within the limit plus ``margin_mm`` (``d₁ ≤ d₂``). A point that has since moved by ``δ``
    keeps its nearest point while ``2δ < d₂ − d₁`` (triangle inequality: that point is at most
    ``d₁ + δ`` away, every other at least ``d₂ − δ``), and has none within the limit while it had
    none within the limit plus the margin and ``δ ≤ margin_mm``. Only the other points are searched
    again, and their reference becomes where they are now (their two nearest points searched again);
    when they are more than ``refresh`` of all, the whole query becomes a new reference. Points
    with two nearest points at the same distance are always searched again, so ties are broken as
    :func:`nearest_within` breaks them.

    Parameters
    ----------
    tree : cKDTree
    params : CorrespondenceParams
        Only its distance limit counts.
    margin_mm : float, mm
        How far beyond the limit a reference looks.
    refresh : float
        Share of points searched again above which a query becomes a new reference.

    Attributes
    ----------
    searched : int
        Points searched in the tree so far (a reference counts its points once).

    Examples
    --------
    >>> tree = cKDTree(np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]]))
    >>> track = NearestTracker(tree, CorrespondenceParams())
    >>> p = np.array([[1.0, 0.0, 0.0], [30.0, 0.0, 0.0]])
    >>> [a.round(3).tolist() for a in track.query(p)], [a.round(3).tolist() for a in track.query(p + 0.1)]
    ([[1.0, inf], [0, 2]], [[1.109, inf], [0, 2]])
    >>> track.searched  # the second query searched nothing: neither point can have changed
    2
    """

    def __init__(self, tree: cKDTree, params: CorrespondenceParams, *, margin_mm: float = 1.0,
                 refresh: float = 0.5) -> None:
        self.tree, self.limit = tree, float(params.max_distance_mm)
        self.margin, self.refresh = float(margin_mm), float(refresh)
        self.searched = 0
        self._ref: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``nearest_within(tree, points, params)``: ``d`` (N,) mm (``inf`` where none), ``j`` (N,) int64."""
        x = np.asarray(points, dtype=np.float64)
        ref = self._ref
        if ref is None or ref[0].shape != x.shape:
            return self._reference(x)
        x0, j1, d1, gap = ref
        delta = np.sqrt(np.einsum("ij,ij->i", x - x0, x - x0))
        far = ~np.isfinite(d1)
        # 1e-9 mm of slack for the rounding of the distances
        kept = np.where(far, delta <= self.margin, 2.0 * delta + 1e-9 < gap)
        redo = np.flatnonzero(~kept)
        if len(redo) > self.refresh * len(x):
            return self._reference(x)
        n = self.tree.n
        d = np.full(len(x), np.inf)
        j = np.full(len(x), n, dtype=np.int64)
        near = np.flatnonzero(kept & ~far)
        dn = np.linalg.norm(x[near] - self.tree.data[j1[near]], axis=1)
        inside = dn < self.limit
        d[near[inside]], j[near[inside]] = dn[inside], j1[near[inside]]
        if len(redo):
            # the points searched again become references of their own (where they are now), so that a
            # point that moved once is not searched again at every later query
            x0[redo] = x[redo]
            d[redo], j[redo] = self._search(x[redo], redo)
        return d, j

    def _reference(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._ref = (x.copy(), np.empty(len(x), dtype=np.int64), np.empty(len(x)), np.empty(len(x)))
        return self._search(x, slice(None))

    def _search(self, x: np.ndarray, rows) -> tuple[np.ndarray, np.ndarray]:
        """Search points ``x`` (the reference's ``rows``) for their two nearest within the limit plus the
        margin, record them in the reference and return their ``nearest_within`` answer."""
        reach = self.limit + self.margin
        dd, jj = self.tree.query(x, k=2, workers=query_workers(len(x)), distance_upper_bound=reach)
        d1, j1 = dd[:, 0], jj[:, 0]
        gap = np.where(np.isfinite(dd[:, 1]), dd[:, 1], reach) - d1
        _, ref_j, ref_d, ref_gap = self._ref
        ref_j[rows], ref_d[rows], ref_gap[rows] = j1, d1, gap
        self.searched += len(x)
        n = self.tree.n
        inside = d1 < self.limit
        d = np.where(inside, d1, np.inf)
        j = np.where(inside, j1, n)
        tie = np.flatnonzero(inside & (gap <= 0.0))  # as nearest_within breaks the tie
        if len(tie):
            d[tie], j[tie] = self.tree.query(x[tie], workers=query_workers(len(tie)), distance_upper_bound=self.limit)
        return d, j


__all__ = ["CorrespondenceParams", "NearestTracker", "THREADED_QUERY_MIN", "nearest_within", "query_workers"]
