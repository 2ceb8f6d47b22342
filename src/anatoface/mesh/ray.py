"""Ray casting on triangle meshes: the one ray caster of the package.

:func:`ray_triangle_intersect` tests rays against triangles pairwise (vectorised
Möller–Trumbore, float64); every ray query of the package goes through it.
:class:`MeshRayCaster` finds the first hit of many rays on one mesh with one of two
backends:

``"numpy"``
    Tests each ray only against the triangles whose centroids (of sub-triangles, for big
    ones) lie near it (a :class:`scipy.spatial.cKDTree` over centroids, queried at points
    sampled along the ray), which is exact for rays of bounded length.
``"embree"``
    Intel Embree (the ``embreex`` package of the ``fast`` extra, called as
    ``trimesh.ray.ray_pyembree`` calls it, without importing trimesh) picks the first triangle in float32; the hit is then recomputed on
    that triangle in float64 by :func:`ray_triangle_intersect`, so distances and
    barycentric coordinates are those of the numpy backend. Rays where float64 does not
    confirm Embree's triangle (within about 1e-6 of an edge, or at the distance bounds),
    and rays that start within about 1e-3 of the mesh's size of a triangle (measured
    exactly), are cast again by the numpy backend.

``backend="auto"`` (the default) takes Embree when ``embreex`` is installed. The two
agree hit for hit except for a ray that passes through a vertex or an edge of the mesh
to within float32 precision, which Embree may report as a miss or as a later triangle
(``benchmarks/results_kernels.md`` counts them on the skull and skin; a ray that starts
within 1e-3 of the mesh's size of it goes to numpy, whatever its direction).

References
----------
Möller, T. & Trumbore, B. (1997). Fast, minimum storage ray-triangle intersection.
Journal of Graphics Tools 2(1), 21–28. https://doi.org/10.1080/10867651.1997.10487468

Examples
--------
>>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
>>> hit, t, face, bary = MeshRayCaster(v, np.array([[0, 1, 2]])).cast(
...     np.array([[0.25, 0.25, 1.0]]), np.array([[0.0, 0.0, -1.0]]))
>>> bool(hit[0]), float(t[0]), bary.round(3).tolist()
(True, 1.0, [[0.5, 0.25, 0.25]])
"""

from __future__ import annotations

import functools
import importlib.util
import itertools
from typing import Literal

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import InputError
from .closest import point_triangle_closest, triangle_samples
from .threads import query_workers

#: (ray, candidate triangle) pairs tested per chunk
_CHUNK_PAIRS = 2_000_000
#: a float64 hit this close to ``t_min``/``max_distance`` (relative to the mesh's bounding-box
#: diagonal: about 100 float32 ulps of Embree's scaled coordinates) is re-cast by the numpy backend
_BOUND_REL = 1e-6
#: a ray whose start lies this close to a triangle (relative, as ``_BOUND_REL``: 0.3 mm on a 300 mm head,
#: some ten thousand times Embree's float32 resolution there) is cast by the numpy backend
_NEAR_REL = 1e-3

RayBackend = Literal["auto", "embree", "numpy"]


def embree_available() -> bool:
    """Whether the Embree backend (``pip install anatoface[fast]``: embreex) can be used."""
    return importlib.util.find_spec("embreex") is not None


