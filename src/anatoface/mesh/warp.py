"""Smooth space warps driven by point pairs (radial basis functions plus an affine part).

A warp maps every point of space, not only mesh vertices, so it can carry a layer
that has no correspondence of its own (the skull, muscle attachments) along with a
layer that has one (the fitted skin):

.. math::

    f(p) = p + \\sum_k w_k \\, \\varphi(\\lVert p - c_k \\rVert / s) + A^T [p, 1]

with centres :math:`c_k` (the source points), weights :math:`w_k \\in R^3`, an
affine part :math:`A` (4, 3) and a length scale :math:`s`. With the affine part the
weights satisfy the side conditions :math:`\\sum_k w_k = 0`,
:math:`\\sum_k w_k c_k^T = 0`, so affine maps are reproduced exactly and the warp
far from the centres tends to the best affine fit.

Kernels (3D):

- ``'biharmonic'``: :math:`\\varphi(r) = r`, the fundamental solution of the
  biharmonic operator in 3D; the interpolant minimises the 3D thin-plate bending
  energy (Duchon 1977). The default, and what anatomy layers use.
- ``'thin_plate'``: :math:`\\varphi(r) = r^2 \\log r`, the 2D thin-plate spline
  kernel (Bookstein 1989) applied in 3D; smoother, grows faster away from the data.
- ``'gaussian'``: :math:`\\varphi(r) = \\exp(-(r/\\sigma)^2)` with width
  :math:`\\sigma` (``width``, mm); local influence.

References
----------
Bookstein, F. L. (1989). Principal warps: thin-plate splines and the decomposition
of deformations. IEEE TPAMI 11(6), 567–585. https://doi.org/10.1109/34.24792
Duchon, J. (1977). Splines minimizing rotation-invariant semi-norms in Sobolev spaces.
Lecture Notes in Mathematics 571, 85–100. https://doi.org/10.1007/BFb0086566
Wendland, H. (2005). *Scattered Data Approximation*. Cambridge University Press.

Examples
--------
>>> src = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
>>> w = fit_warp(src, src * 2.0 + 1.0)
>>> np.allclose(w(np.array([[0.5, 0.25, 3.0]])), [[2.0, 1.5, 7.0]])
True
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
from scipy.spatial import cKDTree

from ..errors import FitError, InputError

Kernel = Literal["thin_plate", "biharmonic", "gaussian"]
KERNELS: tuple[str, ...] = ("thin_plate", "biharmonic", "gaussian")

#: kernel-matrix entries evaluated per chunk when warping many points (2 MB of float64: the chunk's two
#: arrays stay in the cache and in the heap, where larger ones are fresh zeroed pages every time)
_CHUNK_ENTRIES = 262_144


def _phi(kernel: str, r: np.ndarray, width: float) -> np.ndarray:
    """Kernel value of normalised distances ``r`` (any shape)."""
    if kernel == "biharmonic":
        return r
    if kernel == "thin_plate":
        with np.errstate(divide="ignore", invalid="ignore"):
            out = r * r * np.log(r)
        return np.where(r > 0, out, 0.0)
    return np.exp(-(r / width) ** 2)


def _as_points(a, name: str) -> np.ndarray:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"`{name}` should have shape (N, 3), shape is {p.shape}")
    if not np.isfinite(p).all():
        raise InputError(f"`{name}` contains NaN or infinite values")
    return p


@dataclass(frozen=True, eq=False)
class Warp:
    """A smooth map of 3D space, fitted by :func:`fit_warp`.

    Attributes
    ----------
    centres : (K, 3) float64, mm
        Kernel centres (the source points).
    weights : (K, 3) float64, mm
        Kernel weights.
    affine : (4, 3) float64
        Affine part of the displacement: ``[p, 1] @ affine`` (zero when fitted with
        ``affine=False``). The full map is ``p + kernel part + [p, 1] @ affine``.
    kernel : {'biharmonic', 'thin_plate', 'gaussian'}
    scale : float, mm
        Length scale: kernels are evaluated on ``r / scale``.
    width : float
        Gaussian width in units of ``scale`` (unused by the other kernels).
    regularization : float
        The (largest) smoothing the warp was fitted with (0 = exact interpolation).
    """

    centres: np.ndarray
    weights: np.ndarray
    affine: np.ndarray
    kernel: str = "biharmonic"
    scale: float = 1.0
    width: float = 1.0
    regularization: float = 0.0

    def __post_init__(self) -> None:
        c = np.asarray(self.centres, dtype=np.float64)
        w = np.asarray(self.weights, dtype=np.float64)
        a = np.asarray(self.affine, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 3 or w.shape != c.shape:
            raise InputError(f"`centres` and `weights` should both have shape (K, 3), shapes are {c.shape}, {w.shape}")
        if a.shape != (4, 3):
            raise InputError(f"`affine` should have shape (4, 3), shape is {a.shape}")
        if self.kernel not in KERNELS:
            raise InputError(f"`kernel` should be one of {KERNELS}, got {self.kernel!r}")
        if not (self.scale > 0 and self.width > 0):
            raise InputError(f"`scale` and `width` should be > 0, got {self.scale}, {self.width}")
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "affine", a)

    def displacement(self, points: np.ndarray) -> np.ndarray:
        """Displacement ``f(p) - p`` at points.

        Parameters
        ----------
        points : (N, 3) float64, mm

        Returns
        -------
        (N, 3) float64, mm
        """
        p = _as_points(points, "points")
        out = p @ self.affine[:3] + self.affine[3]
        if len(self.centres) == 0 or not np.any(self.weights):
            return out
        for s, phi in _kernel_chunks(p, self.centres, self.kernel, self.scale, self.width):
            out[s:s + len(phi)] += phi @ self.weights
        return out

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Warped positions, (N, 3) float64 mm, of points (N, 3) mm (evaluated in chunks)."""
        p = _as_points(points, "points")
        return p + self.displacement(p)


