"""Detected points moved onto the surface feature their landmark's definition names.

A face-mesh point is a place in a learnt 2D layout; on shaded geometry (no texture) the detector
places the eyes from the relief alone and its inner eye corners can land millimetres off
(``benchmarks/results_detect.md``). Some landmarks are defined by the surface's own shape: the
endocanthion is the inner corner of the palpebral fissure, where the upper and lower lids meet in
the pit of the medial canthus; the exocanthion the outer corner; the cheilion the lateral end of the
oral fissure, where the lip line ends in the commissure's crease. :func:`refine_to_pit` looks, within a
small radius of the detected point, for the surface point lying deepest below its surroundings as seen
from the face's front (:func:`anatoface.detect.shade.cavity`), the radius keeping the search on the
feature the detector found.

Examples
--------
>>> x, y = np.meshgrid(np.linspace(-10, 10, 41), np.linspace(-10, 10, 41))
>>> z = -1.5 * np.exp(-((x - 1.0) ** 2 + y ** 2) / 2)                      # a pit at (1, 0)
>>> v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
>>> i = np.arange(41 * 41).reshape(41, 41)
>>> f = np.concatenate([np.column_stack([i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()]),
...                     np.column_stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()])])
>>> p = refine_to_pit(v, f, np.array([-1.0, 1.0, 0.0]), np.eye(3), radius_mm=3.0)
>>> np.round(p[:2]).tolist()
[1.0, 0.0]
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .camera import Camera
from .lift import lift_points
from .raster import Buffers, rasterize
from .shade import cavity


def _point(point: np.ndarray) -> np.ndarray:
    """``point`` as a finite (3,) float64 array (:class:`InputError` otherwise)."""
    p = np.asarray(point, dtype=np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise InputError(f"`point` should be a finite (3,) point, got {np.asarray(point).tolist()}")
    return p


def _positive(**values: float) -> None:
    """:class:`InputError` for the first of ``values`` that is not finite and > 0."""
    for name, val in values.items():
        if not (np.isfinite(val) and val > 0):
            raise InputError(f"`{name}` should be > 0, got {val!r}")


def _view(vertices: np.ndarray, faces: np.ndarray, p: np.ndarray, rotation: np.ndarray, half_mm: float,
          pixels_per_mm: float) -> tuple[int, np.ndarray, Buffers]:
    """The search render around ``p``: its size (pixels, at least ``2 half_mm`` across), the faces whose
    projection meets it (the rest cannot be seen) and its buffers."""
    size = max(16, int(np.ceil(2.0 * half_mm * pixels_per_mm)) + 2)
    cam = Camera(rotation, p, pixels_per_mm, size)
    faces = np.asarray(faces, dtype=np.int64)
    uv = cam.project(vertices)[0]
    seen = np.ones(len(faces), dtype=bool)
    for k in range(2):  # the corners' extremes, column by column (a reduction over 3 corners is slow)
        c = np.take(uv[:, k], faces)                                       # (F, 3)
        seen &= (np.maximum(np.maximum(c[:, 0], c[:, 1]), c[:, 2]) >= 0)
        seen &= (np.minimum(np.minimum(c[:, 0], c[:, 1]), c[:, 2]) <= cam.size)
    f = faces[seen]
    return size, f, rasterize(vertices, f, cam)


def _disc_r2(size: int, pixels_per_mm: float) -> np.ndarray:
    """(size, size) squared distance (mm^2) of each pixel's centre from the image centre."""
    jj, ii = np.indices((size, size))
    return ((ii + 0.5 - size / 2.0) ** 2 + (jj + 0.5 - size / 2.0) ** 2) / pixels_per_mm ** 2


