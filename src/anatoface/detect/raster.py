"""A vectorised z-buffer rasteriser: triangle id, barycentric and depth buffers of a mesh.

Every triangle is expanded into the pixel centres of its bounding box (in blocks small enough
to stay in the cache), tested with edge functions, and the nearest candidate per pixel wins (the smallest key of pixel and depth, ties to the
lowest triangle id). The buffers give, per pixel, the scan triangle seen there and the
barycentric coordinates of the pixel centre in it, which is what lifting a 2D landmark
onto the surface needs (:mod:`anatoface.detect.lift`).

On the 2-core machine this beats casting one ray per pixel through
:class:`anatoface.mesh.ray.MeshRayCaster` by far (see ``benchmarks/results_detect.md``).

Examples
--------
>>> from anatoface.detect.camera import Camera
>>> v = np.array([[-1.0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])
>>> f = np.array([[0, 1, 2], [0, 2, 3]])
>>> buf = rasterize(v, f, Camera(np.eye(3), np.zeros(3), 4.0, 16))
>>> buf.face.shape, int((buf.face >= 0).sum()), sorted(set(buf.face.ravel().tolist()))
((16, 16), 64, [-1, 0, 1])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .camera import Camera

#: (pixel, triangle) candidates tested per chunk
_CHUNK = 3_000_000


@dataclass(frozen=True)
class Buffers:
    """What a camera sees of a mesh, per pixel.

    Attributes
    ----------
    face : (H, W) int64
        Triangle seen at each pixel centre, ``-1`` for background.
    bary : (H, W, 3) float64
        Barycentric coordinates of the pixel centre in that triangle (0 on background).
    depth : (H, W) float64, mm
        Depth along the camera's forward axis (larger is nearer; ``-inf`` on background).
    camera : Camera
    """

    face: np.ndarray
    bary: np.ndarray
    depth: np.ndarray
    camera: Camera

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: pixels that see the mesh."""
        return self.face >= 0


#: (pixel, triangle) candidates expanded and tested at once by :meth:`_Triangles.inside`: few enough for the
#: block's arrays to stay in the cache (32k: 0.12 / 0.19 CPU s for james' / DemoFace's six detection views,
#: against 0.13 / 0.28 for a whole chunk at once and 0.16 / 0.24 for triangles grouped by box size on padded
#: grids, at a load of 6; the same buffers)
_BLOCK = 1 << 15


