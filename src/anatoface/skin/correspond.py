"""Scan index and correspondence search with rejection.

The scan (a triangle mesh or a bare point cloud) is indexed once: a
:class:`scipy.spatial.cKDTree` over its points, unit normals (from the faces, or
estimated by local PCA on demand for point clouds) and, for meshes, the mask of
hole-rim/border vertices. :func:`model_to_scan` pairs every skin vertex with its
closest scan point and rejects pairs on a scan boundary, too far away or with
normals too far apart; :func:`scan_to_model` does the reverse direction (scan
points pulling their closest skin vertex) for a bidirectional data term. Both take
their rules as one :class:`anatoface.params.CorrespondenceParams` and pair through
:func:`anatoface.pairs.nearest_within` (re-exported here).

References
----------
Turk, G. & Levoy, M. (1994). Zippered polygon meshes from range images. SIGGRAPH.
(rejection of matches on mesh boundaries) https://doi.org/10.1145/192161.192241
"""

from __future__ import annotations

import dataclasses
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import check_mesh, vertex_normals, weld_seams
from ..mesh.threads import query_workers
from ..pairs import CorrespondenceParams, NearestTracker, nearest_within

log = logging.getLogger(__name__)

#: above this share of rim/border vertices a mesh is treated as fragmented: no hole-rim rejection
MAX_BORDER_SHARE = 0.3
#: above this share of triangle edges whose two vertex normals point opposite ways, a mesh's normals
#: are taken as inconsistently oriented (triangles wound both ways) and estimated from the points
#: instead; consistently wound scans stay far below it (spikes and artefacts included)
MAX_OPPOSED_NORMALS = 0.05