def _kernel_chunks(p: np.ndarray, centres: np.ndarray, kernel: str, scale: float, width: float):
    """The kernel matrix ``φ(|p − c| / scale)`` of points ``p`` (N, 3) and ``centres`` (K, 3), in row chunks of
    about :data:`_CHUNK_ENTRIES` entries: yields ``(first row, (rows, K) float64)`` (K > 0)."""
    step = max(1, _CHUNK_ENTRIES // len(centres))
    cc = np.einsum("ij,ij->i", centres, centres)[None]
    for s in range(0, len(p), step):
        q = p[s:s + step]
        # |q|² + |c|² − 2 q·c, then √ and the scale, in two (chunk, K) arrays instead of six; the
        # same operations in the same order (2 q·c is exactly (2q)·c), so the same bits
        g = q @ centres.T
        g *= 2.0
        r = np.einsum("ij,ij->i", q, q)[:, None] + cc
        r -= g
        del g
        np.maximum(r, 0.0, out=r)
        np.sqrt(r, out=r)
        r /= scale
        yield s, _phi(kernel, r, width)


def fit_warp(source: np.ndarray, target: np.ndarray, *, kernel: Kernel = "biharmonic",
             regularization: float | np.ndarray = 0.0, affine: bool = True, width: float | None = None) -> Warp:
    """Fit a smooth space warp that takes ``source`` points to ``target`` points.

    Parameters
    ----------
    source, target : (K, 3) float64, mm
        Point pairs. Source points must be distinct when ``regularization == 0``.
    kernel : {'biharmonic', 'thin_plate', 'gaussian'}
        Radial basis (see the module docstring). ``'biharmonic'`` (:math:`r`) is the
        3D minimum-bending-energy interpolant.
    regularization : float or (K,) float, >= 0
        Smoothing λ: put on the diagonal of the kernel matrix (``Φ − λI`` for the
        conditionally negative definite ``'biharmonic'`` kernel, ``Φ + λI`` otherwise; kernel evaluated on
        distances divided by the RMS spread of the source points). 0 interpolates
        exactly; larger values trade fidelity at the points for smoothness. An array
        gives each point its own value (hard and soft constraints in one warp).
    affine : bool
        Include an affine part (needs at least 4 non-coplanar source points). With it,
        affine maps are reproduced exactly.
    width : float, optional, mm
        Gaussian width; default three times the median nearest-neighbour spacing of
        the source points. Ignored by the other kernels.

    Returns
    -------
    Warp

    Raises
    ------
    InputError
        Bad shapes, NaN, unknown kernel, negative regularization, duplicate source
        points (without regularization), or too few / coplanar points for ``affine``.
    FitError
        ``DEGENERATE_INPUT`` when the linear system is singular.

    Notes
    -----
    Solves the symmetric system ``[[Φ + λI, P], [Pᵀ, 0]] [W; A] = [T − S; 0]`` with
    ``P = [S, 1]`` (Wendland 2005, ch. 8) by a dense LU factorisation: cost
    O(K³) time and O(K²) memory, so K up to a few thousand points.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> src = rng.normal(size=(20, 3))
    >>> tgt = src + 0.1 * rng.normal(size=(20, 3))
    >>> w = fit_warp(src, tgt)
    >>> bool(np.allclose(w(src), tgt))
    True
    """
    s = _as_points(source, "source")
    t = _as_points(target, "target")
    if s.shape != t.shape:
        raise InputError(f"`source` and `target` should have the same shape, shapes are {s.shape}, {t.shape}")
    k = len(s)
    m, centre, scale, width_n, reg = _system(s, kernel, regularization, affine, width)
    d = t - s
    rhs = np.vstack([d, np.zeros((4, 3))]) if affine else d
    try:
        # LU with partial pivoting (LAPACK gesv): 3x less CPU than the symmetric-indefinite
        # Bunch-Kaufman solver (sysv) on this system, same solution to 1e-11 mm
        # (benchmarks/results_kernels.md)
        sol = scipy.linalg.solve(m, rhs, assume_a="gen", check_finite=False)
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgError) as exc:
        raise FitError(f"warp system is singular ({kernel}, {k} points): {exc}", code="DEGENERATE_INPUT") from exc
    return _solved(sol, s, centre, scale, width_n, kernel, affine, float(reg.max()))


