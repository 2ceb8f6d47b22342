"""Triangulation of range images: the valid pixels of an (H, W) grid joined into triangles."""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def grid_triangles(index: np.ndarray, points: np.ndarray, *, max_edge: float | np.ndarray | None = None,
                   three_corner_quads: bool = True) -> np.ndarray:
    """Triangles joining neighbouring valid pixels of a range image.

    Every 2 × 2 block of pixels ``a b / c d`` (``a`` at row ``i``, column ``j``) gives the
    triangles ``(a, c, b)`` and ``(b, c, d)`` when their corners are valid. With
    ``three_corner_quads`` a block missing only ``b`` or only ``c`` gives the triangle of its
    other three corners (``(a, c, d)`` or ``(a, d, b)``), so one missing pixel leaves a hole of
    its own size rather than of its two diagonal triangles. Every triangle has the same winding
    in the image: counter-clockwise with rows running down the image and columns to the right.

    Parameters
    ----------
    index : (H, W) int
        Point index of each pixel, ``-1`` where the pixel has no point.
    points : (N, 3) float64, mm
        The points.
    max_edge : float or (N,) float64 or None, mm
        Triangles with an edge longer than this are not made (depth discontinuities between
        a nose and a cheek, surfaces seen at grazing angles). A per-point array gives each
        triangle the mean of its corners' limits (a footprint that grows with the range).
        ``None``: no limit.
    three_corner_quads : bool
        Also triangulate blocks of three valid pixels whose missing corner is ``b`` or ``c``.

    Returns
    -------
    faces : (F, 3) int64
        The two triangles of every block first (row-major), then the three-corner ones.

    Examples
    --------
    >>> idx = np.arange(6).reshape(2, 3)
    >>> pts = np.array([[0., 0, 0], [1, 0, 0], [2, 0, 0], [0, -1, 0], [1, -1, 0], [2, -1, 0]])
    >>> grid_triangles(idx, pts).tolist()
    [[0, 3, 1], [1, 4, 2], [1, 3, 4], [2, 4, 5]]
    """
    index = np.asarray(index)
    if index.ndim != 2 or not np.issubdtype(index.dtype, np.integer):
        raise InputError(f"`index` should be an (H, W) integer array, got {index.dtype} of shape {index.shape}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"`points` should have shape (N, 3), shape is {pts.shape}")
    if index.size and (index.max() >= len(pts) or index.min() < -1):
        raise InputError(f"`index` should hold -1 or point indices below {len(pts)}")
    limit = None if max_edge is None else np.asarray(max_edge, dtype=np.float64)
    if limit is not None and limit.shape not in ((), (len(pts),)):
        raise InputError(f"`max_edge` should be a number or have shape ({len(pts)},), shape is {limit.shape}")
    index = index.astype(np.int64, copy=False)
    a, b = index[:-1, :-1], index[:-1, 1:]
    c, d = index[1:, :-1], index[1:, 1:]
    tris = [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    if three_corner_quads:
        ok_a, ok_b, ok_c, ok_d = a >= 0, b >= 0, c >= 0, d >= 0
        tris.append(np.stack([a, c, d], -1)[ok_a & ~ok_b & ok_c & ok_d])
        tris.append(np.stack([a, d, b], -1)[ok_a & ok_b & ~ok_c & ok_d])
    tris = np.concatenate(tris)
    tris = tris[(tris >= 0).all(axis=1)]
    if len(tris) == 0 or limit is None:
        return tris.astype(np.int64)
    p = pts[tris]
    longest = np.max(np.stack([np.linalg.norm(p[:, 0] - p[:, 1], axis=1),
                               np.linalg.norm(p[:, 1] - p[:, 2], axis=1),
                               np.linalg.norm(p[:, 2] - p[:, 0], axis=1)]), axis=0)
    tri_limit = limit if limit.ndim == 0 else limit[tris].mean(axis=1)
    return tris[longest < tri_limit].astype(np.int64)


__all__ = ["grid_triangles"]
