"""Shaded geometry of noisy range scans (ADR 029): smoothed normals, a noise-averaged cavity, holes painted over
and points in a hole lifted onto the depth across it."""

from __future__ import annotations

import numpy as np

from anatoface.detect import api
from anatoface.detect.camera import Camera
from anatoface.detect.raster import rasterize
from anatoface.detect.shade import cavity, hole_depth, shade, shading_normals
from anatoface.mesh import vertex_normals


def _grid(n: int, half: float, noise: float = 0.0, hole: float = 0.0, seed: int = 0):
    """A plane z = 0 over a square (n x n vertices), noise along z (mm) and a round hole of radius ``hole`` (mm)."""
    xs = np.linspace(-half, half, n)
    x, y = np.meshgrid(xs, xs)
    z = noise * np.random.default_rng(seed).standard_normal(x.shape)
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]).astype(np.int64)
    if hole > 0:
        f = f[np.linalg.norm(v[f].mean(axis=1)[:, :2], axis=1) > hole]
    return v, f


def test_shading_normals_average_a_dense_scans_noise_and_leave_a_coarse_mesh_flat():
    v, f = _grid(101, 30.0, noise=0.2)                     # 0.6 mm spacing, 0.2 mm noise along z
    n = shading_normals(v, f)
    tilt = np.degrees(np.arccos(np.clip(n[:, 2], -1, 1)))
    raw = np.degrees(np.arccos(np.clip(np.abs(vertex_normals(v, f)[:, 2]), -1, 1)))
    assert np.median(tilt) < 0.5 * np.median(raw)
    vc, fc = _grid(11, 30.0)                               # 6 mm spacing: not averaged
    assert shading_normals(vc, fc) is None


def test_cavity_averages_the_depth_noise():
    v, f = _grid(161, 24.0, noise=0.2)
    buf = rasterize(v, f, Camera(np.eye(3), np.zeros(3), 4.0, 160))
    on = buf.face >= 0
    raw, avg = cavity(buf, 2.0)[on], cavity(buf, 2.0, 0.75)[on]
    assert np.abs(avg).mean() < 0.4 * np.abs(raw).mean()


def test_holes_are_painted_and_points_in_them_lifted_onto_the_depth_across():
    v, f = _grid(81, 16.0, hole=4.0)
    v[:, 2] += 10.0
    cam = Camera(np.eye(3), np.zeros(3), 3.0, 128)
    buf = rasterize(v, f, cam)
    assert buf.face[64, 64] < 0                            # the hole's centre sees no surface
    img = shade(buf, v, f, cavities=(), hole_mm=12.0)
    assert img[64, 64, 0] > 200 and img[2, 2, 0] == 0      # painted; the background outside stays black
    d = hole_depth(buf, 12.0)
    assert abs(d[64, 64] - 10.0) < 1e-6 and np.isnan(d[2, 2]) and np.isnan(d[40, 40])
    scene = api._Scene(v, f, None, None, None, 128)
    assert scene.hole_mm > 0                               # 0.4 mm spacing: a range scan
    li = api._lift(np.array([[64.2, 63.7], [40.0, 40.0], [1.0, 1.0]]), buf, scene)
    assert np.allclose(li.points[0], [0.2 / 3.0, 0.3 / 3.0, 10.0], atol=1e-6) and li.cosine[0] == api._HOLE_COSINE
    assert np.isfinite(li.points[1]).all() and np.isnan(li.points[2]).all()
