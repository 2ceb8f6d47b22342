"""Point-cloud geometry: normals of points without faces (PCA over their nearest neighbours)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from .threads import query_workers


def estimate_normals(points, *, k: int = 16,
                     orient: Literal["centroid", "+z"] | np.ndarray = "centroid") -> np.ndarray:
    """Unit normals of a point cloud by PCA over the ``k`` nearest neighbours.

    The normal of each point is the eigenvector of the smallest eigenvalue of the
    covariance of its neighbourhood (itself included).

    Parameters
    ----------
    points : (N, 3) float
        Positions, mm. At least 3 points.
    k : int
        Neighbourhood size (clipped to N).
    orient : {'centroid', '+z'} or (3,) float
        Sign convention: away from the centroid of the cloud, towards +z (a viewer
        in front of the face), or towards the given viewpoint (mm).

    Returns
    -------
    (N, 3) float64
        Unit normals.

    Examples
    --------
    >>> g = np.stack(np.meshgrid(np.arange(5.), np.arange(5.)), -1).reshape(-1, 2)
    >>> p = np.column_stack([g, np.zeros(25)])
    >>> np.allclose(estimate_normals(p, k=8, orient="+z"), [0, 0, 1])
    True
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3:
        raise InputError(f"`points` should have shape (N >= 3, 3), shape is {p.shape}")
    if not isinstance(k, (int, np.integer)) or k < 3:
        raise InputError(f"`k` should be an integer >= 3, got {k!r}")
    tree = cKDTree(p)
    normals = np.empty_like(p)
    step = 200_000  # query points per batch (memory)
    for s in range(0, len(p), step):
        q = p[s:s + step]
        _, idx = tree.query(q, k=int(min(k, len(p))), workers=query_workers(len(q)))
        normals[s:s + step] = pca_normals(p, idx)
    if isinstance(orient, str):
        if orient == "centroid":
            ref = p - p.mean(axis=0)
        elif orient == "+z":
            ref = np.broadcast_to([0.0, 0.0, 1.0], p.shape)
        else:
            raise InputError(f"`orient` should be 'centroid', '+z' or a (3,) viewpoint, got {orient!r}")
    else:
        view = np.asarray(orient, dtype=np.float64)
        if view.shape != (3,):
            raise InputError(f"`orient` viewpoint should have shape (3,), shape is {view.shape}")
        ref = view - p
    flip = np.einsum("ij,ij->i", normals, ref) < 0
    normals[flip] *= -1.0
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def pca_normals(p: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Unsigned PCA normals of the neighbourhoods ``p[idx]`` ((M, k) indices into ``p``): (M, 3)."""
    nb = p[idx]
    nb = nb - nb.mean(axis=1, keepdims=True)
    cov = np.matmul(nb.transpose(0, 2, 1), nb)
    return np.linalg.eigh(cov)[1][:, :, 0]