class _Triangles:
    """Projected triangles' bounding boxes (first pixel, width, height), corners and double areas."""

    def __init__(self, lo_x, lo_y, w, h, corners, safe):
        # pixel and triangle indices in int32 (faster to divide and gather); the corners' coordinates in
        # contiguous columns (ax, ay, bx, by, cx, cy)
        self.lo_x, self.lo_y, self.w = (a.astype(np.int32) for a in (lo_x, lo_y, w))
        self.count = w * h
        self.corners, self.safe = corners, safe

    def inside(self, ids: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pixel centres inside triangles ``ids``: their triangles, pixel indices and barycentric rows.

        Each triangle is expanded into the pixel centres of its bounding box and tested with
        :func:`_edge_weights`, in blocks of about :data:`_BLOCK` candidates.
        """
        if not len(ids):
            return np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros((0, 3))
        cs = np.cumsum(self.count[ids])
        cuts = np.searchsorted(cs, np.arange(_BLOCK, cs[-1], _BLOCK), side="right")
        parts = [self._block(part, size) for part in np.split(ids, cuts) if len(part)]
        t, pix, wa, wb, wc = (np.concatenate(c) for c in zip(*parts, strict=True))
        return t, pix, np.column_stack([wa, wb, wc])

    def _block(self, ids: np.ndarray, size: int):
        ids = ids.astype(np.int32)
        n = self.count[ids].astype(np.int32)
        t = np.repeat(ids, n)
        off = np.arange(int(n.sum()), dtype=np.int32) - np.repeat(np.cumsum(n, dtype=np.int32) - n, n)
        row, col = np.divmod(off, np.take(self.w, t))
        px = np.take(self.lo_x, t) + col
        py = np.take(self.lo_y, t) + row
        wa, wb = _edge_weights(px + 0.5, py + 0.5, *[np.take(c, t) for c in self.corners], np.take(self.safe, t))
        wc = 1.0 - wa - wb
        inside = np.flatnonzero((wa >= -1e-9) & (wb >= -1e-9) & (wc >= -1e-9))
        return (np.take(t, inside), np.take(py, inside) * size + np.take(px, inside), np.take(wa, inside),
                np.take(wb, inside), np.take(wc, inside))


def _nearest(pix: np.ndarray, key: np.ndarray, t: np.ndarray, n_pixels: int) -> np.ndarray:
    """Indices of the candidates that win their pixels: the smallest ``key``, ties to the smallest ``t``."""
    best = np.full(n_pixels, np.inf)
    np.minimum.at(best, pix, key)
    win = np.flatnonzero(key == best[pix])
    first = np.full(n_pixels, np.iinfo(np.int64).max)
    np.minimum.at(first, pix[win], t[win])
    return win[t[win] == first[pix[win]]]


def _double_area(ax, ay, bx, by, cx, cy):
    """Signed double area of 2D triangles, from their corners' coordinates (arrays alike)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def _edge_weights(x, y, ax, ay, bx, by, cx, cy, safe):
    """Weights of ``a`` and ``b`` of 2D points (edge functions over ``safe``, the double area, 1 where degenerate)."""
    wa = ((bx - x) * (cy - y) - (by - y) * (cx - x)) / safe
    wb = ((cx - x) * (ay - y) - (cy - y) * (ax - x)) / safe
    return wa, wb


def _edge_bary(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric coordinates of 2D points in 2D triangles, row by row, and the signed double area."""
    corners = (a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1])
    area = _double_area(*corners)
    wa, wb = _edge_weights(p[:, 0], p[:, 1], *corners, np.where(np.abs(area) > 1e-12, area, 1.0))
    return np.column_stack([wa, wb, 1.0 - wa - wb]), area


def barycentric_2d(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of 2D points in 2D triangles, row by row.

    Parameters
    ----------
    points, a, b, c : (N, 2) float64

    Returns
    -------
    (N, 3) float64
        Weights of ``a``, ``b``, ``c`` (rows of degenerate triangles are meaningless).

    Examples
    --------
    >>> barycentric_2d(np.array([[0.25, 0.25]]), np.array([[0.0, 0]]), np.array([[1.0, 0]]),
    ...                np.array([[0.0, 1]])).tolist()
    [[0.5, 0.25, 0.25]]
    """
    return _edge_bary(points, a, b, c)[0]


def rasterize(vertices: np.ndarray, faces: np.ndarray, camera: Camera) -> Buffers:
    """Render the triangle id, barycentric and depth buffers of a mesh.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    camera : Camera

    Returns
    -------
    Buffers
        Both sides of every triangle are drawn; the nearest surface wins.

    Raises
    ------
    InputError
        Bad shapes or face indices out of range.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"`vertices` should have shape (V, 3), shape is {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= len(v))):
        raise InputError(f"`faces` should be (F, 3) indices into {len(v)} vertices, shape is {f.shape}")
    f = f.astype(np.int64)
    size = camera.size
    uv, depth = camera.project(v)
    best_key = np.full(size * size, -np.inf)
    best_face = np.full(size * size, -1, dtype=np.int64)
    best_bary = np.zeros((size * size, 3))
    if not len(f):
        return _buffers(best_face, best_bary, best_key, camera)
    tx, ty = np.take(uv[:, 0], f), np.take(uv[:, 1], f)     # (F, 3) each: the corners' pixel coordinates
    fz = np.take(depth, f)                                  # (F, 3): their depths
    area = _double_area(tx[:, 0], ty[:, 0], tx[:, 1], ty[:, 1], tx[:, 2], ty[:, 2])
    ok = np.abs(area) > 1e-12  # not degenerate in the image (no pixel is inside those that are)
    safe = np.where(ok, area, 1.0)
    zmax = float(depth.max())
    zspan = max(zmax - float(depth.min()), 1e-9) * (1.0 + 1e-9)

    def first_pixel(c: np.ndarray) -> np.ndarray:  # first pixel index whose centre may be at or past ``c``
        return np.clip(np.floor(c - 0.5).astype(np.int64) + 1, 0, size)

    lo_x = first_pixel(np.minimum(np.minimum(tx[:, 0], tx[:, 1]), tx[:, 2]))
    lo_y = first_pixel(np.minimum(np.minimum(ty[:, 0], ty[:, 1]), ty[:, 2]))
    w = np.maximum(first_pixel(np.maximum(np.maximum(tx[:, 0], tx[:, 1]), tx[:, 2])) - lo_x, 0)   # one past the last
    h = np.maximum(first_pixel(np.maximum(np.maximum(ty[:, 0], ty[:, 1]), ty[:, 2])) - lo_y, 0)
    count = w * h
    live = np.nonzero(count > 0)[0]
    csum = np.cumsum(count[live])
    tri = _Triangles(lo_x, lo_y, w, h, [np.ascontiguousarray(c[:, k]) for k in range(3) for c in (tx, ty)], safe)
    start = 0
    while start < len(live):
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + _CHUNK, side="right"))
        stop = max(stop, start + 1)
        ids = live[start:stop]
        t, pix, bary = tri.inside(ids[ok[ids]], size)   # (degenerate triangles have no pixel inside)
        z = np.einsum("ij,ij->i", bary, np.take(fz, t, axis=0))
        # the nearest candidate per pixel: the smallest key, the depth scaled into [0, 0.5) after the pixel
        # (ties within a key's resolution: the lowest triangle id)
        sel = _nearest(pix, pix + 0.5 * (zmax - z) / zspan, t, size * size)
        pix = pix[sel]
        better = z[sel] > best_key[pix]
        pix, sel = pix[better], sel[better]
        best_key[pix] = z[sel]
        best_face[pix] = t[sel]
        best_bary[pix] = bary[sel]
        start = stop
    return _buffers(best_face, best_bary, best_key, camera)


def _buffers(face: np.ndarray, bary: np.ndarray, depth: np.ndarray, camera: Camera) -> Buffers:
    s = camera.size
    return Buffers(face.reshape(s, s), bary.reshape(s, s, 3), depth.reshape(s, s), camera)
