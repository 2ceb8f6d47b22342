"""Initial alignment: landmark similarity (Umeyama) and robust rigid ICP.

The prototype is brought into the scan's frame before the skin fit: a similarity
transform (rotation, translation, uniform scale) from corresponding landmarks,
optionally refined by a robust (trimmed + Huber-weighted) point-to-plane rigid ICP
against the scan.

References
----------
Umeyama, S. (1991). Least-squares estimation of transformation parameters between
two point patterns. IEEE TPAMI 13(4), 376–380. https://doi.org/10.1109/34.88573

Rusinkiewicz, S. & Levoy, M. (2001). Efficient variants of the ICP algorithm. 3DIM.
https://doi.org/10.1109/IM.2001.924423
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .errors import FitError, InputError
from .mesh.threads import query_workers
from .mesh.warp import fit_warp
from .pairs import CorrespondenceParams, NearestTracker
from .sides import sided_partner

log = logging.getLogger(__name__)

#: :func:`rigid_icp`'s pairs by default: twice the skin fit's default distance limit (20 mm; ICP
#: starts from a landmark similarity, farther off the scan than the fit starts)
ICP_PAIRS = CorrespondenceParams().widened(2.0)


@dataclass(frozen=True)
class Similarity:
    """A similarity transform ``x' = s R x + t``.

    Attributes
    ----------
    scale : float
        Uniform scale ``s`` (> 0).
    rotation : (3, 3) float64
        Proper rotation ``R`` (det +1).
    translation : (3,) float64, mm
        Translation ``t``.

    Examples
    --------
    >>> T = Similarity(2.0, np.eye(3), np.array([1.0, 0, 0]))
    >>> T.apply(np.array([[1.0, 1, 1]])).tolist()
    [[3.0, 2.0, 2.0]]
    >>> np.allclose(T.inverse().apply(T.apply(np.ones((1, 3)))), 1)
    True
    """

    scale: float = 1.0
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64)
        if r.shape != (3, 3):
            raise InputError(f"rotation should have shape (3, 3), shape is {r.shape}")
        if t.shape != (3,):
            raise InputError(f"translation should have shape (3,), shape is {t.shape}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"scale must be a positive finite number, got {self.scale}")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "scale", float(self.scale))

    @property
    def matrix(self) -> np.ndarray:
        """Homogeneous (4, 4) matrix."""
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> Similarity:
        """Decompose a homogeneous similarity matrix (4, 4)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4):
            raise InputError(f"matrix should have shape (4, 4), shape is {m.shape}")
        a = m[:3, :3]
        s = float(np.cbrt(np.linalg.det(a)))
        if not s > 0:
            raise InputError("matrix is not an orientation-preserving similarity")
        return cls(s, a / s, m[:3, 3].copy())

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform points (N, 3) mm."""
        return self.scale * np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def apply_vectors(self, vectors: np.ndarray) -> np.ndarray:
        """Rotate direction vectors (N, 3) (no scale, no translation)."""
        return np.asarray(vectors, dtype=np.float64) @ self.rotation.T

    def inverse(self) -> Similarity:
        """The inverse transform."""
        rt = self.rotation.T
        return Similarity(1.0 / self.scale, rt, -(rt @ self.translation) / self.scale)

    def compose(self, first: Similarity) -> Similarity:
        """``self ∘ first``: apply ``first``, then ``self``."""
        return Similarity(self.scale * first.scale, self.rotation @ first.rotation,
                          self.scale * self.rotation @ first.translation + self.translation)


def umeyama(source: np.ndarray, target: np.ndarray, *, scale: bool = True,
            weights: np.ndarray | None = None) -> Similarity:
    """Least-squares similarity (or rigid) transform mapping ``source`` onto ``target``.

    Parameters
    ----------
    source, target : (N, 3) float64, mm
        Corresponding points, N ≥ 3, not all collinear.
    scale : bool
        Estimate a uniform scale (similarity); otherwise rigid.
    weights : (N,) float64, optional
        Non-negative weights per correspondence.

    Returns
    -------
    Similarity
        ``T`` minimising ``Σ w_i |T(source_i) - target_i|²``.

    Raises
    ------
    InputError
        Shapes differ, fewer than 3 points, or non-finite values.
    FitError
        ``DEGENERATE_INPUT`` when the points are (nearly) collinear.

    References
    ----------
    Umeyama (1991), https://doi.org/10.1109/34.88573

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> a = rng.normal(size=(5, 3))
    >>> T = umeyama(a, 2 * a + 1)
    >>> round(T.scale, 6), np.allclose(T.translation, 1)
    (2.0, True)
    """
    a = np.asarray(source, dtype=np.float64)
    b = np.asarray(target, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise InputError(f"source and target should both have shape (N, 3), shapes are {a.shape} and {b.shape}")
    if len(a) < 3:
        raise InputError(f"need at least 3 corresponding points for an alignment, got {len(a)}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise InputError("alignment points contain NaN or infinite values")
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(a),) or (w < 0).any() or w.sum() <= 0:
        raise InputError("weights should be (N,) non-negative with a positive sum")
    w = w / w.sum()
    ma = w @ a
    mb = w @ b
    da = a - ma
    db = b - mb
    var_a = float(w @ (da * da).sum(axis=1))
    cov = (db * w[:, None]).T @ da
    u, sv, vt = np.linalg.svd(cov)
    extent = np.sqrt(max(var_a, 0.0))
    if extent == 0 or sv[1] < 1e-9 * max(sv[0], 1e-300) or np.linalg.svd(da * np.sqrt(w)[:, None],
                                                                      compute_uv=False)[1] < 1e-6 * extent:
        raise FitError("alignment points are collinear or coincident; use landmarks spread over the face",
                       code="DEGENERATE_INPUT")
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    r = u @ np.diag(d) @ vt
    s = float((sv * d).sum() / var_a) if scale else 1.0
    if not s > 0:
        raise FitError("alignment failed: the landmarks are mirrored relative to the prototype",
                       code="DEGENERATE_INPUT")
    t = mb - s * r @ ma
    return Similarity(s, r, t)


@dataclass(frozen=True)
class IcpResult:
    """Outcome of :func:`rigid_icp`.

    Attributes
    ----------
    transform : Similarity
        Refined transform (source frame → target frame).
    iterations : int
    rms_mm : float
        RMS distance of the inlier correspondences at the end (mm).
    inlier_fraction : float
    converged : bool
    """

    transform: Similarity
    iterations: int
    rms_mm: float
    inlier_fraction: float
    converged: bool


def _point_to_plane_step(x: np.ndarray, p: np.ndarray, n: np.ndarray, w: np.ndarray,
                         anchors: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> Similarity:
    """Linearised point-to-plane rigid update (small-angle rotation + translation)."""
    a = np.c_[np.cross(x, n), n]
    b = np.einsum("ij,ij->i", p - x, n)
    ww = w
    if anchors is not None:
        ax, ap, aw = anchors
        eye = np.eye(3)
        rows = [np.c_[np.cross(ax, np.broadcast_to(e, ax.shape)), np.broadcast_to(e, ax.shape)] for e in eye]
        a = np.vstack([a] + rows)
        b = np.concatenate([b] + [(ap - ax) @ e for e in eye])
        ww = np.concatenate([w] + [aw] * 3)
    h = (a * ww[:, None]).T @ a
    g = (a * ww[:, None]).T @ b
    h += 1e-9 * np.trace(h) * np.eye(6)
    sol = np.linalg.solve(h, g)
    om, t = sol[:3], sol[3:]
    ang = float(np.linalg.norm(om))
    if ang > 0:
        k = om / ang
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        r = np.eye(3) + np.sin(ang) * kx + (1 - np.cos(ang)) * kx @ kx
    else:
        r = np.eye(3)
    return Similarity(1.0, r, t)


def rigid_icp(source: np.ndarray, target: np.ndarray, *, init: Similarity | None = None,
              target_normals: np.ndarray | None = None, tree: cKDTree | None = None,
              iterations: int = 30, trim: float = 0.8, huber_mm: float = 2.0,
              pairs: CorrespondenceParams = ICP_PAIRS, scale: bool = False, tol_mm: float = 1e-3,
              anchors: tuple[np.ndarray, np.ndarray, float] | None = None) -> IcpResult:
    """Robust rigid (or similarity) ICP of ``source`` points onto a target point set.

    Each iteration matches every transformed source point to its nearest target
    point within ``pairs``' distance limit (:func:`anatoface.pairs.nearest_within`),
    drops the worst ``1 - trim`` share, weights the rest with Huber weights on the
    (point-to-plane, when normals are given) residual and re-solves the transform
    with :func:`umeyama` on the projected targets.

    Parameters
    ----------
    source : (N, 3) float64, mm
        Points to move (e.g. prototype skin vertices of the face region).
    target : (M, 3) float64, mm
        Scan points.
    init : Similarity, optional
        Start transform (default identity).
    target_normals : (M, 3) float64, optional
        Unit scan normals, for point-to-plane targets.
    tree : cKDTree, optional
        Prebuilt tree over ``target`` (reused across calls).
    iterations : int
        Iteration cap.
    trim : float
        Share of correspondences kept (0 < trim ≤ 1).
    huber_mm : float
        Huber threshold on the residual (mm).
    pairs : CorrespondenceParams
        Its distance limit: correspondences farther apart are ignored (default
        :data:`ICP_PAIRS`, 20 mm). Its other rules are the skin fit's, not ICP's.
    scale : bool
        Also refine the uniform scale.
    tol_mm : float
        Stop when the transform moves the points by less than this (RMS, mm).
    anchors : (src (K, 3), dst (K, 3), weight), optional
        Landmark pairs kept in the solve with a total weight share ``weight``
        (0–1), so ICP cannot drift away from the landmarks.

    Returns
    -------
    IcpResult

    Raises
    ------
    FitError
        ``INSUFFICIENT_DATA`` when fewer than 10 correspondences survive.
    """
    src = np.asarray(source, dtype=np.float64)
    tgt = np.asarray(target, dtype=np.float64)
    if not 0 < trim <= 1:
        raise InputError(f"trim must lie in (0, 1], got {trim}")
    T = init if init is not None else Similarity()
    tree = tree if tree is not None else cKDTree(tgt)
    rms = np.inf
    frac = 0.0
    converged = False
    it = 0
    # the same pairs as nearest_within(tree, x, pairs), the tree searched again only where they may have changed
    nearest = NearestTracker(tree, pairs)
    for it in range(1, iterations + 1):  # noqa: B007 - it is reported after the loop
        x = T.apply(src)
        d, j = nearest.query(x)
        ok = np.isfinite(d)
        if ok.sum() < 10:
            raise FitError(f"rigid ICP found only {int(ok.sum())} scan points within {pairs.distance_text()} of "
                           "the prototype; check the landmarks and units", code="INSUFFICIENT_DATA")
        xi = x[ok]
        p = tgt[j[ok]]
        if target_normals is not None:
            n = target_normals[j[ok]]
            r = np.einsum("ij,ij->i", xi - p, n)
            q = xi - r[:, None] * n
            res = np.abs(r)
        else:
            q = p
            res = d[ok]
        keep = res <= np.quantile(res, trim)
        w = np.where(res > huber_mm, huber_mm / np.maximum(res, 1e-12), 1.0) * keep
        srcs = src[ok]
        if anchors is not None:
            a_src, a_dst, a_w = anchors
            share = a_w / max(1e-12, 1.0 - a_w)
            w = np.concatenate([w, np.full(len(a_src), share * w.sum() / len(a_src))])
            srcs = np.concatenate([srcs, a_src])
            q = np.concatenate([q, a_dst])
        # solve for the update in the current frame, then compose
        cur = T.apply(srcs)
        if target_normals is not None and not scale:
            dT = _point_to_plane_step(xi, p, n, w[:len(xi)], anchors=None if anchors is None else
                                      (T.apply(anchors[0]), anchors[1], w[len(xi):]))
        else:
            dT = umeyama(cur, q, scale=scale, weights=w)
        newT = dT.compose(T)
        step = float(np.sqrt(np.mean(np.sum((newT.apply(src[ok]) - xi) ** 2, axis=1))))
        T = newT
        rms = float(np.sqrt(np.average(res[keep] ** 2)))
        frac = float(keep.sum() / len(src))
        if step < tol_mm:
            converged = True
            break
    log.debug("rigid ICP: %d iterations, rms %.3f mm, inliers %.2f", it, rms, frac)
    return IcpResult(T, it, rms, frac, converged)


def axis_rotations() -> np.ndarray:
    """The 24 rotations that map the coordinate axes onto each other (the cube's rotation group).

    Returns
    -------
    (24, 3, 3) float64
        Proper rotations (determinant +1), the identity first.

    Examples
    --------
    >>> r = axis_rotations()
    >>> r.shape, bool(np.allclose(r[0], np.eye(3))), bool(np.allclose(np.linalg.det(r), 1))
    ((24, 3, 3), True, True)
    """
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return np.array(out)


@dataclass(frozen=True, eq=False)
class PoseSearch:
    """Outcome of :func:`search_pose`.

    Attributes
    ----------
    transform : Similarity
        The best start pose (rigid), source frame → target frame.
    score : float
        Its share of source points within ``inlier_mm`` of the target with normals within 60°.
    runner_up : float
        The best score among starts of another orientation (more than 30° away); near
        ``score`` the choice was ambiguous.
    candidates : int
        Start poses tried.
    ranked : tuple of (float, Similarity)
        The refined starts with their scores, best first (``ranked[0]`` is ``(score, transform)``),
        for a caller that settles several of them with its own ICP.
    """

    transform: Similarity
    score: float
    runner_up: float
    candidates: int
    ranked: tuple[tuple[float, Similarity], ...] = ()


def _rodrigues(om: np.ndarray) -> np.ndarray:
    """Rotation matrices (B, 3, 3) of rotation vectors ``om`` (B, 3)."""
    ang = np.linalg.norm(om, axis=1)
    k = om / np.maximum(ang, 1e-300)[:, None]
    kx = np.zeros((len(om), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx -= kx.transpose(0, 2, 1)
    s, c = np.sin(ang)[:, None, None], (1.0 - np.cos(ang))[:, None, None]
    return np.eye(3) + s * kx + c * kx @ kx


def _batched_icp(src: np.ndarray, tgt: np.ndarray, tgt_n: np.ndarray, tree: cKDTree, rot: np.ndarray,
                 trans: np.ndarray, scale: np.ndarray, *, iterations: int, max_distance: float, trim: float,
                 huber: float, eps: float = 0.0, fit_scale: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trimmed point-to-plane ICP of ``src`` (N, 3) from B start poses ``x = s R src + t`` at once.

    One tree query per iteration serves every start. The update is linearised about the target's
    centroid (rotation, translation and, with ``fit_scale``, a uniform scale kept within [0.5, 2]).
    ``eps`` > 0 accepts approximate nearest neighbours (within ``1 + eps`` times the nearest
    distance), which makes the queries of far-off starts much cheaper.
    """
    b, n = len(rot), len(src)
    ct = tgt.mean(axis=0)
    k = 7 if fit_scale else 6
    for _ in range(iterations):
        x = scale[:, None, None] * np.einsum("bij,nj->bni", rot, src) + trans[:, None, :]
        d, j = tree.query(x.reshape(-1, 3), workers=query_workers(x.size // 3), distance_upper_bound=max_distance, eps=eps)
        d, j = d.reshape(b, n), j.reshape(b, n)
        ok = np.isfinite(d)
        jj = np.where(ok, j, 0)
        p, nn = tgt[jj], tgt_n[jj]
        r = np.einsum("bni,bni->bn", x - p, nn)
        res = np.where(ok, np.abs(r), np.inf)
        m = ok.sum(axis=1)  # the trim quantile of each start's matched residuals (none matched: keep none)
        cut = np.take_along_axis(np.sort(res, axis=1), np.maximum((trim * (m - 1)).astype(np.int64), 0)[:, None],
                                 axis=1)[:, 0]
        keep = ok & (res <= np.where(m > 0, cut, -1.0)[:, None])
        w = np.where(keep, np.where(res > huber, huber / np.maximum(np.where(ok, res, 1.0), 1e-12), 1.0), 0.0)
        xc = x - ct
        cols = [np.cross(xc, nn), nn] + ([np.einsum("bni,bni->bn", xc, nn)[:, :, None]] if fit_scale else [])
        a = np.concatenate(cols, axis=2)  # (B, N, k)
        h = np.einsum("bn,bni,bnj->bij", w, a, a)
        g = np.einsum("bn,bni,bn->bi", w, a, -r)
        h += (1e-9 * np.trace(h, axis1=1, axis2=2) + 1e-12)[:, None, None] * np.eye(k)
        sol = np.linalg.solve(h, g[:, :, None])[:, :, 0]
        dr = _rodrigues(sol[:, :3])
        grow = 1.0 + (sol[:, 6] if fit_scale else 0.0)
        grow = np.clip(grow * scale, 0.5, 2.0) / scale
        rot = dr @ rot
        trans = ct + grow[:, None] * np.einsum("bij,bj->bi", dr, trans - ct) + sol[:, 3:6]
        scale = scale * grow
    return rot, trans, scale


def _pose_scores(rot: np.ndarray, trans: np.ndarray, src: np.ndarray, src_n: np.ndarray, tree: cKDTree,
                 tgt_n: np.ndarray | None, inlier_mm: float, oriented: bool,
                 scale: np.ndarray | float = 1.0) -> np.ndarray:
    """Per pose: share of source points within ``inlier_mm`` of the target with normals within 60°."""
    b, n = len(rot), len(src)
    x = np.reshape(scale, (-1, 1, 1)) * np.einsum("bij,nj->bni", rot, src) + trans[:, None, :]
    d, j = tree.query(x.reshape(-1, 3), workers=query_workers(x.size // 3), distance_upper_bound=inlier_mm)
    ok = np.isfinite(d).reshape(b, n)
    if tgt_n is not None:
        nr = np.einsum("bij,nj->bni", rot, src_n)
        cos = np.einsum("bni,bni->bn", nr, tgt_n[np.where(ok.ravel(), j, 0)].reshape(b, n, 3))
        ok &= (cos if oriented else np.abs(cos)) > 0.5
    return ok.mean(axis=1)


def search_pose(source: np.ndarray, source_normals: np.ndarray, target: np.ndarray, target_normals: np.ndarray, *,
                tree: cKDTree | None = None, oriented: bool = True, extra_starts: tuple[Similarity, ...] = (),
                iterations: int = 8, refine: int = 12, inlier_mm: float = 4.0) -> PoseSearch:
    """Rigid pose of a face template on a scan in an unknown pose: multi-start robust ICP.

    Scanners write faces in their own frames (z up, facing −y, half a metre from the origin).
    Every one of the 24 axis-aligned orientations (:func:`axis_rotations`) is tried from ten
    placements each: along the orientation's facing direction the source centroid on the target's,
    or the frontmost points together (the nose tip; a bust has its centroid far behind the face);
    along its up direction the centroids together or an eighth or a quarter of the target's extent
    apart (a head-and-shoulders scan has its centroid below the face, a bust with a headdress above). A short trimmed point-to-plane ICP with a wide
    matching distance moves all starts at once into their basins; each is scored by the share of
    source points within ``inlier_mm`` of the target with normals within 60° of the target's (a
    face upside down or looking into the head fits far worse), and the best ``refine`` starts get
    more, tighter iterations before the best one is chosen.

    Parameters
    ----------
    source : (N, 3) float64, mm
        Template points (a few hundred of the prototype's face region suffice).
    source_normals : (N, 3) float64
        Their outward unit normals.
    target : (M, 3) float64, mm
        Scan points.
    target_normals : (M, 3) float64
        Unit scan normals.
    tree : cKDTree, optional
        Prebuilt tree over ``target``.
    oriented : bool
        The target normals point outwards (mesh scans); otherwise the normal test is sign-blind.
    extra_starts : tuple of Similarity
        Further start poses (e.g. the identity, for a scan already in the template's frame).
    iterations : int
        ICP iterations from every start (the refined ones get four times as many).
    refine : int
        Best starts refined.
    inlier_mm : float, mm
        Distance under which a source point counts as on the scan.

    Returns
    -------
    PoseSearch

    Examples
    --------
    A template found on a copy of itself turned to face −y, z up, and moved half a metre:

    >>> from anatoface.mesh import vertex_normals
    >>> import trimesh
    >>> m = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    >>> v = np.asarray(m.vertices) * [60.0, 80.0, 40.0]; f = np.asarray(m.faces)
    >>> v[v[:, 2] > 30, 2] += 15.0  # a "nose" and a "crown": no rotation maps the shape onto itself
    >>> v[v[:, 1] > 70, 1] += 10.0
    >>> n = vertex_normals(v, f)
    >>> r = axis_rotations()[7]
    >>> res = search_pose(v, n, v @ r.T + [0, 500, 200], n @ r.T)
    >>> bool(np.allclose(res.transform.rotation, r, atol=0.05)), res.score > 0.9
    (True, True)
    """
    src = np.asarray(source, dtype=np.float64)
    src_n = np.asarray(source_normals, dtype=np.float64)
    tgt = np.asarray(target, dtype=np.float64)
    tgt_n = np.asarray(target_normals, dtype=np.float64)
    tree = tree if tree is not None else cKDTree(tgt)
    cs, ct = src.mean(axis=0), tgt.mean(axis=0)
    extent = float(np.linalg.norm(np.ptp(tgt, axis=0)))
    wide = max(0.25 * extent, 4.0 * inlier_mm)
    up, fwd = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])  # the template's up and facing directions
    rots, trans = [e.rotation for e in extra_starts], [e.translation for e in extra_starts]
    for r in axis_rotations():
        u, f = r @ up, r @ fwd
        du = 0.25 * float(np.ptp(tgt @ u))
        # along the facing direction: the centroids together, or the frontmost points (the nose tip on a
        # face scan, whatever else the scan holds behind it)
        front = float((tgt @ f).max() - (src @ r.T @ f).max() - (ct - r @ cs) @ f)
        for a in (0.0, 0.5, -0.5, 1.0, -1.0):
            for b in (0.0, front):
                rots.append(r)
                trans.append(ct + a * du * u + b * f - r @ cs)
    rot, tr = np.array(rots, dtype=np.float64), np.array(trans, dtype=np.float64)
    sc = np.array([e.scale for e in extra_starts] + [1.0] * (len(rot) - len(extra_starts)))
    rot, tr, sc = _batched_icp(src, tgt, tgt_n, tree, rot, tr, sc, iterations=iterations, max_distance=wide,
                               trim=0.5, huber=2.0 * inlier_mm, eps=1.0)
    score = _pose_scores(rot, tr, src, src_n, tree, tgt_n, inlier_mm, oriented, sc)
    if not score.max() > 0:
        raise FitError("no start pose of the template finds the scan", code="INSUFFICIENT_DATA")
    top = np.argsort(-score, kind="stable")[:refine]
    # the subject's size differs from the template's: the finalists settle with a scale
    r2, t2, s2_ = _batched_icp(src, tgt, tgt_n, tree, rot[top], tr[top], sc[top], iterations=4 * iterations,
                               max_distance=4.0 * inlier_mm, trim=0.7, huber=inlier_mm, fit_scale=True)
    s2 = _pose_scores(r2, t2, src, src_n, tree, tgt_n, inlier_mm, oriented, s2_)
    order = np.argsort(-s2, kind="stable")
    ranked = tuple((float(s2[i]), Similarity(float(s2_[i]), r2[i], t2[i])) for i in order)
    best_score, best = ranked[0]
    all_rot = np.concatenate([rot, r2])
    cos = (np.einsum("bij,ij->b", all_rot, best.rotation) - 1.0) / 2.0
    far = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) > 30.0
    others = np.concatenate([score, s2])[far]
    return PoseSearch(best, best_score, float(others.max(initial=0.0)), len(rot), ranked)


def pose_score(transform: Similarity, source: np.ndarray, source_normals: np.ndarray, tree: cKDTree,
               target_normals: np.ndarray | None, *, inlier_mm: float = 4.0, oriented: bool = True) -> float:
    """Share of ``source`` points that ``transform`` puts within ``inlier_mm`` of the target, normals within 60°.

    The score :func:`search_pose` ranks its starts by; ``tree`` is built over the target points.
    """
    return float(_pose_scores(transform.rotation[None], transform.translation[None], np.asarray(source, float),
                              np.asarray(source_normals, float), tree, target_normals, inlier_mm, oriented,
                              scale=transform.scale)[0])


@dataclass(frozen=True, eq=False)
class LandmarkWarp:
    """A landmark-driven space warp that fades out away from the landmarks.

    ``x + exp(-(d(x) / falloff)²) · u(x)``, with ``u`` the displacement of a biharmonic
    warp with an affine part and ``d(x)`` the distance to the nearest landmark. Near the
    landmarks it is the warp; far from all of them (the back of the head, or the ears
    when the lateral landmarks are missing, where the affine part fitted to a central
    landmark set would extrapolate by centimetres) it fades to the similarity.

    Attributes
    ----------
    warp : anatoface.mesh.warp.Warp
    landmarks : (K, 3) float64, mm
        The warp's source landmarks.
    falloff_mm : float, mm
        Gaussian fall-off length (``inf``: no fall-off).
    """

    warp: object
    landmarks: np.ndarray
    falloff_mm: float

    def displacement(self, points: np.ndarray) -> np.ndarray:
        """Displacement (N, 3) mm of ``points`` (N, 3) mm."""
        p = np.asarray(points, dtype=np.float64)
        u = self.warp.displacement(p)
        if np.isfinite(self.falloff_mm):
            d, _ = cKDTree(self.landmarks).query(p, workers=query_workers(len(p)))
            u = u * np.exp(-(d / self.falloff_mm) ** 2)[:, None]
        return u

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) + self.displacement(points)


def landmark_warp(source: np.ndarray, target: np.ndarray, *, smoothing: float = 0.1,
                  falloff_mm: float = 60.0) -> LandmarkWarp | None:
    """Smooth space warp taking (aligned) prototype landmarks to the scan landmarks.

    The similarity alignment leaves the landmarks several millimetres apart wherever
    the subject's proportions differ from the prototype's (a wider mouth, a smile, a
    longer chin). A biharmonic radial-basis warp with an affine part
    (:func:`anatoface.mesh.warp.fit_warp`) spreads those offsets smoothly over the
    face, so the skin starts the fit with its tangential layout (where the mouth
    corners, the eyes and the jaw angle sit) already set by the landmarks; the data
    forces then mostly act along the normal, where they are informative. The warp
    fades out with the distance to the landmarks (:class:`LandmarkWarp`), so a
    landmark set that covers only the middle of the face does not extrapolate.

    Parameters
    ----------
    source, target : (K, 3) float64, mm
        Aligned prototype landmarks and the scan's, in the scan frame.
    smoothing : float, >= 0
        Regularisation λ of the warp (0 interpolates the landmarks exactly; about 0.1
        tolerates landmark noise of a millimetre or two on a face-sized set).
    falloff_mm : float, mm
        Gaussian fall-off of the displacement with the distance to the nearest
        landmark (``inf`` disables it).

    Returns
    -------
    LandmarkWarp or None
        ``None`` when the landmarks cannot support a warp (fewer than 5, or coplanar):
        the fit then starts from the similarity alone.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> src = rng.normal(size=(8, 3)) * 50
    >>> w = landmark_warp(src, src + [1.0, 0, 0], smoothing=0.0, falloff_mm=np.inf)
    >>> bool(np.allclose(w(np.zeros((1, 3))), [[1.0, 0, 0]]))
    True
    """
    src = np.asarray(source, dtype=np.float64)
    tgt = np.asarray(target, dtype=np.float64)
    if len(src) < 5:
        return None
    if not falloff_mm > 0:
        raise InputError(f"`falloff_mm` should be > 0 mm, got {falloff_mm!r}")
    try:
        w = fit_warp(src, tgt, kernel="biharmonic", regularization=float(smoothing))
    except (InputError, FitError) as exc:  # coplanar or degenerate landmark sets
        log.info("no landmark warp: %s", exc)
        return None
    return LandmarkWarp(w, src, float(falloff_mm))


def symmetrise_landmarks(names: Sequence[str], points: np.ndarray, transform: Similarity, share: float
                         ) -> np.ndarray:
    """Landmarks with ``share`` of their asymmetric part removed.

    Each landmark moves towards the mirror image of its partner (``cheilion_R`` ↔
    ``cheilion_L``) or, on the midline, of itself: ``p' = (1 − share/2) p + (share/2) M(q)``,
    with ``M`` the reflection through the face's midplane, the prototype's ``x = 0`` plane
    carried into the scan by ``transform``. A sided landmark whose partner is absent stays.

    Parameters
    ----------
    names : sequence of str
        Prototype landmark names (``_R``/``_L`` the subject's sides).
    points : (K, 3) float64, mm
        Their scan positions.
    transform : Similarity
        Prototype → scan (the landmark alignment).
    share : float
        0 keeps the points; 1 makes the set mirror-symmetric.

    Returns
    -------
    (K, 3) float64, mm

    Examples
    --------
    >>> T = Similarity()
    >>> p = np.array([[30.0, 0, 0], [-28.0, 2, 0], [1.0, 5, 0]])
    >>> symmetrise_landmarks(["a_L", "a_R", "m"], p, T, 1.0).round(1).tolist()
    [[29.0, 1.0, 0.0], [-29.0, 1.0, 0.0], [0.0, 5.0, 0.0]]
    """
    pts = np.asarray(points, dtype=np.float64)
    names = list(names)
    if share == 0 or not len(pts):
        return pts.copy()
    inv = transform.inverse()
    mirrored = transform.apply(inv.apply(pts) * [-1.0, 1.0, 1.0])
    where = {n: i for i, n in enumerate(names)}
    other = [sided_partner(n) for n in names]
    partner = np.array([i if o is None else where.get(o, i) for i, o in enumerate(other)])
    keep = np.array([o is not None and o not in where for o in other], dtype=bool)
    out = (1.0 - share / 2) * pts + (share / 2) * mirrored[partner]
    out[keep] = pts[keep]
    return out


__all__ = ["IcpResult", "LandmarkWarp", "PoseSearch", "Similarity", "axis_rotations", "landmark_warp",
           "pose_score", "rigid_icp", "search_pose", "symmetrise_landmarks", "umeyama"]
