"""Differential quantities on triangle meshes: normals and areas."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from .topology import adjacency, edge_lengths, edges


def _cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unnormalised face normals ``(b - a) × (c - a)``, (F, 3); written out (np.cross is ~2x slower here).

    The corners are gathered with :func:`numpy.take`, 3x faster than fancy indexing of rows in numpy 1.26.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    a = np.take(v, f[:, 0], axis=0)
    e1 = np.take(v, f[:, 1], axis=0) - a
    e2 = np.take(v, f[:, 2], axis=0) - a
    n = np.empty_like(e1)
    n[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    n[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    n[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return n


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas, shape (F,), in squared units of ``vertices`` (mm²)."""
    return 0.5 * np.linalg.norm(_cross(vertices, faces), axis=1)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit face normals (right-handed winding), shape (F, 3); zero for degenerate faces."""
    n = _cross(vertices, faces)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, *, merge: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals, shape (V, 3).

    Each face's unnormalised normal (twice its area times the unit normal) is
    accumulated onto its three vertices; isolated vertices get a zero normal.
    ``merge`` (the representative of each vertex, e.g. from
    :func:`~anatoface.mesh.weld_seams`) accumulates the copies of a vertex together, so
    the two sides of a texture seam share one normal.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> vertex_normals(v, np.array([[0, 1, 2]]))[0].tolist()
    [0.0, 0.0, 1.0]
    """
    n = _cross(vertices, faces)
    out = np.empty(np.shape(vertices), dtype=np.float64)
    idx = np.asarray(faces).ravel() if merge is None else np.asarray(merge)[np.asarray(faces).ravel()]
    for c in range(3):  # bincount: several times faster than np.add.at
        out[:, c] = np.bincount(idx, weights=np.repeat(n[:, c], 3), minlength=len(out))
    if merge is not None:
        out = out[merge]
    ln = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, ln, out=np.zeros_like(out), where=ln > 0)


def lumped_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Barycentric (lumped) vertex areas: one third of each incident triangle, shape (V,) mm².

    Their sum equals the surface area; used as lumped masses of the skin.
    """
    a = face_areas(vertices, faces) / 3.0
    return np.bincount(faces.ravel(), weights=np.repeat(a, 3), minlength=len(vertices))


def normal_cosines(rest: np.ndarray, deformed: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Cosine of the angle each face's normal turned through from ``rest`` to ``deformed``.

    Parameters
    ----------
    rest, deformed : ndarray, (V, 3)
        Same topology, two geometries.
    faces : ndarray, (F, 3)

    Returns
    -------
    ndarray, (F,) float64
        1 for an unturned face, −1 for one turned over flat, 0 for a zero-area face.
    """
    return np.einsum("ij,ij->i", face_normals(rest, faces), face_normals(deformed, faces))


def flipped_faces(rest: np.ndarray, deformed: np.ndarray, faces: np.ndarray,
                  *, threshold: float = 0.0) -> np.ndarray:
    """Faces whose normal turned by more than 90° from ``rest`` to ``deformed``.

    Parameters
    ----------
    rest, deformed : ndarray, (V, 3)
        Same topology, two geometries.
    faces : ndarray, (F, 3)
    threshold : float
        Cosine below which a face counts as flipped (0 = more than 90°).

    Returns
    -------
    ndarray, (F,) bool
    """
    return normal_cosines(rest, deformed, faces) < threshold


def unfold(deformed: np.ndarray, reference: np.ndarray, faces: np.ndarray, *, max_rounds: int = 10
           ) -> tuple[np.ndarray, int, int]:
    """Turn back the triangles a deformation turned over, moving only the vertices around them.

    A fit that pulls tiny triangles (a mouth corner, an eye corner, a nostril rim) onto a
    scan can fold them over their neighbours: their normal then points into the head,
    which shows as a dark speck in a render and inverts the local frame that the muscle
    and texture layers use. The vertices of the turned-over triangles are freed and their
    displacement ``deformed − reference`` is replaced by the harmonic one (one sparse solve)
    that the displacement of the surrounding vertices determines: the smoothest the rim
    allows. The Laplacian weighs each edge by ``1 / length²`` in ``reference``, so the
    displacement is smooth in space, not merely from vertex to vertex (with equal weights
    a patch of tiny triangles next to large ones takes the large ones' differences across
    a fraction of a millimetre and folds again). Where a triangle is still turned over, the
    free patch grows by its vertices and one ring of neighbours, and is solved again.

    Parameters
    ----------
    deformed : (V, 3) float64, mm
        The deformed mesh (e.g. a fitted skin).
    reference : (V, 3) float64, mm
        The same mesh without folds, in roughly the same orientation (e.g. the template,
        similarity-aligned to the fit).
    faces : (F, 3) int64
    max_rounds : int
        Solves (growths of the patch) at most.

    Returns
    -------
    vertices : (V, 3) float64, mm
        ``deformed`` with the folds relaxed (a new array; vertices away from them unchanged).
    before, after : int
        Turned-over triangles before and after.

    Examples
    --------
    >>> v = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 2, 0], [1, 1, 0]])
    >>> f = np.array([[0, 1, 4], [1, 3, 4], [3, 2, 4], [2, 0, 4]])
    >>> folded = v.copy(); folded[4] = [3.0, 1, 0]   # the centre pushed past an edge
    >>> x, before, after = unfold(folded, v, f)
    >>> before, after, bool(np.allclose(x[[0, 2]], v[[0, 2]]))  # the far corners stay
    (1, 0, True)
    """
    x = np.array(deformed, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    flipped = flipped_faces(ref, x, f)
    before = int(flipped.sum())
    if before == 0:
        return x, 0, 0
    a = adjacency(f, len(x), weights=1.0 / np.maximum(edge_lengths(ref, edges(f)) ** 2, 1e-12))
    deg = np.asarray(a.sum(axis=1)).ravel()
    d = x - ref
    free = np.zeros(len(x), dtype=bool)
    free[f[flipped].ravel()] = True
    for _ in range(max_rounds):
        fi, bi = np.flatnonzero(free), np.flatnonzero(~free)
        # L_ff d_f = A_fb d_b; the small diagonal term keeps a patch without a rim (all free) solvable
        rows = a[fi]
        lff = sp.diags(deg[fi] * (1.0 + 1e-9) + 1e-12) - rows[:, fi]
        rhs = rows[:, bi] @ d[bi]
        df = spsolve(lff.tocsc(), rhs)
        x[fi] = ref[fi] + np.asarray(df).reshape(-1, 3)
        flipped = flipped_faces(ref, x, f)
        if not flipped.any():
            break
        free[f[flipped].ravel()] = True
        free |= (a @ free.astype(np.float64)) > 0  # one ring of neighbours
    return x, before, int(flipped.sum())
