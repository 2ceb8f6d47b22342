"""Mesh topology: edges, adjacency, boundaries, topological (edge-hop) distance."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from ..errors import InputError


def check_mesh(vertices: np.ndarray, faces: np.ndarray | None = None, *, name: str = "mesh"
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate and convert a mesh to ``(V, 3) float64`` / ``(F, 3) int64``.

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
        Vertex positions (mm).
    faces : array_like, shape (F, 3), optional
        Triangle vertex indices.
    name : str
        Name used in error messages.

    Returns
    -------
    vertices : ndarray, (V, 3) float64
    faces : ndarray, (F, 3) int64 or None

    Raises
    ------
    InputError
        Wrong shape, non-finite coordinates or out-of-range indices.

    Examples
    --------
    >>> v, f = check_mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> v.dtype, f.dtype
    (dtype('float64'), dtype('int64'))
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"{name}: vertices should have shape (V, 3), shape is {v.shape}")
    if v.shape[0] == 0:
        raise InputError(f"{name}: has no vertices")
    if not np.isfinite(v).all():
        raise InputError(f"{name}: {int((~np.isfinite(v)).any(axis=1).sum())} vertices are NaN or infinite")
    if faces is None:
        return v, None
    f = np.asarray(faces)
    if f.size == 0:
        return v, np.zeros((0, 3), dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"{name}: faces should have shape (F, 3), shape is {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.mod(f, 1) == 0):
            raise InputError(f"{name}: faces must hold integer vertex indices")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise InputError(f"{name}: face indices must lie in [0, {v.shape[0] - 1}], found [{f.min()}, {f.max()}]")
    return v, f


def edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : ndarray, (F, 3) int

    Returns
    -------
    ndarray, (E, 2) int64
        Each edge once, ``e[:, 0] < e[:, 1]``, sorted lexicographically.

    Examples
    --------
    >>> edges(np.array([[0, 1, 2], [2, 1, 3]])).tolist()
    [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    n = int(f.max()) + 1
    key = np.unique(e[:, 0] * n + e[:, 1])  # 1-D keys: far faster than unique(axis=0)
    return np.column_stack([key // n, key % n])


def edge_lengths(vertices: np.ndarray, edge_index: np.ndarray) -> np.ndarray:
    """Lengths of edges ``(E, 2)`` in the units of ``vertices`` (mm); shape (E,)."""
    return np.linalg.norm(vertices[edge_index[:, 1]] - vertices[edge_index[:, 0]], axis=1)


def adjacency(faces: np.ndarray, n_vertices: int, weights: np.ndarray | None = None) -> sp.csr_matrix:
    """Symmetric vertex adjacency as a CSR matrix, shape (V, V).

    Its entries are ones, or ``weights`` (E,), one per edge in the order of
    :func:`edges` ``(faces)`` (e.g. a function of :func:`edge_lengths`).
    """
    e = edges(faces)
    if weights is None:
        data = np.ones(2 * len(e))
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (len(e),):
            raise InputError(f"weights should have shape ({len(e)},), one per edge, shape is {w.shape}")
        data = np.concatenate([w, w])
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    return sp.csr_matrix((data, (rows, cols)), shape=(n_vertices, n_vertices))


def boundary_edges(faces: np.ndarray) -> np.ndarray:
    """Edges used by exactly one face, oriented as in that face; shape (B, 2) int64."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    key = np.minimum(directed[:, 0], directed[:, 1]) * n + np.maximum(directed[:, 0], directed[:, 1])
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    return directed[counts[inv] == 1]


