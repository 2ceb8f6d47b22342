"""A virtual structured-light / laser range scanner (Minolta VIVID 900 style).

Each view is a pinhole range camera (default 640 × 480 pixels, wide lens: about
333 × 250 mm at 600 mm) that casts one ray per pixel and records the first surface hit
(true occlusion: a numpy z-buffer rasteriser that intersects each pixel ray exactly
with every triangle whose screen bounding box covers the pixel, by the package's one
Möller–Trumbore kernel, :func:`anatoface.mesh.ray.ray_triangle_intersect`).
The returns are then degraded the way a real scanner degrades them:

* **grazing-angle dropout** — a return whose incidence angle (between the ray and the
  surface normal) exceeds ``grazing_dropout_deg[0]`` is dropped with a probability
  rising linearly to 1 at ``grazing_dropout_deg[1]`` (back faces are always dropped);
* **range noise** along the ray, Gaussian with a standard deviation growing linearly
  from ``noise_mm[0]`` at normal incidence to ``noise_mm[1]`` at the dropout angle;
* **holes** — ``holes`` random discs (3D radius drawn from ``hole_radius_mm``) centred
  on random surface returns are cut out of every view (missing data from dark or
  specular patches);
* the scanner software triangulates the range image: neighbouring pixels are joined
  when every edge of the triangle is shorter than ``max_edge_px`` pixel footprints
  (depth discontinuities stay open), and isolated returns are removed.

Several views (e.g. front and ±45° yaw, as a turntable or a multi-scanner rig) are
concatenated without merging, so they overlap as real multi-view scans do. Every
point keeps its ground truth: the source triangle and barycentric coordinates of the
noise-free hit.

References
----------
Möller, T., Trumbore, B. (1997). Fast, minimum storage ray-triangle intersection.
Journal of Graphics Tools 2(1), 21–28. doi:10.1080/10867651.1997.10487468
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import check_mesh, vertex_normals
from ..mesh.grid import grid_triangles
from ..mesh.ray import ray_triangle_intersect

#: candidate (triangle, pixel) pairs processed per chunk of the rasteriser
_CHUNK = 1_500_000


@dataclass(frozen=True, eq=False)
class CameraPose:
    """A pinhole range camera.

    Attributes
    ----------
    position : (3,) float64, mm
        Centre of projection.
    rotation : (3, 3) float64
        World-to-camera rotation; its rows are the camera's right, up and backward
        axes in world coordinates (the camera looks along minus its third row).
    """

    position: np.ndarray
    rotation: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=np.float64)
        r = np.asarray(self.rotation, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise InputError(f"position should be a finite (3,) array, got shape {p.shape}")
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
            raise InputError("rotation should be a (3, 3) orthonormal matrix")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "rotation", r)

    @property
    def forward(self) -> np.ndarray:
        """Viewing direction, (3,) unit vector in world coordinates."""
        return -self.rotation[2]


def look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)) -> CameraPose:
    """Camera at ``position`` (mm) looking at ``target`` (mm) with ``up`` roughly up."""
    position = np.asarray(position, dtype=np.float64)
    back = position - np.asarray(target, dtype=np.float64)
    n = np.linalg.norm(back)
    if n == 0:
        raise InputError("camera position and target coincide")
    back /= n
    right = np.cross(np.asarray(up, dtype=np.float64), back)
    if np.linalg.norm(right) < 1e-9:
        raise InputError("up vector is parallel to the viewing direction")
    right /= np.linalg.norm(right)
    return CameraPose(position, np.stack([right, np.cross(back, right), back]))


def orbit_pose(yaw_deg: float, *, target: np.ndarray, distance_mm: float, pitch_deg: float = 0.0
               ) -> CameraPose:
    """Camera on a sphere around ``target``: yaw about +y (0 = in front, on +z), pitch up.

    Positive yaw moves the camera towards +x (the subject's left).
    """
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    d = np.array([np.sin(a) * np.cos(b), np.sin(b), np.cos(a) * np.cos(b)])
    return look_at(np.asarray(target, dtype=np.float64) + distance_mm * d, target)


def default_yaws(views: int) -> list[float]:
    """Yaw angles (degrees) for ``views`` viewpoints: 0; ±30; 0 and ±45; else spread over ±45."""
    if views == 1:
        return [0.0]
    if views == 2:
        return [-30.0, 30.0]
    if views == 3:
        return [0.0, -45.0, 45.0]
    return list(np.linspace(-45.0, 45.0, views))


@dataclass(frozen=True, eq=False)
class RangeImage:
    """Raw first hits of one view (before dropout, noise and holes).

    Attributes
    ----------
    depth : (H, W) float64, mm
        Distance along the ray to the first hit (inf where the ray misses).
    face : (H, W) int64
        Hit triangle (-1 where none).
    bary : (H, W, 3) float64
        Barycentric coordinates of the hit in that triangle.
    directions : (H, W, 3) float64
        Unit ray directions in world coordinates.
    camera : CameraPose
    """

    depth: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    directions: np.ndarray
    camera: CameraPose


@dataclass(frozen=True, eq=False)
class VirtualScan:
    """A simulated range scan with per-point ground truth.

    Attributes
    ----------
    points : (N, 3) float64, mm
        Measured (noisy) points.
    normals : (N, 3) float64
        Unit normals estimated from the range-image triangulation (as scanner software does).
    faces : (M, 3) int64
        Range-image triangles, oriented towards their camera.
    source_face : (N,) int64
        Triangle of the scanned mesh each point came from.
    barycentric : (N, 3) float64
        Barycentric coordinates of the noise-free hit in ``source_face``.
    true_points : (N, 3) float64, mm
        Noise-free hit positions.
    view : (N,) int64
        Index of the view (camera) of each point.
    cameras : tuple of CameraPose
    """

    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    source_face: np.ndarray
    barycentric: np.ndarray
    true_points: np.ndarray
    view: np.ndarray
    cameras: tuple[CameraPose, ...]

    def __post_init__(self) -> None:
        n = len(self.points)
        for name in ("normals", "barycentric", "true_points"):
            if getattr(self, name).shape != (n, 3):
                raise InputError(f"{name} should have shape ({n}, 3)")
        for name in ("source_face", "view"):
            if getattr(self, name).shape != (n,):
                raise InputError(f"{name} should have shape ({n},)")

    @property
    def n_points(self) -> int:
        """Number of points."""
        return len(self.points)


def _focal(resolution: tuple[int, int], fov_deg: float) -> float:
    return 0.5 * resolution[0] / np.tan(np.radians(fov_deg) / 2)


def _ray_directions(camera: CameraPose, resolution: tuple[int, int], f: float) -> np.ndarray:
    w, h = resolution
    jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    d_cam = np.stack([(jj + 0.5 - w / 2) / f, -(ii + 0.5 - h / 2) / f, -np.ones_like(jj)], axis=-1)
    d_cam /= np.linalg.norm(d_cam, axis=-1, keepdims=True)
    return d_cam @ camera.rotation  # rows: R^T d


def cast_rays(vertices: np.ndarray, faces: np.ndarray, camera: CameraPose, *,
              resolution: tuple[int, int] = (640, 480), fov_deg: float = 31.0) -> RangeImage:
    """First hit of every pixel ray (exact ray casting with a rasterised candidate set).

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    camera : CameraPose
    resolution : (int, int)
        Image width and height in pixels.
    fov_deg : float
        Horizontal field of view, degrees.

    Returns
    -------
    RangeImage
    """
    w, h = (int(resolution[0]), int(resolution[1]))
    f = _focal((w, h), fov_deg)
    dirs = _ray_directions(camera, (w, h), f)
    flat_dirs = dirs.reshape(-1, 3)
    c = camera.position
    cam = (vertices - c) @ camera.rotation.T
    z = -cam[:, 2]
    near = 1e-3
    with np.errstate(divide="ignore", invalid="ignore"):
        u = f * cam[:, 0] / z + w / 2 - 0.5
        v = -f * cam[:, 1] / z + h / 2 - 0.5
    tri_ok = (z[faces] > near).all(axis=1)
    fu, fv = u[faces], v[faces]
    j0 = np.ceil(fu.min(axis=1)).clip(0, w)
    j1 = np.floor(fu.max(axis=1)).clip(-1, w - 1)
    i0 = np.ceil(fv.min(axis=1)).clip(0, h)
    i1 = np.floor(fv.max(axis=1)).clip(-1, h - 1)
    nw = (j1 - j0 + 1).clip(0)
    nh = (i1 - i0 + 1).clip(0)
    nw[~tri_ok] = 0
    counts = (nw * nh).astype(np.int64)
    tris = np.flatnonzero(counts > 0)
    j0, i0, nw = j0.astype(np.int64), i0.astype(np.int64), nw.astype(np.int64)

    a, b, cc = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]

    zbuf = np.full(w * h, np.inf)
    fbuf = np.full(w * h, -1, dtype=np.int64)
    bbuf = np.zeros((w * h, 2))
    csum = np.cumsum(counts[tris])
    start = 0
    while start < len(tris):
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + _CHUNK, side="right"))
        stop = max(stop, start + 1)
        t_ids = tris[start:stop]
        cnt = counts[t_ids]
        tri = np.repeat(t_ids, cnt)
        local = np.arange(len(tri)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        col = j0[tri] + local % nw[tri]
        row = i0[tri] + local // nw[tri]
        pix = row * w + col
        ok, t, bw = ray_triangle_intersect(np.broadcast_to(c, (len(pix), 3)), flat_dirs[pix], a[tri], b[tri],
                                           cc[tri], tol=1e-9)
        ok &= t > 0
        bu, bv = bw[:, 1], bw[:, 2]
        if ok.any():
            pix, t, tri, bu, bv = pix[ok], t[ok], tri[ok], bu[ok], bv[ok]
            order = np.argsort(t, kind="stable")
            _, first = np.unique(pix[order], return_index=True)
            win = order[first]
            pw = pix[win]
            better = t[win] < zbuf[pw]
            win, pw = win[better], pw[better]
            zbuf[pw] = t[win]
            fbuf[pw] = tri[win]
            bbuf[pw, 0] = bu[win]
            bbuf[pw, 1] = bv[win]
        start = stop
    bary = np.stack([1 - bbuf[:, 0] - bbuf[:, 1], bbuf[:, 0], bbuf[:, 1]], axis=1)
    bary[fbuf < 0] = 0
    return RangeImage(zbuf.reshape(h, w), fbuf.reshape(h, w), bary.reshape(h, w, 3), dirs, camera)


def _pair(x, name: str) -> tuple[float, float]:
    lo, hi = (float(x), float(x)) if np.isscalar(x) else (float(x[0]), float(x[1]))
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0 or hi < lo:
        raise InputError(f"{name} should be a number >= 0 or a (low, high) pair, got {x!r}")
    return lo, hi


def _grid_faces(index: np.ndarray, depth: np.ndarray, pixel_angle: float, max_edge_px: float,
                points: np.ndarray) -> np.ndarray:
    """Triangulate the valid pixels of a range image.

    ``index`` (H, W) is the point index per pixel (-1 where invalid), ``depth`` (N,) the
    range of each point (mm), ``pixel_angle`` the angular size of a pixel (rad).
    """
    return grid_triangles(index, points, max_edge=max_edge_px * pixel_angle * np.asarray(depth, dtype=np.float64),
                          three_corner_quads=False)


def scan_mesh(vertices: np.ndarray, faces: np.ndarray, *,
              views: int | Sequence[float | CameraPose] = 1,
              resolution: tuple[int, int] = (640, 480),
              fov_deg: float = 31.0,
              distance_mm: float = 600.0,
              target_mm: np.ndarray | None = None,
              noise_mm: float | tuple[float, float] = (0.1, 0.3),
              grazing_dropout_deg: float | tuple[float, float] | None = (70.0, 80.0),
              holes: int = 0,
              hole_radius_mm: float | tuple[float, float] = (3.0, 10.0),
              max_edge_px: float = 5.0,
              keep_isolated: bool = False,
              rng: np.random.Generator | int | None = None) -> VirtualScan:
    """Scan a triangle mesh with a virtual range scanner.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    views : int or sequence of float or CameraPose
        Number of viewpoints (1: front; 2: ±30° yaw; 3: front and ±45° yaw), or explicit
        yaw angles in degrees (orbit around ``target_mm`` at ``distance_mm``) and/or camera poses.
    resolution : (int, int)
        Range image width and height, pixels (points per view ≤ width × height).
    fov_deg : float
        Horizontal field of view, degrees (31° ≈ VIVID 900 wide lens).
    distance_mm : float
        Camera distance from ``target_mm`` for orbit views, mm.
    target_mm : (3,) float64, optional
        Point the orbit cameras look at; default the centre of the mesh's bounding box.
    noise_mm : float or (float, float)
        Standard deviation of the range noise along the ray, mm: at normal incidence and
        at the dropout angle (linear in the incidence angle in between).
    grazing_dropout_deg : float or (float, float) or None
        Incidence angles (degrees) where dropout starts and where it is certain; a single
        value is a hard cut; ``None`` keeps every front-facing return.
    holes : int
        Number of random circular holes cut into the scan.
    hole_radius_mm : float or (float, float)
        Hole radius (or uniform range of radii), mm.
    max_edge_px : float
        Range-image triangles with an edge longer than this many pixel footprints are not
        made (depth discontinuities, grazing surfaces).
    keep_isolated : bool
        Keep returns that are in no triangle (their normal then faces the camera).
    rng : numpy.random.Generator or int or None
        Source of noise, dropout and holes.

    Returns
    -------
    VirtualScan

    Examples
    --------
    >>> v = np.array([[-50., -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]])
    >>> f = np.array([[0, 1, 2], [0, 2, 3]])
    >>> s = scan_mesh(v, f, resolution=(64, 48), noise_mm=0.0, rng=0)
    >>> s.points.shape[1], bool(np.allclose(s.points[:, 2], 0))
    (3, True)
    """
    vertices, faces = check_mesh(vertices, faces, name="mesh")
    if len(faces) == 0:
        raise InputError("mesh has no faces to scan")
    w, h = (int(resolution[0]), int(resolution[1]))
    if w < 2 or h < 2:
        raise InputError(f"resolution should be at least (2, 2), got {resolution}")
    if not 0 < fov_deg < 179:
        raise InputError(f"fov_deg should be in (0, 179), got {fov_deg}")
    if not distance_mm > 0:
        raise InputError(f"distance_mm should be > 0, got {distance_mm}")
    if holes < 0:
        raise InputError(f"holes should be >= 0, got {holes}")
    if not max_edge_px > 0:
        raise InputError(f"max_edge_px should be > 0, got {max_edge_px}")
    n_lo, n_hi = _pair(noise_mm, "noise_mm")
    r_lo, r_hi = _pair(hole_radius_mm, "hole_radius_mm")
    if grazing_dropout_deg is None:
        g_lo, g_hi = 90.0, 90.0
    else:
        g_lo, g_hi = _pair(grazing_dropout_deg, "grazing_dropout_deg")
        if g_hi > 90:
            raise InputError(f"grazing_dropout_deg should be <= 90, got {grazing_dropout_deg!r}")
    rng = np.random.default_rng(rng)

    if target_mm is None:
        used = vertices[np.unique(faces)]
        target_mm = 0.5 * (used.min(axis=0) + used.max(axis=0))
    target_mm = np.asarray(target_mm, dtype=np.float64)
    if isinstance(views, (int, np.integer)):
        if views < 1:
            raise InputError(f"views should be >= 1, got {views}")
        views = default_yaws(int(views))
    cameras = tuple(v if isinstance(v, CameraPose) else
                    orbit_pose(float(v), target=target_mm, distance_mm=distance_mm) for v in views)
    if not cameras:
        raise InputError("views is empty")

    vn = vertex_normals(vertices, faces)
    f = _focal((w, h), fov_deg)
    per_view = []
    for k, cam in enumerate(cameras):
        ri = cast_rays(vertices, faces, cam, resolution=(w, h), fov_deg=fov_deg)
        hit = ri.face.ravel() >= 0
        pix = np.flatnonzero(hit)
        face = ri.face.ravel()[pix]
        bary = ri.bary.reshape(-1, 3)[pix]
        d = ri.directions.reshape(-1, 3)[pix]
        t = ri.depth.ravel()[pix]
        n = np.einsum("ij,ijk->ik", bary, vn[faces[face]])
        n /= np.linalg.norm(n, axis=1, keepdims=True).clip(1e-12)
        cos_inc = -np.einsum("ij,ij->i", d, n)
        theta = np.degrees(np.arccos(np.clip(cos_inc, -1, 1)))
        if g_hi > g_lo:
            p_drop = np.clip((theta - g_lo) / (g_hi - g_lo), 0, 1)
        else:
            p_drop = (theta > g_lo).astype(np.float64)
        p_drop[cos_inc <= 0] = 1.0
        keep = rng.random(len(pix)) >= p_drop
        pix, face, bary, d, t, theta = pix[keep], face[keep], bary[keep], d[keep], t[keep], theta[keep]
        sigma = n_lo + (n_hi - n_lo) * np.clip(theta / max(g_hi, 1e-9), 0, 1)
        true_p = cam.position + t[:, None] * d
        t_noisy = t + sigma * rng.standard_normal(len(t))
        per_view.append(dict(pix=pix, face=face, bary=bary, d=d, t=t_noisy, true=true_p,
                             pts=cam.position + t_noisy[:, None] * d, view=k))

    if holes:
        allp = np.concatenate([pv["true"] for pv in per_view])
        if len(allp):
            centres = allp[rng.integers(0, len(allp), holes)]
            radii = rng.uniform(r_lo, r_hi, holes) if r_hi > r_lo else np.full(holes, r_lo)
            for pv in per_view:
                if not len(pv["true"]):
                    continue
                tree = cKDTree(pv["true"])
                drop = np.zeros(len(pv["true"]), dtype=bool)
                hit = tree.query_ball_point(centres, radii)
                idx = np.concatenate([np.asarray(h, dtype=np.int64) for h in hit])
                drop[idx] = True
                for key in ("pix", "face", "bary", "d", "t", "true", "pts"):
                    pv[key] = pv[key][~drop]

    out_pts, out_faces, out_src, out_bary, out_true, out_view, out_dirs = [], [], [], [], [], [], []
    offset = 0
    for pv in per_view:
        index = np.full(w * h, -1, dtype=np.int64)
        index[pv["pix"]] = np.arange(len(pv["pix"]))
        tri = _grid_faces(index.reshape(h, w), pv["t"], 1.0 / f, max_edge_px, pv["pts"])
        keep = np.ones(len(pv["pix"]), dtype=bool)
        if not keep_isolated:
            keep = np.zeros(len(pv["pix"]), dtype=bool)
            keep[tri.ravel()] = True
            remap = np.cumsum(keep) - 1
            tri = remap[tri]
        out_faces.append(tri + offset)
        out_pts.append(pv["pts"][keep])
        out_src.append(pv["face"][keep])
        out_bary.append(pv["bary"][keep])
        out_true.append(pv["true"][keep])
        out_dirs.append(pv["d"][keep])
        out_view.append(np.full(int(keep.sum()), pv["view"], dtype=np.int64))
        offset += int(keep.sum())

    pts = np.concatenate(out_pts) if out_pts else np.zeros((0, 3))
    tri = np.concatenate(out_faces).astype(np.int64)
    dirs = np.concatenate(out_dirs)
    normals = vertex_normals(pts, tri) if len(tri) else np.zeros_like(pts)
    bad = np.linalg.norm(normals, axis=1) < 0.5
    normals[bad] = -dirs[bad]
    return VirtualScan(pts, normals, tri, np.concatenate(out_src).astype(np.int64),
                       np.concatenate(out_bary), np.concatenate(out_true),
                       np.concatenate(out_view), cameras)


__all__ = ["CameraPose", "RangeImage", "VirtualScan", "cast_rays", "default_yaws", "look_at",
           "orbit_pose", "scan_mesh"]