def ray_triangle_intersect(origins: np.ndarray, directions: np.ndarray, a: np.ndarray, b: np.ndarray,
                           c: np.ndarray, *, eps: float = 1e-12, tol: float = 1e-12
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersect rays with triangles row by row (Möller–Trumbore 1997).

    Parameters
    ----------
    origins, directions : (N, 3) float64
        Ray origins and directions (any length; ``t`` is in units of the direction's length).
    a, b, c : (N, 3) float64
        Triangle corners, one triangle per ray.
    eps : float
        Rays closer than this to parallel with the triangle plane (relative
        determinant) count as missing it.
    tol : float
        Barycentric slack: a hit may lie this far outside the triangle (in barycentric
        units), so that a ray through a shared edge hits at least one of its triangles.

    Returns
    -------
    hit : (N,) bool
        The line meets the triangle (closed triangle: edges count) at any ``t``.
    t : (N,) float64
        Ray parameter of the intersection, ``origin + t * direction`` (NaN without hit).
    bary : (N, 3) float64
        Barycentric coordinates of the intersection with respect to (a, b, c).

    Examples
    --------
    >>> o = np.array([[0.2, 0.2, -1.0]]); d = np.array([[0.0, 0.0, 2.0]])
    >>> a, b, c = np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    >>> hit, t, w = ray_triangle_intersect(o, d, a, b, c)
    >>> bool(hit[0]), float(t[0])
    (True, 0.5)
    """
    e1 = b - a
    e2 = c - a
    pvec = np.cross(directions, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(directions, axis=1)
    ok = np.abs(det) > eps * np.maximum(scale, 1e-300)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = origins - a
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("ij,ij->i", directions, qvec) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    hit = ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol)
    t = np.where(hit, t, np.nan)
    bary = np.stack([1 - u - v, u, v], axis=1)
    return hit, t, bary


class _EmbreeScene:
    """An Embree scene of one mesh, scaled as ``trimesh.ray.ray_pyembree`` scales it.

    embreex is called directly: the same float32 scene and rays as trimesh 4–5's
    ``RayMeshIntersector(...).intersects_first`` (vertices shifted to the bounding box's
    minimum and scaled to a diagonal of 100, directions unitised in float32), without
    importing trimesh, which costs about a second per process.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        used = vertices[np.unique(faces)] if len(faces) else vertices
        diag = float(np.sqrt((np.ptp(used, axis=0) ** 2).sum())) if len(used) else 0.0
        self.scale = 100.0 / diag if diag >= 1e-13 else 100.0
        self.origin = vertices.min(axis=0)
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=((vertices - self.origin) * self.scale).astype(np.float32),
                     indices=faces.astype(np.int32))

    def first(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N,) int64: the first triangle each ray hits in float32, -1 for none."""
        o32 = np.asarray(origins, dtype=np.float32)
        d32 = np.asarray(directions, dtype=np.float32)
        norm = np.sqrt(np.dot(d32 * d32, np.ones(3)))
        valid = norm > 1e-13
        norm[valid] **= -1
        unit = (d32 * norm[:, None]).astype(np.float32)
        scaled = ((o32.astype(np.float64) - self.origin) * self.scale).astype(np.float32)
        return np.asarray(self.scene.run(scaled, unit), dtype=np.int64)


class MeshRayCaster:
    """First-hit ray queries on one triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    backend : {'auto', 'embree', 'numpy'}
        ``'embree'`` needs the ``embreex`` package (the ``fast`` extra); ``'auto'`` takes it
        when installed, else ``'numpy'``. Both give the same hits (module docstring).

    Notes
    -----
    The numpy backend: each triangle stands in the tree as its centroid, or as the centroids of a regular
    subdivision when it is over 1.5× the median size (:func:`anatoface.mesh.closest.triangle_samples`),
    so that a few big triangles (a warped skull's rim) do not widen every query ball.
    A triangle hit at ray point ``p`` has a sample within ``radius`` (the largest
    sample-to-corner distance) of ``p``, so querying samples within ``radius + step / 2``
    of points taken every ``step`` along the ray finds every triangle the ray segment can hit.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, backend: RayBackend = "auto") -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise InputError(f"`vertices` should have shape (V, 3), shape is {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise InputError(f"`faces` should have shape (F, 3) with F > 0, shape is {self.faces.shape}")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise InputError(f"`faces` index vertices 0..{len(self.vertices) - 1}, "
                             f"range is {self.faces.min()}..{self.faces.max()}")
        if backend not in ("auto", "embree", "numpy"):
            raise InputError(f"`backend` should be one of 'auto', 'embree', 'numpy', got {backend!r}")
        if backend == "embree" and not embree_available():
            raise InputError("backend='embree' needs the embreex package: pip install 'anatoface[fast]'")
        self.backend: Literal["embree", "numpy"] = (
            "embree" if backend == "embree" or (backend == "auto" and embree_available()) else "numpy")
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        self.diagonal = float(np.linalg.norm(hi - lo))

    @functools.cached_property
    def _samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return triangle_samples(self.vertices, self.faces)

    @property
    def samples(self) -> np.ndarray:
        """(S, 3) float64, mm: the points standing for the triangles in the numpy backend's tree."""
        return self._samples[0]

    @property
    def owner(self) -> np.ndarray:
        """(S,) int64: the triangle of each sample."""
        return self._samples[1]

    @property
    def sample_radius(self) -> np.ndarray:
        """(S,) float64, mm: the largest distance from a sample to a corner of its (sub-)triangle."""
        return self._samples[2]

    @functools.cached_property
    def radius(self) -> float:
        """The largest sample radius, mm."""
        return float(self.sample_radius.max())

    @functools.cached_property
    def tree(self) -> cKDTree:
        """k-d tree over :attr:`samples` (unbalanced, uncompacted: it builds in half the time, and its ball
        queries, whose answers are sets, run as fast)."""
        return cKDTree(self.samples, balanced_tree=False, compact_nodes=False)

    @functools.cached_property
    def _embree(self) -> _EmbreeScene:
        return _EmbreeScene(self.vertices, self.faces)

    def cast(self, origins: np.ndarray, directions: np.ndarray, *, max_distance: float | None = None,
             t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """First intersection of each ray with the mesh.

        Parameters
        ----------
        origins : (N, 3) float64, mm
        directions : (N, 3) float64
            Ray directions (normalised internally).
        max_distance : float, optional, mm
            Only hits with ``t_min <= t <= max_distance`` count (default: the length of
            the mesh's bounding-box diagonal plus the farthest origin's distance to it).
        t_min : float, mm
            Smallest accepted distance (e.g. a small positive value to leave the
            surface a ray starts on).

        Returns
        -------
        hit : (N,) bool
        t : (N,) float64, mm
            Distance along the unit direction (NaN without hit).
        face : (N,) int64
            Hit triangle (-1 without hit).
        bary : (N, 3) float64
            Barycentric coordinates of the hit in that triangle (NaN without hit).
        """
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise InputError(f"`origins` and `directions` should both have shape (N, 3), shapes are "
                             f"{o.shape}, {d.shape}")
        nrm = np.linalg.norm(d, axis=1)
        if not (np.isfinite(o).all() and np.isfinite(d).all()) or (nrm <= 0).any():
            raise InputError("`origins`/`directions` must be finite and directions non-zero")
        d = d / nrm[:, None]
        n = len(o)
        if max_distance is None:
            centre = 0.5 * (self.vertices.min(axis=0) + self.vertices.max(axis=0))
            max_distance = self.diagonal + float(np.linalg.norm(o - centre, axis=1).max(initial=0.0))
        if not max_distance > t_min:
            raise InputError(f"`max_distance` ({max_distance}) should exceed `t_min` ({t_min})")
        if self.backend == "embree" and n:
            return self._cast_embree(o, d, float(max_distance), float(t_min))
        return self._cast_numpy(o, d, float(max_distance), float(t_min))

    def _cast_embree(self, o: np.ndarray, d: np.ndarray, max_distance: float, t_min: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Embree's first triangle, confirmed in float64; the doubtful rays through numpy."""
        n = len(o)
        bound = _BOUND_REL * max(self.diagonal, float(np.abs(o).max(initial=0.0)))
        # start a little before t_min, so that a surface at t_min is seen, and sent to numpy below
        face = self._embree.first(o + (t_min - bound) * d, d)
        t = np.full(n, np.nan)
        w = np.full((n, 3), np.nan)
        r = np.flatnonzero(face >= 0)
        tri = self.faces[face[r]]
        hit, tr, wr = ray_triangle_intersect(o[r], d[r], self.vertices[tri[:, 0]], self.vertices[tri[:, 1]],
                                             self.vertices[tri[:, 2]])
        sure_hit = hit & (tr >= t_min + bound) & (tr <= max_distance - bound)
        sure_miss = hit & (tr > max_distance + bound)      # the first hit lies beyond the bound
        doubt = r[~(sure_hit | sure_miss)]
        # a ray that starts on the surface (within _NEAR_REL of the scale of a triangle) may start on a
        # triangle Embree does not see in float32, and miss it or report a later one: those rays go to numpy too
        near = self._near_surface(o + t_min * d, _NEAR_REL / _BOUND_REL * bound)
        doubt = np.union1d(doubt, np.flatnonzero(near))
        sure_hit &= ~near[r]
        keep = sure_hit
        t[r[keep]] = tr[keep]
        w[r[keep]] = np.clip(wr[keep], 0.0, 1.0) / np.clip(wr[keep], 0.0, 1.0).sum(axis=1, keepdims=True)
        face[r[~keep]] = -1
        if len(doubt):
            h2, t2, f2, w2 = self._cast_numpy(o[doubt], d[doubt], max_distance, t_min)
            t[doubt], face[doubt], w[doubt] = t2, f2, w2
        return face >= 0, t, face, w

    def _near_surface(self, points: np.ndarray, reach: float) -> np.ndarray:
        """(N,) bool: points within ``reach`` (mm) of a triangle, exactly (float64 closest points).

        The nearest sample prefilters (a triangle within ``reach`` has a sample within
        ``radius + reach``); the triangles of the samples in reach are then measured.
        """
        dist, _ = self.tree.query(points, distance_upper_bound=self.radius + reach, workers=query_workers(len(points)))
        out = np.zeros(len(points), dtype=bool)
        cand = np.flatnonzero(np.isfinite(dist))
        if len(cand) == 0:
            return out
        p = points[cand]
        balls = self.tree.query_ball_point(p, self.radius + reach, workers=query_workers(len(p)))
        lens = np.fromiter(map(len, balls), dtype=np.int64, count=len(balls))
        pt = np.repeat(np.arange(len(p)), lens)
        smp = np.fromiter(itertools.chain.from_iterable(balls), dtype=np.int64, count=int(lens.sum()))
        close = np.linalg.norm(self.samples[smp] - p[pt], axis=1) <= self.sample_radius[smp] + reach
        pt, tri = pt[close], self.faces[self.owner[smp[close]]]  # a split triangle may come more than once
        q, _ = point_triangle_closest(p[pt], self.vertices[tri[:, 0]], self.vertices[tri[:, 1]],
                                      self.vertices[tri[:, 2]])
        out[cand[pt[np.linalg.norm(q - p[pt], axis=1) <= reach]]] = True
        return out

    def _cast_numpy(self, o: np.ndarray, d: np.ndarray, max_distance: float, t_min: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The k-d tree candidate search (exact in float64)."""
        n = len(o)
        step = max(self.radius, (max_distance - t_min) / 512.0)
        ns = int(np.ceil((max_distance - t_min) / step)) + 1
        s = t_min + np.linspace(0.0, max_distance - t_min, ns)
        best_t = np.full(n, np.inf)
        best_f = np.full(n, -1, dtype=np.int64)
        best_w = np.full((n, 3), np.nan)
        rays_per_chunk = max(1, _CHUNK_PAIRS // (ns * 8))
        for lo in range(0, n, rays_per_chunk):
            idx = np.arange(lo, min(n, lo + rays_per_chunk))
            pts = (o[idx, None, :] + s[None, :, None] * d[idx, None, :]).reshape(-1, 3)
            near = self.tree.query_ball_point(pts, self.radius + 0.5 * step, workers=query_workers(len(pts)))
            # the lists flattened in C (map, chain), not element by element in Python
            lens = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
            total = int(lens.sum())
            if total == 0:
                continue
            ray_of_pt = np.repeat(idx, ns)
            pt_of_pair = np.repeat(np.arange(len(pts)), lens)
            rr = ray_of_pt[pt_of_pair]
            smp = np.fromiter(itertools.chain.from_iterable(near), dtype=np.int64, count=total)
            # keep samples whose own (sub-)triangle reaches the stretch of ray around the point
            close = (np.linalg.norm(self.samples[smp] - pts[pt_of_pair], axis=1)
                     <= self.sample_radius[smp] + 0.5 * step)
            rr, ff = rr[close], self.owner[smp[close]]
            if len(rr) == 0:
                continue
            # drop duplicate (ray, triangle) pairs from overlapping sample balls
            dedup = sp.csr_matrix((np.ones(len(rr), dtype=np.int32), (rr - lo, ff)),  # int8 could wrap to 0 at 256
                                  shape=(len(idx), len(self.faces)))
            dedup.sum_duplicates()
            r_loc, ff = dedup.nonzero()
            rr = r_loc.astype(np.int64) + lo
            ff = ff.astype(np.int64)
            tri = self.faces[ff]
            hit, t, w = ray_triangle_intersect(o[rr], d[rr], self.vertices[tri[:, 0]],
                                               self.vertices[tri[:, 1]], self.vertices[tri[:, 2]])
            good = hit & (t >= t_min) & (t <= max_distance)
            if not good.any():
                continue
            rr, ff, t, w = rr[good], ff[good], t[good], w[good]
            order = np.lexsort((t, rr))
            rr, ff, t, w = rr[order], ff[order], t[order], w[order]
            first = np.ones(len(rr), dtype=bool)
            first[1:] = rr[1:] != rr[:-1]
            r1 = rr[first]
            best_t[r1] = t[first]
            best_f[r1] = ff[first]
            best_w[r1] = np.clip(w[first], 0.0, 1.0) / np.clip(w[first], 0.0, 1.0).sum(axis=1, keepdims=True)
        hit = best_f >= 0
        best_t[~hit] = np.nan
        return hit, best_t, best_f, best_w
