"""Tangential relaxation of a fitted skin: the point-to-plane data term with its sliding left free.

The fit's data springs pull each vertex towards the projection of the vertex onto the
scan's tangent plane (:func:`anatoface.skin.correspond.model_to_scan`). As an isotropic
spring to that point, each one also holds the vertex where it is *along* the surface, so
between two correspondence updates the skin's tangential layout moves only by the small
share the membrane wins against the data springs. Its fixed point is the point-to-plane
optimum, but the smooth, face-wide sliding modes approach it by a fraction of a percent
per iteration: the fit stops long before (``results_fit_variants.md``: a softer last stage
changes nothing).

:func:`slide` solves for those modes directly. It minimises

``½ k_s (x − X)ᵀ (L + b LᵀL) (x − X) ⊗ I₃ + ½ Σ_i k_i (n_i · (x_i − t_i))² + ½ Σ_i f_i |x_i − s_i|²``

(membrane and bending on the displacement from the rest shape ``X``; data only along the
scan normal ``n_i`` at the matched point ``t_i``; the landmark springs isotropic) over
corrections ``x = y + U δ`` that a coarse prototype level can express, ``U`` its
barycentric map to the full level (the pipeline uses the slide level,
:attr:`anatoface.prototype.Prototype.slide_level`, about 850 vertices). The smooth modes are
what the coarse space holds, so one sparse solve of ``3 V_c`` unknowns (about 2.5k) per
correspondence update does what the isotropic iterations cannot; the fine detail of ``y``
(the fit's own normal offsets) is kept. A two-level (Galerkin coarse-correction) step, in
multigrid terms. A finer basis (the 3.1k-vertex coarse level) frees a little more of the
sliding at several times the cost, since the coupled 3-D system fills in far more.

References
----------
Chen, Y. & Medioni, G. (1992). Object modelling by registration of multiple range
images. Image and Vision Computing 10(3). (point-to-plane distance)
https://doi.org/10.1016/0262-8856(92)90066-C
Briggs, W., Henson, V. E. & McCormick, S. (2000). A Multigrid Tutorial, 2nd ed., SIAM,
ch. 5 (Galerkin coarse-grid correction).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import FitError
from ..params import CorrespondenceParams
from .correspond import ScanIndex, model_to_scan, onto_tangent_planes
from .forces import Features
from .model import SkinModel
from .spd import SpdFactor


def coarse_basis(coarse_faces: np.ndarray, fine_face: np.ndarray, fine_bary: np.ndarray,
                 n_coarse: int) -> sp.csr_matrix:
    """Barycentric map ``U`` (V, V_c) from coarse-level to full-level vertex positions.

    Parameters
    ----------
    coarse_faces : (F_c, 3) int64
        Coarse-level triangles.
    fine_face : (V,) int64
        The coarse triangle each full-level vertex is attached to.
    fine_bary : (V, 3) float64
        Its barycentric weights in that triangle (rows sum to 1).
    n_coarse : int
        Number of coarse vertices V_c.

    Returns
    -------
    (V, V_c) CSR float64
        ``U @ xc`` are the full-level positions that the coarse positions ``xc`` carry
        (without the rest offsets that :meth:`CoarseLevel.upsample` rotates along).

    Examples
    --------
    >>> u = coarse_basis(np.array([[0, 1, 2]]), np.array([0, 0]), np.array([[1., 0, 0], [.2, .3, .5]]), 3)
    >>> u.toarray().tolist()
    [[1.0, 0.0, 0.0], [0.2, 0.3, 0.5]]
    """
    f = np.asarray(coarse_faces, dtype=np.int64)[np.asarray(fine_face, dtype=np.int64)]
    bary = np.asarray(fine_bary, dtype=np.float64)
    nv = len(f)
    u = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(nv), 3), f.ravel())), shape=(nv, int(n_coarse)))
    u.sum_duplicates()
    return u


@dataclass(frozen=True)
class SlideReport:
    """What :func:`slide` did.

    Attributes
    ----------
    iterations : int
        Correspondence updates, each followed by one coarse-space solve.
    seconds : float
    max_move_mm : float
        Largest vertex displacement over all iterations together.
    rms_move_mm : float
        RMS vertex displacement over all iterations together.
    """

    iterations: int
    seconds: float
    max_move_mm: float
    rms_move_mm: float


class SlideOperators:
    """The parts of the coarse-space system that depend only on the topology and the basis.

    The regulariser is the uniform graph Laplacian ``L`` of the skin (plus ``b LᵀL``), so its
    coarse-space form ``Uᵀ (L + b LᵀL) U`` is the same for every fit of one prototype; build
    this once and pass it to every :func:`slide`.

    Parameters
    ----------
    model : SkinModel
        The skin (its :attr:`SkinModel.laplacian` and :attr:`SkinModel.bilaplacian`, which
        depend on the topology only).
    basis : (V, V_c) CSR float64
        Coarse-to-full map (:func:`coarse_basis`).
    bending : float
        Weight ``b`` of ``LᵀL`` against ``L`` (0: membrane alone).
    """

    def __init__(self, model: SkinModel, basis: sp.csr_matrix, bending: float) -> None:
        k = model.laplacian + bending * model.bilaplacian if bending > 0 else model.laplacian
        self.stiffness = sp.csr_matrix(k)
        self.basis = sp.csr_matrix(basis)
        self.basis3 = sp.kron(self.basis, sp.identity(3, format="csr"), format="csr")
        coarse = (self.basis.T @ self.stiffness @ self.basis).tocsr()
        self.coarse_stiffness3 = sp.kron(coarse, sp.identity(3, format="csr"), format="csr")
        n = self.basis.shape[0]
        self._indptr, self._indices = np.arange(n + 1), np.arange(n)

    def block_diagonal(self, blocks: np.ndarray) -> sp.csr_matrix:
        """(3V, 3V) CSR matrix with one 3×3 block per full-level vertex."""
        n = self.basis.shape[0]
        return sp.bsr_matrix((blocks, self._indices, self._indptr), shape=(3 * n, 3 * n)).tocsr()


def slide(model: SkinModel, x: np.ndarray, scan: ScanIndex, ops: SlideOperators, *, stiffness: float,
          data_weight: np.ndarray, features: Features | None, feature_strength: float,
          iterations: int, correspondence: CorrespondenceParams,
          eligible: np.ndarray | None = None, project: bool = False) -> tuple[np.ndarray, SlideReport]:
    """Relax the fitted skin's tangential layout against the point-to-plane data (see module docstring).

    Parameters
    ----------
    model : SkinModel
        The full level (its rest shape ``X`` and graph Laplacian ``L``).
    x : (V, 3) float64, mm
        The fitted skin (not modified).
    scan : ScanIndex
    ops : SlideOperators
        The coarse basis and the regulariser on it (built once per prototype).
    stiffness : float, mN/mm
        Regulariser stiffness ``k_s`` against data springs of about 1.
    data_weight : (V,) float64
        Per-vertex data stiffness before the robust weight (the fit's α/H × area weight).
    features : Features or None
        Landmark springs, applied as in the fit (isotropic).
    feature_strength : float, mN/mm
        Their ``β/L`` × the full level's feature scale.
    iterations : int
        Correspondence updates (each one coarse solve).
    correspondence : CorrespondenceParams
        Correspondence rejection and robust weights, as in the fit (always point-to-plane here).
    eligible : (V,) bool, optional
        Vertices that may take data, as in the fit.
    project : bool
        Last, move every vertex that found the scan along the scan normal onto its closest
        point's tangent plane (the layout stays; a stiff regulariser on the coarse space may
        have held the surface off the scan).

    Returns
    -------
    x : (V, 3) float64, mm
    report : SlideReport

    Raises
    ------
    FitError
        The solve produced non-finite positions.
    """
    t0 = time.perf_counter()
    nv = model.n_vertices
    y = np.asarray(x, dtype=np.float64).copy()
    # keeps the coarse system definite where nothing holds it, and every 3×3 block's pattern
    # fixed from one iteration to the next (so the factorisation is a numeric update)
    tiny = 1e-9 * max(float(np.mean(data_weight)) if len(data_weight) else 0.0, 1e-3)
    factor = SpdFactor(context="tangential relaxation")
    n_it = max(0, int(iterations))
    pairs = dataclasses.replace(correspondence, point_to_plane=True)  # the relaxation is the point-to-plane term
    for _ in range(n_it):
        corr = model_to_scan(scan, y, model.normals(y), params=pairs, eligible=eligible)
        k = data_weight * corr.weight
        n = corr.normal
        # −∇E at y: regulariser, data along the scan normal, landmark springs
        grad = stiffness * (ops.stiffness @ (model.rest - y))
        grad += (k * np.einsum("ij,ij->i", n, corr.target - y))[:, None] * n
        blocks = k[:, None, None] * (n[:, :, None] * n[:, None, :]) + tiny * (1.0 + np.eye(3))
        if features is not None and feature_strength > 0:
            tf, kf = features.targets(y, feature_strength)
            grad += kf[:, None] * (tf - y)
            blocks += kf[:, None, None] * np.eye(3)
        u3 = ops.basis3
        a = stiffness * ops.coarse_stiffness3 + u3.T @ ops.block_diagonal(blocks) @ u3
        factor.factor(sp.triu(a, format="csc"))
        step = (u3 @ factor.solve(u3.T @ grad.ravel())).reshape(nv, 3)
        if not np.isfinite(step).all():
            raise FitError("tangential relaxation produced non-finite positions", code="NON_CONVERGENCE")
        y = y + step
    if project and n_it:
        onto_tangent_planes(scan, y, model.normals(y), params=pairs, eligible=eligible)
    move = y - x
    m2 = np.einsum("ij,ij->i", move, move)
    return y, SlideReport(n_it, time.perf_counter() - t0, float(np.sqrt(m2.max(initial=0.0))),
                          float(np.sqrt(m2.mean())) if len(m2) else 0.0)


__all__ = ["SlideOperators", "SlideReport", "coarse_basis", "slide"]
