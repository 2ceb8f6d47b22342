"""A vectorised z-buffer rasteriser: triangle id, barycentric and depth buffers of a mesh.

Every triangle is expanded into the pixel centres of its bounding box (in chunks; triangles
of about the same box size together, on one padded grid), tested with edge functions, and
the nearest candidate per pixel wins (the smallest key of pixel and depth, ties to the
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


#: bounding-box sides (pixels) of the triangle groups :meth:`_Triangles.inside` tests together: a triangle's
#: box is padded to the largest of its group, the triangles whose widths and heights lie between the same powers
#: of two (about 1.6x the candidates on james and DemoFace in about 30 groups; a ladder of 1.5x steps pads less,
#: in three times as many groups, and was slower)
_LADDER = 2 ** np.arange(13)
#: padded (pixel, triangle) candidates tested at once by :meth:`_Triangles.inside` (bounds its working memory)
_BLOCK = 1 << 18


class _Triangles:
    """Projected triangles' bounding boxes (first pixel, width, height), corners and double areas."""

    def __init__(self, lo_x, lo_y, w, h, corners, safe):
        self.lo_x, self.lo_y, self.w, self.h, self.corners, self.safe = lo_x, lo_y, w, h, corners, safe

    def inside(self, ids: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pixel centres inside triangles ``ids``: their triangles, pixel indices and barycentric rows.

        Triangles whose boxes fall in the same :data:`_LADDER` steps are tested together on a grid padded to
        the group's largest box (no per-candidate gathers); the edge functions are computed as
        :func:`_edge_weights` computes them, operation by operation, so the weights are the same numbers.
        """
        if not len(ids):
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
        w, h = self.w[ids], self.h[ids]
        group = np.searchsorted(_LADDER, w) * len(_LADDER) + np.searchsorted(_LADDER, h)
        order = np.argsort(group, kind="stable")
        bounds = np.flatnonzero(np.diff(group[order])) + 1
        parts = []
        for sel in np.split(order, bounds):
            gw, gh = int(w[sel].max()), int(h[sel].max())
            step = max(1, _BLOCK // (gw * gh))
            for k in range(0, len(sel), step):
                parts.append(self._block(ids[sel[k:k + step]], gw, gh, size))
        t, pix, wa, wb, wc = (np.concatenate(c) for c in zip(*parts, strict=True))
        return t, pix, np.column_stack([wa, wb, wc])

    def _block(self, g: np.ndarray, gw: int, gh: int, size: int):
        # (rows, columns, triangles): the triangles on the innermost axis, the long one numpy's loops run over
        lx, ly = self.lo_x[g], self.lo_y[g]
        cols, rows = np.arange(gw)[:, None], np.arange(gh)[:, None]
        x = (lx + cols) + 0.5                                              # (gw, n) pixel centres
        y = (ly + rows) + 0.5                                              # (gh, n)
        ax, ay, bx, by, cx, cy = (c[g] for c in self.corners)
        sx = [q - x for q in (ax, bx, cx)]                                 # (gw, n) -> (1, gw, n)
        sy = [(q - y)[:, None, :] for q in (ay, by, cy)]                   # (gh, 1, n)
        safe = self.safe[g]
        wa = (sx[1] * sy[2] - sy[1] * sx[2]) / safe                        # as _edge_weights, op by op
        wb = (sx[2] * sy[0] - sy[2] * sx[0]) / safe
        wc = 1.0 - wa - wb
        box = (cols < self.w[g]) & (rows < self.h[g])[:, None, :]
        inside = box & (wa >= -1e-9) & (wb >= -1e-9) & (wc >= -1e-9)
        r, c, i = np.nonzero(inside)
        t = g[i]
        return t, (ly[i] + r) * size + (lx[i] + c), wa[inside], wb[inside], wc[inside]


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
