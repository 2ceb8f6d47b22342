"""SpdFactor: reuse of the symbolic factorisation, fallback, singular systems."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import anatoface.skin.spd as spd
from anatoface.errors import FitError
from anatoface.skin.spd import SpdFactor, spd_solve


def _spd(n: int, seed: int, density: float = 0.1) -> sp.csc_matrix:
    m = sp.random(n, n, density=density, random_state=seed)
    return (m @ m.T + sp.identity(n) * 3.0).tocsc()


def test_the_factorisation_is_reused_only_for_the_same_pattern():
    rng = np.random.default_rng(0)
    a = _spd(30, 1)
    b = (sp.diags(rng.uniform(1, 2, 30)) + sp.diags(np.ones(29), 1) * 0.3 + sp.diags(np.ones(29), -1) * 0.3).tocsc()
    f = SpdFactor()
    for mat in (a, 2.0 * a, b, a):  # same pattern twice (numeric update), then other patterns
        f.factor(sp.triu(mat, format="csc"))
        rhs = rng.normal(size=30)
        assert np.allclose(mat @ f.solve(rhs), rhs)
    assert f.factorisations == 4
    assert f.symbolic == 3  # a, b, a again: 2a reused a's


def test_several_right_hand_sides_and_unsorted_indices():
    a = _spd(25, 2)
    up = sp.triu(a, format="csc")
    # the same matrix with its row indices reversed within each column
    rows = np.concatenate([up.indices[s:e][::-1] for s, e in zip(up.indptr[:-1], up.indptr[1:], strict=True)])
    vals = np.concatenate([up.data[s:e][::-1] for s, e in zip(up.indptr[:-1], up.indptr[1:], strict=True)])
    shuffled = sp.csc_matrix((vals, rows, up.indptr), shape=up.shape)
    shuffled.has_sorted_indices = False
    f = SpdFactor()
    f.factor(shuffled)
    rhs = np.random.default_rng(1).normal(size=(25, 3))
    y = f.solve(rhs)
    assert y.shape == (25, 3)
    assert np.allclose(a @ y, rhs)


def test_superlu_fallback_agrees(monkeypatch):
    a = _spd(40, 3)
    rhs = np.random.default_rng(2).normal(size=(40, 2))
    y0 = spd_solve(a, rhs)
    monkeypatch.setattr(spd, "_qdldl", None)
    assert np.allclose(spd_solve(a, rhs), y0, atol=1e-10)


def test_indefinite_matrix_falls_back_to_superlu():
    # a zero leading pivot: LDLᵀ without pivoting cannot start, LU with pivoting can
    a = sp.csc_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    assert np.allclose(spd_solve(a, np.array([2.0, 3.0])), [3.0, 2.0])


def test_singular_system_is_a_fit_error():
    a = sp.csc_matrix(np.zeros((3, 3)))
    with pytest.raises(FitError, match="example: singular"):
        spd_solve(a, np.ones(3), context="example")


def test_solve_before_factor_is_an_error():
    with pytest.raises(RuntimeError, match="before factor"):
        SpdFactor().solve(np.ones(3))


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 40), seed=st.integers(0, 10_000), scale=st.floats(1e-3, 1e3))
def test_solves_random_spd_systems(n, seed, scale):
    a = scale * _spd(n, seed, density=0.2)
    rhs = np.random.default_rng(seed).normal(size=n)
    y = spd_solve(a, rhs)
    assert np.allclose(a @ y, rhs, rtol=1e-8, atol=1e-8 * np.abs(rhs).max())
