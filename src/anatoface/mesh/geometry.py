"""Differential quantities on triangle meshes: normals and areas."""

from __future__ import annotations

import numpy as np


def _cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unnormalised face normals ``(b - a) × (c - a)``, (F, 3); written out (np.cross is ~2x slower here)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    a = v[f[:, 0]]
    e1 = v[f[:, 1]] - a
    e2 = v[f[:, 2]] - a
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
    n0 = face_normals(rest, faces)
    n1 = face_normals(deformed, faces)
    return np.einsum("ij,ij->i", n0, n1) < threshold