def _system(s: np.ndarray, kernel: str, regularization: float | np.ndarray, affine: bool, width: float | None
            ) -> tuple[np.ndarray, np.ndarray, float, float, np.ndarray]:
    """:func:`fit_warp`'s arguments checked and its system matrix built for source points ``s`` (K, 3), mm.

    Returns
    -------
    m : (K [+ 4], K [+ 4]) float64
        ``[[Φ ± λI, P], [Pᵀ, 0]]`` in centred, normalised coordinates (``Φ ± λI`` without the affine part).
    centre : (3,) float64, mm
    scale : float, mm
    width : float
        The Gaussian width in units of ``scale`` (1 for the other kernels).
    regularization : () or (K,) float64
    """
    if kernel not in KERNELS:
        raise InputError(f"`kernel` should be one of {KERNELS}, got {kernel!r}")
    k = len(s)
    reg = np.asarray(regularization, dtype=np.float64)
    if reg.ndim > 1 or (reg.ndim == 1 and reg.shape != (k,)):
        raise InputError(f"`regularization` should be a number or shape ({k},), shape is {reg.shape}")
    if not (np.isfinite(reg).all() and (reg >= 0).all()):
        raise InputError(f"`regularization` should be finite and >= 0, got {regularization}")
    if k == 0:
        raise InputError("`source` should hold at least one point, it is empty")
    if affine:
        if k < 4 or np.linalg.matrix_rank(s - s.mean(axis=0), tol=1e-9 * (np.abs(s).max() + 1.0)) < 3:
            raise InputError(f"`affine=True` needs at least 4 non-coplanar source points, got {k} "
                             "(pass affine=False or add points)")
    centre = s.mean(axis=0)
    scale = float(np.sqrt(((s - centre) ** 2).sum(axis=1).mean())) or 1.0
    tree = cKDTree(s)
    if k > 1:
        nn = tree.query(s, k=2)[0][:, 1]
        dup = nn <= 1e-12 * scale
        if dup.any() and (np.broadcast_to(reg, (k,))[dup] == 0).any():
            raise InputError("`source` holds duplicate points; remove them or pass regularization > 0")
        spacing = float(np.median(nn))
    else:
        spacing = scale
    if kernel == "gaussian":
        if width is None:
            width_n = 3.0 * spacing / scale
        else:
            if not (np.isfinite(width) and width > 0):
                raise InputError(f"`width` should be a finite number > 0 mm, got {width}")
            width_n = float(width) / scale
    else:
        width_n = 1.0
    # fit in centred, normalised coordinates for conditioning, then map back
    sn = (s - centre) / scale
    # squared distances summed over x, y, z in that order (as a sum over the last axis does), without a (K, K, 3) array
    r = np.subtract.outer(sn[:, 0], sn[:, 0])
    r *= r
    for ax in (1, 2):
        dx = np.subtract.outer(sn[:, ax], sn[:, ax])
        dx *= dx
        r += dx
    del dx
    np.sqrt(np.maximum(r, 0.0, out=r), out=r)
    phi = _phi(kernel, r, width_n)
    # Smoothing adds λ to the kernel's definite side: r² log r is conditionally positive
    # definite (order 2), so Φ + λI; r is conditionally *negative* definite (−r is CPD of
    # order 1; Wendland 2005, Thm 8.16), so Φ − λI. The wrong sign drives the system
    # through singularity as λ grows instead of towards the affine least-squares fit.
    phi[np.diag_indices(k)] += -reg if kernel == "biharmonic" else reg
    if affine:
        p = np.hstack([sn, np.ones((k, 1))])
        m = np.zeros((k + 4, k + 4))
        m[:k, :k] = phi
        m[:k, k:] = p
        m[k:, :k] = p.T
    else:
        m = phi
    return m, centre, scale, width_n, reg


