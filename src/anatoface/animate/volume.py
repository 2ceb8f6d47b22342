"""The soft-tissue volume layer: one prism per skin face over bone, and the prisms' volumes."""

from __future__ import annotations

import numpy as np


def prism_volumes(top: np.ndarray, bottom: np.ndarray, *, gradient: bool = False):
    """Signed volumes of prisms between skin triangles and their triangles on the skull.

    The prism's surface is its top and bottom triangles and three side quads, each the mean of
    its two diagonal splits (so no diagonal is preferred); the volume is the divergence
    theorem's sum over that closed surface, exact for planar sides and invariant under rigid
    motion.

    Parameters
    ----------
    top : (K, 3, 3) float64, mm
        The skin triangles' corners, counter-clockwise seen from outside (the skin's face order).
    bottom : (K, 3, 3) float64, mm
        The corresponding points below them (the same corner order).
    gradient : bool
        Also return the volumes' gradient with respect to the top corners.

    Returns
    -------
    volumes : (K,) float64, mm³
        Positive when the top lies outside the bottom (along the top's normal).
    grad : (K, 3, 3) float64, mm²
        ``∂V/∂top`` (only with ``gradient=True``).

    Examples
    --------
    >>> top = np.array([[[0.0, 0, 2], [1, 0, 2], [0, 1, 2]]])
    >>> round(float(prism_volumes(top, top - [0, 0, 2])[0]), 12)  # a 1 x 1 / 2 triangle, 2 mm deep
    1.0
    """
    return _prism_volumes_over(tuple(top[:, i] for i in range(3)), _PrismBottoms(bottom), gradient=gradient)


class _PrismBottoms:
    """What :func:`prism_volumes` computes from the bottoms alone (fixed during a pose solve).

    Parameters
    ----------
    bottom : (K, 3, 3) float64, mm
    """

    __slots__ = ("o", "pqr", "pq", "qr", "rp", "sab", "sbc", "sca", "half", "hpq", "hqr", "hrp")

    def __init__(self, bottom: np.ndarray) -> None:
        o = bottom.mean(axis=1, keepdims=True)          # local origin: no cancellation far from 0
        self.o = np.ascontiguousarray(o[:, 0])
        p, q, r = (np.ascontiguousarray(bottom[:, i] - o[:, 0]) for i in range(3))
        self.pq, self.qr, self.rp = pq, qr, rp = _cross(p, q), _cross(q, r), _cross(r, p)
        self.pqr = _rowdot(p, qr)
        self.sab, self.sbc, self.sca = p + q, q + r, r + p
        self.half = 0.5 * (pq + qr + rp)
        self.hpq, self.hqr, self.hrp = 0.5 * pq, 0.5 * qr, 0.5 * rp


def _prism_volumes_over(corners: tuple[np.ndarray, np.ndarray, np.ndarray], base: _PrismBottoms, *,
                        gradient: bool = False):
    """:func:`prism_volumes` of the top corners ``corners`` (three (K, 3) arrays, mm) over precomputed bottoms."""
    a, b, c = (t - base.o for t in corners)
    pq, qr, rp, sab, sbc, sca = base.pq, base.qr, base.rp, base.sab, base.sbc, base.sca
    bc, ca, ab = _cross(b, c), _cross(c, a), _cross(a, b)
    xa, xb, xc = _cross(sab, b), _cross(sbc, c), _cross(sca, a)
    # side quads b a p q, c b q r, a c r p as the mean of their two diagonal splits
    vol = (_rowdot(a, bc) - base.pqr
           + 0.5 * (_rowdot(a, xa) + _rowdot(b, xb) + _rowdot(c, xc)
                    + _rowdot(a + b, pq) + _rowdot(b + c, qr) + _rowdot(c + a, rp))) / 6.0
    if not gradient:
        return vol
    half = base.half
    g = np.empty((len(vol), 3, 3))
    g[:, 0] = bc + 0.5 * (xa + _cross(c, sca)) + half - base.hqr
    g[:, 1] = ca + 0.5 * (xb + _cross(a, sab)) + half - base.hrp
    g[:, 2] = ab + 0.5 * (xc + _cross(b, sbc)) + half - base.hpq
    g /= 6.0
    return vol, g


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (K, 3) arrays (faster than :func:`numpy.cross` on many short rows)."""
    u0, u1, u2 = u[:, 0], u[:, 1], u[:, 2]
    v0, v1, v2 = v[:, 0], v[:, 1], v[:, 2]
    out = np.empty((len(u), 3))
    np.subtract(u1 * v2, u2 * v1, out=out[:, 0])
    np.subtract(u2 * v0, u0 * v2, out=out[:, 1])
    np.subtract(u0 * v1, u1 * v0, out=out[:, 2])
    return out


def _rowdot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", u, v)


def volume_layer(skin_vertices: np.ndarray, faces: np.ndarray, anchors: np.ndarray, depth: np.ndarray,
                 max_depth_mm: float, *, normals: np.ndarray | None = None, min_volume_share: float = 0.05
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The soft-tissue layer: one prism per skin face over bone, down to the skull anchors.

    Parameters
    ----------
    skin_vertices : (V, 3) float64, mm
        Rest skin.
    faces : (F, 3) int64
    anchors : (V, 3) float64, mm
        Each skin vertex's point on the skull (the tissue spring's anchor).
    depth : (V,) float64, mm
        Tissue depth of each vertex (its distance to the anchor).
    max_depth_mm : float
        A face is in the layer only if every corner lies over bone at most this deep (the
        neck and the back of the head have none close below).
    normals : (V, 3) float64, optional
        Unit skin normals. Where the prism down to the anchors is too thin (``min_volume_share``:
        the closest skull points of neighbouring vertices cross, as around the mouth), the face's
        bottom is its corners' inward offsets by their tissue depths along these normals instead,
        if that prism is not too thin.
    min_volume_share : float
        Faces whose prism has less than this share of ``area × mean depth`` (anchor directions
        crossing under a fold, sliver prisms) are left out.

    Returns
    -------
    faces : (K,) int64
        Index of each prism's skin face.
    bottom : (K, 3, 3) float64, mm
        Its bottom triangle (the anchors of the face's corners, or their normal offsets, in the
        face's corner order).
    volume : (K,) float64, mm³
        Rest volumes, all positive.
    """
    f = np.asarray(faces, dtype=np.int64)
    over = (depth[f] <= max_depth_mm).all(axis=1)
    top = skin_vertices[f]
    bottom = anchors[f]
    vol = prism_volumes(top, bottom)
    area = 0.5 * np.linalg.norm(np.cross(top[:, 1] - top[:, 0], top[:, 2] - top[:, 0]), axis=1)
    least = np.maximum(min_volume_share * area * depth[f].mean(axis=1), 1e-9)
    if normals is not None:
        redo = np.flatnonzero(over & (vol <= least))
        alt = (skin_vertices - depth[:, None] * normals)[f[redo]]
        va = prism_volumes(top[redo], alt)
        ok = va > least[redo]
        bottom[redo[ok]], vol[redo[ok]] = alt[ok], va[ok]
    keep = np.flatnonzero(over & (vol > least))
    return keep, bottom[keep], vol[keep]
