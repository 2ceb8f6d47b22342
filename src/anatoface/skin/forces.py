"""Forces of the skin mass-spring-damper system, as vectorised sparse operations.

Units: positions in mm, masses in kg, time in s, so forces are in mN and
stiffnesses in mN/mm.

* :func:`spring_forces` — the paper's edge springs, rest length = prototype edge length.
* :func:`shape_forces` — a linear membrane on the displacement from the rest shape
  (``k Σ_e |B(x − X)|²``); resists tangential sliding and folding over holes.
* :func:`bending_forces` — ``k |L(x − X)|²``, the curvature of the displacement.
* :func:`zero_length_forces` — zero-rest-length springs to targets. The data force
  (paper Eq. 2), ``α (|x − p| / H) (p − x)/|p − x| = (α/H)(p − x)``, and the feature
  force (Eq. 3), ``β (|x − s| / L)(s − x)/|s − x|``, are both of this form.
* :class:`Features` — landmark s_k pulls its prototype vertex q_k and the vertices
  within Q_k^ref edge hops (see :func:`build_features`).

References
----------
Zhang, Sim & Sung (2005), section 3, Eqs. 1–3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..mesh import hop_distance
from .model import SkinModel


def spring_forces(model: SkinModel, x: np.ndarray, k: float) -> tuple[np.ndarray, float]:
    """Hooke forces of the edge springs.

    Parameters
    ----------
    model : SkinModel
    x : (V, 3) float64, mm
    k : float, mN/mm
        Spring stiffness (same for every edge).

    Returns
    -------
    force : (V, 3) float64, mN
    energy : float, mN·mm
    """
    d = model.incidence @ x
    ln = np.linalg.norm(d, axis=1)
    stretch = ln - model.rest_lengths
    f_edge = (k * stretch / np.maximum(ln, 1e-12))[:, None] * d
    return -(model.incidence.T @ f_edge), 0.5 * k * float(stretch @ stretch)


def spring_directions(model: SkinModel, x: np.ndarray) -> np.ndarray:
    """Projective-dynamics local step: edge vectors of rest length along the current edges, (E, 3)."""
    e = model.edges
    d = x[e[:, 1]] - x[e[:, 0]]  # = incidence @ x, without the sparse product (2.5x faster)
    ln = np.sqrt(np.einsum("ij,ij->i", d, d))
    scale = np.divide(model.rest_lengths, ln, out=np.zeros_like(ln), where=ln > 1e-12)
    return d * scale[:, None]


def shape_forces(model: SkinModel, x: np.ndarray, k: float) -> tuple[np.ndarray, float]:
    """Membrane forces on the displacement from the rest shape, ``-k L (x - X)``.

    Returns
    -------
    force : (V, 3) float64, mN
    energy : float, mN·mm
    """
    u = x - model.rest
    lu = model.laplacian @ u
    return -k * lu, 0.5 * k * float(np.einsum("ij,ij->", u, lu))


def bending_forces(model: SkinModel, x: np.ndarray, k: float) -> tuple[np.ndarray, float]:
    """Bending forces on the displacement from the rest shape, ``-k LᵀL (x - X)``.

    The energy ``½ k |L (x − X)|²`` penalises the curvature of the displacement field
    rather than its gradient, so smooth stretches and tilts (of the neck, the jaw) are
    carried into regions where the data only constrain the normal direction.

    Returns
    -------
    force : (V, 3) float64, mN
    energy : float, mN·mm
    """
    lu = model.laplacian @ x - model.rest_laplacian
    return -k * (model.laplacian.T @ lu), 0.5 * k * float(np.einsum("ij,ij->", lu, lu))


def zero_length_forces(x: np.ndarray, target: np.ndarray, stiffness: np.ndarray
                       ) -> tuple[np.ndarray, float]:
    """Zero-rest-length springs ``k_i (t_i - x_i)`` (data and feature forces).

    Parameters
    ----------
    x, target : (V, 3) float64, mm
    stiffness : (V,) float64, mN/mm

    Returns
    -------
    force : (V, 3) float64, mN
    energy : float, mN·mm
    """
    r = target - x
    return stiffness[:, None] * r, 0.5 * float(stiffness @ np.einsum("ij,ij->i", r, r))


@dataclass(frozen=True, eq=False)
class Features:
    """Landmark (feature) springs of one skin level.

    Attributes
    ----------
    names : tuple of str
    anchor : (K, V) CSR float64
        Row k: the barycentric weights of landmark k's model point ``q_k``.
    scan_points : (K, 3) float64, mm
        Scan landmarks ``s_k``.
    landmark : (R,) int64
        Landmark of each (landmark, vertex) pair within Q_ref hops.
    vertex : (R,) int64
    falloff : (R,) float64
        Weight of the pair in [0, 1] (1 at q_k).
    """

    names: tuple[str, ...]
    anchor: sp.csr_matrix
    scan_points: np.ndarray
    landmark: np.ndarray
    vertex: np.ndarray
    falloff: np.ndarray

    def model_points(self, x: np.ndarray) -> np.ndarray:
        """Current model landmark positions q_k, (K, 3) mm."""
        return self.anchor @ x

    def targets(self, x: np.ndarray, strength: float) -> tuple[np.ndarray, np.ndarray]:
        """Zero-length spring targets and stiffnesses realising the feature forces.

        Vertex i within Q_ref hops of q_k is pulled by ``strength · w_ik · (s_k − q_k)``:
        the neighbourhood is dragged along with its landmark (its own shape kept)
        rather than collapsed onto ``s_k``; at q_k itself the force is exactly Eq. 3.

        Parameters
        ----------
        x : (V, 3) float64, mm
        strength : float, mN/mm
            ``β / L``.

        Returns
        -------
        target : (V, 3) float64, mm
        stiffness : (V,) float64, mN/mm
        """
        nv = x.shape[0]
        delta = self.scan_points - self.model_points(x)
        w = self.falloff
        wsum = np.bincount(self.vertex, weights=w, minlength=nv)
        shift = np.empty((nv, 3))
        for c in range(3):
            shift[:, c] = np.bincount(self.vertex, weights=w * delta[self.landmark, c], minlength=nv)
        has = wsum > 0
        shift[has] /= wsum[has, None]
        return x + shift, strength * np.minimum(wsum, 1.0)


def build_features(model: SkinModel, anchor_faces: np.ndarray, anchor_bary: np.ndarray,
                   scan_points: np.ndarray, names: tuple[str, ...], *, q_ref: int,
                   adjacency: sp.spmatrix | None = None) -> Features:
    """Feature springs for landmarks located on a skin level.

    Parameters
    ----------
    model : SkinModel
    anchor_faces : (K, 3) int64
        Vertices of the triangle holding each landmark (repeat an index for a vertex landmark).
    anchor_bary : (K, 3) float64
        Barycentric weights in that triangle.
    scan_points : (K, 3) float64, mm
    names : tuple of str
    q_ref : int
        Q_k^ref: vertices within this many edge hops of the landmark's triangle are pulled.
    adjacency : sparse (V, V), optional
        Vertex adjacency (computed from the model when omitted).

    Returns
    -------
    Features
    """
    k = len(names)
    if anchor_faces.shape != (k, 3) or anchor_bary.shape != (k, 3) or scan_points.shape != (k, 3):
        raise InputError("features: anchors, weights and scan points must all have K rows")
    if q_ref < 0:
        raise InputError(f"q_ref must be >= 0, got {q_ref}")
    nv = model.n_vertices
    rows = np.repeat(np.arange(k), 3)
    anchor = sp.csr_matrix((anchor_bary.ravel(), (rows, anchor_faces.ravel())), shape=(k, nv))
    adj = adjacency if adjacency is not None else (abs(model.laplacian) > 0).astype(np.float64)
    lm, vx, fo = [], [], []
    for i in range(k):
        src = np.unique(anchor_faces[i][anchor_bary[i] > 0])
        if len(src) == 0:
            src = np.unique(anchor_faces[i])
        h = hop_distance(adj, src, limit=q_ref)
        near = np.flatnonzero(np.isfinite(h))
        lm.append(np.full(len(near), i))
        vx.append(near)
        fo.append(1.0 - h[near] / (q_ref + 1.0))
    return Features(tuple(names), anchor, np.asarray(scan_points, dtype=np.float64),
                    np.concatenate(lm).astype(np.int64), np.concatenate(vx).astype(np.int64),
                    np.concatenate(fo))


__all__ = ["Features", "bending_forces", "build_features", "shape_forces", "spring_directions", "spring_forces",
           "zero_length_forces"]
