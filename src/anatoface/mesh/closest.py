"""Closest points on triangle meshes and barycentric location."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .threads import query_workers


def point_triangle_closest(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on triangles to points, vectorised (Ericson, *Real-Time Collision Detection*, 5.1.5).

    Parameters
    ----------
    p, a, b, c : ndarray, (N, 3)
        Query points and triangle corners, row by row.

    Returns
    -------
    closest : ndarray, (N, 3)
    bary : ndarray, (N, 3)
        Barycentric coordinates of ``closest`` with respect to (a, b, c).

    Examples
    --------
    >>> a, b, c = np.eye(3)[None, 0] * 0, np.eye(3)[None, 0], np.eye(3)[None, 1]
    >>> q, w = point_triangle_closest(np.array([[0.25, 0.25, 1.0]]), a, b, c)
    >>> q.round(6).tolist(), w.round(6).tolist()
    ([[0.25, 0.25, 0.0]], [[0.5, 0.25, 0.25]])
    """
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    # the dot products with bp = ap - ab and cp = ap - ac, from three more
    ab2 = np.einsum("ij,ij->i", ab, ab)
    ac2 = np.einsum("ij,ij->i", ac, ac)
    abac = np.einsum("ij,ij->i", ab, ac)
    d3 = d1 - ab2
    d4 = d2 - abac
    d5 = d1 - abac
    d6 = d2 - ac2
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    eps = 1e-300

    def ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
        return num / np.where(np.abs(den) > eps, den, eps)

    # (v, w) are the weights of b and c. Ericson tests the Voronoi regions in the order vertex a,
    # vertex b, edge ab, vertex c, edge ac, edge bc, face; here the face comes first and each
    # region, in the reverse order, overrides what came before where its test holds
    v = ratio(vb, va + vb + vc)
    w = ratio(vc, va + vb + vc)
    e1, e2 = d4 - d3, d5 - d6
    t = ratio(e1, e1 + e2)
    m = (va <= 0) & (e1 >= 0) & (e2 >= 0)
    v, w = np.where(m, 1 - t, v), np.where(m, t, w)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    v, w = np.where(m, 0.0, v), np.where(m, ratio(d2, d2 - d6), w)
    m = (d6 >= 0) & (d5 <= d6)
    v, w = np.where(m, 0.0, v), np.where(m, 1.0, w)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    v, w = np.where(m, ratio(d1, d1 - d3), v), np.where(m, 0.0, w)
    m = (d3 >= 0) & (d4 <= d3)
    v, w = np.where(m, 1.0, v), np.where(m, 0.0, w)
    m = (d1 <= 0) & (d2 <= 0)
    v, w = np.where(m, 0.0, v), np.where(m, 0.0, w)
    q = a + v[:, None] * ab + w[:, None] * ac
    return q, np.stack([1 - v - w, v, w], axis=1)


