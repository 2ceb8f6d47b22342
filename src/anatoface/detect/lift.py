"""Lifting 2D image points onto the rendered surface through the triangle-id buffer.

A point ``(u, v)`` is looked up in the triangle seen at its pixel (or, near a triangle
edge, at the neighbouring pixels); its barycentric coordinates in that triangle's
projection give the exact surface point under the orthographic ray through ``(u, v)``.

Examples
--------
>>> from anatoface.detect.camera import Camera
>>> from anatoface.detect.raster import rasterize
>>> v = np.array([[-10.0, -10, 0], [10, -10, 0], [0, 10, 5]])
>>> f = np.array([[0, 1, 2]])
>>> cam = Camera(np.eye(3), np.zeros(3), 2.0, 64)
>>> lifted = lift_points(np.array([[32.0, 32.0]]), rasterize(v, f, cam), v, f)
>>> lifted.points.round(6).tolist(), lifted.face.tolist()
([[0.0, 0.0, 2.5]], [0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh import face_normals
from .raster import Buffers, barycentric_2d

#: pixel offsets searched around a point whose own pixel's triangle does not contain it
_RING = np.array([(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)])


@dataclass(frozen=True)
class Lifted:
    """2D points lifted to the surface.

    Attributes
    ----------
    points : (N, 3) float64, mm
        Surface points (NaN where the point falls on background).
    face : (N,) int64
        Scan triangle of each point (``-1`` on background).
    bary : (N, 3) float64
        Barycentric coordinates in that triangle.
    cosine : (N,) float64
        ``|n . forward|`` of the triangle: 1 facing the camera, 0 grazing (0 on background).
    inside : (N,) bool
        The point's ray meets its triangle (else, at a silhouette or a hole's rim, it was
        clamped onto the nearest triangle around its pixel).
    """

    points: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    cosine: np.ndarray
    inside: np.ndarray


def lift_points(uv: np.ndarray, buffers: Buffers, vertices: np.ndarray, faces: np.ndarray) -> Lifted:
    """Lift image points onto the surface seen by the camera.

    Parameters
    ----------
    uv : (N, 2) float64
        Pixel coordinates (``u`` right, ``v`` down).
    buffers : Buffers
        The render of ``vertices``/``faces`` the points were found in.
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64

    Returns
    -------
    Lifted
    """
    uv = np.asarray(uv, dtype=np.float64)
    n = len(uv)
    s = buffers.camera.size
    proj, _ = buffers.camera.project(vertices)
    face = np.full(n, -1, dtype=np.int64)
    bary = np.zeros((n, 3))
    slack = np.full(n, -np.inf)               # the smallest barycentric weight found so far
    finite = np.isfinite(uv).all(axis=1)
    base = np.floor(np.where(finite[:, None], uv, -10.0)).astype(np.int64)
    for du, dv in _RING:
        px, py = base[:, 0] + du, base[:, 1] + dv
        ok = finite & (px >= 0) & (px < s) & (py >= 0) & (py < s)
        idx = np.nonzero(ok)[0]
        t = buffers.face[py[idx], px[idx]]
        keep = t >= 0
        idx, t = idx[keep], t[keep]
        tri = proj[faces[t]]
        b = barycentric_2d(uv[idx], tri[:, 0], tri[:, 1], tri[:, 2])
        m = b.min(axis=1)
        better = m > slack[idx]
        idx, t, b, m = idx[better], t[better], b[better], m[better]
        face[idx], bary[idx], slack[idx] = t, b, m
        if (slack[finite] >= 0).all():
            break
    hit = face >= 0
    # a point just outside every nearby triangle (a silhouette or a hole's rim): clamp onto the best one
    out = hit & (slack < 0)
    if out.any():
        b = np.clip(bary[out], 0.0, None)
        bary[out] = b / b.sum(axis=1, keepdims=True)
    pts = np.full((n, 3), np.nan)
    pts[hit] = np.einsum("ij,ijk->ik", bary[hit], vertices[faces[face[hit]]])
    cos = np.zeros(n)
    cos[hit] = np.abs(face_normals(vertices, faces[face[hit]]) @ buffers.camera.forward)
    return Lifted(pts, face, bary, cos, hit & ~out)
