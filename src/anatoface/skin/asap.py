"""As-rigid / as-similar-as-possible membrane: the shape term with local rotations (and scales).

The default shape term ``½ k |B(x − X)|²`` (:func:`anatoface.skin.forces.shape_forces`) keeps every
edge vector of the skin equal to its rest vector: it resists rotating a part of the face as much
as shearing it. Its local-frame variant keeps every one-ring *similar* to its rest shape:

``½ k Σ_e |(x_j − x_i) − ½ (s_i R_i + s_j R_j)(X_j − X_i)|²``,

with ``R_i`` the rotation (``'rigid'``) or ``s_i R_i`` the similarity (``'similar'``) that best
maps vertex ``i``'s rest one-ring onto its current one (orthogonal Procrustes, Sorkine & Alexa
2007). In projective dynamics this is a local step (a 3×3 SVD per vertex) and the same global
matrix as the linear term, so the factorisation is shared.

References
----------
Sorkine, O. & Alexa, M. (2007). As-rigid-as-possible surface modeling. SGP. doi:10.2312/SGP/SGP07/109-116
Fan, Z., Peng, S. & Xia, S. (2023). Towards fine-grained optimal 3D face dense registration: an iterative
dividing and diffusing method. IJCV. doi:10.1007/s11263-023-01825-7
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .model import SkinModel

ShapeLocal = Literal["linear", "rigid", "similar"]
#: the shape term's local frames (FitParams.shape_local)
SHAPE_LOCAL: tuple[str, ...] = ("linear", "rigid", "similar")


def local_frames(model: SkinModel, x: np.ndarray, mode: ShapeLocal, *,
                 scale_range: tuple[float, float] = (0.5, 2.0)) -> np.ndarray:
    """Per-vertex rotation (times scale) best mapping the rest one-ring onto the current one.

    Parameters
    ----------
    model : SkinModel
    x : (V, 3) float64, mm
    mode : {'rigid', 'similar'}
    scale_range : (float, float)
        Clamp of the similarity scale.

    Returns
    -------
    (V, 3, 3) float64

    Examples
    --------
    >>> import numpy as np
    >>> from anatoface.skin.model import SkinModel
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.2]])
    >>> m = SkinModel.from_mesh(v, np.array([[0, 1, 2], [1, 3, 2]]))
    >>> r = local_frames(m, 1.5 * v, "similar")
    >>> bool(np.allclose(r, 1.5 * np.eye(3)))
    True
    """
    e = model.edges
    p = model.rest[e[:, 1]] - model.rest[e[:, 0]]
    q = x[e[:, 1]] - x[e[:, 0]]
    pq = np.einsum("ei,ej->eij", p, q)
    nv = model.n_vertices
    s = np.zeros((nv, 3, 3))
    np.add.at(s, e[:, 0], pq)
    np.add.at(s, e[:, 1], pq)
    u, sig, vt = np.linalg.svd(s)
    d = np.sign(np.linalg.det(np.einsum("nij,njk->nik", u, vt)))
    d[d == 0] = 1.0
    vt[:, 2, :] *= d[:, None]
    sig[:, 2] *= d
    r = np.einsum("nji,nkj->nik", vt, u)  # R = V Uᵀ
    if mode == "similar":
        pp = np.zeros(nv)
        sq = np.einsum("ei,ei->e", p, p)
        np.add.at(pp, e[:, 0], sq)
        np.add.at(pp, e[:, 1], sq)
        scale = np.divide(sig.sum(axis=1), pp, out=np.ones(nv), where=pp > 0)
        r = r * np.clip(scale, *scale_range)[:, None, None]
    return r


def rest_edges(model: SkinModel, x: np.ndarray, mode: ShapeLocal) -> np.ndarray:
    """Target edge vectors of the shape term, (E, 3) mm: the rest ones, turned (and scaled) locally.

    ``'linear'`` gives the rest edge vectors ``B X`` themselves.
    """
    e = model.edges
    p = model.rest[e[:, 1]] - model.rest[e[:, 0]]
    if mode == "linear":
        return p
    r = local_frames(model, x, mode)
    return 0.5 * (np.einsum("eij,ej->ei", r[e[:, 0]], p) + np.einsum("eij,ej->ei", r[e[:, 1]], p))


def local_shape_forces(model: SkinModel, x: np.ndarray, k: float, mode: ShapeLocal) -> tuple[np.ndarray, float]:
    """Forces and energy of the shape term with local frames (frames held fixed: the PD local step).

    Returns
    -------
    force : (V, 3) float64, mN
    energy : float, mN·mm
    """
    r = model.incidence @ x - rest_edges(model, x, mode)
    return -k * (model.incidence.T @ r), 0.5 * k * float(np.einsum("ij,ij->", r, r))


__all__ = ["SHAPE_LOCAL", "ShapeLocal", "local_frames", "local_shape_forces", "rest_edges"]
