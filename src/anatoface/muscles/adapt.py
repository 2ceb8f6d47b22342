"""Adapt the muscle layer and the skull to a fitted skin (Zhang, Sim & Sung 2005, section 3).

After the prototype skin has been deformed onto a scan ("outside-in"), the inner
layers follow it:

- **Insertions** are (skin triangle, barycentric) anchors: their new positions come
  from the same triangle of the fitted skin; nothing needs to be stored.
- **Attachments** (linear and sheet fibres): the skin counterpart moves with the
  skin; the new attachment is the new counterpart minus the tissue-depth vector
  rotated by the *local rotation of the skin* around the counterpart,
  ``a' = c' - R d``. ``R`` is the Kabsch rotation (Kabsch 1976) of the prototype →
  fitted positions of the skin vertices within ``ring`` edge hops of the
  counterpart's triangle, computed for all attachments at once. The depth keeps
  its length (the scan says nothing about the bone) unless
  ``AdaptParams.scale_depth`` asks to scale it by the local skin scale (the
  Umeyama similarity scale of the same neighbourhood).
- **Sphincters**: the two reference points move with the skin. Two points do not
  determine an ellipse's epicentre, so the epicentre (and the ellipse plane's
  normal) is carried by the local similarity (Umeyama 1991: rotation, uniform
  scale, translation) of the skin vertices around the ellipse (elliptical radius
  up to ``sphincter_ring`` in the ellipse plane, near the plane). The half-lengths
  are then recomputed from the new reference points, as the prototype half-length
  times the ratio of the in-plane distance from the epicentre to the reference
  point (new / prototype), and the orientation as the in-plane angle that best
  aligns the two prototype reference directions with the new ones (about the new
  normal, starting from the rotated prototype axes). On the prototype itself this
  returns the prototype ellipse exactly; a rigid motion moves it rigidly; a uniform
  scaling scales both half-axes.
- **Skull**: a smooth space warp (:func:`anatoface.mesh.warp.fit_warp`,
  biharmonic, affine part) driven by (i) the attachment pairs, (ii) the skull
  points under the tissue-depth table points of the prototype skull and (iii) the
  skull points under a sparse, evenly spread set of skin vertices, each carried as
  ``s' - R (s - h)`` (new skin position minus the locally rotated prototype depth
  offset ``s - h``). So tissue depths stay what they were on the prototype where
  the skin is known; where the skull still comes closer than
  ``AdaptParams.clearance_mm`` to the fitted skin (or through it), a smooth
  correction field moves it inward (:func:`anatoface.muscles.clearance.enforce_clearance`),
  and :func:`anatoface.muscles.clearance.check_skull` measures the result.

Muscle fall-off distances (Waters' ``R_s``, ``R_f``) are scaled by the ratio of the
adapted to the prototype mean fibre length of each muscle, so they keep their
proportion to the muscle.

References
----------
Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based human face reconstruction using
multi-layer deformation. WSCG 2005, section 3 "Muscle Layer Deformation".
Kabsch, W. (1976). A solution for the best rotation to relate two sets of vectors.
Acta Crystallographica A32, 922–923. https://doi.org/10.1107/S0567739476001873
Umeyama, S. (1991). Least-squares estimation of transformation parameters between
two point patterns. IEEE TPAMI 13(4), 376–380. https://doi.org/10.1109/34.88573
"""

from __future__ import annotations

import functools
import hashlib
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import FitError, InputError
from ..mesh import adjacency, boundary_vertices, vertex_normals
from ..mesh.ray import MeshRayCaster
from ..mesh.threads import query_workers
from ..mesh.warp import WarpPoints, warp_system
from .clearance import (
    ClearanceParams,
    SkullCheck,
    _enforce_clearance,
    _mask,
    _near_skin,
    _Skin,
    failing_rays,
    outward_face_normals,
)
from .types import Fibre, LinearMuscle, MuscleSet, SheetMuscle, SkinAnchor, SphincterMuscle

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AdaptParams:
    """Options of the muscle and skull adaptation.

    Attributes
    ----------
    ring : int
        Edge hops around an attachment's counterpart triangle whose skin vertices
        define the local rotation (1 or 2 are typical).
    scale_depth : bool
        Scale tissue-depth vectors by the local skin scale (default False: keep
        their length, the scan does not see the bone).
    sphincter_ring : float
        Skin vertices with in-plane elliptical radius up to this (1 = the ellipse)
        carry a sphincter's epicentre.
    skin_spacing_mm : float
        Spacing of the sparse skin control points of the skull warp.
    max_depth_mm : float
        Skin control points whose prototype depth (inward ray to the skull) exceeds
        this are not used (nose tip, neck).
    clearance_mm : float
        Minimum skin–skull distance after adaptation, mm of the scan frame (see the
        ``scale`` of :func:`adapt_model`); where the skull comes closer, it is moved
        inward (:func:`anatoface.muscles.clearance.enforce_clearance`).
    regularization : float
        Smoothing of the skull warp (see :func:`anatoface.mesh.warp.fit_warp`).
    """

    ring: int = 2
    scale_depth: bool = False
    sphincter_ring: float = 1.3
    skin_spacing_mm: float = 12.0
    max_depth_mm: float = 25.0
    clearance_mm: float = 1.0
    regularization: float = 1e-6

    def __post_init__(self) -> None:
        if not (isinstance(self.ring, int) and self.ring >= 1):
            raise InputError(f"`ring` should be an int >= 1, got {self.ring!r}")
        for k in ("sphincter_ring", "skin_spacing_mm", "max_depth_mm"):
            if not getattr(self, k) > 0:
                raise InputError(f"`{k}` should be > 0, got {getattr(self, k)!r}")
        if not self.clearance_mm >= 0 or not self.regularization >= 0:
            raise InputError("`clearance_mm` and `regularization` should be >= 0")