def _solved(sol: np.ndarray, s: np.ndarray, centre: np.ndarray, scale: float, width_n: float, kernel: str,
            affine: bool, regularization: float) -> Warp:
    """The :class:`Warp` of a solution ``sol`` (K [+ 4], 3) of the system of source points ``s``."""
    k = len(s)
    if not np.isfinite(sol).all():
        raise FitError(f"warp system is singular ({kernel}, {k} points)", code="DEGENERATE_INPUT")
    w = sol[:k]
    a_out = np.zeros((4, 3))
    if affine:
        # displacement affine part in normalised coords: sn @ L + b, sn = (p - centre)/scale
        lin, b = sol[k:k + 3], sol[k + 3]
        a_out[:3] = lin / scale
        a_out[3] = b - centre @ lin / scale
    return Warp(centres=s.copy(), weights=w, affine=a_out, kernel=kernel, scale=scale, width=width_n,
                regularization=regularization)


@dataclass(frozen=True, eq=False)
class WarpSystem:
    """The linear system of :func:`fit_warp` for fixed source points, factorised once (:func:`warp_system`).

    :meth:`fit` takes the source points to any target points at the cost of the back-substitution
    only, for a warp fitted again and again from the same points to new targets (the skull's, from
    the prototype's muscle attachments and control points). It gives the warp :func:`fit_warp` gives
    for the same arguments: the same LU factorisation (LAPACK getrf) and solve (getrs) as its
    ``scipy.linalg.solve``, so the same solution bit for bit; only the affine part's offset
    (``b - centre @ lin / scale``, a 3-term dot product) may differ in its last bit, which numpy
    rounds by the arrays' memory alignment (tests/mesh/test_warp.py).

    Attributes
    ----------
    source : (K, 3) float64, mm
    kernel : {'biharmonic', 'thin_plate', 'gaussian'}
    affine : bool
    regularization : float
        The largest smoothing of the system.
    centre : (3,) float64, mm
        Mean of the source points.
    scale : float, mm
        RMS spread of the source points.
    width : float
        As :attr:`Warp.width`.
    lu : tuple
        ``scipy.linalg.lu_factor`` of the system matrix: (K [+ 4], K [+ 4]) float64 factors and their pivots.
    """

    source: np.ndarray
    kernel: str
    affine: bool
    regularization: float
    centre: np.ndarray
    scale: float
    width: float
    lu: tuple

    def fit(self, target: np.ndarray) -> Warp:
        """The warp that takes :attr:`source` to ``target`` (K, 3) mm, as :func:`fit_warp` fits it.

        Raises
        ------
        InputError
            ``target`` not of the source's shape, or not finite.
        FitError
            ``DEGENERATE_INPUT`` when the solution is not finite.
        """
        t = _as_points(target, "target")
        if t.shape != self.source.shape:
            raise InputError(f"`source` and `target` should have the same shape, shapes are {self.source.shape}, "
                             f"{t.shape}")
        d = t - self.source
        rhs = np.vstack([d, np.zeros((4, 3))]) if self.affine else d
        sol = scipy.linalg.lu_solve(self.lu, rhs, check_finite=False)
        return _solved(sol, self.source, self.centre, self.scale, self.width, self.kernel, self.affine,
                       self.regularization)

    def at(self, points: np.ndarray) -> WarpPoints:
        """``points`` (N, 3) mm with their kernel matrix against :attr:`source`, to warp many times
        (:meth:`WarpPoints.warped`)."""
        p = _as_points(points, "points").copy()
        chunks = tuple(phi for _, phi in _kernel_chunks(p, self.source, self.kernel, self.scale, self.width))
        return WarpPoints(p, self, chunks)