def boundary_vertices(faces: np.ndarray, n_vertices: int | None = None) -> np.ndarray:
    """Boolean mask (V,) of vertices on a boundary (hole rim or outer border).

    The endpoints of :func:`boundary_edges`, found with one sort of 1-D edge keys
    (no orientation needed), so that million-face scans take a fraction of a second.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = (int(f.max()) + 1 if len(f) else 0) if n_vertices is None else n_vertices
    mask = np.zeros(n, dtype=bool)
    if len(f) == 0:
        return mask
    a = f.ravel()
    b = f[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * n + np.maximum(a, b)
    # the same sorted keys; a scan's faces come in row order, so its keys come in long sorted runs,
    # which the stable sort (timsort) merges several times faster than the default quicksort sorts them
    key.sort(kind="stable")
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    single = key[start[np.diff(np.r_[start, len(key)]) == 1]]
    mask[single // n] = True
    mask[single % n] = True
    return mask


def weld_seams(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge the coincident copies of seam vertices; the boundary of the merged mesh.

    Meshes split along texture seams (glTF always; PLY, OFF or OBJ files written with one
    vertex per texture corner) hold two copies of every seam vertex, one per side, so
    :func:`boundary_vertices` sees each seam as a hole rim. Boundary vertices at exactly the
    same position are merged into the first of them (interior vertices are never merged),
    and the boundary is found again on the merged faces.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    representative : (V,) int64
        The vertex each vertex is merged into (itself for all but the later seam copies);
        ``representative[faces]`` are the merged faces.
    boundary : (V,) bool
        Boundary mask of the merged mesh, given to every copy of a vertex.

    Examples
    --------
    Two triangles of a square, written with the diagonal's vertices twice (a seam):

    >>> v = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> f = np.array([[0, 1, 2], [3, 4, 5]])
    >>> int(boundary_vertices(f, 6).sum()), weld_seams(v, f)[0].tolist()
    (6, [0, 1, 2, 0, 2, 5])
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = len(v)
    rep = np.arange(n, dtype=np.int64)
    bnd = boundary_vertices(f, n)
    bi = np.flatnonzero(bnd)
    if len(bi) < 2:
        return rep, bnd
    _, first, inv = np.unique(v[bi], axis=0, return_index=True, return_inverse=True)
    if len(first) == len(bi):  # no two rim vertices coincide: nothing to merge
        return rep, bnd
    rep[bi] = bi[first[inv.ravel()]]
    return rep, boundary_vertices(rep[f], n)[rep]


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Boundary loops as ordered vertex index arrays, longest first.

    Non-manifold boundary vertices (more than one outgoing boundary edge) are
    split greedily; every boundary edge appears in exactly one loop.
    """
    be = boundary_edges(faces)
    if len(be) == 0:
        return []
    nxt: dict[int, list[int]] = {}
    for a, b in be.tolist():
        nxt.setdefault(a, []).append(b)
    loops: list[np.ndarray] = []
    while nxt:
        start = next(iter(nxt))
        loop = [start]
        cur = start
        while True:
            outs = nxt.get(cur)
            if not outs:
                break
            n = outs.pop()
            if not outs:
                del nxt[cur]
            if n == start:
                break
            loop.append(n)
            cur = n
        loops.append(np.asarray(loop, dtype=np.int64))
    loops.sort(key=len, reverse=True)
    return loops


def hop_distance(adj: sp.spmatrix, sources: np.ndarray | int, *, limit: int | None = None
                 ) -> np.ndarray:
    """Topological distance in edge hops from a vertex set (multi-source BFS).

    Parameters
    ----------
    adj : sparse matrix, (V, V)
        Vertex adjacency, e.g. from :func:`adjacency`.
    sources : int or array_like of int
        Source vertex indices.
    limit : int, optional
        Stop the search beyond this many hops (those vertices get ``inf``).

    Returns
    -------
    ndarray, (V,) float64
        Hops to the nearest source; ``inf`` where unreachable or beyond ``limit``.

    Examples
    --------
    >>> a = adjacency(np.array([[0, 1, 2], [1, 3, 2], [3, 4, 2]]), 5)
    >>> hop_distance(a, 0).tolist()
    [0.0, 1.0, 1.0, 2.0, 2.0]
    """
    src = np.atleast_1d(np.asarray(sources, dtype=np.int64))
    return csgraph.dijkstra(adj, directed=False, indices=src, unweighted=True, min_only=True,
                            limit=np.inf if limit is None else float(limit) + 0.5)
