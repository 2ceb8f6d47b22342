"""Sparse symmetric positive definite solves that reuse their factorisation.

The skin fit solves many systems with one sparsity pattern and changing values (the
implicit steps of a level, the tangential relaxation's iterations): :class:`SpdFactor`
does the symbolic factorisation once per pattern and a numeric refactorisation for every
later matrix of that pattern. Systems of :data:`CHOLMOD_MIN_ROWS` rows or more (the full
level of the skin) take CHOLMOD's supernodal Cholesky factorisation when cvxopt is installed
(the ``fast`` extra); the others, and every system without cvxopt, qdldl's LDLᵀ (AMD
ordering). Both give the solution to rounding; which one is the faster at which size is
measured in ``benchmarks/results_spd.md``. Where CHOLMOD finds the matrix not positive
definite, qdldl is tried; where qdldl fails (a zero pivot), SuperLU.

References
----------
Stellato, B., Banjac, G., Goulart, P., Bemporad, A. & Boyd, S. (2020). OSQP: an operator
splitting solver for quadratic programs. Math. Prog. Comp. 12 (qdldl, its LDLᵀ).
https://doi.org/10.1007/s12532-020-00179-2
Chen, Y., Davis, T. A., Hager, W. W. & Rajamanickam, S. (2008). Algorithm 887: CHOLMOD,
supernodal sparse Cholesky factorization and update/downdate. ACM TOMS 35(3).
https://doi.org/10.1145/1391989.1391995
Amestoy, P., Davis, T. A. & Duff, I. S. (1996). An approximate minimum degree ordering
algorithm. SIAM J. Matrix Anal. Appl. 17(4). https://doi.org/10.1137/S0895479894278952
"""

from __future__ import annotations

import logging

import numpy as np
import qdldl as _qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..errors import FitError, InputError

try:  # the fast extra: CHOLMOD (SuiteSparse) as cvxopt's wheel ships it
    import cvxopt as _cvxopt
    import cvxopt.cholmod as _cholmod
except ImportError:  # pragma: no cover - depends on the environment
    _cvxopt = _cholmod = None

log = logging.getLogger(__name__)

#: systems with at least this many rows are factorised by CHOLMOD when cvxopt is installed: between the
#: skin's coarse level, where qdldl is the faster, and its full level, where CHOLMOD is (results_spd.md)
CHOLMOD_MIN_ROWS = 6000


def cholmod_available() -> bool:
    """Whether :class:`SpdFactor` can use CHOLMOD (``pip install anatoface[fast]``: cvxopt)."""
    return _cholmod is not None


class _Cholmod:
    """CHOLMOD's supernodal LLᵀ of one sparsity pattern (cvxopt), refactorised numerically per matrix."""

    def __init__(self, upper: sp.csc_matrix) -> None:
        n = upper.shape[0]
        coo = upper.tocoo()
        self.pattern = (upper.indptr.copy(), upper.indices.copy())
        # CSC order of the upper triangle: cvxopt keeps the values in that order (`V`)
        self.a = _cvxopt.spmatrix(_cvxopt.matrix(upper.data.astype(np.float64)),
                                  _cvxopt.matrix(coo.row.astype(np.int64)),
                                  _cvxopt.matrix(coo.col.astype(np.int64)), (n, n))
        with _options(supernodal=2, print=0):
            self.f = _cholmod.symbolic(self.a, uplo="U")

    def same(self, upper: sp.csc_matrix) -> bool:
        return np.array_equal(upper.indptr, self.pattern[0]) and np.array_equal(upper.indices, self.pattern[1])

    def numeric(self, upper: sp.csc_matrix) -> None:
        """Factorise ``upper`` (this pattern); ArithmeticError when it is not positive definite."""
        self.a.V = _cvxopt.matrix(upper.data.astype(np.float64))
        with _options(supernodal=2, print=0):
            _cholmod.numeric(self.a, self.f)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        x = _cvxopt.matrix(np.asarray(rhs, dtype=np.float64))
        _cholmod.solve(self.f, x)
        return np.array(x).reshape(np.shape(rhs))


class _options:
    """cvxopt.cholmod's (module-wide) options set for a block, and restored after it."""

    def __init__(self, **values) -> None:
        self.values = values

    def __enter__(self) -> None:
        self.saved = {k: _cholmod.options.get(k) for k in self.values}
        _cholmod.options.update(self.values)

    def __exit__(self, *exc) -> None:
        for k, v in self.saved.items():
            if v is None:
                _cholmod.options.pop(k, None)
            else:
                _cholmod.options[k] = v


