"""Local orthonormal frames of triangles (for carrying offsets with a deforming surface)."""

from __future__ import annotations

import numpy as np

from .geometry import vertex_normals


def triangle_frames(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Orthonormal frame of each triangle, columns (edge direction, in-plane normal, face normal).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    (F, 3, 3) float64
        ``R[f] @ local`` maps local coordinates to world coordinates.
    """
    a = vertices[faces[:, 0]]
    e1 = vertices[faces[:, 1]] - a
    e2 = vertices[faces[:, 2]] - a
    n = np.cross(e1, e2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    t = e1 / np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    b = np.cross(n, t)
    return np.stack([t, b, n], axis=2)


def vertex_frames(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None
                  ) -> np.ndarray:
    """Orthonormal frame per vertex (tangent from the first incident edge, normal), (V, 3, 3)."""
    n = vertex_normals(vertices, faces) if normals is None else normals
    nb = np.zeros(len(vertices), dtype=np.int64)
    nb[faces[:, 0]] = faces[:, 1]
    nb[faces[:, 1]] = faces[:, 2]
    nb[faces[:, 2]] = faces[:, 0]
    e = vertices[nb] - vertices
    e -= np.einsum("ij,ij->i", e, n)[:, None] * n
    t = e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
    b = np.cross(n, t)
    return np.stack([t, b, n], axis=2)
