"""Free geometry kernels of the solver: spring pairs, closest points, mirror partners, rotations."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..mesh import edges, local_closest_points, points_from_barycentric
from .params import MIRROR_TOL_MM


def _smoothstep(x: np.ndarray) -> np.ndarray:
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about unit ``axis`` by ``angle`` (N,) rad → (N, 3, 3)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s = np.sin(angle)[:, None, None]
    c = np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """Inner product of two equal-shape arrays without BLAS.

    ``np.vdot`` goes to the threaded BLAS, whose thread hand-off costs milliseconds per
    call on a busy 2-core machine; the einsum stays in the calling thread.
    """
    return float(np.einsum("ij,ij->", a, b))


def _spring_pairs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Skin springs: every edge, plus the second diagonal of every quad-like triangle pair.

    Two triangles form a quad when their shared edge is the longest edge of both (the
    diagonal that split the quad). Adding the other diagonal makes the spring network
    independent of which diagonal the triangulation chose, so a mirror-symmetric quad
    mesh gives a mirror-symmetric spring network (and symmetric expressions).

    Returns
    -------
    (E, 2) int64
    """
    e = edges(faces)
    tri_e = np.sort(np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1), axis=2)  # (F,3,2)
    opp = faces[:, [2, 0, 1]]                                   # vertex opposite each edge
    ln = np.linalg.norm(vertices[tri_e[..., 0]] - vertices[tri_e[..., 1]], axis=2)
    longest = ln >= ln.max(axis=1, keepdims=True) - 1e-12
    key = tri_e[..., 0].astype(np.int64) * len(vertices) + tri_e[..., 1]
    k = key.ravel()
    o = opp.ravel()
    lg = longest.ravel()
    order = np.argsort(k, kind="stable")
    ks = k[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    i1, i2 = order[same], order[same + 1]
    quad = lg[i1] & lg[i2]
    extra = np.sort(np.c_[o[i1[quad]], o[i2[quad]]], axis=1)
    allp = np.unique(np.r_[e, extra], axis=0)
    return allp[allp[:, 0] != allp[:, 1]].astype(np.int64)


def _closest_on_mesh(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *, k: int = 8):
    """Closest points and distances among the triangles around the k nearest mesh vertices.

    :func:`anatoface.mesh.local_closest_points`: exact unless the closest triangle touches none of the
    k nearest vertices (large sliver triangles); fast for any query distance, unlike a global-radius search.
    """
    d, f, w = local_closest_points(vertices, faces, points, k=k)
    return points_from_barycentric(vertices, faces, f, w), d


def _symmetric_partners(vertices: np.ndarray) -> np.ndarray | None:
    """Mirror partners if the skin is mirror-symmetric about x = 0 (else None)."""
    p = mirror_partners(vertices)
    err = np.linalg.norm(vertices[p] * np.array([-1.0, 1.0, 1.0]) - vertices, axis=1)
    if err.max() > MIRROR_TOL_MM or not (p[p] == np.arange(len(p))).all():
        return None
    return p


def mirror_partners(vertices: np.ndarray) -> np.ndarray:
    """Index of each vertex's mirror partner under ``x → -x`` (nearest neighbour).

    Parameters
    ----------
    vertices : (V, 3) float64, mm
        A skin symmetric about the plane x = 0 (the prototype).

    Returns
    -------
    (V,) int64
    """
    v = np.asarray(vertices, dtype=np.float64)
    m = v * np.array([-1.0, 1.0, 1.0])
    _, idx = cKDTree(v).query(m, workers=-1)
    return idx.astype(np.int64)