def triangle_samples(vertices: np.ndarray, faces: np.ndarray, *, split: float = 1.5
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points standing for the triangles of a mesh in a search tree, big triangles split.

    Each triangle is represented by its centroid; triangles over ``split`` times the
    median size are represented by the centroids of a regular n×n subdivision instead, so
    that the few big ones (scan hole fills, a head's coarse back, a warped skull's rim)
    do not loosen the search bound (the largest sample radius) of every query. The split
    size grows from the median only where splitting would more than quadruple the
    number of samples.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    split : float
        Triangles with a centroid-to-corner radius above ``split`` × the median are split.

    Returns
    -------
    points : (S, 3) float64
        Sample points (sub-triangle centroids).
    owner : (S,) int64
        Triangle of each sample.
    radius : (S,) float64
        Distance from each sample to the farthest corner of its (sub-)triangle: every point
        of the triangle lies within ``radius`` of one of its samples.
    """
    tri = vertices[faces]
    if len(tri) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0)
    # the same floats as tri.mean(axis=1) and norm(tri - cen, axis=2).max(axis=1), without numpy's strided
    # reductions over the short axes (a third of the time on a 240k-triangle scan); sqrt is monotonic
    cen = (tri[:, 0] + tri[:, 1] + tri[:, 2]) / 3
    d = tri - cen[:, None]
    d *= d
    rad = np.sqrt((d[:, :, 0] + d[:, :, 1] + d[:, :, 2]).max(axis=1))
    nsub = np.ones(len(rad), dtype=np.int64)
    for pct in (50, 75, 90, 100):
        r0 = split * float(np.percentile(rad, pct))
        if not r0 > 0:  # most triangles degenerate at this percentile: try a larger one
            continue
        n = np.maximum(1.0, np.ceil(rad / r0))
        if (n * n).sum() <= 4 * len(rad):  # in floats: no integer overflow for huge ratios
            nsub = n.astype(np.int64)
            break
    pts = [cen[nsub == 1]]
    owner = [np.flatnonzero(nsub == 1)]
    for n in np.unique(nsub[nsub > 1]):
        ids = np.flatnonzero(nsub == n)
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        up = (i + j) <= n - 1
        dn = (i + j) <= n - 2
        bu = np.stack([(i[up] + 1 / 3) / n, (j[up] + 1 / 3) / n], 1)
        bd = np.stack([(i[dn] + 2 / 3) / n, (j[dn] + 2 / 3) / n], 1)
        b = np.concatenate([bu, bd])
        w = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], 1)
        t = tri[ids]  # sum_k w[s, k] t[:, k] (as einsum "sk,tkj->tsj" adds them, in half its time)
        pts.append((w[None, :, 0, None] * t[:, None, 0] + w[None, :, 1, None] * t[:, None, 1]
                    + w[None, :, 2, None] * t[:, None, 2]).reshape(-1, 3))
        owner.append(np.repeat(ids, len(w)))
    owner_all = np.concatenate(owner)
    # sub-triangles are similar to their triangle, scaled by 1/n (up and down ones alike)
    return np.concatenate(pts), owner_all, (rad / nsub)[owner_all]


class MeshClosestPoint:
    """Reusable closest-point query structure for one triangle mesh.

    Builds a :class:`scipy.spatial.cKDTree` over triangle centroids once; each
    query tests the ``k`` nearest triangles exactly and widens the search for the
    few points where a farther triangle could still be closer, so results are exact.

    Parameters
    ----------
    vertices : ndarray, (V, 3) float64
    faces : ndarray, (F, 3) int64
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.centroids, self.owner, self.sample_radius = triangle_samples(self.vertices, self.faces)
        self.radius = float(self.sample_radius.max()) if len(self.sample_radius) else 0.0
        self.tree = cKDTree(self.centroids)
        # one sample per triangle (its first), to test each candidate triangle once (``test`` takes samples)
        self._first_sample = np.unique(self.owner, return_index=True)[1]
        # voxel size for grouping near-surface queries (:meth:`query`)
        self._voxel = max(float(np.median(self.sample_radius)), 1e-9) if len(self.sample_radius) else 1.0
        # each triangle's centroid and bounding radius, the per-point bounds of :meth:`query_clustered`
        tri = self.vertices[self.faces]
        self._tri_centre = tri.mean(axis=1)
        self._tri_radius = np.linalg.norm(tri - self._tri_centre[:, None], axis=2).max(axis=1)

    def query(self, points: np.ndarray, *, k: int = 8, max_distance: float = np.inf, per_point: bool = False
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points.

        Parameters
        ----------
        points : ndarray, (N, 3)
        k : int
            Initial number of candidate triangles per point (of the per-point search).
        max_distance : float
            Results are exact up to this distance (mm); beyond it the search stops
            early and the returned point is a close, not necessarily the closest, one.
        per_point : bool
            Search point by point, without the voxel clusters near the surface (see Notes).
            Faster for sparse points on or very near the surface, such as a random sample of a
            scan against the mesh fitted to it (with ``k`` about 24); slower for dense points or
            points a few millimetres off. Exact either way.

        Returns
        -------
        closest : (N, 3) float64
        distance : (N,) float64
        face : (N,) int64
        bary : (N, 3) float64

        Raises
        ------
        ValueError
            ``points`` not an (N, 3) array of finite numbers.

        Notes
        -----
        Points within twice the largest sample radius of a sample (near the surface) are grouped
        by voxels of the median sample radius and answered by :meth:`query_clustered`, which
        needs one candidate search per voxel instead of per point; the others go through a
        per-point search: the ``k`` nearest samples, of which only those that can beat the exact
        distance to the nearest one's triangle are tested, then a wider exact search where
        those cannot certify the answer. Both are exact up to ``max_distance``.
        """
        p = _finite_points(points)
        if per_point or len(p) < _CLUSTER_MIN_POINTS or len(self.centroids) == 0:
            return self._query_points(p, k=k, max_distance=max_distance)
        d0, _ = self.tree.query(p, k=1, distance_upper_bound=2.0 * self.radius, workers=query_workers(len(p)))
        near = np.flatnonzero(np.isfinite(d0))
        if len(near) < _CLUSTER_MIN_POINTS:
            return self._query_points(p, k=k, max_distance=max_distance)
        key = np.floor(p[near] / self._voxel).astype(np.int64)
        key -= key.min(axis=0)
        ext = key.max(axis=0) + 1
        if float(np.prod(ext.astype(np.float64))) < 2.0 ** 62:  # one label per voxel, no collisions
            label = (key[:, 0] * ext[1] + key[:, 1]) * ext[2] + key[:, 2]
        else:  # a huge mesh for its triangle size: label the occupied voxels instead
            label = np.unique(key, axis=0, return_inverse=True)[1].ravel()
        q, d, face, w = self.query_clustered(p[near], label, max_distance=max_distance)
        out = (np.zeros((len(p), 3)), np.full(len(p), np.inf), np.zeros(len(p), dtype=np.int64), np.zeros((len(p), 3)))
        for o, a in zip(out, (q, d, face, w), strict=True):
            o[near] = a
        rest = np.ones(len(p), dtype=bool)
        rest[near[face >= 0]] = False  # out of reach of their whole voxel: the per-point search
        if rest.any():
            for o, a in zip(out, self._query_points(p[rest], k=k, max_distance=max_distance), strict=True):
                o[rest] = a
        return out

    def _query_points(self, p: np.ndarray, *, k: int, max_distance: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`query` point by point (finite (N, 3) ``p``)."""
        n = len(p)
        nf = len(self.centroids)
        best_q = np.zeros((n, 3))
        best_d = np.full(n, np.inf)
        best_f = np.zeros(n, dtype=np.int64)
        best_w = np.zeros((n, 3))
        todo = np.arange(n)
        def test(rows_pt: np.ndarray, cand: np.ndarray) -> None:
            # exact distances from points p[rows_pt] to sample owners cand (flat pairs)
            ff = self.owner[cand]
            tri = self.faces[ff]
            pp = p[rows_pt]
            q, w = point_triangle_closest(pp, self.vertices[tri[:, 0]], self.vertices[tri[:, 1]],
                                          self.vertices[tri[:, 2]])
            d = np.linalg.norm(q - pp, axis=1)
            order = np.lexsort((d, rows_pt))
            first = np.ones(len(order), dtype=bool)
            first[1:] = rows_pt[order[1:]] != rows_pt[order[:-1]]
            sel = order[first]
            r = rows_pt[sel]
            better = d[sel] < best_d[r]
            r, sel = r[better], sel[better]
            best_d[r] = d[sel]
            best_q[r] = q[sel]
            best_f[r] = ff[sel]
            best_w[r] = w[sel]

        budget = 2_000_000  # point-triangle pairs per batch (memory bound)
        kk = min(k, nf)
        reach = max_distance + self.radius
        unsure_all = []
        step = max(1, budget // kk)
        for c0 in range(0, n, step):
            idx = todo[c0:c0 + step]
            # samples beyond max_distance + radius stand for triangles beyond max_distance: a bounded
            # search skips them (points far off the mesh would otherwise visit much of the tree)
            dk, ik = self.tree.query(p[idx], k=kk, distance_upper_bound=reach, workers=query_workers(len(idx)))
            dk = dk.reshape(len(idx), kk)
            ik = ik.reshape(len(idx), kk)
            none = ~np.isfinite(dk[:, 0])
            if none.any():  # nothing in reach: any close triangle will do, from an approximate search
                d1, i1 = self.tree.query(p[idx[none]], k=1, eps=1.0, workers=query_workers(int(none.sum())))
                dk[none, 0], ik[none, 0] = d1, i1
            found = np.isfinite(dk)
            ik = np.where(found, ik, 0)
            # the nearest sample's triangle, exactly: its distance bounds the answer from above, and a
            # candidate whose sample, less its radius, is farther than that cannot be closer
            ff = self.owner[ik]
            tri = self.faces[ff[:, 0]]
            pp = p[idx]
            q0, w0 = point_triangle_closest(pp, self.vertices[tri[:, 0]], self.vertices[tri[:, 1]],
                                            self.vertices[tri[:, 2]])
            d0 = np.linalg.norm(q0 - pp, axis=1)
            live = found & (dk - self.sample_radius[ik] <= d0[:, None]) & (ff != ff[:, :1])
            rows, cols = np.nonzero(live)
            tri = self.faces[ff[rows, cols]]
            pp = p[idx[rows]]
            q, w = point_triangle_closest(pp, self.vertices[tri[:, 0]], self.vertices[tri[:, 1]],
                                          self.vertices[tri[:, 2]])
            d = np.full((len(idx), kk), np.inf)
            d[:, 0] = d0
            d[rows, cols] = np.linalg.norm(q - pp, axis=1)
            j = np.argmin(d, axis=1)
            # each (point, column) pair's row in the tested results: column 0 first, then the live ones
            q, w = np.concatenate([q0, q]), np.concatenate([w0, w])
            pair = np.zeros((len(idx), kk), dtype=np.int64)
            pair[:, 0] = np.arange(len(idx))
            pair[rows, cols] = len(idx) + np.arange(len(rows))
            sel = pair[np.arange(len(idx)), j]
            best_d[idx] = d[np.arange(len(idx)), j]
            best_q[idx] = q[sel]
            best_f[idx] = ff[np.arange(len(idx)), j]
            best_w[idx] = w[sel]
            if kk < nf:
                # samples beyond the k-th are at least dk[:, -1] - radius away
                bound = dk[:, -1] - self.radius
                unsure_all.append(idx[(best_d[idx] > bound) & (bound < max_distance)])
        todo = np.concatenate(unsure_all) if unsure_all else np.zeros(0, dtype=np.int64)
        n_tri = len(self.faces)

        def test_samples(rows_pt: np.ndarray, cand: np.ndarray) -> None:
            # a triangle is no closer than its sample's distance less the sample's radius:
            # drop the samples that cannot beat the best so far, then repeated triangles
            lower = np.linalg.norm(self.centroids[cand] - p[rows_pt], axis=1) - self.sample_radius[cand]
            keep = lower <= np.minimum(best_d[rows_pt], max_distance)
            key = np.unique(rows_pt[keep] * n_tri + self.owner[cand[keep]])
            rows_pt, cand = key // n_tri, self._first_sample[key % n_tri]
            for s0 in range(0, len(cand), budget):
                test(rows_pt[s0:s0 + budget], cand[s0:s0 + budget])

        # the rest: every sample within best distance + radius. First the nearest ``wide``
        # samples within that radius as fixed-width arrays (coarse meshes leave most points
        # here, and ball queries return Python lists); the few points with more samples in
        # range than that go through the ball query (exact, chunked).
        wide = min(32, len(self.centroids))
        # points far off the mesh (search radius several sample radii) have many samples in range
        far = np.minimum(best_d[todo], max_distance) > 2.0 * self.radius
        full = [todo[far]]
        todo = todo[~far]
        step = max(1, budget // wide)
        for c0 in range(0, len(todo), step):
            idx = todo[c0:c0 + step]
            radius = np.minimum(best_d[idx], max_distance) + self.radius
            dw, iw = self.tree.query(p[idx], k=wide, distance_upper_bound=float(radius.max()), workers=query_workers(len(idx)))
            dw, iw = dw.reshape(len(idx), wide), iw.reshape(len(idx), wide)
            ok = dw <= radius[:, None]
            if wide < len(self.centroids):
                full.append(idx[ok[:, -1]])  # saturated: more samples in range than ``wide``
            test_samples(np.repeat(idx, ok.sum(axis=1)), iw[ok])
        todo = np.concatenate(full)
        c0 = 0
        while c0 < len(todo):
            idx = todo[c0:c0 + 1024]
            c0 += len(idx)
            radius = np.minimum(best_d[idx], max_distance) + self.radius
            lists = self.tree.query_ball_point(p[idx], radius, workers=query_workers(len(idx)))
            lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(idx))
            if lens.sum() == 0:
                continue
            cand = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists if len(x)])
            test_samples(np.repeat(idx, lens), cand)
        return best_q, best_d, best_f, best_w

    def query_clustered(self, points: np.ndarray, cluster: np.ndarray, *, max_distance: float = np.inf,
                        budget: int = 1 << 20) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points for points that come in small, tight clusters (exact).

        One candidate search per cluster instead of per point: every triangle that can be closest
        to some point of a cluster has a sample within ``d₀ + 2ρ + r`` of the cluster's centre
        (``d₀`` the centre's distance to its nearest sample, ``ρ`` the cluster's radius, ``r`` the
        sample radius). Each point then tests exactly only the candidates whose sample, less its
        radius, is no farther than the point's nearest candidate sample. Fast when clusters are
        small compared with the triangles (the texels of one skin triangle in a texture transfer).

        Parameters
        ----------
        points : (N, 3) float64
        cluster : (N,) int64
            Cluster label of each point (any integers; points of one cluster should lie close together).
        max_distance : float
            As in :meth:`query`: exact up to this distance; farther points get a close surface
            point, or (when their whole cluster is out of reach) distance ``inf``, face -1.
        budget : int
            Point-candidate pairs per batch (memory bound).

        Returns
        -------
        closest : (N, 3) float64
        distance : (N,) float64
        face : (N,) int64
        bary : (N, 3) float64

        Raises
        ------
        ValueError
            ``points`` not an (N, 3) array of finite numbers, or ``cluster`` not of shape (N,).

        Examples
        --------
        >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
        >>> m = MeshClosestPoint(v, np.array([[0, 1, 2]]))
        >>> _, d, f, _ = m.query_clustered(np.array([[0.2, 0.2, 2.0], [0.3, 0.2, 2.0]]), np.array([7, 7]))
        >>> d.tolist(), f.tolist()
        ([2.0, 2.0], [0, 0])
        """
        p = _finite_points(points)
        n = len(p)
        best_q = np.zeros((n, 3))
        best_d = np.full(n, np.inf)
        best_f = np.full(n, -1, dtype=np.int64)
        best_w = np.zeros((n, 3))
        if n == 0 or len(self.centroids) == 0:
            return best_q, best_d, best_f, best_w
        cluster = np.asarray(cluster)
        if cluster.shape != (n,):
            raise ValueError(f"cluster should have one label per point, shape ({n},), got {cluster.shape}")
        labels, group = np.unique(cluster, return_inverse=True)
        order = np.argsort(group, kind="stable")
        counts = np.bincount(group, minlength=len(labels))
        starts = np.concatenate([[0], np.cumsum(counts)])
        centre = np.zeros((len(labels), 3))
        np.add.at(centre, group, p)
        centre /= counts[:, None]
        rho = np.zeros(len(labels))
        np.maximum.at(rho, group, np.linalg.norm(p - centre[group], axis=1))
        d0, _ = self.tree.query(centre, k=1, workers=query_workers(len(centre)))
        # what a point of the cluster can be from the mesh (at most), capped where exactness ends
        reach = np.minimum(d0 + rho, max_distance) + rho
        balls = self.tree.query_ball_point(centre, reach + self.radius, workers=query_workers(len(centre)))
        sizes = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(balls))
        g_of = np.repeat(np.arange(len(labels)), sizes)
        cand = np.concatenate([np.asarray(b, dtype=np.int64) for b in balls]) if len(balls) else np.zeros(0, np.int64)
        keep = np.linalg.norm(self.centroids[cand] - centre[g_of], axis=1) - self.sample_radius[cand] <= reach[g_of]
        # candidate triangles per cluster, each once (its samples stand for parts of it)
        nf = len(self.faces)
        key = np.unique(g_of[keep] * nf + self.owner[cand[keep]])
        g_of, cand_tri = key // nf, key % nf
        t_centre, t_radius = self._tri_centre, self._tri_radius
        m_g = np.bincount(g_of, minlength=len(labels))
        c_start = np.concatenate([[0], np.cumsum(m_g)])
        cum = np.cumsum(counts * m_g)  # point-candidate pairs up to each cluster
        g0 = 0
        while g0 < len(labels):
            base = cum[g0 - 1] if g0 else 0
            g1 = max(g0 + 1, int(np.searchsorted(cum, base + budget, side="right")))
            # the points of clusters g0..g1-1, less those of clusters with no candidate (out of reach)
            pts = order[starts[g0]:starts[g1]]
            g0 = g1
            per_pt_g = group[pts]
            inside = m_g[per_pt_g] > 0
            pts, per_pt_g = pts[inside], per_pt_g[inside]
            if len(pts) == 0:
                continue
            # pairs (point, candidate triangle): each point with each candidate of its cluster
            reps = m_g[per_pt_g]
            seg = np.cumsum(reps) - reps
            row = np.repeat(pts, reps)
            k = np.arange(len(row)) - np.repeat(seg, reps)
            tid = cand_tri[np.repeat(c_start[per_pt_g], reps) + k]
            dist = np.linalg.norm(t_centre[tid] - p[row], axis=1)
            # the triangle of each point's nearest centroid, exactly: its distance bounds the answer
            # from above, and only triangles whose bounding sphere comes that close can beat it
            near = _run_argmin(dist, seg, reps)
            tri = self.faces[tid[near]]
            q0, w0 = point_triangle_closest(p[pts], self.vertices[tri[:, 0]], self.vertices[tri[:, 1]],
                                            self.vertices[tri[:, 2]])
            d0p = np.linalg.norm(q0 - p[pts], axis=1)
            live = dist - t_radius[tid] <= np.repeat(d0p, reps)
            live[near] = False
            row, tid = np.concatenate([pts, row[live]]), np.concatenate([tid[near], tid[live]])
            tri = self.faces[tid[len(pts):]]
            q, w = point_triangle_closest(p[row[len(pts):]], self.vertices[tri[:, 0]], self.vertices[tri[:, 1]],
                                          self.vertices[tri[:, 2]])
            q, w = np.concatenate([q0, q]), np.concatenate([w0, w])
            d = np.concatenate([d0p, np.linalg.norm(q[len(pts):] - p[row[len(pts):]], axis=1)])
            o = np.argsort(row, kind="stable")  # runs per point again
            row, tid, q, w, d = row[o], tid[o], q[o], w[o], d[o]
            # rows come in contiguous runs (one per point): the best of each run
            head = np.flatnonzero(np.concatenate([[True], row[1:] != row[:-1]]))
            sel = _run_argmin(d, head, np.diff(np.concatenate([head, [len(d)]])))
            r = row[sel]
            best_d[r], best_q[r], best_f[r], best_w[r] = d[sel], q[sel], tid[sel], w[sel]
        return best_q, best_d, best_f, best_w


#: below this many (near-surface) points :meth:`MeshClosestPoint.query` searches point by point
_CLUSTER_MIN_POINTS = 256


def _finite_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"query points should be an (N, 3) array, shape is {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("query points must be finite (NaN or infinite coordinates given)")
    return p


def _run_argmin(values: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Index of the smallest value in each run ``values[starts[i]:starts[i] + lengths[i]]`` (the first of ties)."""
    run_min = np.minimum.reduceat(values, starts)
    hit = np.flatnonzero(values == np.repeat(run_min, lengths))
    run = np.searchsorted(starts, hit, side="right") - 1
    first = np.concatenate([[True], run[1:] != run[:-1]])
    return hit[first]


def closest_points(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closest points on a triangle mesh for many query points (exact).

    Parameters
    ----------
    vertices : ndarray, (V, 3)
    faces : ndarray, (F, 3)
    points : ndarray, (N, 3)

    Returns
    -------
    closest : (N, 3) float64
    distance : (N,) float64
    face : (N,) int64
        Index of the triangle holding ``closest``.
    bary : (N, 3) float64
        Barycentric coordinates of ``closest`` in that triangle.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> q, d, f, w = closest_points(v, np.array([[0, 1, 2]]), np.array([[0.2, 0.2, 2.0]]))
    >>> float(d[0]), int(f[0])
    (2.0, 0)
    """
    return MeshClosestPoint(vertices, faces).query(points)


def local_closest_points(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *, k: int = 16,
                         chunk: int = 20_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points over the triangles around each point's ``k`` nearest vertices.

    The closest surface point lies on a triangle around one of the nearest vertices except where
    long triangles pass closer than the vertices (then the distance is too large, never too small),
    so near a finely meshed surface this is the exact closest point. It needs no index of the
    triangles (:class:`MeshClosestPoint` builds one), only a KD-tree of the vertices, and its
    candidate sets stay local even for huge triangles: it suits few queries on a large mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    points : (N, 3) float64
    k : int
        Nearest vertices whose triangles are tested.
    chunk : int
        Points per batch (bounded memory).

    Returns
    -------
    distance : (N,) float64
    face : (N,) int64
    bary : (N, 3) float64
        Barycentric coordinates of the closest point in ``face``.

    Examples
    --------
    Two triangles of a square; one point above it, one beside its edge:

    >>> sq = np.array([[0.0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]])
    >>> d, f, w = local_closest_points(sq, np.array([[0, 1, 2], [0, 2, 3]]), np.array([[1.0, 3, 2], [7.0, 2, 0]]))
    >>> d.round(6).tolist()
    [2.0, 3.0]
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    p = np.asarray(points, dtype=np.float64)
    k = int(min(k, len(v)))
    nf = len(f)
    inc = sp.csr_matrix((np.ones(3 * nf), (f.ravel(), np.repeat(np.arange(nf), 3))), shape=(len(v), nf))
    tree = cKDTree(v)
    dist, face, bary = np.empty(len(p)), np.empty(len(p), dtype=np.int64), np.empty((len(p), 3))
    for s in range(0, len(p), chunk):
        q = p[s:s + chunk]
        _, vi = tree.query(q, k=k, workers=query_workers(len(q)))
        vi = vi.reshape(len(q), k)
        rows = inc[vi.ravel()]  # (m*k, F) incidence rows
        r_idx = np.repeat(np.arange(len(q)), k)[np.repeat(np.arange(vi.size), np.diff(rows.indptr))]
        pair = np.unique(r_idx * nf + rows.indices)
        pi, fi = pair // nf, pair % nf
        tri = f[fi]
        cq, w = point_triangle_closest(q[pi], v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]])
        d = np.linalg.norm(cq - q[pi], axis=1)
        order = np.lexsort((d, pi))
        first = order[np.unique(pi[order], return_index=True)[1]]
        dist[s:s + chunk] = d[first]
        face[s:s + chunk] = fi[first]
        bary[s:s + chunk] = w[first]
    return dist, face, bary


def surface_distances(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *,
                      max_distance: float = np.inf, k: int = 24, chunk: int = 100_000) -> np.ndarray:
    """Distance from points to a triangle mesh, for one batch of queries: an exact search on a lean index.

    The distances of :class:`MeshClosestPoint` (``query(points, max_distance=...)[1]``, exact up to
    ``max_distance``) at about half its cost where the mesh is queried once, as a model's skin
    against its scan is: the index is built for speed rather than for many queries (an unbalanced
    k-d tree of the :func:`triangle_samples`, no per-triangle tables), and each point takes its
    ``k`` nearest samples, tests those whose triangle can beat the nearest one's, and only where the
    ``k`` cannot certify the answer (a farther sample, less the largest sample radius, could still
    be closer) searches the ball of the best distance plus that radius.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        At least one triangle.
    points : (N, 3) float64
    max_distance : float
        Exact up to this distance; beyond it the distance is to a near triangle, never less than
        ``max_distance`` (points with no sample within reach take the triangle of an approximate
        nearest sample).
    k : int
        Nearest samples per point in the first search.
    chunk : int
        Points per batch (bounded memory).

    Returns
    -------
    (N,) float64

    Raises
    ------
    ValueError
        ``points`` not an (N, 3) array of finite numbers, or no faces.

    Examples
    --------
    >>> sq = np.array([[0.0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]])
    >>> surface_distances(sq, np.array([[0, 1, 2], [0, 2, 3]]), np.array([[1.0, 3, 2], [7.0, 2, 0]])).round(6).tolist()
    [2.0, 3.0]
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    p = _finite_points(points)
    if len(f) == 0:
        raise ValueError("`faces` should hold at least one triangle, got none")
    out = np.empty(len(p))
    if len(p) == 0:
        return out
    cen, owner, rad = triangle_samples(v, f)
    r = float(rad.max())
    # unbalanced, uncompacted nodes: built in about half the time, queried about as fast
    tree = cKDTree(cen, balanced_tree=False, compact_nodes=False)
    kk = int(min(max(k, 1), len(cen)))
    for s in range(0, len(p), chunk):
        out[s:s + chunk] = _sample_search(v, f, p[s:s + chunk], tree, cen, owner, rad, r, kk, float(max_distance))
    return out


def _tri_distance(v: np.ndarray, f: np.ndarray, p: np.ndarray, face: np.ndarray) -> np.ndarray:
    """Exact distances from ``p`` (N, 3) to the triangles ``face`` (N,), row by row."""
    tri = f[face]
    q, _ = point_triangle_closest(p, v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]])
    return np.linalg.norm(q - p, axis=1)


