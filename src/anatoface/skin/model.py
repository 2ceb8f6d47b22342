"""The fixed part of the skin mass-spring-damper system: topology, rest lengths, masses."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..mesh import boundary_vertices, check_mesh, edges, lumped_areas, vertex_normals


@dataclass(frozen=True, eq=False)
class SkinModel:
    """Fixed topology and rest state of a skin mesh treated as a mass-spring system.

    Every mesh edge is a damped spring whose rest length is its length in the rest
    (aligned prototype) geometry; every vertex is a point mass.

    Attributes
    ----------
    rest : (V, 3) float64, mm
        Rest geometry (the aligned prototype).
    faces : (F, 3) int64
    edges : (E, 2) int64
    rest_lengths : (E,) float64, mm
    incidence : (E, V) CSR float64
        Signed incidence matrix ``B`` (row e: +1 at ``edges[e, 1]``, -1 at ``edges[e, 0]``),
        so ``B @ x`` are the edge vectors.
    laplacian : (V, V) CSR float64
        Graph Laplacian ``BᵀB`` (unit edge weights).
    masses : (V,) float64, kg
        Lumped masses ``density × vertex area``.
    boundary : (V,) bool
        Mesh boundary vertices (openings, cuts).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> m = SkinModel.from_mesh(v, np.array([[0, 1, 2]]))
    >>> m.incidence.shape, np.round(m.rest_lengths, 3).tolist()
    ((3, 3), [1.0, 1.0, 1.414])
    """

    rest: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    rest_lengths: np.ndarray
    incidence: sp.csr_matrix
    laplacian: sp.csr_matrix
    masses: np.ndarray
    boundary: np.ndarray

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, faces: np.ndarray, *, density: float = 1e-6) -> SkinModel:
        """Build the model from a rest mesh.

        Parameters
        ----------
        vertices : (V, 3) float64, mm
        faces : (F, 3) int64
        density : float, kg/mm²
            Areal density of the skin (the default 1e-6 kg/mm² = 1 g/cm²).
        """
        v, f = check_mesh(vertices, faces, name="skin")
        if f is None or len(f) == 0:
            raise InputError("skin: a skin model needs faces")
        if not density > 0:
            raise InputError(f"density must be positive, got {density}")
        e = edges(f)
        n = len(v)
        ne = len(e)
        rows = np.repeat(np.arange(ne), 2)
        cols = e[:, ::-1].ravel()  # (+1 at e1, -1 at e0)
        data = np.tile([1.0, -1.0], ne)
        b = sp.csr_matrix((data, (rows, cols)), shape=(ne, n))
        lap = (b.T @ b).tocsr()
        lengths = np.linalg.norm(v[e[:, 1]] - v[e[:, 0]], axis=1)
        area = lumped_areas(v, f)
        mass = density * np.maximum(area, 1e-6 * max(area.mean(), 1e-12))
        return cls(v, f, e, lengths, b, lap, mass, boundary_vertices(f, n))

    @property
    def n_vertices(self) -> int:
        return len(self.rest)

    @functools.cached_property
    def degree(self) -> np.ndarray:
        """Number of edges per vertex, (V,)."""
        return np.asarray(self.laplacian.diagonal())

    @functools.cached_property
    def bilaplacian(self) -> sp.csr_matrix:
        """``LᵀL`` (V, V): the bending (thin-plate-like) operator on displacements."""
        return (self.laplacian.T @ self.laplacian).tocsr()

    def upper_system(self, bending: bool = False
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Upper-triangular CSC pattern of ``a L + diag(d)`` (or ``a L + b LᵀL + diag(d)``).

        The implicit solver refills it every outer iteration instead of building, adding
        and triangulating sparse matrices (cached per model).

        Parameters
        ----------
        bending : bool
            Include the pattern of ``LᵀL`` (2-ring; denser factors).

        Returns
        -------
        indices, indptr : int64 arrays
            CSC structure of the upper triangle, diagonal included.
        lap, bilap : (nnz,) float64
            Values of ``L`` and ``LᵀL`` on that pattern (``bilap`` all 0 without bending).
        diag : (V,) int64
            Positions of the diagonal entries in the data array.
        """
        cache = self.__dict__.setdefault("_upper_cache", {})
        if bending in cache:
            return cache[bending]
        n = self.n_vertices
        lap = sp.triu(self.laplacian, format="coo")
        parts = [lap.col.astype(np.int64) * n + lap.row, np.arange(n, dtype=np.int64) * (n + 1)]
        if bending:
            bil = sp.triu(self.bilaplacian, format="coo")
            parts.append(bil.col.astype(np.int64) * n + bil.row)
        keys = np.unique(np.concatenate(parts))
        row, col = keys % n, keys // n
        indptr = np.searchsorted(col, np.arange(n + 1)).astype(np.int64)
        lv = np.zeros(len(keys))
        lv[np.searchsorted(keys, lap.col.astype(np.int64) * n + lap.row)] = lap.data
        bv = np.zeros(len(keys))
        if bending:
            bv[np.searchsorted(keys, bil.col.astype(np.int64) * n + bil.row)] = bil.data
        diag = np.searchsorted(keys, np.arange(n, dtype=np.int64) * (n + 1))
        cache[bending] = (row.astype(np.int64), indptr, lv, bv, diag)
        return cache[bending]

    @functools.cached_property
    def rest_laplacian(self) -> np.ndarray:
        """``L X`` of the rest geometry, (V, 3) mm."""
        return self.laplacian @ self.rest

    @functools.cached_property
    def mean_edge_length(self) -> float:
        """Mean rest edge length (mm)."""
        return float(self.rest_lengths.mean())

    def normals(self, x: np.ndarray) -> np.ndarray:
        """Unit vertex normals of the skin at positions ``x`` (V, 3)."""
        return vertex_normals(x, self.faces)


__all__ = ["SkinModel"]
