"""How open a surface is to the outside: the share of view directions that see each vertex."""

from __future__ import annotations

import numpy as np

from .geometry import face_areas, vertex_normals

#: largest z-buffer (pixels) :func:`openness` builds (about 400 MB of float64)
_MAX_PIXELS = 50_000_000


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice).

    Parameters
    ----------
    n : int
        Number of directions (≥ 1).

    Returns
    -------
    (n, 3) float64

    Examples
    --------
    >>> d = fibonacci_directions(100)
    >>> d.shape, bool(np.allclose(np.linalg.norm(d, axis=1), 1.0)), bool(np.abs(d.mean(axis=0)).max() < 0.02)
    ((100, 3), True, True)
    """
    if int(n) < 1:
        raise ValueError(f"need at least one direction, got {n!r}")
    i = np.arange(int(n)) + 0.5
    polar = np.arccos(1.0 - 2.0 * i / n)
    azimuth = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1)


def openness(vertices: np.ndarray, faces: np.ndarray, *, normals: np.ndarray | None = None,
             directions: int | np.ndarray = 48, pixel_mm: float = 1.0, samples_per_pixel: float = 6.0,
             min_cos: float = 0.5, seed: int = 0) -> np.ndarray:
    """Share of the view directions facing each vertex from which the vertex is not hidden.

    For each direction ``u`` (a parallel projection, as from a distant camera) the surface is
    splatted into a z-buffer of ``pixel_mm`` pixels from random points on its triangles
    (``samples_per_pixel`` per pixel of surface, by area). A vertex faces ``u`` when its normal
    is within ``arccos(min_cos)`` of it; it is seen from ``u`` unless the surface in its pixel
    lies nearer the camera by more than a tolerance (half a pixel plus 1.5 pixels per unit of
    slope, so that a tilted surface does not hide itself). The outside of a convex surface
    has openness 1; the inside of a deep pocket (a nostril, a closed mouth's lips where they
    touch) has openness near 0: no range scanner, from any side, sees it.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    normals : (V, 3) float64, optional
        Unit outward vertex normals (default: area-weighted from ``faces``).
    directions : int or (D, 3) float64
        Number of evenly spread directions (:func:`fibonacci_directions`), or the directions.
    pixel_mm : float, mm
        Z-buffer pixel size: pockets narrower than a few pixels are not resolved.
    samples_per_pixel : float
        Surface sampling density, in points per pixel area.
    min_cos : float
        A vertex faces a direction when ``normal · u ≥ min_cos`` (0 < min_cos ≤ 1).
    seed : int
        Seed of the surface sampling (the result is deterministic for a given seed).

    Returns
    -------
    (V,) float64
        In [0, 1]; 0 for vertices that face none of the directions (a zero normal).

    Raises
    ------
    ValueError
        Shapes that do not match, a non-positive ``pixel_mm``, ``samples_per_pixel`` or ``min_cos``,
        directions that are not non-zero 3-vectors, or a mesh too large for ``pixel_mm``
        (over :data:`_MAX_PIXELS` pixels in one view).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"vertices and faces should be (V, 3) and (F, 3), shapes are {v.shape} and {f.shape}")
    if not (pixel_mm > 0 and samples_per_pixel > 0 and 0 < min_cos <= 1):
        raise ValueError("pixel_mm and samples_per_pixel should be positive and 0 < min_cos <= 1, got "
                         f"{pixel_mm!r}, {samples_per_pixel!r}, {min_cos!r}")
    n = vertex_normals(v, f) if normals is None else np.asarray(normals, dtype=np.float64)
    if n.shape != v.shape:
        raise ValueError(f"normals should have shape {v.shape}, shape is {n.shape}")
    dirs = fibonacci_directions(directions) if np.ndim(directions) == 0 else np.asarray(directions, np.float64)
    if dirs.ndim != 2 or dirs.shape[1] != 3 or not (np.isfinite(dirs).all() and (np.linalg.norm(dirs, axis=1) > 0).all()):
        raise ValueError(f"directions should be a count or a (D, 3) array of non-zero vectors, got shape {dirs.shape}")
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    if len(v) == 0 or len(f) == 0:
        return np.zeros(len(v))
    rng = np.random.default_rng(seed)
    area = face_areas(v, f)
    total = float(area.sum())
    diagonal = float(np.linalg.norm(np.ptp(v, axis=0)))
    m = max(1, int(np.ceil(samples_per_pixel * total / pixel_mm ** 2)))
    if (diagonal / pixel_mm) ** 2 > _MAX_PIXELS or m > _MAX_PIXELS:
        raise ValueError(f"a mesh of {diagonal:.4g} mm across and {total:.4g} mm² needs too many pixels of "
                         f"{pixel_mm} mm; use a larger pixel_mm")
    tri = rng.choice(len(f), size=m, p=area / total) if total > 0 else rng.integers(0, len(f), m)
    r1, r2 = rng.random(m), rng.random(m)
    s = np.sqrt(r1)
    w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    pts = np.einsum("ij,ijk->ik", w, v[f[tri]])
    seen = np.zeros(len(v))
    facing = np.zeros(len(v))
    for u in dirs:
        # a frame (a, b) across the direction: pixel coordinates
        a = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(u, a)
        grid_s = np.floor(np.stack([pts @ a, pts @ b], axis=1) / pixel_mm).astype(np.int64)
        grid_v = np.floor(np.stack([v @ a, v @ b], axis=1) / pixel_mm).astype(np.int64)
        lo = np.minimum(grid_s.min(axis=0), grid_v.min(axis=0))
        grid_s -= lo
        grid_v -= lo
        width = int(max(grid_s[:, 0].max(), grid_v[:, 0].max())) + 1
        height = int(max(grid_s[:, 1].max(), grid_v[:, 1].max())) + 1
        zbuf = np.full(width * height, -np.inf)  # depth along u: larger is nearer the camera
        np.maximum.at(zbuf, grid_s[:, 1] * width + grid_s[:, 0], pts @ u)
        c = n @ u
        faces_u = c >= min_cos
        slope = np.sqrt(np.maximum(1.0 - c * c, 0.0)) / np.maximum(c, min_cos)
        tol = pixel_mm * (0.5 + 1.5 * slope)
        hidden = zbuf[grid_v[:, 1] * width + grid_v[:, 0]] > v @ u + tol
        seen += faces_u & ~hidden
        facing += faces_u
    return np.divide(seen, facing, out=np.zeros(len(v)), where=facing > 0)


__all__ = ["fibonacci_directions", "openness"]