def _sample_search(v: np.ndarray, f: np.ndarray, p: np.ndarray, tree: cKDTree, cen: np.ndarray, owner: np.ndarray,
                   rad: np.ndarray, r: float, kk: int, max_distance: float, ball_chunk: int = 2048) -> np.ndarray:
    """:func:`surface_distances` of one batch of points."""
    n = len(p)
    dk, ik = tree.query(p, k=kk, distance_upper_bound=max_distance + r, workers=query_workers(len(p)))
    dk, ik = dk.reshape(n, kk), ik.reshape(n, kk)
    found = np.isfinite(dk)
    none = ~found[:, 0]
    if none.any():  # nothing in reach: any near triangle will do (farther than max_distance)
        _, ik[none, 0] = tree.query(p[none], k=1, eps=1.0, workers=query_workers(int(none.sum())))
        dk[none, 0], found[none, 0] = -np.inf, True
    ik = np.where(found, ik, 0)
    ff = owner[ik]
    # the nearest sample's triangle bounds the answer; a sample less its radius farther than that cannot win
    best = _tri_distance(v, f, p, ff[:, 0])
    live = found & (dk - rad[ik] <= best[:, None]) & (ff != ff[:, :1])
    rows, cols = np.nonzero(live)
    if len(rows):
        d = np.full((n, kk), np.inf)
        d[rows, cols] = _tri_distance(v, f, p[rows], ff[rows, cols])
        best = np.minimum(best, d.min(axis=1))
    # samples beyond the k-th lie at dk[:, -1] or farther: their triangles at least that less r
    cap = np.minimum(best, max_distance)
    unsure = np.flatnonzero(found[:, -1] & (dk[:, -1] - r < cap) & ~none)
    nf = len(f)
    for c0 in range(0, len(unsure), ball_chunk):
        idx = unsure[c0:c0 + ball_chunk]
        lists = tree.query_ball_point(p[idx], cap[idx] + r, workers=query_workers(len(idx)))
        lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(idx))
        if not lens.any():
            continue
        cand = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists if len(x)])
        row = np.repeat(idx, lens)
        keep = np.linalg.norm(cen[cand] - p[row], axis=1) - rad[cand] <= cap[row]
        key = np.unique(row[keep] * nf + owner[cand[keep]])  # each (point, triangle) pair once
        row, face = key // nf, key % nf
        np.minimum.at(best, row, _tri_distance(v, f, p[row], face))
    return best


