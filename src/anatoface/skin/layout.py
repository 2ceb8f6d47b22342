"""Tangential layout of a fitted skin: every one-ring as rigid (or similar) as possible to the template's.

After the fit the skin lies on the scan, and only the elastic terms choose where *along* the
surface each vertex sits. :func:`layout` re-chooses that layout with a shape energy that is
blind to rotation (and, ``'similar'``, to a local change of scale), the surface held on the
scan's tangent planes and the landmarks held:

``½ Σ_e |(x_j − x_i) − ½ (R_i + R_j)(X_j − X_i)|² + ½ Σ_i w_n c_i (n_i · (x_i − t_i))²
+ ½ w_l Σ_k |a_k x − s_k|²``

``X`` the template (the aligned prototype), ``R_i`` vertex ``i``'s rotation (``'rigid'``) or
rotation times scale (``'similar'``) best mapping its template one-ring onto its current one
(:func:`anatoface.skin.asap.local_frames`), ``t_i``/``n_i`` the closest scan point and its
normal with robust weight ``c_i`` (point-to-plane: only the normal offset is charged, so the
vertex is free to slide), ``a_k`` the barycentric row of landmark ``k`` and ``s_k`` its target.
Each iteration is a local step (the frames, a 3×3 SVD per vertex), a correspondence update and
one global sparse solve of ``(BᵀB ⊗ I₃ + blocks)``, ``BᵀB`` the graph Laplacian; its pattern
never changes, so after the first the factorisation is a numeric update. As in the tangential
relaxation (:mod:`anatoface.skin.slide`) the correction may be restricted to a coarse level's
span ``x = y + U δ``.

References
----------
Sorkine, O. & Alexa, M. (2007). As-rigid-as-possible surface modeling. SGP.
doi:10.2312/SGP/SGP07/109-116
Fan, Z., Peng, S. & Xia, S. (2023). Towards fine-grained optimal 3D face dense registration: an
iterative dividing and diffusing method. IJCV. doi:10.1007/s11263-023-01825-7
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp

from ..errors import FitError, InputError
from ..params import CorrespondenceParams
from .asap import local_frames
from .correspond import ScanIndex, model_to_scan, onto_tangent_planes
from .model import SkinModel
from .spd import SpdFactor

LayoutMode = Literal["rigid", "similar"]


@dataclass(frozen=True)
class LayoutReport:
    """What :func:`layout` did.

    Attributes
    ----------
    iterations : int
        Local/global iterations run.
    seconds : float
    max_move_mm : float
        Largest vertex displacement, all iterations together.
    rms_move_mm : float
        RMS vertex displacement, all iterations together.
    """

    iterations: int
    seconds: float
    max_move_mm: float
    rms_move_mm: float


def layout(template: SkinModel, x: np.ndarray, scan: ScanIndex | None, *, mode: LayoutMode = "rigid",
           iterations: int = 5, normal_weight: float = 10.0, anchor: sp.spmatrix | None = None,
           targets: np.ndarray | None = None, landmark_weight: float = 10.0,
           correspondence: CorrespondenceParams | None = None, eligible: np.ndarray | None = None,
           basis: sp.spmatrix | None = None, project: bool = True, mirror: np.ndarray | None = None,
           symmetry_weight: float = 0.0) -> tuple[np.ndarray, LayoutReport]:
    """Re-lay the skin along the scan, each one-ring as rigid or similar as possible to the template's.

    Parameters
    ----------
    template : SkinModel
        Its ``rest`` (V, 3) mm is the template ``X`` (the aligned prototype), its edges and
        incidence the shape term's.
    x : (V, 3) float64, mm
        The fitted skin (not modified).
    scan : ScanIndex or None
        The scan whose tangent planes hold the surface (None: no surface term, a plain
        as-rigid-as-possible deformation with the landmarks as handles).
    mode : {'rigid', 'similar'}
        Per-vertex rotation, or rotation and scale (clamped to 0.5–2).
    iterations : int
        Local/global iterations (each: frames, correspondences, one solve).
    normal_weight : float
        ``w_n``: weight of a vertex's normal offset from its scan tangent plane against the unit
        edge weights of the shape term.
    anchor : (K, V) sparse, optional
        Barycentric rows of the landmarks' model points.
    targets : (K, 3) float64, mm, optional
        Their targets ``s_k`` (with ``anchor``).
    landmark_weight : float
        ``w_l``, against the unit edge weights.
    correspondence : CorrespondenceParams, optional
        Rejection and robust weights (always point-to-plane here; default ``CorrespondenceParams()``).
    eligible : (V,) bool, optional
        Vertices that may take data.
    basis : (V, V_c) sparse, optional
        Restrict each correction to ``U δ`` (:func:`anatoface.skin.slide.coarse_basis`); default the
        full level.
    project : bool
        Last, move every vertex that found the scan along the scan normal onto its tangent plane.
    mirror : (V,) int64, optional
        Each vertex's mirror partner in the template (itself on the midline), -1 for vertices
        left out of the symmetry term (the template symmetric about a plane).
    symmetry_weight : float
        ``w_s`` of the symmetric layout ``½ w_s Σ_i |x_m(i) − (Q x_i + t)|²`` (with ``mirror``),
        ``(Q, t)`` the reflection about the current skin's plane of symmetry (refitted every
        iteration from the mirror pairs): mirrored template vertices land on mirrored points.

    Returns
    -------
    x : (V, 3) float64, mm
    report : LayoutReport

    Raises
    ------
    InputError
        ``x`` is not (V, 3) for the template's V, ``anchor`` and ``targets`` disagree, or
        ``mode`` is unknown.
    FitError
        ``NON_CONVERGENCE`` when a solve gives non-finite positions.

    Examples
    --------
    A stretched flat grid, the corners held at the template's, recovers the template:

    >>> import numpy as np, scipy.sparse as sp
    >>> g = np.stack(np.meshgrid(np.arange(5.), np.arange(5.)), -1).reshape(-1, 2)
    >>> v = np.c_[g, np.zeros(25)]
    >>> q = np.arange(25).reshape(5, 5)
    >>> f = np.r_[np.c_[q[:-1, :-1].ravel(), q[:-1, 1:].ravel(), q[1:, 1:].ravel()],
    ...           np.c_[q[:-1, :-1].ravel(), q[1:, 1:].ravel(), q[1:, :-1].ravel()]]
    >>> m = SkinModel.from_mesh(v, f)
    >>> corners = [0, 4, 20, 24]
    >>> a = sp.csr_matrix((np.ones(4), (range(4), corners)), shape=(4, 25))
    >>> y, rep = layout(m, v * [1.0, 1.0, 0] + v ** 2 * [0.1, 0, 0], None, anchor=a, targets=v[corners],
    ...                 landmark_weight=1e6, iterations=20)
    >>> bool(np.abs(y - v).max() < 1e-3)
    True
    """
    t0 = time.perf_counter()
    model = template
    nv = model.n_vertices
    y = np.array(x, dtype=np.float64)
    if y.shape != (nv, 3):
        raise InputError(f"layout: x should have shape ({nv}, 3), shape is {y.shape}")
    if mode not in ("rigid", "similar"):
        raise InputError(f"layout: mode should be 'rigid' or 'similar', got {mode!r}")
    if (anchor is None) != (targets is None):
        raise InputError("layout: anchor and targets go together")
    if anchor is not None:
        anchor = sp.csr_matrix(anchor, dtype=np.float64)
        targets = np.asarray(targets, dtype=np.float64)
        if anchor.shape[1] != nv or targets.shape != (anchor.shape[0], 3):
            raise InputError(f"layout: anchor should be (K, {nv}) and targets (K, 3), got {anchor.shape} and "
                             f"{targets.shape}")
    pairs = dataclasses.replace(correspondence if correspondence is not None else CorrespondenceParams(),
                                point_to_plane=True)
    inc = model.incidence
    e = model.edges
    p = model.rest[e[:, 1]] - model.rest[e[:, 0]]
    eye3 = sp.identity(3, format="csr")
    lap3 = sp.kron(model.laplacian, eye3, format="csr")
    if anchor is not None and landmark_weight > 0:
        lap3 = lap3 + landmark_weight * sp.kron((anchor.T @ anchor).tocsr(), eye3, format="csr")
        lm_rhs = landmark_weight * (anchor.T @ targets)
    else:
        lm_rhs = np.zeros((nv, 3))
    u3 = None if basis is None else sp.kron(sp.csr_matrix(basis), eye3, format="csr")
    idx, ptr = np.arange(nv), np.arange(nv + 1)
    sym = mirror is not None and symmetry_weight > 0
    if sym:
        mirror = np.asarray(mirror, dtype=np.int64)
        if mirror.shape != (nv,) or mirror.max(initial=-1) >= nv:
            raise InputError(f"layout: mirror should be ({nv},) vertex indices (-1: none), got shape {mirror.shape}")
        sv = np.flatnonzero(mirror >= 0)
        su = mirror[sv]
        # pattern of the (u, v) 3×3 blocks of the symmetry term: rows u then v, columns v then u
        srow = np.r_[np.repeat(3 * su[:, None] + np.arange(3), 3, axis=1).ravel(),
                     np.repeat(3 * sv[:, None] + np.arange(3), 3, axis=1).ravel()]
        scol = np.r_[np.tile(3 * sv[:, None] + np.arange(3), 3).ravel(),
                     np.tile(3 * su[:, None] + np.arange(3), 3).ravel()]
        sdiag = np.r_[su, sv]
    tiny = 1e-8 * (1.0 + np.eye(3))  # holds the blocks' pattern (and the system definite)
    factor = SpdFactor(context="tangential layout")
    n_it = max(0, int(iterations))
    for _ in range(n_it):
        r = local_frames(model, y, mode)
        rhs_e = 0.5 * (np.einsum("eij,ej->ei", r[e[:, 0]], p) + np.einsum("eij,ej->ei", r[e[:, 1]], p))
        blocks = np.broadcast_to(tiny, (nv, 3, 3)).copy()
        rhs = inc.T @ rhs_e + lm_rhs
        if scan is not None and normal_weight > 0:
            corr = model_to_scan(scan, y, model.normals(y), params=pairs, eligible=eligible)
            k = normal_weight * corr.weight
            n = corr.normal
            blocks += k[:, None, None] * (n[:, :, None] * n[:, None, :])
            rhs += (k * np.einsum("ij,ij->i", n, corr.target))[:, None] * n
        if sym:
            q, t = _reflection(y[sv], y[su])
            ws = symmetry_weight
            np.add.at(blocks, sdiag, ws * np.eye(3))
            np.add.at(rhs, su, ws * t)
            np.add.at(rhs, sv, -ws * (q.T @ t))
            vals = np.r_[np.tile(-ws * q.ravel(), len(sv)), np.tile(-ws * q.T.ravel(), len(sv))]
        a = lap3 + sp.bsr_matrix((blocks, idx, ptr), shape=(3 * nv, 3 * nv)).tocsr()
        if sym:
            a = a + sp.csr_matrix((vals, (srow, scol)), shape=(3 * nv, 3 * nv))
        if u3 is None:
            factor.factor(sp.triu(a, format="csc"))
            new = factor.solve(rhs.ravel()).reshape(nv, 3)
        else:  # the correction δ in the coarse span: Uᵀ A U δ = Uᵀ (b − A y)
            res = rhs.ravel() - a @ y.ravel()
            factor.factor(sp.triu((u3.T @ a @ u3).tocsc(), format="csc"))
            new = y + (u3 @ factor.solve(u3.T @ res)).reshape(nv, 3)
        if not np.isfinite(new).all():
            raise FitError("tangential layout produced non-finite positions", code="NON_CONVERGENCE")
        y = new
    if project and scan is not None and n_it:
        onto_tangent_planes(scan, y, model.normals(y), params=pairs, eligible=eligible)
    move = y - np.asarray(x, dtype=np.float64)
    m2 = np.einsum("ij,ij->i", move, move)
    return y, LayoutReport(n_it, time.perf_counter() - t0, float(np.sqrt(m2.max(initial=0.0))),
                           float(np.sqrt(m2.mean())) if len(m2) else 0.0)


def _reflection(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reflection ``x ↦ Q x + t`` about the plane that best maps points ``p`` onto their mirror points ``q``.

    The plane's normal is the dominant direction of ``q − p``, its offset the mean of the
    midpoints along it. Returns ``Q`` (3, 3) and ``t`` (3,) mm.
    """
    d = q - p
    w, v = np.linalg.eigh(d.T @ d)
    n = v[:, -1]
    c = float(np.mean((p + q) @ n)) / 2.0
    return np.eye(3) - 2.0 * np.outer(n, n), 2.0 * c * n


__all__ = ["LayoutMode", "LayoutReport", "layout"]