# ----------------------------------------------------------------------------- input checks


def _points(a: Any, name: str, n: int | None = None) -> np.ndarray:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or (n is not None and len(p) != n):
        want = "(N, 3)" if n is None else f"({n}, 3)"
        raise InputError(f"`{name}` should have shape {want}, shape is {p.shape}")
    if not np.isfinite(p).all():
        raise InputError(f"`{name}` contains NaN or infinite values")
    return p


def _faces(f: Any, nv: int, name: str = "faces") -> np.ndarray:
    f = np.asarray(f, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.min() < 0 or f.max() >= nv:
        raise InputError(f"`{name}` should be (F, 3) indices into {nv} vertices, shape is {f.shape}")
    return f


# ----------------------------------------------------------------------------- local transforms


def local_similarities(pairs_rows: np.ndarray, pairs_cols: np.ndarray, n: int, source: np.ndarray,
                       target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Best rotation and scale of many point groups at once (Kabsch / Umeyama).

    Parameters
    ----------
    pairs_rows, pairs_cols : (P,) int64
        Group index and point index of each membership (every group needs >= 3
        non-collinear points for a unique rotation).
    n : int
        Number of groups.
    source, target : (V, 3) float64, mm
        Point positions before and after.

    Returns
    -------
    rotation : (n, 3, 3) float64
        Proper rotations with ``target - target_centroid ≈ s R (source - source_centroid)``.
    scale : (n,) float64
        Similarity scale ``s`` (Umeyama 1991).
    source_centroid, target_centroid : (n, 3) float64, mm

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> p = rng.normal(size=(10, 3)); c, s_ = np.cos(0.3), np.sin(0.3)
    >>> r = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
    >>> rot, s, _, _ = local_similarities(np.zeros(10, int), np.arange(10), 1, p, 2 * p @ r.T)
    >>> bool(np.allclose(rot[0], r)), round(float(s[0]), 6)
    (True, 2.0)
    """
    rows = np.asarray(pairs_rows, dtype=np.int64)
    cols = np.asarray(pairs_cols, dtype=np.int64)
    cnt = np.bincount(rows, minlength=n).astype(np.float64)
    if (cnt < 3).any():
        raise FitError("a local rotation needs at least 3 skin vertices", code="INSUFFICIENT_DATA")
    cs = np.stack([np.bincount(rows, source[cols, k], minlength=n) for k in range(3)], axis=1) / cnt[:, None]
    ct = np.stack([np.bincount(rows, target[cols, k], minlength=n) for k in range(3)], axis=1) / cnt[:, None]
    dp = source[cols] - cs[rows]
    dq = target[cols] - ct[rows]
    outer = (dq[:, :, None] * dp[:, None, :]).reshape(-1, 9)
    h = np.stack([np.bincount(rows, outer[:, k], minlength=n) for k in range(9)], axis=1).reshape(n, 3, 3)
    u, sig, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    dm = np.ones((n, 3))
    dm[:, 2] = d
    rot = np.einsum("nij,nj,njk->nik", u, dm, vt)
    var = np.bincount(rows, (dp ** 2).sum(axis=1), minlength=n)
    scale = (sig * dm).sum(axis=1) / np.maximum(var, 1e-300)
    return rot, scale, cs, ct


#: :func:`_ring_pairs` by the digest of its arguments: the prototype's faces with its fibres' or its skull
#: controls' triangles are the same for every scan (a few hundred kB each, the last few kept)
_RING_PAIRS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_RING_PAIRS_KEPT = 4


def _ring_pairs(faces: np.ndarray, nv: int, face_index: np.ndarray, ring: int) -> tuple[np.ndarray, np.ndarray]:
    """(group, vertex) memberships: vertices within ``ring`` hops of each given triangle.

    Returns read-only arrays, computed once per process for the same faces and triangles (a digest of
    their contents is the key).
    """
    f = np.ascontiguousarray(faces, dtype=np.int64)
    fi = np.ascontiguousarray(face_index, dtype=np.int64)
    digest = hashlib.blake2b(f.tobytes(), digest_size=16)
    digest.update(fi.tobytes())
    key = (digest.digest(), f.shape, fi.shape, int(nv), int(ring))
    pairs = _RING_PAIRS.get(key)
    if pairs is None:
        pairs = _ring_pairs_of(f, nv, fi, ring)
        for a in pairs:
            a.flags.writeable = False
        if len(_RING_PAIRS) >= _RING_PAIRS_KEPT:
            _RING_PAIRS.pop(next(iter(_RING_PAIRS)))
        _RING_PAIRS[key] = pairs
    return pairs


def _ring_pairs_of(faces: np.ndarray, nv: int, face_index: np.ndarray, ring: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ring_pairs`, computed."""
    n = len(face_index)
    seed = sp.csr_matrix((np.ones(3 * n), (np.repeat(np.arange(n), 3), faces[face_index].ravel())), shape=(n, nv))
    a = (adjacency(faces, nv) + sp.identity(nv, format="csr")).tocsr()
    s = seed
    for _ in range(ring):
        s = s @ a
    s = s.tocoo()
    return s.row.astype(np.int64), s.col.astype(np.int64)


# ----------------------------------------------------------------------------- muscles


def _fibres_of(m) -> list[Fibre]:
    if isinstance(m, LinearMuscle):
        return [m.fibre]
    if isinstance(m, SheetMuscle):
        return list(m.fibres)
    return []


def _anchor_pos(anchors: list[SkinAnchor], vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    if not anchors:
        return np.zeros((0, 3))
    f = np.array([a.face for a in anchors], dtype=np.int64)
    b = np.stack([a.bary for a in anchors])
    return np.einsum("nk,nkj->nj", b, vertices[faces[f]])


def adapt_muscles(proto_skin_vertices: np.ndarray, fitted_skin_vertices: np.ndarray, faces: np.ndarray,
                  muscles: MuscleSet, *, params: AdaptParams | None = None) -> MuscleSet:
    """Carry a muscle layer from the prototype skin to a fitted skin.

    Parameters
    ----------
    proto_skin_vertices : (V, 3) float64, mm
        The skin the muscles were built on.
    fitted_skin_vertices : (V, 3) float64, mm
        The same skin (same topology) deformed onto a scan.
    faces : (F, 3) int64
    muscles : MuscleSet
        Built on ``proto_skin_vertices``.
    params : AdaptParams, optional

    Returns
    -------
    MuscleSet
        Same muscles, anchors and order; new attachments, tissue-depth vectors,
        fall-offs and ellipses (see the module docstring).

    Raises
    ------
    InputError
        Shapes differ, NaN, or anchors outside ``faces``.

    Examples
    --------
    >>> from anatoface.prototype import load_prototype          # doctest: +SKIP
    >>> p = load_prototype(); v = p.skin.vertices               # doctest: +SKIP
    >>> ms = adapt_muscles(v, v * 1.1, p.skin.faces, p.muscles)  # doctest: +SKIP
    """
    params = AdaptParams() if params is None else params
    p0 = _points(proto_skin_vertices, "proto_skin_vertices")
    p1 = _points(fitted_skin_vertices, "fitted_skin_vertices", len(p0))
    f = _faces(faces, len(p0))
    if not isinstance(muscles, MuscleSet):
        raise InputError(f"`muscles` should be a MuscleSet, got {type(muscles).__name__}")
    nf = len(f)
    for m in muscles:
        anchors = [a for fb in _fibres_of(m) for a in (fb.insertion, fb.attachment_skin)]
        if isinstance(m, SphincterMuscle):
            anchors += [m.ref_u, m.ref_v]
        if any(not (0 <= a.face < nf) for a in anchors):
            raise InputError(f"muscle {m.name!r} has skin anchors outside the {nf} faces given")

    fibres = [fb for m in muscles for fb in _fibres_of(m)]
    new_att: np.ndarray = np.zeros((0, 3))
    new_depth: np.ndarray = np.zeros((0, 3))
    if fibres:
        cf = np.array([fb.attachment_skin.face for fb in fibres], dtype=np.int64)
        rows, cols = _ring_pairs(f, len(p0), cf, params.ring)
        rot, scale, _, _ = local_similarities(rows, cols, len(fibres), p0, p1)
        c1 = _anchor_pos([fb.attachment_skin for fb in fibres], p1, f)
        d0 = np.stack([fb.tissue_depth for fb in fibres])
        new_depth = np.einsum("nij,nj->ni", rot, d0)
        if params.scale_depth:
            new_depth *= scale[:, None]
        new_att = c1 - new_depth

    out = []
    k = 0
    for m in muscles:
        fs = _fibres_of(m)
        if fs:
            nfb = len(fs)
            new_fs = tuple(Fibre(new_att[k + i], fb.insertion, fb.attachment_skin, new_depth[k + i])
                           for i, fb in enumerate(fs))
            k += nfb
            len0 = np.mean([np.linalg.norm(fb.insertion.position(p0, f) - fb.attachment) for fb in fs])
            len1 = np.mean([np.linalg.norm(fb.insertion.position(p1, f) - fb.attachment) for fb in new_fs])
            ratio = float(len1 / len0) if len0 > 0 else 1.0
            if isinstance(m, LinearMuscle):
                out.append(LinearMuscle(m.name, m.side, new_fs[0], m.zone_angle_deg,
                                        m.falloff_start_mm * ratio, m.falloff_end_mm * ratio, m.normal_share))
            else:
                out.append(SheetMuscle(m.name, m.side, new_fs, m.band_width_mm * ratio,
                                       m.falloff_start_mm * ratio, m.falloff_end_mm * ratio, m.normal_share,
                                       m.mobile_origin))
        elif isinstance(m, SphincterMuscle):
            out.append(_adapt_sphincter(m, p0, p1, f, params))
        else:  # pragma: no cover - MuscleSet holds only the three kinds
            out.append(m)
    return MuscleSet(tuple(out))


def sphincter_ring_vertices(m: SphincterMuscle, skin_vertices: np.ndarray, *, ring: float = 1.3) -> np.ndarray:
    """Skin vertices around a sphincter ellipse (elliptical radius ≤ ``ring``, near its plane).

    Parameters
    ----------
    m : SphincterMuscle
    skin_vertices : (V, 3) float64, mm
    ring : float
        Largest in-plane elliptical radius (1 = on the ellipse).

    Returns
    -------
    (K,) int64
        Vertex indices, K >= 3 (the nearest vertices to the centre if fewer qualify).
    """
    d = skin_vertices - m.centre
    x = d @ m.axis_u / m.semi_u_mm
    y = d @ m.axis_v / m.semi_v_mm
    z = d @ m.normal
    rho = np.hypot(x, y)
    sel = np.where((rho <= ring) & (np.abs(z) <= max(m.semi_u_mm, m.semi_v_mm)))[0]
    if len(sel) < 8:
        sel = np.argsort(np.linalg.norm(d, axis=1))[:8]
    return sel


def _inplane(vec: np.ndarray, n: np.ndarray) -> np.ndarray:
    return vec - (vec @ n) * n


def _adapt_sphincter(m: SphincterMuscle, p0: np.ndarray, p1: np.ndarray, f: np.ndarray,
                     params: AdaptParams) -> SphincterMuscle:
    idx = sphincter_ring_vertices(m, p0, ring=params.sphincter_ring)
    rot, scale, cs, ct = local_similarities(np.zeros(len(idx), dtype=np.int64), idx, 1, p0, p1)
    r, s = rot[0], float(scale[0])
    c1 = ct[0] + s * r @ (m.centre - cs[0])
    n0 = m.normal
    n1 = r @ n0
    u_rot, v_rot = r @ m.axis_u, r @ m.axis_v
    ru0, rv0 = m.ref_u.position(p0, f), m.ref_v.position(p0, f)
    ru1, rv1 = m.ref_u.position(p1, f), m.ref_v.position(p1, f)
    eu0, ev0 = _inplane(ru0 - m.centre, n0), _inplane(rv0 - m.centre, n0)
    eu1, ev1 = _inplane(ru1 - c1, n1), _inplane(rv1 - c1, n1)
    lu0, lv0, lu1, lv1 = (float(np.linalg.norm(e)) for e in (eu0, ev0, eu1, ev1))
    if min(lu0, lv0, lu1, lv1) <= 1e-9:
        raise FitError(f"sphincter {m.name!r}: a reference point coincides with the epicentre",
                       code="DEGENERATE_INPUT")
    # angles of the reference directions in the (axis_u, axis_v) frame, before and after
    au0 = np.arctan2(eu0 @ m.axis_v, eu0 @ m.axis_u)
    av0 = np.arctan2(ev0 @ m.axis_v, ev0 @ m.axis_u)
    au1 = np.arctan2(eu1 @ v_rot, eu1 @ u_rot)
    av1 = np.arctan2(ev1 @ v_rot, ev1 @ u_rot)
    # least-squares in-plane rotation aligning both directions (circular mean of the angle changes)
    z = lu1 * np.exp(1j * (au1 - au0)) + lv1 * np.exp(1j * (av1 - av0))
    theta = float(np.angle(z))
    u1 = np.cos(theta) * u_rot + np.sin(theta) * v_rot
    v1 = -np.sin(theta) * u_rot + np.cos(theta) * v_rot
    return SphincterMuscle(m.name, m.side, c1, u1, v1, m.semi_u_mm * lu1 / lu0, m.semi_v_mm * lv1 / lv0,
                           m.ref_u, m.ref_v, m.falloff, m.depth_mm * (s if params.scale_depth else 1.0))


# ----------------------------------------------------------------------------- skull


def _thin(points: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of one point per ``spacing``-sized voxel (sorted)."""
    key = np.floor(points / spacing).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return np.sort(first)


def skull_control_points(proto_skull_vertices: np.ndarray, skull_faces: np.ndarray,
                         proto_skin_vertices: np.ndarray, faces: np.ndarray, *,
                         extra_skin_vertices: np.ndarray | None = None, extra_skull_points: np.ndarray | None = None,
                         exclude_skin: np.ndarray | None = None, params: AdaptParams | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Prototype skin vertices and the skull points under them that drive the skull warp.

    Parameters
    ----------
    proto_skull_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64
    proto_skin_vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    extra_skin_vertices : (K,) int64, optional
        Skin vertices that must be included (e.g. the tissue-depth table points).
    extra_skull_points : (K, 3) float64, optional
        Their skull points (default: the inward-normal ray hits).
    exclude_skin : (V,) bool, optional
        Skin vertices that drive nothing (the external ears, whose fit on a scan without ears
        says nothing of the bone; :attr:`anatoface.prototype.Prototype.ears`). They also
        exclude the extra vertices among them.
    params : AdaptParams, optional

    Returns
    -------
    skin_vertex : (C,) int64
    skull_point : (C, 3) float64, mm
        Inward-normal ray hit on the skull (depth ≤ ``params.max_depth_mm``).
    """
    params = AdaptParams() if params is None else params
    vn = vertex_normals(proto_skin_vertices, faces)
    bnd = boundary_vertices(faces, len(proto_skin_vertices))
    # skin vertices not on or next to an opening
    near_bnd = np.zeros(len(proto_skin_vertices), dtype=bool)
    near_bnd[bnd] = True
    a = adjacency(faces, len(proto_skin_vertices))
    near_bnd |= (a @ near_bnd.astype(float)) > 0
    skip = _mask(exclude_skin, len(proto_skin_vertices), "exclude_skin")
    cand = np.where(~(near_bnd | skip))[0]
    cand = cand[_thin(proto_skin_vertices[cand], params.skin_spacing_mm)]
    hit, t, fh, wh = MeshRayCaster(proto_skull_vertices, skull_faces).cast(
        proto_skin_vertices[cand], -vn[cand], max_distance=params.max_depth_mm)
    cand, t = cand[hit], t[hit]
    pts = proto_skin_vertices[cand] - t[:, None] * vn[cand]
    if extra_skin_vertices is not None and len(extra_skin_vertices):
        ev = np.asarray(extra_skin_vertices, dtype=np.int64)
        if extra_skull_points is None:
            h2, t2, _, _ = MeshRayCaster(proto_skull_vertices, skull_faces).cast(
                proto_skin_vertices[ev], -vn[ev], max_distance=4 * params.max_depth_mm)
            ev, ep = ev[h2], proto_skin_vertices[ev[h2]] - t2[h2, None] * vn[ev[h2]]
        else:
            ep = _points(extra_skull_points, "extra_skull_points", len(ev))
        ev, ep = ev[~skip[ev]], ep[~skip[ev]]
        # drop sparse points close to the extra ones
        if len(ev):
            far = cKDTree(ep).query(pts)[0] > 0.5 * params.skin_spacing_mm
            cand, pts = np.concatenate([ev, cand[far]]), np.vstack([ep, pts[far]])
    return cand, pts


def adapt_skull(proto_skull_vertices: np.ndarray, proto_skin_vertices: np.ndarray,
                fitted_skin_vertices: np.ndarray, faces: np.ndarray, proto_muscles: MuscleSet,
                adapted_muscles: MuscleSet, *, skull_faces: np.ndarray,
                control_skin_vertices: np.ndarray | None = None, control_skull_points: np.ndarray | None = None,
                skip_skin: np.ndarray | None = None, boneless_skin: np.ndarray | None = None, scale: float = 1.0,
                params: AdaptParams | None = None) -> np.ndarray:
    """Warp the prototype skull consistently with the adapted muscles and the fitted skin.

    Parameters
    ----------
    proto_skull_vertices : (S, 3) float64, mm
    proto_skin_vertices, fitted_skin_vertices : (V, 3) float64, mm
    faces : (F, 3) int64
        Skin triangles.
    proto_muscles, adapted_muscles : MuscleSet
        The muscle layer before and after :func:`adapt_muscles` (attachment pairs).
    skull_faces : (G, 3) int64
    control_skin_vertices : (C,) int64, optional
        Skin vertices whose skull points drive the warp, with
        ``control_skull_points`` (C, 3); default :func:`skull_control_points`.
    control_skull_points : (C, 3) float64, optional
    skip_skin : (V,) bool, optional
        Skin vertices whose depth rays the clearance does not judge (the nostril linings,
        :func:`nostril_rays`); default: those whose rays fail on the prototype itself
        (:func:`anatoface.muscles.clearance.failing_rays`).
    boneless_skin : (V,) bool, optional
        Skin vertices with no bone under them (the ears, ``Prototype.ears``): the clearance
        does not judge the skull vertices nearest them.
    scale : float
        Similarity scale from this frame to the scan's: the clearance is held in scan millimetres.
    params : AdaptParams, optional

    Returns
    -------
    (S, 3) float64, mm
        Adapted skull vertices, at least ``params.clearance_mm`` under the fitted skin where
        :func:`anatoface.muscles.clearance.enforce_clearance` can move them there (its check
        says where it could not: :func:`adapt_model` reports it).

    Raises
    ------
    InputError
        Bad shapes, or muscle sets that do not match.
    """
    return _adapt_skull_checked(proto_skull_vertices, proto_skin_vertices, fitted_skin_vertices, faces,
                                proto_muscles, adapted_muscles, skull_faces=skull_faces,
                                control_skin_vertices=control_skin_vertices,
                                control_skull_points=control_skull_points, skip_skin=skip_skin,
                                boneless_skin=boneless_skin, scale=scale, params=params)[0]


def _adapt_skull_checked(proto_skull_vertices: np.ndarray, proto_skin_vertices: np.ndarray,
                         fitted_skin_vertices: np.ndarray, faces: np.ndarray, proto_muscles: MuscleSet,
                         adapted_muscles: MuscleSet, *, skull_faces: np.ndarray,
                         control_skin_vertices: np.ndarray | None = None,
                         control_skull_points: np.ndarray | None = None, skip_skin: np.ndarray | None = None,
                         boneless_skin: np.ndarray | None = None, scale: float = 1.0,
                         params: AdaptParams | None = None) -> tuple[np.ndarray, SkullCheck, MeshRayCaster]:
    """:func:`adapt_skull`, the :class:`~anatoface.muscles.clearance.SkullCheck` of its result and the
    ray caster of that skull (built for the check)."""
    params = AdaptParams() if params is None else params
    k0 = _points(proto_skull_vertices, "proto_skull_vertices")
    kf = _faces(skull_faces, len(k0), "skull_faces")
    s0 = _points(proto_skin_vertices, "proto_skin_vertices")
    s1 = _points(fitted_skin_vertices, "fitted_skin_vertices", len(s0))
    f = _faces(faces, len(s0))
    if proto_muscles.names != adapted_muscles.names:
        raise InputError("`proto_muscles` and `adapted_muscles` should hold the same muscles in the same order")
    a0 = [fb.attachment for m in proto_muscles for fb in _fibres_of(m)]
    a1 = [fb.attachment for m in adapted_muscles for fb in _fibres_of(m)]
    if control_skin_vertices is None:
        cv, cp = skull_control_points(k0, kf, s0, f, params=params)
    else:
        cv = np.asarray(control_skin_vertices, dtype=np.int64)
        cp = _points(control_skull_points, "control_skull_points", len(cv))
    # carry each control's prototype depth offset with the local skin rotation
    vf = _vertex_faces(f, len(s0))[cv]
    rows, cols = _ring_pairs(f, len(s0), vf, params.ring)
    rot, local_scale, _, _ = local_similarities(rows, cols, len(cv), s0, s1)
    off = np.einsum("nij,nj->ni", rot, s0[cv] - cp)
    if params.scale_depth:
        off *= local_scale[:, None]
    tgt = s1[cv] - off
    src = np.vstack([np.asarray(a0).reshape(-1, 3), cp])
    dst = np.vstack([np.asarray(a1).reshape(-1, 3), tgt])
    # merge sources closer than 1 mm (keep the first: attachments win) to keep the system well posed
    keep = np.ones(len(src), dtype=bool)
    tree = cKDTree(src)
    for i, j in sorted(tree.query_pairs(1.0)):
        if keep[i] and keep[j]:
            keep[j] = False

    # the sources are the prototype's (its attachments and skull basis) and so is the skull for every scan:
    # the system factorised and the skull's kernel matrix evaluated once per process
    skull = _skull_warp_points(src[keep], float(params.regularization), k0)
    warped = skull.warped(skull.system.fit(dst[keep]))
    cp = ClearanceParams(min_clearance_mm=params.clearance_mm)
    if skip_skin is None:
        skip_skin = failing_rays(k0, kf, s0, f, params=cp)
    # the smooth correction, then the vertices it leaves outside the skin put under their closest
    # skin point; checked with the stretch against the prototype skull
    return _enforce_clearance(warped, kf, s1, f, reference_vertices=k0, skip_skin=skip_skin,
                              boneless_skin=boneless_skin, report_scale=scale, params=cp)


def _skull_warp_points(source: np.ndarray, regularization: float, skull: np.ndarray) -> WarpPoints:
    """The skull vertices ``skull`` (S, 3) mm to warp by warps from ``source`` (K, 3) mm, cached by both.

    :class:`~anatoface.mesh.warp.WarpPoints` of the skull warp's factorised system (biharmonic, affine):
    ``p.warped(p.system.fit(target))`` is ``fit_warp(source, target, kernel="biharmonic",
    regularization=regularization)(skull)`` (the same solution and kernel matrix), with the system
    factorised and the skull's kernel matrix evaluated once per process for the prototype's sources and
    skull, the same for every scan (the LU and the kernel matrix are most of the warp's cost).
    """
    src = np.ascontiguousarray(source, dtype=np.float64)
    k = np.ascontiguousarray(skull, dtype=np.float64)
    return _cached_warp_points(src.shape, src.tobytes(), regularization, k.shape, k.tobytes())


@functools.lru_cache(maxsize=1)  # one prototype per process: 5.5 MB of LU factors and 34 MB of kernel matrix
def _cached_warp_points(shape: tuple[int, ...], points: bytes, regularization: float, skull_shape: tuple[int, ...],
                        skull: bytes) -> WarpPoints:
    src = np.frombuffer(points, dtype=np.float64).reshape(shape)
    system = warp_system(src, kernel="biharmonic", regularization=regularization, affine=True)
    return system.at(np.frombuffer(skull, dtype=np.float64).reshape(skull_shape))


def _vertex_faces(faces: np.ndarray, nv: int) -> np.ndarray:
    """One incident face per vertex (-1 for isolated vertices)."""
    out = np.full(nv, -1, dtype=np.int64)
    fi = np.repeat(np.arange(len(faces)), 3)
    out[faces.ravel()[::-1]] = fi[::-1]
    if (out < 0).any():
        raise InputError("the skin has vertices without faces")
    return out


def skull_outside_skin(skull_vertices: np.ndarray, skin_vertices: np.ndarray, faces: np.ndarray, *,
                       clearance_mm: float = 0.0) -> np.ndarray:
    """Mask of skull vertices closer than ``clearance_mm`` to the skin or outside it.

    Parameters
    ----------
    skull_vertices : (S, 3) float64, mm
    skin_vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    clearance_mm : float
        0 flags only vertices outside the skin.

    Returns
    -------
    (S,) bool
        Skull vertices whose closest skin point is next to an opening (eyes, mouth,
        neck) are not judged (False).
    """
    k = _points(skull_vertices, "skull_vertices")
    s = _points(skin_vertices, "skin_vertices")
    f = _faces(faces, len(s))
    idx, sd, _, _, near = _near_skin(k, _Skin(s, f), max(clearance_mm, 0.0))
    out = np.zeros(len(k), dtype=bool)
    out[idx[(~near) & (sd > -clearance_mm)]] = True
    return out


def tissue_depth_stats(skin_vertices: np.ndarray, faces: np.ndarray, skull_vertices: np.ndarray, *,
                       skull_faces: np.ndarray | None = None, mask: np.ndarray | None = None,
                       max_depth_mm: float = 40.0, rays: MeshRayCaster | None = None) -> dict[str, float]:
    """Soft-tissue depth statistics of a skin over a skull.

    With ``skull_faces``, the depth of a skin vertex is measured along its inward
    normal to the first skull hit (as the needle probes of tissue-depth studies
    do, and as the prototype skull's depth table is measured); a hit on the skull's
    inner side (the ray leaves the skull: the skin vertex is inside the bone)
    is not a depth: such vertices are counted in ``inside_hits`` instead (on the
    prototype they are the nostril linings, whose inward rays meet inner surfaces
    of the skull mesh's nasal cavity). Without faces, the distance to the
    nearest skull vertex is used. Vertices without a hit within ``max_depth_mm``
    (neck, ears, the nose tip) are not counted.

    Parameters
    ----------
    skin_vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    skull_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64, optional
    mask : (V,) bool, optional
        Skin vertices to consider (default all).
    max_depth_mm : float
    rays : MeshRayCaster, optional
        A ray caster already built on ``skull_vertices`` and ``skull_faces`` (its Embree scene and
        sample tree), cast on instead of a new one; one built on another mesh is not used.

    Returns
    -------
    dict
        ``min``, ``p05`` (5th percentile) and ``median`` depth (mm), ``n`` (vertices counted),
        ``inside_hits`` (vertices whose first hit leaves the skull).
    """
    sv = _points(skin_vertices, "skin_vertices")
    f = _faces(faces, len(sv))
    kv = _points(skull_vertices, "skull_vertices")
    sel = np.ones(len(sv), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if sel.shape != (len(sv),):
        raise InputError(f"`mask` should have shape ({len(sv)},), shape is {sel.shape}")
    if not max_depth_mm > 0:
        raise InputError(f"`max_depth_mm` should be > 0, got {max_depth_mm!r}")
    idx = np.where(sel)[0]
    if skull_faces is None:
        d, _ = cKDTree(kv).query(sv[idx], workers=query_workers(len(idx)))
        signed = d[d <= max_depth_mm]
    else:
        kf = _faces(skull_faces, len(kv), "skull_faces")
        inward = -vertex_normals(sv, f)[idx]
        same = (rays is not None and rays.vertices.shape == kv.shape and rays.faces.shape == kf.shape
                and np.array_equal(rays.vertices, kv) and np.array_equal(rays.faces, kf))
        caster = rays if same else MeshRayCaster(kv, kf)
        hit, t, fh, _ = caster.cast(sv[idx], inward, max_distance=max_depth_mm)
        fn = outward_face_normals(kv, kf)
        leaving = np.einsum("ij,ij->i", fn[fh[hit]], inward[hit]) > 0
        signed = t[hit][~leaving]
        n_leaving = int(leaving.sum())
    if skull_faces is None:
        n_leaving = 0
    if len(signed) == 0:
        raise FitError("no skin vertex lies within max_depth_mm of the skull", code="INSUFFICIENT_DATA")
    return {"min": float(signed.min()), "p05": float(np.percentile(signed, 5)), "median": float(np.median(signed)),
            "n": int(len(signed)), "inside_hits": n_leaving}


# ----------------------------------------------------------------------------- one call


@dataclass(frozen=True, eq=False)
class AdaptedLayers:
    """The inner layers of a head adapted to a fitted skin.

    Attributes
    ----------
    muscles : MuscleSet
    skull_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64
    depth_stats : dict
        :func:`tissue_depth_stats` of the fitted skin (face region) over the adapted skull.
    skull_check : dict
        :meth:`anatoface.muscles.clearance.SkullCheck.to_dict` of the adapted skull
        (``report.json``'s ``skull``).
    """

    muscles: MuscleSet
    skull_vertices: np.ndarray
    skull_faces: np.ndarray
    depth_stats: dict = field(default_factory=dict)
    skull_check: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.asarray(self.skull_vertices, dtype=np.float64)
        f = np.asarray(self.skull_faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"`skull_vertices` should have shape (S, 3), shape is {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"`skull_faces` should have shape (G, 3), shape is {f.shape}")
        object.__setattr__(self, "skull_vertices", v)
        object.__setattr__(self, "skull_faces", f)

    def as_dict(self) -> dict:
        """Model-bundle fields: ``skull_vertices``, ``skull_faces``, ``muscles`` (JSON-able), ``depth_stats``,
        ``skull_check``."""
        return {"skull_vertices": self.skull_vertices, "skull_faces": self.skull_faces,
                "muscles": self.muscles.to_dict(), "depth_stats": dict(self.depth_stats),
                "skull_check": dict(self.skull_check)}


@dataclass(frozen=True, eq=False)
class SkullBasis:
    """What the skull adaptation needs of the prototype alone (the same for every fit).

    Attributes
    ----------
    control_skin_vertices : (C,) int64
        The skin vertices that drive the skull warp (:func:`skull_control_points`, the
        tissue-depth table's points included).
    control_skull_points : (C, 3) float64, mm
        Their points on the prototype skull.
    """

    control_skin_vertices: np.ndarray
    control_skull_points: np.ndarray

    def as_arrays(self) -> dict[str, np.ndarray]:
        """The arrays by field name (for a disk cache; ``SkullBasis(**arrays)`` reads them back)."""
        return {"control_skin_vertices": self.control_skin_vertices,
                "control_skull_points": self.control_skull_points}


def skull_basis(prototype, *, params: AdaptParams | None = None) -> SkullBasis:
    """The prototype's :class:`SkullBasis`: its skull control points (the ears left out).

    :attr:`anatoface.prototype.Prototype.skull_basis` keeps it on disk (it costs about 0.3 s).

    Parameters
    ----------
    prototype : anatoface.prototype.Prototype
    params : AdaptParams, optional

    Returns
    -------
    SkullBasis
    """
    params = AdaptParams() if params is None else params
    skin, skull = prototype.skin, prototype.skull
    extra_v = extra_p = None
    table = getattr(skull, "depth_table", None)
    if table:
        extra_v = np.array([r.skin_vertex for r in table], dtype=np.int64)
        extra_p = np.stack([np.asarray(r.skull_point, dtype=np.float64) for r in table])
    cv, cp = skull_control_points(skull.vertices, skull.faces, skin.vertices, skin.faces,
                                  extra_skin_vertices=extra_v, extra_skull_points=extra_p,
                                  exclude_skin=getattr(prototype, "ears", None), params=params)
    return SkullBasis(np.asarray(cv, dtype=np.int64), np.asarray(cp, dtype=np.float64))


def adapt_model(prototype, fitted_skin_vertices: np.ndarray, *, scale: float = 1.0,
                params: AdaptParams | None = None, basis: SkullBasis | None = None) -> AdaptedLayers:
    """Adapt the prototype's muscles and skull to a fitted skin.

    Parameters
    ----------
    prototype : anatoface.prototype.Prototype
    fitted_skin_vertices : (V, 3) float64, mm
        The prototype skin deformed onto a scan (prototype topology and frame).
    scale : float
        Similarity scale from the prototype frame to the scan's: the skull's clearance is held,
        and ``skull_check`` reports it, in scan millimetres.
    params : AdaptParams, optional
    basis : SkullBasis, optional
        The prototype's skull basis; default ``prototype.skull_basis(params)`` (cached on
        disk), or :func:`skull_basis` for a prototype without that method.

    Returns
    -------
    AdaptedLayers
    """
    params = AdaptParams() if params is None else params
    skin = prototype.skin
    v1 = _points(fitted_skin_vertices, "fitted_skin_vertices", len(skin.vertices))
    skull = prototype.skull
    muscles0 = prototype.muscles
    muscles1 = adapt_muscles(skin.vertices, v1, skin.faces, muscles0, params=params)
    if basis is None:
        basis = (prototype.skull_basis(params) if hasattr(prototype, "skull_basis")
                 else skull_basis(prototype, params=params))
    k1, check, rays = _adapt_skull_checked(skull.vertices, skin.vertices, v1, skin.faces, muscles0, muscles1,
                                           skull_faces=skull.faces, control_skin_vertices=basis.control_skin_vertices,
                                           control_skull_points=basis.control_skull_points,
                                           skip_skin=unjudged_rays(prototype),
                                           boneless_skin=getattr(prototype, "ears", None), scale=scale,
                                           params=params)
    stats = tissue_depth_stats(v1, skin.faces, k1, skull_faces=skull.faces, mask=skin.face_region, rays=rays)
    return AdaptedLayers(muscles1, k1, skull.faces, stats, check.to_dict())


def nostril_rays(prototype) -> np.ndarray | None:
    """Skin vertices whose depth rays the skull check leaves out: the nostril linings and one edge ring around.

    Their inward rays run along the nasal cavity and meet its inner walls from behind, on the
    prototype itself (None for a prototype without ``nostril_lining``).

    Returns
    -------
    (V,) bool or None
    """
    lining = getattr(prototype, "nostril_lining", None)
    if lining is None:
        return None
    lining = np.asarray(lining, dtype=bool)
    skin = prototype.skin
    return lining | ((adjacency(skin.faces, len(skin.vertices)) @ lining.astype(np.float64)) > 0)


def unjudged_rays(prototype) -> np.ndarray | None:
    """Skin vertices whose depth rays the skull check leaves out: :func:`nostril_rays` and the ears.

    The external ear (``prototype.ears``) is cartilage with no bone under it: its inward rays say
    nothing of the skull, and on a scan without ears the fit pulls it, and the canal's mouth,
    well out of the head. (None for a prototype with neither.)

    Returns
    -------
    (V,) bool or None
    """
    out = nostril_rays(prototype)
    ear = getattr(prototype, "ears", None)
    if ear is None:
        return out
    ear = np.asarray(ear, dtype=bool)
    return ear if out is None else out | ear


__all__ = ["AdaptParams", "AdaptedLayers", "SkullBasis", "adapt_model", "adapt_muscles", "adapt_skull",
           "local_similarities", "nostril_rays", "skull_basis", "skull_control_points", "skull_outside_skin",
           "sphincter_ring_vertices", "tissue_depth_stats", "unjudged_rays"]