def exhaustive_distances(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *,
                         budget: int = 1 << 21) -> np.ndarray:
    """Distance from each point to a mesh by testing every triangle: the reference for tests and benchmarks.

    O(N·F) work; use :class:`MeshClosestPoint` for real queries.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    points : (N, 3) float64
    budget : int
        Point-triangle pairs per batch (memory bound).

    Returns
    -------
    (N,) float64

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> exhaustive_distances(v, np.array([[0, 1, 2]]), np.array([[0.2, 0.2, 2.0], [2.0, 0.0, 0.0]])).tolist()
    [2.0, 1.0]
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    p = np.asarray(points, dtype=np.float64)
    out = np.full(len(p), np.inf)
    step = max(1, budget // max(1, len(tri)))
    for s in range(0, len(p), step):
        q = p[s:s + step]
        pp = np.repeat(q, len(tri), axis=0)
        c, _ = point_triangle_closest(pp, *[np.tile(tri[:, i], (len(q), 1)) for i in range(3)])
        out[s:s + step] = np.linalg.norm(c - pp, axis=1).reshape(len(q), -1).min(axis=1)
    return out


def barycentric(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of the projections of points onto triangle planes, (N, 3).

    Coordinates may be negative for points outside the triangle.
    """
    v0 = b - a
    v1 = c - a
    v2 = points - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) > 1e-300, den, 1e-300)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - v - w, v, w], axis=1)


def points_from_barycentric(vertices: np.ndarray, faces: np.ndarray, face_index: np.ndarray,
                            bary: np.ndarray) -> np.ndarray:
    """Points given as (triangle, barycentric) on a mesh, shape (N, 3)."""
    tri = faces[np.asarray(face_index, dtype=np.int64)]
    return np.einsum("nk,nkj->nj", bary, vertices[tri])
