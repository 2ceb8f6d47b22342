"""Sparse symmetric positive definite solves that reuse their factorisation.

The skin fit solves many systems with one sparsity pattern and changing values (the
implicit steps of a level, the tangential relaxation's iterations): :class:`SpdFactor`
does the symbolic LDLᵀ factorisation (qdldl, AMD ordering) once per pattern and a
numeric refactorisation for every later matrix of that pattern. Where qdldl fails (a zero
pivot: the matrix is not positive definite in floating point) it falls back to SuperLU.

References
----------
Stellato, B., Banjac, G., Goulart, P., Bemporad, A. & Boyd, S. (2020). OSQP: an operator
splitting solver for quadratic programs. Math. Prog. Comp. 12 (qdldl, its LDLᵀ).
https://doi.org/10.1007/s12532-020-00179-2
Amestoy, P., Davis, T. A. & Duff, I. S. (1996). An approximate minimum degree ordering
algorithm. SIAM J. Matrix Anal. Appl. 17(4). https://doi.org/10.1137/S0895479894278952
"""

from __future__ import annotations

import logging

import numpy as np
import qdldl as _qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..errors import FitError

log = logging.getLogger(__name__)


class SpdFactor:
    """Factorisation of symmetric positive definite sparse matrices, refactorised numerically
    while their sparsity pattern holds.

    Parameters
    ----------
    context : str
        What the systems are, for the error message of a singular one.
    permc_spec : str
        SuperLU column ordering of the fallback.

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

    def __init__(self, *, context: str = "sparse solve", permc_spec: str = "MMD_AT_PLUS_A") -> None:
        self.context = context
        self.permc_spec = permc_spec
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