def _lifted(u: float, v: float, buf: Buffers, vertices: np.ndarray, faces: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The surface point under pixel coordinates ``(u, v)``; ``p`` itself where there is none."""
    q = lift_points(np.array([[u, v]]), buf, vertices, faces).points[0]
    return q if np.isfinite(q).all() else p.copy()


def refine_to_pit(vertices: np.ndarray, faces: np.ndarray, point: np.ndarray, rotation: np.ndarray, *,
                  radius_mm: float, sigma_mm: float = 1.0, pixels_per_mm: float = 8.0,
                  depth_noise_mm: float = 0.0) -> np.ndarray:
    """The surface point near ``point`` that lies deepest below its surroundings, seen along ``rotation``.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    point : (3,) float64, mm
        The detected point (on or near the surface).
    rotation : (3, 3) float64
        The view: rows right, up and towards the viewer (the face's frame, looking at its front).
    radius_mm : float
        Search radius around ``point`` in the image plane, mm (> 0).
    sigma_mm : float
        Scale of the surroundings (:func:`anatoface.detect.shade.cavity`), mm.
    pixels_per_mm : float
        Resolution of the search render.
    depth_noise_mm : float
        :func:`anatoface.detect.shade.cavity`'s ``depth_noise_mm`` (a range scan's noise), mm.

    Returns
    -------
    (3,) float64, mm
        The surface point maximising ``cavity * exp(-r^2 / (2 radius^2))`` over the disc ``r <= radius``
        (``r`` the distance from ``point`` in the image plane); ``point`` itself where no pixel of the disc
        lies in a hollow (a cavity > 0) or the disc sees no surface.

    Raises
    ------
    InputError
        A non-finite point, a non-positive radius, sigma or resolution.
    """
    p = _point(point)
    _positive(radius_mm=radius_mm, sigma_mm=sigma_mm, pixels_per_mm=pixels_per_mm)
    size, faces, buf = _view(vertices, faces, p, rotation, radius_mm + 3.0 * sigma_mm, pixels_per_mm)
    r2 = _disc_r2(size, pixels_per_mm)
    score = np.where(buf.mask & (r2 <= radius_mm ** 2), cavity(buf, sigma_mm, depth_noise_mm) * np.exp(-r2 / (2.0 * radius_mm ** 2)),
                     -np.inf)
    best = int(np.argmax(score))
    if not score.flat[best] > 0:
        return p.copy()
    j, i = divmod(best, size)
    return _lifted(i + 0.5, j + 0.5, buf, vertices, faces, p)


def refine_to_tip(vertices: np.ndarray, faces: np.ndarray, point: np.ndarray, rotation: np.ndarray, *,
                  radius_mm: float, pixels_per_mm: float = 8.0) -> np.ndarray:
    """The surface point near ``point`` that stands farthest towards the viewer of ``rotation``.

    The pronasale's definition (the most prominent point of the nose tip, seen along the face's
    direction), searched within ``radius_mm`` of the detected point in the image plane.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    point : (3,) float64, mm
    rotation : (3, 3) float64
        Rows right, up and towards the viewer (the face's frame).
    radius_mm : float
        Search radius in the image plane, mm (> 0).
    pixels_per_mm : float

    Returns
    -------
    (3,) float64, mm
        ``point`` itself where the disc sees no surface.

    Raises
    ------
    InputError
        A non-finite point, a non-positive radius or resolution.

    Examples
    --------
    >>> x, y = np.meshgrid(np.linspace(-10, 10, 41), np.linspace(-10, 10, 41))
    >>> z = 5.0 * np.exp(-((x - 1.0) ** 2 + (y + 1.0) ** 2) / 8)                 # a bump at (1, -1)
    >>> v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    >>> i = np.arange(41 * 41).reshape(41, 41)
    >>> f = np.concatenate([np.column_stack([i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()]),
    ...                     np.column_stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()])])
    >>> np.round(refine_to_tip(v, f, np.array([-1.0, 1.0, 0.0]), np.eye(3), radius_mm=4.0)[:2]).tolist()
    [1.0, -1.0]
    """
    p = _point(point)
    _positive(radius_mm=radius_mm, pixels_per_mm=pixels_per_mm)
    size, faces, buf = _view(vertices, faces, p, rotation, radius_mm, pixels_per_mm)
    score = np.where(buf.mask & (_disc_r2(size, pixels_per_mm) <= radius_mm ** 2), buf.depth, -np.inf)
    best = int(np.argmax(score))
    if not np.isfinite(score.flat[best]):
        return p.copy()
    j, i = divmod(best, size)
    return _lifted(i + 0.5, j + 0.5, buf, vertices, faces, p)


def crease_end(vertices: np.ndarray, faces: np.ndarray, point: np.ndarray, rotation: np.ndarray, side: int, *,
               reach_mm: float = 8.0, keep: float = 0.7, sigma_mm: float = 1.0, band_mm: float = 1.0,
               pixels_per_mm: float = 8.0, depth_noise_mm: float = 0.0) -> np.ndarray:
    """Where the crease through ``point`` ends, followed sideways: the cheilion as the lateral end of the lip line.

    Seen along ``rotation``, the crease is the ridge of :func:`anatoface.detect.shade.cavity` (sigma
    ``sigma_mm``): it is picked up at the deepest pixel within 2 mm above or below ``point`` and followed
    column by column towards ``side`` (each column's deepest pixel within ``band_mm`` of the last) while it
    stays at least ``keep`` times as deep as where it was picked up, at most ``reach_mm``.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    point : (3,) float64, mm
        The detected point (a mouth corner).
    rotation : (3, 3) float64
        Rows right, up and towards the viewer (the face's frame).
    side : {-1, 1}
        Follow the crease towards ``-right`` or ``+right`` (``+1`` for the subject's left corner in the
        face's frame, whose right axis points to the subject's left).
    reach_mm, keep, sigma_mm, band_mm, pixels_per_mm : float
        As above; ``keep`` in (0, 1).
    depth_noise_mm : float
        :func:`anatoface.detect.shade.cavity`'s ``depth_noise_mm`` (a range scan's noise), mm.

    Returns
    -------
    (3,) float64, mm
        The crease's last point; ``point`` itself where no crease passes within 2 mm of it.

    Raises
    ------
    InputError
        A non-finite point, a ``side`` other than -1 or 1, a ``keep`` outside (0, 1), a non-positive length.

    Examples
    --------
    >>> x, y = np.meshgrid(np.linspace(-15, 15, 61), np.linspace(-10, 10, 41))
    >>> z = -1.0 * np.exp(-y ** 2 / 0.5) * (np.abs(x) < 6.0)                   # a groove from x = -6 to 6
    >>> v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    >>> i = np.arange(61 * 41).reshape(41, 61)
    >>> f = np.concatenate([np.column_stack([i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()]),
    ...                     np.column_stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()])])
    >>> bool(5.0 < crease_end(v, f, np.array([2.0, 0.5, 0.0]), np.eye(3), 1)[0] < 6.5)
    True
    """
    p = _point(point)
    if side not in (-1, 1):
        raise InputError(f"`side` should be -1 or 1, got {side!r}")
    if not (0.0 < keep < 1.0):
        raise InputError(f"`keep` should be in (0, 1), got {keep!r}")
    _positive(reach_mm=reach_mm, sigma_mm=sigma_mm, band_mm=band_mm, pixels_per_mm=pixels_per_mm)
    size, faces, buf = _view(vertices, faces, p, rotation, reach_mm + 3.0 * sigma_mm, pixels_per_mm)
    c = np.where(buf.mask, cavity(buf, sigma_mm, depth_noise_mm), -np.inf)
    col = row = size // 2
    w, b = max(1, round(2.0 * pixels_per_mm)), max(1, round(band_mm * pixels_per_mm))

    def deepest(r: int, half: int, k: int) -> tuple[int, float]:
        lo, hi = max(0, r - half), min(size, r + half + 1)
        j = lo + int(np.argmax(c[lo:hi, k]))
        return j, float(c[j, k])

    row, start = deepest(row, w, col)
    if not start > 0:
        return p.copy()
    last = (row, col)
    for step in range(1, int(reach_mm * pixels_per_mm) + 1):
        k = col + side * step
        if not 0 <= k < size:
            break
        j, depth = deepest(last[0], b, k)
        if not depth >= keep * start:
            break
        last = (j, k)
    return _lifted(last[1] + 0.5, last[0] + 0.5, buf, vertices, faces, p)
