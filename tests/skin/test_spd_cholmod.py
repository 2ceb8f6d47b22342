"""SpdFactor's CHOLMOD backend (the ``fast`` extra, cvxopt): the same solutions as qdldl to rounding."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from anatoface.errors import InputError
from anatoface.skin import spd
from anatoface.skin.spd import CHOLMOD_MIN_ROWS, SpdFactor, cholmod_available


def _grid_system(n_side: int, diag: np.ndarray) -> sp.csc_matrix:
    """Upper triangle of a grid Laplacian plus a positive diagonal (the skin's system, on a grid)."""
    one = sp.diags([np.ones(n_side - 1)], [1], shape=(n_side, n_side))
    adj = sp.kron(sp.eye(n_side), one) + sp.kron(one, sp.eye(n_side))
    adj = adj + adj.T
    lap = sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj
    return sp.triu(lap + sp.diags(diag), format="csc")


needs_cholmod = pytest.mark.skipif(not cholmod_available(), reason="cvxopt (the fast extra) is not installed")


@needs_cholmod
def test_cholmod_solves_as_qdldl_and_refactorises_on_its_pattern():
    rng = np.random.default_rng(0)
    side = int(np.ceil(np.sqrt(CHOLMOD_MIN_ROWS)))
    n = side * side
    fast, ref = SpdFactor(context="test"), SpdFactor(context="test", backend="qdldl")
    for _ in range(3):  # one pattern, new values each time: one symbolic factorisation
        a = _grid_system(side, rng.uniform(0.1, 2.0, n))
        rhs = rng.normal(size=(n, 3))
        fast.factor(a)
        ref.factor(a)
        y, y0 = fast.solve(rhs), ref.solve(rhs)
        assert y.shape == (n, 3)
        assert np.allclose(y, y0, rtol=0, atol=1e-10 * np.abs(y0).max())
        assert np.allclose(fast.solve(rhs[:, 0]), y0[:, 0], rtol=0, atol=1e-10 * np.abs(y0).max())
    assert fast._cm is not None and fast.symbolic == 1 and fast.factorisations == 3


@needs_cholmod
def test_cholmod_not_positive_definite_falls_back():
    side = int(np.ceil(np.sqrt(CHOLMOD_MIN_ROWS)))
    n = side * side
    d = np.full(n, 1.0)
    d[0] = -50.0  # indefinite, not singular
    a = _grid_system(side, d)
    f = SpdFactor(context="test")
    f.factor(a)
    full = (a + sp.triu(a, k=1).T).tocsc()
    rhs = np.ones(n)
    assert not f._cm_ok
    assert np.allclose(full @ f.solve(rhs), rhs, atol=1e-8)


def test_small_systems_and_the_qdldl_backend_stay_on_qdldl(monkeypatch):
    a = _grid_system(10, np.full(100, 0.5))
    for backend in ("auto", "qdldl"):
        f = SpdFactor(context="test", backend=backend)
        f.factor(a)
        assert f._cm is None and f._qd is not None
    monkeypatch.setattr(spd, "CHOLMOD_MIN_ROWS", 10)
    f = SpdFactor(context="test", backend="qdldl")
    f.factor(a)
    assert f._cm is None
    with pytest.raises(InputError, match="backend"):
        SpdFactor(backend="cholmod")