class SpdFactor:
    """Factorisation of symmetric positive definite sparse matrices, refactorised numerically
    while their sparsity pattern holds.

    Parameters
    ----------
    context : str
        What the systems are, for the error message of a singular one.
    permc_spec : str
        SuperLU column ordering of the fallback.
    backend : {'auto', 'qdldl'}
        ``'auto'``: CHOLMOD for systems of :data:`CHOLMOD_MIN_ROWS` rows or more when cvxopt is
        installed, qdldl otherwise; ``'qdldl'``: always qdldl.

    Attributes
    ----------
    factorisations : int
        Matrices factorised so far (symbolic and numeric).
    symbolic : int
        Of those, the ones that needed a new symbolic factorisation (a new pattern).

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> a = sp.diags([4.0, 5.0, 6.0]).tocsc() + sp.diags([1.0, 1.0], 1) + sp.diags([1.0, 1.0], -1)
    >>> f = SpdFactor(context="example")
    >>> f.factor(sp.triu(a, format="csc"))
    >>> bool(np.allclose(a @ f.solve(np.ones(3)), 1.0))
    True
    """

    def __init__(self, *, context: str = "sparse solve", permc_spec: str = "MMD_AT_PLUS_A",
                 backend: str = "auto") -> None:
        if backend not in ("auto", "qdldl"):
            raise InputError(f"`backend` should be 'auto' or 'qdldl', got {backend!r}")
        self.context = context
        self.permc_spec = permc_spec
        self.backend = backend
        self._cm: _Cholmod | None = None
        self._cm_ok = False
        self._qd = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self._lu = None
        self.factorisations = 0
        self.symbolic = 0

    def factor(self, upper: sp.csc_matrix) -> None:
        """Factorise the matrix whose upper triangle (diagonal included) is ``upper``.

        Parameters
        ----------
        upper : (n, n) sparse CSC
            Upper triangle of the symmetric matrix, sorted indices.

        Raises
        ------
        FitError
            ``DEGENERATE_INPUT`` when the matrix is singular.
        """
        upper = sp.csc_matrix(upper)
        if not upper.has_sorted_indices:
            upper = upper.sorted_indices()
        self.factorisations += 1
        self._lu = None
        self._cm_ok = False
        if self.backend == "auto" and _cholmod is not None and upper.shape[0] >= CHOLMOD_MIN_ROWS:
            try:
                if self._cm is None or not self._cm.same(upper):
                    self._cm = _Cholmod(upper)
                    self.symbolic += 1
                self._cm.numeric(upper)
                self._cm_ok = True
                return
            except ArithmeticError as exc:  # not positive definite in floating point: qdldl, then SuperLU
                log.debug("CHOLMOD failed (%s); using qdldl", exc)
        if _qdldl is not None:
            try:
                same = (self._qd is not None and self._pattern is not None
                        and np.array_equal(upper.indptr, self._pattern[0])
                        and np.array_equal(upper.indices, self._pattern[1]))
                if same:
                    self._qd.update(upper, upper=True)  # same pattern: numeric refactorisation only
                else:
                    self._qd = _qdldl.Solver(upper, upper=True)
                    self._pattern = (upper.indptr.copy(), upper.indices.copy())
                    self.symbolic += 1
                return
            except Exception as exc:  # a zero pivot: SuperLU below
                log.debug("qdldl failed (%s); using SuperLU", exc)
                self._qd, self._pattern = None, None
        full = (upper + sp.triu(upper, k=1, format="csc").T).tocsc()
        try:
            self._lu = sla.splu(full, permc_spec=self.permc_spec)
        except RuntimeError as exc:  # singular matrix
            raise FitError(f"{self.context}: singular system ({exc})", code="DEGENERATE_INPUT") from None

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve with the last factorised matrix.

        Parameters
        ----------
        rhs : (n,) or (n, k) float64

        Returns
        -------
        ndarray, the shape of ``rhs``
        """
        if self._lu is not None:
            return self._lu.solve(np.asarray(rhs, dtype=np.float64))
        if self._cm_ok:
            return self._cm.solve(rhs)
        if self._qd is None:
            raise RuntimeError("SpdFactor.solve before factor")
        rhs = np.asarray(rhs, dtype=np.float64)
        if rhs.ndim == 1:
            return self._qd.solve(np.ascontiguousarray(rhs))
        return np.column_stack([self._qd.solve(np.ascontiguousarray(rhs[:, c])) for c in range(rhs.shape[1])])


def spd_solve(a: sp.spmatrix, rhs: np.ndarray, *, context: str = "sparse solve") -> np.ndarray:
    """One solve ``a y = rhs`` of a symmetric positive definite sparse ``a`` (no reuse).

    Parameters
    ----------
    a : (n, n) sparse, symmetric
    rhs : (n,) or (n, k) float64
    context : str
        For the error message.

    Raises
    ------
    FitError
        ``DEGENERATE_INPUT`` when ``a`` is singular.
    """
    f = SpdFactor(context=context)
    f.factor(sp.triu(a, format="csc"))
    return f.solve(rhs)


__all__ = ["SpdFactor", "spd_solve"]
