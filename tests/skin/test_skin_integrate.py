"""Tests of anatoface.skin.integrate: explicit Verlet–leapfrog and the implicit solver."""

from __future__ import annotations

import numpy as np
import pytest
from test_skin_model import grid  # noqa: E402  (same folder)

from anatoface.errors import FitError
from anatoface.skin.integrate import (
    Loads,
    implicit,
    max_frequency,
    stable_time_step,
    total_forces,
    verlet,
)
from anatoface.skin.model import SkinModel


def _stretched(n=5):
    v, f = grid(n)
    m = SkinModel.from_mesh(v, f)
    rng = np.random.default_rng(0)
    x0 = v * 1.2 + rng.normal(scale=0.05, size=v.shape)
    # pin two corners to their rest positions with zero-length springs
    k = np.zeros(len(v))
    k[[0, n * n - 1]] = 5.0
    return m, v, x0, Loads(1.0, 0.0, 0.0, k, v.copy())


def test_gershgorin_bounds_the_spectrum():
    m, v, x0, loads = _stretched()
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla
    # at rest the spring Hessian is B^T diag(k) (unit edge directions outer) B ≤ k L; check with the Laplacian
    kmat = loads.k_spring * m.laplacian + sp.diags(loads.k_zero)
    mi = sp.diags(1.0 / m.masses)
    lam = sla.eigs(mi @ kmat, k=1, which="LM", return_eigenvectors=False)
    assert np.sqrt(abs(lam[0])) <= max_frequency(m, loads) * (1 + 1e-9)


def test_verlet_relaxes_to_rest_lengths():
    m, v, x0, loads = _stretched()
    x, vel, info = verlet(m, x0, np.zeros_like(x0), loads, steps=20000, damping=2 * np.sqrt(1.0 / m.masses.mean()) / 3,
                          tol_mm=1e-6)
    lengths = np.linalg.norm(m.incidence @ x, axis=1)
    assert np.abs(lengths - m.rest_lengths).max() < 1e-2
    assert np.abs(np.linalg.norm(m.incidence @ x0, axis=1) - m.rest_lengths).max() > 0.1
    assert info.restarts == 0
    assert info.dt == pytest.approx(stable_time_step(m, loads))


def test_verlet_recovers_from_too_large_step():
    m, v, x0, loads = _stretched()
    dt = 4 * stable_time_step(m, loads)  # unstable on purpose
    x, vel, info = verlet(m, x0, np.zeros_like(x0), loads, steps=3000, damping=50.0, dt=dt, max_restarts=6)
    assert info.restarts >= 1
    assert np.isfinite(x).all()
    assert total_forces(m, x, loads)[1] < total_forces(m, x0, loads)[1]


def test_verlet_gives_up_cleanly():
    m, v, x0, loads = _stretched()
    with pytest.raises(FitError) as exc:
        verlet(m, x0, np.zeros_like(x0), loads, steps=3000, damping=0.0, dt=100 * stable_time_step(m, loads),
               max_restarts=1)
    assert exc.value.code == "NON_CONVERGENCE"


def test_implicit_matches_explicit_equilibrium():
    m, v, x0, loads = _stretched()
    loads = Loads(1.0, 0.2, 0.05, loads.k_zero, loads.target)
    x = x0
    for _ in range(200):
        x, info = implicit(m, x, loads, proximal=1e-3, sweeps=3)
        if info.max_move_mm < 1e-9:
            break
    xe, _, _ = verlet(m, x0, np.zeros_like(x0), loads, steps=40000, damping=2 * np.sqrt(1.0 / m.masses.mean()) / 3,
                      tol_mm=1e-9)
    assert np.abs(x - xe).max() < 1e-3
    # equilibrium: forces vanish
    assert np.abs(total_forces(m, x, loads)[0]).max() < 1e-4


def test_implicit_decreases_energy():
    m, v, x0, loads = _stretched()
    e0 = total_forces(m, x0, loads)[1]
    x, _ = implicit(m, x0, loads, proximal=m.masses / 0.01 ** 2, sweeps=2)
    assert total_forces(m, x, loads)[1] < e0


def test_implicit_superlu_fallback_agrees(monkeypatch):
    import anatoface.skin.spd as spd

    m, v, x0, loads = _stretched()
    a, _ = implicit(m, x0, loads, proximal=1e-3, sweeps=2)
    monkeypatch.setattr(spd, "_qdldl", None)
    b, _ = implicit(m, x0, loads, proximal=1e-3, sweeps=2)
    assert np.allclose(a, b, atol=1e-9)


@pytest.mark.parametrize("k_bend", [0.0, 0.7])
def test_upper_assembly_matches_the_full_matrix(k_bend):
    """The refilled upper-triangular pattern equals triu of the assembled system."""
    import scipy.sparse as sp

    from anatoface.skin.integrate import ImplicitSolver, Loads

    v, f = grid(6)
    m = SkinModel.from_mesh(v + np.random.default_rng(0).normal(scale=0.05, size=v.shape), f)
    loads = Loads(0.5, 1.2, k_bend, np.linspace(0, 1, len(v)), v)
    s = ImplicitSolver(m)
    diag = np.linspace(1, 2, len(v))
    full = s.matrix(loads, diag)
    up = s.upper(loads, diag)
    assert abs(sp.triu(full) - up).max() < 1e-12
