"""Integrators for the skin system ``M ẍ + D ẋ + F_e(x, K) = F_d(x) + F_f(x)``.

* :func:`verlet` — the paper's explicit Verlet–leapfrog scheme with mass-proportional
  damping ``D = c M``, a time step below the stability limit ``2 / ω_max`` (ω_max
  bounded by Gershgorin's theorem on ``M⁻¹ K``), and recovery (halve the step,
  restore the last good state) on NaN or energy growth.
* :func:`implicit` — a quasi-static solver: backward-Euler-style proximal steps
  solved by projective dynamics (local step: spring directions; global step: one
  sparse LDLᵀ (qdldl) or LU (SuperLU) factorisation of ``(k_s + k_m) L + k_b LᵀL + diag(k_z + M/h²)`` reused for several
  local/global sweeps). Same energy as the explicit scheme, far fewer steps.

The data and feature forces enter both as zero-length springs with per-vertex
stiffness ``k_z`` and targets ``t`` held fixed during one call (they are
recomputed by the fitting schedule between calls).

References
----------
Liu, T., Bargteil, A., O'Brien, J. & Kavan, L. (2013). Fast simulation of
mass-spring systems. ACM TOG 32(6). https://doi.org/10.1145/2508363.2508406
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import FitError
from .asap import local_shape_forces, rest_edges
from .forces import (
    bending_forces,
    shape_forces,
    spring_directions,
    spring_forces,
    zero_length_forces,
)
from .model import SkinModel
from .spd import SpdFactor

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Loads:
    """Stiffnesses and zero-length spring targets for one integration call.

    Attributes
    ----------
    k_spring : float, mN/mm
        Edge spring stiffness.
    k_shape : float, mN/mm
        Displacement-membrane stiffness.
    k_bend : float, mN/mm
        Displacement-bending stiffness.
    k_zero : (V,) float64, mN/mm
        Combined data + feature stiffness per vertex.
    target : (V, 3) float64, mm
        Combined target per vertex.
    shape_local : {'linear', 'rigid', 'similar'}
        Local frames of the shape term (:mod:`anatoface.skin.asap`; ``'linear'``: none).
    """

    k_spring: float
    k_shape: float
    k_bend: float
    k_zero: np.ndarray
    target: np.ndarray
    shape_local: str = "linear"


def total_forces(model: SkinModel, x: np.ndarray, loads: Loads) -> tuple[np.ndarray, float]:
    """Sum of elastic, data and feature forces (mN) and the potential energy (mN·mm)."""
    f1, e1 = spring_forces(model, x, loads.k_spring)
    if loads.k_shape > 0 and loads.shape_local != "linear":
        f2, e2 = local_shape_forces(model, x, loads.k_shape, loads.shape_local)
    else:
        f2, e2 = shape_forces(model, x, loads.k_shape) if loads.k_shape > 0 else (0.0, 0.0)
    f3, e3 = zero_length_forces(x, loads.target, loads.k_zero)
    f4, e4 = bending_forces(model, x, loads.k_bend) if loads.k_bend > 0 else (0.0, 0.0)
    return f1 + f2 + f3 + f4, e1 + e2 + e3 + e4


def max_frequency(model: SkinModel, loads: Loads) -> float:
    """Gershgorin bound on the largest angular frequency of ``M⁻¹ K`` (rad/s).

    The spring Hessian of an edge is bounded by ``k`` in every direction, so row
    ``i`` of ``K`` has absolute sum at most ``2 deg_i (k_s + k_m) + k_b |LᵀL|_i + k_z,i``.
    """
    rows = 2.0 * model.degree * (loads.k_spring + loads.k_shape) + loads.k_zero
    if loads.k_bend > 0:
        rows = rows + loads.k_bend * np.asarray(abs(model.bilaplacian).sum(axis=1)).ravel()
    return float(np.sqrt(np.max(rows / model.masses)))


def stable_time_step(model: SkinModel, loads: Loads, *, safety: float = 0.9) -> float:
    """Largest safe explicit step ``safety · 2 / ω_max`` (s)."""
    return safety * 2.0 / max_frequency(model, loads)


@dataclass(frozen=True)
class StepInfo:
    """What one integration call did.

    Attributes
    ----------
    steps : int
    dt : float, s
        Final time step (explicit) or proximal step (implicit).
    max_move_mm : float
        Largest vertex displacement in the last step.
    kinetic : float, mN·mm
        Kinetic energy at the end (explicit; 0 for the quasi-static solver).
    restarts : int
        Times the explicit step was halved after NaN/energy growth.
    """

    steps: int
    dt: float
    max_move_mm: float
    kinetic: float
    restarts: int = 0


def verlet(model: SkinModel, x: np.ndarray, v: np.ndarray, loads: Loads, *, steps: int,
           damping: float, dt: float | None = None, safety: float = 0.9, tol_mm: float = 1e-4,
           max_restarts: int = 6) -> tuple[np.ndarray, np.ndarray, StepInfo]:
    """Explicit damped Verlet–leapfrog integration.

    ``v_{n+½} = ((1 − c·dt/2) v_{n−½} + dt M⁻¹ F(x_n)) / (1 + c·dt/2)``,
    ``x_{n+1} = x_n + dt v_{n+½}``.

    Parameters
    ----------
    model : SkinModel
    x, v : (V, 3) float64
        Positions (mm) and (half-step) velocities (mm/s); not modified.
    loads : Loads
    steps : int
        Step cap.
    damping : float, 1/s
        Mass-proportional damping rate ``c`` (``D = c M``).
    dt : float, s, optional
        Time step; default :func:`stable_time_step`.
    tol_mm : float
        Stop when no vertex moves more than this in a step.
    max_restarts : int
        Halvings of the step allowed on divergence.

    Returns
    -------
    x, v : (V, 3) float64
    info : StepInfo

    Raises
    ------
    FitError
        ``NON_CONVERGENCE`` if the integration still diverges after ``max_restarts`` halvings.
    """
    dt = stable_time_step(model, loads, safety=safety) if dt is None else float(dt)
    m = model.masses[:, None]
    x = x.copy()
    v = v.copy()
    good_x, good_v = x.copy(), v.copy()
    f, e_pot = total_forces(model, x, loads)
    e_ref = e_pot + 0.5 * float(np.sum(m * v * v))
    restarts = 0
    n = 0
    move = np.inf
    check = 25
    while n < steps:
        a = (1.0 - 0.5 * damping * dt)
        b = 1.0 / (1.0 + 0.5 * damping * dt)
        v = (a * v + dt * f / m) * b
        dx = dt * v
        x += dx
        n += 1
        f, e_pot = total_forces(model, x, loads)
        if n % check == 0 or n == steps:
            e_tot = e_pot + 0.5 * float(np.sum(m * v * v))
            if not np.isfinite(e_tot) or e_tot > 1.5 * e_ref + 1e-9:
                if restarts >= max_restarts:
                    raise FitError("explicit integration diverged even with a reduced time step",
                                   code="NON_CONVERGENCE")
                restarts += 1
                dt *= 0.5
                log.warning("verlet: energy growth or NaN; restarting with dt=%.3g s", dt)
                x, v = good_x.copy(), good_v.copy()
                f, e_pot = total_forces(model, x, loads)
                continue
            e_ref = min(e_ref, e_tot)
            good_x, good_v = x.copy(), v.copy()
            move = float(np.sqrt(np.max(np.einsum("ij,ij->i", dx, dx))))
            if move < tol_mm:
                break
    if not np.isfinite(x).all():
        raise FitError("explicit integration produced NaN", code="NON_CONVERGENCE")
    kin = 0.5 * float(np.sum(m * v * v))
    return x, v, StepInfo(n, dt, move, kin, restarts)


class ImplicitSolver:
    """Factorisation cache for :func:`implicit`.

    The system ``A = (k_s + k_m) L + k_b LᵀL + diag(k_z + μ)`` is symmetric positive
    definite and keeps its sparsity pattern through a level (only the data weights
    and the stiffness schedule change its values). :class:`~anatoface.skin.spd.SpdFactor`
    (qdldl's LDLᵀ with AMD ordering) does the symbolic factorisation once and every
    later matrix is a numeric update (about 17 ms on the 11k-vertex skin, against about
    100 ms for a fresh SuperLU factorisation, the fallback).
    Within one step the factors are shared by the local/global sweeps.
    """

    def __init__(self, model: SkinModel) -> None:
        self.model = model
        self._diag: np.ndarray | None = None
        self._key: tuple | None = None
        self._factor = SpdFactor(context="implicit step", permc_spec="COLAMD")

    @property
    def factorisations(self) -> int:
        """Systems factorised so far (numeric refactorisations included)."""
        return self._factor.factorisations

    def matrix(self, loads: Loads, diag: np.ndarray) -> sp.csc_matrix:
        kk = loads.k_spring + loads.k_shape
        a = kk * self.model.laplacian + sp.diags(diag)
        if loads.k_bend > 0:
            a = a + loads.k_bend * self.model.bilaplacian
        return a.tocsc()

    def upper(self, loads: Loads, diag: np.ndarray) -> sp.csc_matrix:
        """Upper triangle of :meth:`matrix`, assembled on the model's fixed pattern."""
        indices, indptr, lap, bilap, dpos = self.model.upper_system(loads.k_bend > 0)
        data = (loads.k_spring + loads.k_shape) * lap
        if loads.k_bend > 0:
            data = data + loads.k_bend * bilap
        data[dpos] += diag
        n = self.model.n_vertices
        return sp.csc_matrix((data, indices, indptr), shape=(n, n))

    def solve(self, loads: Loads, diag: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solve ``A y = rhs`` (V, 3), refactorising only when the system changed."""
        key = (loads.k_spring, loads.k_shape, loads.k_bend)
        if not (self._key == key and diag is self._diag):
            self._factor.factor(self.upper(loads, diag))
            self._key, self._diag = key, diag
        return self._factor.solve(rhs)


def implicit(model: SkinModel, x: np.ndarray, loads: Loads, *, proximal: np.ndarray | float,
             sweeps: int = 3, solver: ImplicitSolver | None = None) -> tuple[np.ndarray, StepInfo]:
    """One quasi-static (proximal backward-Euler) step by projective dynamics.

    Minimises ``½ k_s Σ_e (|B x|_e − L_e)² + ½ k_m |B(x − X)|² + ½ k_b |L(x − X)|² + ½ Σ k_z |x − t|²
    + ½ Σ μ |x − x₀|²`` with ``sweeps`` local/global alternations on one factorisation.

    Parameters
    ----------
    model : SkinModel
    x : (V, 3) float64, mm
        Start positions ``x₀`` (not modified).
    loads : Loads
    proximal : float or (V,) float64, mN/mm
        ``μ = M / h²``: the inertia of a backward-Euler step of length h; larger
        values take smaller, safer steps.
    sweeps : int
        Local/global iterations.
    solver : ImplicitSolver, optional
        Factorisation cache reused across calls (one per stage and level).

    Returns
    -------
    x : (V, 3) float64
    info : StepInfo
    """
    mu = np.broadcast_to(np.asarray(proximal, dtype=np.float64), (model.n_vertices,))
    solver = solver if solver is not None else ImplicitSolver(model)
    diag = loads.k_zero + mu + 1e-12
    base = loads.k_zero[:, None] * loads.target + mu[:, None] * x
    local = loads.k_shape > 0 and loads.shape_local != "linear"
    if loads.k_shape > 0 and not local:
        base = base + loads.k_shape * model.rest_laplacian
    if loads.k_bend > 0:
        base = base + loads.k_bend * (model.laplacian.T @ model.rest_laplacian)
    bt = model.incidence.T
    y = x
    for _ in range(max(1, sweeps)):
        rhs = base + loads.k_spring * (bt @ spring_directions(model, y)) if loads.k_spring > 0 else base
        if local:  # the local step of the as-rigid/similar-as-possible shape term
            rhs = rhs + loads.k_shape * (bt @ rest_edges(model, y, loads.shape_local))
        y = solver.solve(loads, diag, rhs)
    if not np.isfinite(y).all():
        raise FitError("implicit step produced NaN", code="NON_CONVERGENCE")
    d = y - x
    move = float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))))
    return y, StepInfo(sweeps, 0.0, move, 0.0)


__all__ = ["ImplicitSolver", "Loads", "StepInfo", "implicit", "max_frequency", "stable_time_step", "total_forces", "verlet"]