def opposed_normal_share(faces: np.ndarray, normals: np.ndarray, *, sample: int = 200_000) -> float:
    """Share of triangle edges whose two vertex normals point opposite ways (negative dot product).

    Near 0 for a consistently oriented mesh; triangles wound both ways make their vertex normals
    partly cancel and flip from vertex to vertex. Estimated on an evenly spaced subset of at most
    ``sample`` triangles (every edge of a triangle counts, shared edges twice).

    Parameters
    ----------
    faces : (F, 3) int64
    normals : (V, 3) float64

    Returns
    -------
    float in [0, 1]
    """
    f = np.asarray(faces)
    if len(f) == 0:
        return 0.0
    f = f[:: max(1, len(f) // sample)]
    a, b, c = normals[f[:, 0]], normals[f[:, 1]], normals[f[:, 2]]
    opposed = ((np.einsum("ij,ij->i", a, b) < 0).sum() + (np.einsum("ij,ij->i", b, c) < 0).sum()
               + (np.einsum("ij,ij->i", c, a) < 0).sum())
    return float(opposed) / (3 * len(f))


def _tree(points: np.ndarray) -> cKDTree:
    """A k-d tree for closest-point queries: unbalanced, uncompacted nodes build 2x faster and query as fast."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


@dataclass(frozen=True, eq=False)
class ScanIndex:
    """A scan prepared for repeated closest-point queries.

    Attributes
    ----------
    points : (N, 3) float64, mm
        Scan points (mesh vertices that some face uses, or the cloud).
    normals : (N, 3) float64 or None
        Unit normals (None for point clouds: estimated on demand).
    boundary : (N,) bool or None
        Hole-rim/border vertices (None for point clouds).
    tree : cKDTree
    spacing : float, mm
        Median nearest-neighbour spacing of the points.
    oriented : bool
        Normals are consistently oriented (mesh scans); otherwise normal tests are
        sign-blind.
    """

    points: np.ndarray
    normals: np.ndarray | None
    boundary: np.ndarray | None
    tree: cKDTree
    spacing: float
    oriented: bool = True

    @property
    def is_mesh(self) -> bool:
        return self.boundary is not None

    @classmethod
    def build(cls, vertices: np.ndarray, faces: np.ndarray | None = None,
              normals: np.ndarray | None = None, *, rng: np.random.Generator | None = None) -> ScanIndex:
        """Index a scan.

        Parameters
        ----------
        vertices : (N, 3) float64, mm
        faces : (F, 3) int64, optional
            Triangles; ``None`` or empty for a point cloud.
        normals : (N, 3) float64, optional
            Per-vertex normals; computed from the faces when omitted.

        Raises
        ------
        InputError
            Empty scan, non-finite points, bad faces, fewer than 100 points.
        """
        v, f = check_mesh(vertices, faces, name="scan")
        if f is not None and len(f) == 0:
            f = None
        nrm = None
        oriented = f is not None
        if normals is not None:
            nrm = np.asarray(normals, dtype=np.float64)
            if nrm.shape != v.shape:
                raise InputError(f"scan: normals should have shape {v.shape}, shape is {nrm.shape}")
            ln = np.linalg.norm(nrm, axis=1, keepdims=True)
            nrm = np.divide(nrm, ln, out=np.zeros_like(nrm), where=ln > 0)
        bnd = None
        tree = None
        if f is not None:
            used = np.zeros(len(v), dtype=bool)
            used[f.ravel()] = True
            keep = None if used.all() else np.flatnonzero(used)
            with ThreadPoolExecutor(max_workers=1) as pool:
                # the k-d tree of the points the faces use builds (without the GIL) beside the rest
                future = pool.submit(_tree, v if keep is None else v[keep])
                # texture seams split a mesh into coincident vertex copies: merged, they are no hole rims
                rep, bnd = weld_seams(v, f)
                if nrm is None:
                    nrm = vertex_normals(v, f, merge=rep)
                opposed = opposed_normal_share(f, nrm)
                tree = future.result()
            if opposed > MAX_OPPOSED_NORMALS:
                log.warning("scan: the normals at %.0f%% of the mesh's edges point opposite ways (triangles wound "
                            "inconsistently); its normals are estimated from the points instead (local PCA, "
                            "sign-blind, as for a point cloud)", 100 * opposed)
                nrm, oriented = None, False
            if keep is not None:
                v, bnd = v[keep], bnd[keep]
                nrm = None if nrm is None else nrm[keep]
            if len(bnd) and bnd.mean() > MAX_BORDER_SHARE:
                # a shredded mesh (e.g. scattered dropped samples): its rims say nothing about holes
                log.warning("scan: %.0f%% of the mesh's vertices lie on a hole rim or border (a fragmented "
                            "mesh); hole-rim rejection is off for it", 100 * bnd.mean())
                bnd = np.zeros(len(v), dtype=bool)
        if len(v) < 100:
            raise InputError(f"the scan has only {len(v)} usable points; a face scan needs thousands")
        tree = tree if tree is not None else _tree(v)
        rng = rng if rng is not None else np.random.default_rng(0)
        probe = v[rng.choice(len(v), size=min(len(v), 2000), replace=False)]
        dd, _ = tree.query(probe, k=2, workers=query_workers(len(probe)))
        spacing = float(np.median(dd[:, 1]))
        return cls(v, nrm, bnd, tree, max(spacing, 1e-9), oriented=oriented)

    def thinned(self, spacing_mm: float) -> ScanIndex:
        """A sparser view of the scan for the fitting iterations: one point per voxel.

        Keeps the first point of every ``spacing_mm`` voxel and every hole-rim/border point
        (so rim rejection is unchanged), with their normals. Point-to-plane data forces
        hardly notice the difference while the skin's edges are several times longer than
        the spacing, and each closest-point query gets cheaper. Returns ``self`` when
        thinning would not remove at least a third of the points. For a point cloud the
        view carries normals estimated once (local PCA over its own points, unoriented), so
        the iterations do not estimate them again at every query.

        Parameters
        ----------
        spacing_mm : float, mm
            Voxel edge; 0 or less returns ``self``.

        Returns
        -------
        ScanIndex
        """
        if not spacing_mm > 0 or spacing_mm <= self.spacing:
            return self
        p = self.points
        g = np.floor((p - p.min(axis=0)) / spacing_mm).astype(np.int64)
        dims = g.max(axis=0) + 1
        key = (g[:, 0] * dims[1] + g[:, 1]) * dims[2] + g[:, 2]
        _, first = np.unique(key, return_index=True)
        keep = np.zeros(len(p), dtype=bool)
        keep[first] = True
        if self.boundary is not None:
            keep |= self.boundary
        if keep.sum() * 3 > 2 * len(p):
            return self
        idx = np.flatnonzero(keep)
        pts = p[idx]
        view = ScanIndex(pts, None if self.normals is None else self.normals[idx],
                         None if self.boundary is None else self.boundary[idx],
                         _tree(pts),
                         max(self.spacing, float(spacing_mm)), oriented=self.oriented)
        if view.normals is None:  # a cloud: PCA over the view's own (voxel-spaced) neighbours
            view = dataclasses.replace(view, normals=view.normals_at(np.arange(len(pts))))
        return view

    def normals_at(self, index: np.ndarray, *, k: int = 10) -> np.ndarray:
        """Unit normals at scan points ``index`` (M,); local PCA for point clouds (unoriented)."""
        if self.normals is not None:
            return self.normals[index]
        k = min(k, len(self.points))
        index = np.asarray(index)
        out = np.empty((len(index), 3))
        for s in range(0, len(index), 200_000):  # bounded memory for whole clouds
            chunk = self.points[index[s:s + 200_000]]
            _, nb = self.tree.query(chunk, k=k, workers=query_workers(len(chunk)))
            q = self.points[nb]
            q = q - q.mean(axis=1, keepdims=True)
            cov = np.einsum("mki,mkj->mij", q, q)
            _, vec = np.linalg.eigh(cov)
            out[s:s + 200_000] = vec[:, :, 0]
        return out

    def matches(self, points: np.ndarray, normals: np.ndarray, params: CorrespondenceParams
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The closest scan point of each of ``points`` within ``params``' distance limit
        (:func:`nearest_within`) whose normal lies within ``params.max_angle_deg`` of ``normals``
        (unoriented when the scan's normals are).

        Returns ``ok`` (N,) bool, the scan point indices ``jj`` (N,) int64 (0 where none was found)
        and their normals (N, 3) (:meth:`normals_at`). Hole rims and borders are not rejected here.
        """
        d, j = nearest_within(self.tree, points, params)
        ok = np.isfinite(d)
        jj = np.where(ok, j, 0)
        n = self.normals_at(jj)
        cos = np.einsum("ij,ij->i", n, normals)
        ok &= (cos if self.oriented else np.abs(cos)) >= np.cos(np.deg2rad(params.max_angle_deg))
        return ok, jj, n


@dataclass(frozen=True, eq=False)
class Correspondences:
    """Data targets for the skin vertices.

    Attributes
    ----------
    target : (V, 3) float64, mm
        Where the data force pulls each vertex.
    weight : (V,) float64
        Robust weight in [0, 1] (0: rejected, no data force).
    distance : (V,) float64, mm
        Distance to the closest scan point (inf where none within range).
    normal : (V, 3) float64 or None
        Unit scan normal at the closest point (the plane of a point-to-plane target;
        zero rows where rejected); None where the pairing has no plane.
    """

    target: np.ndarray
    weight: np.ndarray
    distance: np.ndarray
    normal: np.ndarray | None = None


def model_to_scan(scan: ScanIndex, x: np.ndarray, normals: np.ndarray, *, params: CorrespondenceParams,
                  eligible: np.ndarray | None = None, nearest: NearestTracker | None = None) -> Correspondences:
    """Closest scan point for every skin vertex, with rejection and robust weights.

    Parameters
    ----------
    scan : ScanIndex
    x : (V, 3) float64, mm
        Current skin positions.
    normals : (V, 3) float64
        Current unit skin normals.
    params : CorrespondenceParams
        The rules: pairs beyond its distance limit (:func:`nearest_within`) or whose normals differ
        by more than ``max_angle_deg`` (unoriented for clouds) are rejected; residuals above
        ``huber_mm`` get weight ``huber_mm / r`` (Huber); ``point_to_plane`` targets the projection
        of ``x`` onto the scan's tangent plane at the closest point (lets the skin slide along the
        surface) instead of the point itself; ``reject_boundary`` rejects pairs whose closest scan
        point is on a hole rim or border (meshes), except, with ``rim_tolerance_mm`` > 0, a rim pair
        whose vertex lies within that distance of the rim point along the scan's tangent plane (over
        the data's edge, not out over the hole), its weight ramping from 1 on the rim point to 0 at
        that distance.
    eligible : (V,) bool, optional
        Vertices allowed to receive data at all (others get weight 0).
    nearest : NearestTracker, optional
        A tracker of ``scan.tree`` under ``params``' distance limit, kept by a caller that queries
        positions moving a little at a time (the fit's iterations): the same nearest points as
        :func:`nearest_within`, with fewer tree searches.

    Returns
    -------
    Correspondences
    """
    max_angle_deg, huber_mm, rim_tolerance_mm = params.max_angle_deg, params.huber_mm, params.rim_tolerance_mm
    if nearest is not None and (nearest.tree is not scan.tree or nearest.limit != params.max_distance_mm):
        raise InputError("`nearest` should track the scan's own tree under the same distance limit")
    d, j = nearest_within(scan.tree, x, params) if nearest is None else nearest.query(x)
    ok = np.isfinite(d)
    if eligible is not None:
        ok &= eligible
    jj = np.where(ok, j, 0)
    p = scan.points[jj]
    n = scan.normals_at(jj[ok])
    nn = np.zeros_like(x)
    nn[ok] = n
    cos = np.einsum("ij,ij->i", nn, normals)
    if not scan.oriented:
        cos = np.abs(cos)
    ok &= cos >= np.cos(np.radians(max_angle_deg))
    rim_w = None
    if params.reject_boundary and scan.boundary is not None:
        rim = scan.boundary[jj]
        if rim_tolerance_mm > 0:
            # a ramp, not a cut: a vertex hovering at the cut would take and lose its data from one
            # iteration to the next and keep the stage from converging
            v = x - p
            tang = np.linalg.norm(v - np.einsum("ij,ij->i", v, nn)[:, None] * nn, axis=1)
            rim_w = np.where(rim, np.clip(1.0 - tang / rim_tolerance_mm, 0.0, 1.0), 1.0)
            rim &= rim_w <= 0.0
        ok &= ~rim
    if params.point_to_plane:
        r = np.einsum("ij,ij->i", x - p, nn)
        target = x - r[:, None] * nn
        res = np.abs(r)
    else:
        target = p
        res = d
    w = np.where(res > huber_mm, huber_mm / np.maximum(res, 1e-12), 1.0)
    if rim_w is not None:
        w = w * rim_w
    w = np.where(ok, w, 0.0)
    target = np.where(ok[:, None], target, x)
    return Correspondences(target, w, np.where(np.isfinite(d), d, np.inf), np.where(ok[:, None], nn, 0.0))


def onto_tangent_planes(scan: ScanIndex, x: np.ndarray, normals: np.ndarray, *, params: CorrespondenceParams,
                        eligible: np.ndarray | None = None) -> None:
    """Move every vertex that finds the scan (:func:`model_to_scan`) along the scan normal onto its closest
    point's tangent plane, in place (its place along the surface stays).

    Parameters
    ----------
    scan : ScanIndex
    x : (V, 3) float64, mm
        Skin positions, modified in place.
    normals : (V, 3) float64
        Their unit skin normals.
    params : CorrespondenceParams
        As :func:`model_to_scan` (point-to-plane, so that the target lies on the tangent plane).
    eligible : (V,) bool, optional
    """
    corr = model_to_scan(scan, x, normals, params=params, eligible=eligible)
    on = corr.weight > 0
    x[on] += np.einsum("ij,ij->i", corr.normal[on], corr.target[on] - x[on])[:, None] * corr.normal[on]


def scan_to_model(scan_points: np.ndarray, scan_normals: np.ndarray | None, x: np.ndarray,
                  normals: np.ndarray, *, params: CorrespondenceParams,
                  skip: np.ndarray | None = None) -> Correspondences:
    """Scan points pull their closest skin vertex (the reverse data direction).

    Each vertex's target is the mean of the scan points that chose it; its weight
    the number of such points divided by the mean count over chosen vertices
    (capped at 1), zero where none chose it.

    Parameters
    ----------
    scan_points : (M, 3) float64, mm
        A subsample of the scan.
    scan_normals : (M, 3) float64 or None
    x, normals : (V, 3) float64
        Current skin positions and unit normals.
    params : CorrespondenceParams
        Its distance limit (:func:`nearest_within`) and ``max_angle_deg`` reject pairs.
    skip : (V,) bool, optional
        Skin vertices that may not be chosen (mesh boundary: scan points beyond
        the skin's border must not drag it).
    """
    tree = cKDTree(x)
    d, i = nearest_within(tree, scan_points, params)
    ok = np.isfinite(d)
    ii = np.where(ok, i, 0)
    if scan_normals is not None:
        cos = np.einsum("ij,ij->i", scan_normals, normals[ii])
        ok &= cos >= np.cos(np.radians(params.max_angle_deg))
    if skip is not None:
        ok &= ~skip[ii]
    nv = len(x)
    cnt = np.bincount(ii[ok], minlength=nv).astype(np.float64)
    tgt = np.empty_like(x)
    for c in range(3):
        tgt[:, c] = np.bincount(ii[ok], weights=scan_points[ok, c], minlength=nv)
    has = cnt > 0
    tgt[has] /= cnt[has, None]
    tgt[~has] = x[~has]
    w = np.zeros(nv)
    if has.any():
        w[has] = np.minimum(cnt[has] / cnt[has].mean(), 1.0)
    return Correspondences(tgt, w, np.where(has, np.linalg.norm(tgt - x, axis=1), np.inf))


__all__ = ["Correspondences", "ScanIndex", "model_to_scan", "nearest_within", "scan_to_model"]
