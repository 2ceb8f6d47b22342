"""Contour constraints: scan points on a feature line hold the skin across it, not along it.

A landmark detector or an annotator knows where a lip line or a lid margin is, not which
vertex of it a point is. A contour constraint therefore pulls the model's feature line (a
polyline of skin points, e.g. the prototype's vertex path along the upper lid) towards the
scan's contour points only *across* the line: each scan point ``p`` finds its closest point
``q`` on the current model polyline, with unit tangent ``t`` and surface normal ``n`` there,
and the force acts along the in-surface normal of the curve ``b = n × t / |n × t|``:

``f = k c (r · b) b``, with ``r = p − q`` and ``c`` the point's confidence in [0, 1].

The component along the tangent is left free (the skin slides along its contour), the
component along the surface normal is left to the data term. Like the feature force it is
realised as a zero-length spring to a target recomputed every outer iteration
(:meth:`Contours.targets`), so it plugs into the implicit and explicit integrators unchanged:
the target lies at ``x + (r · b) b`` and moves with the iterate along the tangent.

References
----------
Zhang, Sim & Sung (2005), section 3 (the feature force this generalises from points to curves).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..mesh import adjacency as mesh_adjacency
from ..mesh import edges
from ..prototype.ibug68 import prototype_contour_paths


@dataclass(frozen=True, eq=False)
class Contours:
    """Point-to-curve constraints of one skin level.

    Attributes
    ----------
    names : tuple of str
        Contour names, in order.
    anchor : (M, V) CSR float64
        Row m: barycentric weights of polyline node m on the level's vertices (all contours' nodes).
    seg_start, seg_end : (S,) int64
        Nodes of each polyline segment.
    points : (P, 3) float64, mm
        Scan contour points.
    weight : (P,) float64
        Confidence of each point, in [0, 1].
    point_contour : (P,) int64
        Contour (index into ``names``) of each point.
    pair_point, pair_segment : (R,) int64
        Every (point, segment of the point's contour) pair, sorted by point.
    spread : (M, V) CSR float64
        The nodes' weights spread to the vertices within ``q_ref`` edge hops (falloff
        ``1 − h / (q_ref + 1)``, as the feature springs): a contour point drags the skin around
        its closest point along, its own shape kept, rather than pulling single vertices out.
    strength : float
        Multiplier of the feature stiffness (1: a contour point weighs as much as a landmark).
    """

    names: tuple[str, ...]
    anchor: sp.csr_matrix
    seg_start: np.ndarray
    seg_end: np.ndarray
    points: np.ndarray
    weight: np.ndarray
    point_contour: np.ndarray
    pair_point: np.ndarray
    pair_segment: np.ndarray
    spread: sp.csr_matrix
    strength: float = 1.0

    def closest(self, x: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Closest point of each scan point on its model contour, and the curve's in-surface normal there.

        Parameters
        ----------
        x : (V, 3) float64, mm
        normals : (V, 3) float64
            Unit vertex normals of ``x``.

        Returns
        -------
        segment : (P,) int64
        t : (P,) float64
            Position along the segment, in [0, 1].
        q : (P, 3) float64, mm
        across : (P, 3) float64
            Unit vector ``n × tangent`` (in the surface, across the contour).
        """
        both = self.anchor @ np.hstack([x, normals])
        nodes, nn = both[:, :3], both[:, 3:]
        a, b = nodes[self.seg_start[self.pair_segment]], nodes[self.seg_end[self.pair_segment]]
        ab = b - a
        p = self.points[self.pair_point]
        den = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(den, 1e-24), 0.0, 1.0)
        q = a + t[:, None] * ab
        d2 = np.einsum("ij,ij->i", p - q, p - q)
        best = self._nearest_pair(d2)
        seg, tb, qb = self.pair_segment[best], t[best], q[best]
        tan = ab[best] / np.sqrt(np.maximum(den[best], 1e-24))[:, None]
        n = (1.0 - tb)[:, None] * nn[self.seg_start[seg]] + tb[:, None] * nn[self.seg_end[seg]]
        c = np.cross(n, tan)
        c /= np.maximum(np.linalg.norm(c, axis=1), 1e-12)[:, None]
        return seg, tb, qb, c

    def targets(self, x: np.ndarray, normals: np.ndarray, strength: float) -> tuple[np.ndarray, np.ndarray]:
        """Zero-length spring targets and stiffnesses realising the contour forces.

        The across-contour residual ``(r · b) b`` of each scan point is shared by the
        level vertices under its closest point (barycentric weights of the segment's two nodes
        times the point's confidence); a vertex's target is its position plus the weighted
        mean of the residuals it carries.

        Parameters
        ----------
        x : (V, 3) float64, mm
        normals : (V, 3) float64
        strength : float, mN/mm
            The feature stiffness ``β / L``; multiplied by :attr:`strength`.

        Returns
        -------
        target : (V, 3) float64, mm
        stiffness : (V,) float64, mN/mm
        """
        seg, t, q, across = self.closest(x, normals)
        r = self.points - q
        d = np.einsum("ij,ij->i", r, across)[:, None] * across
        # vertex weights of each point: (1 - t) * spread[start] + t * spread[end], times confidence, over the union
        # of the two rows (:attr:`_segment_spread`); summed per vertex point by point, as the CSR product of the
        # points' node weights with ``spread`` and a bincount over its entries summed them
        nv = x.shape[0]
        cols, w_start, w_end = (a[seg] for a in self._segment_spread)                 # (P, K) each
        w = ((1.0 - t) * self.weight)[:, None] * w_start + (t * self.weight)[:, None] * w_end
        cols = cols.ravel()
        wsum = np.bincount(cols, weights=w.ravel(), minlength=nv + 1)[:nv]
        shift = np.empty((nv, 3))
        for k in range(3):
            shift[:, k] = np.bincount(cols, weights=(w * d[:, k, None]).ravel(), minlength=nv + 1)[:nv]
        has = wsum > 0
        shift[has] /= wsum[has, None]
        return x + shift, strength * self.strength * np.minimum(wsum, 1.0)

    def residual_mm(self, x: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Across-contour distance of each scan point from its model contour, (P,) mm (signed)."""
        _, _, q, across = self.closest(x, normals)
        return np.einsum("ij,ij->i", self.points - q, across)

    @functools.cached_property
    def _pair_starts(self) -> np.ndarray:
        """First pair of each point (pairs are sorted by point; every point has at least one segment)."""
        pp = self.pair_point
        return np.flatnonzero(np.r_[True, pp[1:] != pp[:-1]])

    @functools.cached_property
    def _segment_spread(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per segment, the union of its two nodes' :attr:`spread` rows, padded to the longest: (S, K) vertex ids
        (``V`` in the padding) and the start and end nodes' weights there (0 where a row has none)."""
        ptr, idx, val = self.spread.indptr, self.spread.indices, self.spread.data
        parts = []
        for end, nodes in enumerate((self.seg_start, self.seg_end)):
            cnt = ptr[nodes + 1] - ptr[nodes]
            pos = np.repeat(ptr[nodes], cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            parts.append((np.repeat(np.arange(len(nodes)), cnt), idx[pos], val[pos], np.full(len(pos), end)))
        seg, col, v, end = (np.concatenate(z) for z in zip(*parts, strict=True))
        order = np.lexsort((col, seg))
        seg, col, v, end = seg[order], col[order], v[order], end[order]
        new = np.r_[True, (seg[1:] != seg[:-1]) | (col[1:] != col[:-1])]       # a new (segment, vertex) slot
        slot = np.cumsum(new) - 1
        first = np.searchsorted(seg[new], np.arange(len(self.seg_start)))      # each segment's first slot
        k = slot - first[seg]
        out_cols = np.full((len(self.seg_start), int(k.max()) + 1 if len(k) else 1), self.spread.shape[1])
        out_cols[seg, k] = col
        ws = np.zeros(out_cols.shape), np.zeros(out_cols.shape)
        for e in (0, 1):
            ws[e][seg[end == e], k[end == e]] = v[end == e]
        return out_cols, ws[0], ws[1]

    def _nearest_pair(self, d2: np.ndarray) -> np.ndarray:
        """Per point, its pair of least ``d2`` (the first of equals; the first pair where all are NaN)."""
        starts = self._pair_starts
        low = np.fmin.reduceat(d2, starts)
        counts = np.diff(np.r_[starts, len(d2)])
        pos = np.where(d2 == np.repeat(low, counts), np.arange(len(d2)), len(d2))
        best = np.minimum.reduceat(pos, starts)
        return np.where(best < len(d2), best, starts)


def _hop_falloff(adjacency: sp.spmatrix, q_ref: int, rows: np.ndarray | None = None) -> sp.csr_matrix:
    """(V, V) weights ``1 − h / (q_ref + 1)`` of vertex pairs ``h ≤ q_ref`` edge hops apart (1 on the diagonal);
    with ``rows``, only those vertices' rows, (len(rows), V) (the same numbers: the hops are walked from them)."""
    nv = adjacency.shape[0]
    a = ((abs(adjacency) + sp.identity(nv, format="csr")) > 0).astype(np.float64).tocsr()
    out = sp.identity(nv, format="csr")
    if rows is not None:
        out = out[np.asarray(rows)]
    reach = out
    for h in range(1, q_ref + 1):
        nxt = ((reach @ a) > 0).astype(np.float64)
        out = out + (1.0 - h / (q_ref + 1.0)) * (nxt - reach)
        reach = nxt
    return out.tocsr()


def build_contours(n_vertices: int, polylines: Mapping[str, tuple[np.ndarray, np.ndarray]],
                   points: Mapping[str, np.ndarray], *, weights: Mapping[str, np.ndarray] | None = None,
                   strength: float = 1.0, q_ref: int = 0, adjacency: sp.spmatrix | None = None) -> Contours:
    """Contour constraints of one skin level.

    Parameters
    ----------
    n_vertices : int
        Vertices of the level.
    polylines : dict of str to ((M, 3) int64, (M, 3) float64)
        Per contour, the model polyline's nodes: vertices of the level triangle holding each
        node and barycentric weights (repeat a vertex for a node at a vertex), in order along
        the contour.
    points : dict of str to (P, 3) float64, mm
        Scan points on each contour (any order, any number ≥ 1); contours without a polyline
        are an error, polylines without points are left out.
    weights : dict of str to (P,) float64, optional
        Confidence of each point in [0, 1] (default 1).
    strength : float
        Multiplier of the feature stiffness.
    q_ref : int
        The force is spread over the vertices within this many edge hops of the closest
        point's nodes (0: the nodes alone); needs ``adjacency`` when > 0.
    adjacency : sparse (V, V), optional
        Vertex adjacency of the level.

    Returns
    -------
    Contours

    Raises
    ------
    InputError
        Unknown contour names, points of the wrong shape or not finite, weights outside [0, 1].

    Examples
    --------
    >>> import numpy as np
    >>> line = (np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2]]), np.ones((3, 3)) / 3)
    >>> c = build_contours(3, {"lip": line}, {"lip": np.array([[0.5, 1.0, 0.0]])})
    >>> c.anchor.shape, c.seg_start.tolist(), c.pair_segment.tolist()
    ((3, 3), [0, 1], [0, 1])
    """
    if not isinstance(points, Mapping):
        raise InputError("contour points should be a dict of contour name -> (P, 3) positions in mm")
    unknown = sorted(set(points) - set(polylines))
    if unknown:
        raise InputError(f"unknown contours {unknown}; expected names among {sorted(polylines)}")
    if not np.isfinite(strength) or strength < 0:
        raise InputError(f"contour strength should be a finite number >= 0, got {strength}")
    names, rows, cols, vals, s0, s1, pts, wts, pp, ps, pc = [], [], [], [], [], [], [], [], [], [], []
    node0 = seg0 = pnt0 = 0
    for name in polylines:
        if name not in points:
            continue
        p = np.asarray(points[name], dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            raise InputError(f"contour {name!r}: points should have shape (P, 3) with P >= 1, shape is {p.shape}")
        keep = np.isfinite(p).all(axis=1)
        w = np.ones(len(p)) if weights is None or name not in weights else np.asarray(weights[name], dtype=np.float64)
        if w.shape != (len(p),) or not np.isfinite(w).all() or (w < 0).any() or (w > 1).any():
            raise InputError(f"contour {name!r}: weights should be {len(p)} numbers in [0, 1], got shape {w.shape}")
        p, w = p[keep], w[keep]
        if len(p) == 0:
            continue
        vf, vb = (np.asarray(a) for a in polylines[name])
        m = len(vf)
        if vf.shape != (m, 3) or vb.shape != (m, 3) or m < 2:
            raise InputError(f"contour {name!r}: the polyline needs (M, 3) node vertices and weights, M >= 2")
        names.append(name)
        rows.append(np.repeat(np.arange(m) + node0, 3))
        cols.append(vf.ravel())
        vals.append(vb.ravel())
        s = np.arange(m - 1) + seg0
        s0.append(np.arange(m - 1) + node0)
        s1.append(np.arange(1, m) + node0)
        pts.append(p)
        wts.append(w)
        pc.append(np.full(len(p), len(names) - 1))
        pp.append(np.repeat(np.arange(len(p)) + pnt0, m - 1))
        ps.append(np.tile(s, len(p)))
        node0, seg0, pnt0 = node0 + m, seg0 + m - 1, pnt0 + len(p)
    if not names:
        raise InputError("no contour has finite points")
    if q_ref < 0 or (q_ref > 0 and adjacency is None):
        raise InputError(f"q_ref should be >= 0 (and > 0 only with an adjacency), got {q_ref}")
    anchor = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(node0, n_vertices))
    if q_ref == 0:
        spread = anchor
    else:  # the falloff's rows of the vertices the nodes lie on only (the product needs no others)
        used = np.unique(anchor.indices)
        spread = (anchor[:, used] @ _hop_falloff(adjacency, q_ref, used)).tocsr()
    return Contours(tuple(names), anchor, np.concatenate(s0).astype(np.int64), np.concatenate(s1).astype(np.int64),
                    np.concatenate(pts), np.concatenate(wts), np.concatenate(pc).astype(np.int64),
                    np.concatenate(pp).astype(np.int64),
                    np.concatenate(ps).astype(np.int64), spread, float(strength))


def vertex_polylines(paths: Mapping[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Polylines whose nodes are vertices (``build_contours``'s form), from vertex paths.

    >>> import numpy as np
    >>> f, b = vertex_polylines({"a": np.array([4, 5])})["a"]
    >>> f.tolist(), b.tolist()
    ([[4, 4, 4], [5, 5, 5]], [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    """
    out = {}
    for name, path in paths.items():
        p = np.asarray(path, dtype=np.int64)
        bary = np.zeros((len(p), 3))
        bary[:, 0] = 1.0
        out[name] = (np.repeat(p[:, None], 3, axis=1), bary)
    return out




def prototype_contours(proto, points: Mapping[str, np.ndarray], *, weights: Mapping[str, np.ndarray] | None = None,
                       strength: float = 1.0, q_ref: int = 2) -> tuple[Contours, Contours]:
    """Contour constraints on the prototype's iBUG-68 contours, for its coarse and full levels.

    Parameters
    ----------
    proto : Prototype
        The prototype (or a template in its topology: :meth:`Prototype.with_template`).
    points : dict of str to (P, 3) float64, mm
        Scan points per contour, keyed by :data:`anatoface.prototype.ibug68.IBUG68_CONTOURS` names.
    weights : dict of str to (P,) float64, optional
        Confidences in [0, 1].
    strength : float
        Multiplier of the feature stiffness.
    q_ref : int
        Edge hops the force is spread over on the full level (scaled by the edge-length ratio on
        the coarse one), as ``FitParams.q_ref`` for the landmarks.

    Returns
    -------
    coarse, full : Contours
    """
    paths = prototype_contour_paths()
    unknown = sorted(set(points) - set(paths))
    if unknown:
        raise InputError(f"unknown contours {unknown}; expected names among {sorted(paths)}")
    paths = {k: v for k, v in paths.items() if k in points}
    skin, c = proto.skin, proto.coarse
    full = build_contours(len(skin.vertices), vertex_polylines(paths), points, weights=weights,
                          strength=strength, q_ref=q_ref, adjacency=skin.adjacency)
    cpoly = {k: (c.faces[c.fine_face[p]], c.fine_bary[p]) for k, p in paths.items()}

    def mean_edge(v, e):
        return float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())

    # (the full level's edges as the skin keeps them: the same array, found once per prototype)
    qc = int(max(0, round(q_ref * mean_edge(skin.vertices, skin.edges) / mean_edge(c.vertices, edges(c.faces)))))
    coarse = build_contours(len(c.vertices), cpoly, points, weights=weights, strength=strength, q_ref=qc,
                            adjacency=mesh_adjacency(c.faces, len(c.vertices)) if qc > 0 else None)
    return coarse, full


__all__ = ["Contours", "build_contours", "prototype_contours", "vertex_polylines"]