@dataclass(frozen=True, eq=False)
class WarpPoints:
    """Fixed points to warp again and again with the warps of one :class:`WarpSystem` (:meth:`WarpSystem.at`).

    Holds the points' kernel matrix against the system's centres (N × K float64: 34 MB for the skull's
    5,154 vertices and 823 centres), so that :meth:`warped` costs a matrix product: the positions
    ``warp(points)`` gives, bit for bit (the same chunks of the same kernel matrix, in the same order).

    Attributes
    ----------
    points : (N, 3) float64, mm
    system : WarpSystem
    chunks : tuple of (rows, K) float64
        The kernel matrix in :meth:`Warp.displacement`'s row chunks.
    """

    points: np.ndarray
    system: WarpSystem
    chunks: tuple

    def warped(self, warp: Warp) -> np.ndarray:
        """``warp(points)``, (N, 3) float64 mm, for a warp fitted by :attr:`system` (:meth:`WarpSystem.fit`).

        Raises
        ------
        InputError
            ``warp`` has other centres or another kernel than the system's.
        """
        sy = self.system
        if (warp.kernel, warp.scale, warp.width) != (sy.kernel, sy.scale, sy.width) or not (
                warp.centres.shape == sy.source.shape and np.array_equal(warp.centres, sy.source)):
            raise InputError("the warp was not fitted by this system (other centres, kernel or scale)")
        p = self.points
        out = p @ warp.affine[:3] + warp.affine[3]
        if np.any(warp.weights):
            s = 0
            for phi in self.chunks:
                out[s:s + len(phi)] += phi @ warp.weights
                s += len(phi)
        return p + out


def warp_system(source: np.ndarray, *, kernel: Kernel = "biharmonic", regularization: float | np.ndarray = 0.0,
                affine: bool = True, width: float | None = None) -> WarpSystem:
    """:func:`fit_warp`'s system for these source points, factorised (see :class:`WarpSystem`).

    Parameters, and the errors of bad ones, as :func:`fit_warp`'s (without ``target``).

    Raises
    ------
    FitError
        ``DEGENERATE_INPUT`` when the system is singular.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> src = rng.normal(size=(20, 3)); tgt = src + 0.1 * rng.normal(size=(20, 3))
    >>> w = warp_system(src).fit(tgt)
    >>> bool(np.array_equal(w.weights, fit_warp(src, tgt).weights)), bool(np.allclose(w(src), tgt))
    (True, True)
    """
    s = _as_points(source, "source")
    m, centre, scale, width_n, reg = _system(s, kernel, regularization, affine, width)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)  # an exactly zero pivot: the FitError below
        lu = scipy.linalg.lu_factor(m, check_finite=False)
    if not (np.isfinite(lu[0]).all() and np.abs(np.diag(lu[0])).min() > 0):
        raise FitError(f"warp system is singular ({kernel}, {len(s)} points)", code="DEGENERATE_INPUT")
    return WarpSystem(s.copy(), kernel, bool(affine), float(reg.max()), centre, scale, width_n, lu)


__all__ = ["KERNELS", "Kernel", "Warp", "WarpPoints", "WarpSystem", "fit_warp", "warp_system"]
