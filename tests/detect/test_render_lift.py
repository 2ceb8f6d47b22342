"""The detection stage's geometry: cameras, the z-buffer rasteriser, shading, lifting 2D points, fusing views."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.detect.camera import Camera, fit_camera, frame, turn
from anatoface.detect.fuse import fuse_views
from anatoface.detect.lift import lift_points
from anatoface.detect.raster import rasterize
from anatoface.detect.shade import sample_image, shade
from anatoface.errors import InputError
from anatoface.mesh.ray import MeshRayCaster


def _grid(n: int = 21, half: float = 50.0, height=lambda x, y: 0.0 * x):
    """A triangulated height field z = height(x, y) over a square, (V, 3) and (F, 3)."""
    xs = np.linspace(-half, half, n)
    x, y = np.meshgrid(xs, xs)
    v = np.column_stack([x.ravel(), y.ravel(), height(x, y).ravel()])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return v, f.astype(np.int64)


def test_frame_is_a_right_handed_rotation_and_turn_keeps_it_one():
    r = frame(np.array([0.3, -0.2, 1.0]), np.array([0.0, 1.0, 0.0]))
    assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(r[2], np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0]))
    t = turn(r, 20.0, -10.0, 90.0)
    assert np.allclose(t @ t.T, np.eye(3)) and np.isclose(np.linalg.det(t), 1.0)
    assert np.isclose(np.degrees(np.arccos(np.clip(turn(r, 20.0, 0.0)[2] @ r[2], -1, 1))), 20.0)


def test_camera_invalid_input():
    with pytest.raises(InputError, match="rotation"):
        Camera(np.diag([1.0, 1.0, -1.0]), np.zeros(3), 1.0, 64)
    with pytest.raises(InputError, match="pixels_per_mm"):
        Camera(np.eye(3), np.zeros(3), 0.0, 64)
    with pytest.raises(InputError, match="size"):
        Camera(np.eye(3), np.zeros(3), 1.0, 4)
    with pytest.raises(InputError, match="parallel"):
        frame(np.array([0.0, 1, 0]), np.array([0.0, 2, 0]))


def test_fit_camera_frames_the_points():
    pts = np.array([[-40.0, -10, 0], [40, 10, 5]])
    cam = fit_camera(np.eye(3), pts, 200, fill=0.8)
    uv, _ = cam.project(pts)
    assert np.allclose(uv[:, 0], [20.0, 180.0])


def test_rasterize_plane_covers_its_projection_and_nearest_surface_wins():
    v, f = _grid(11, 50.0)
    cam = Camera(np.eye(3), np.zeros(3), 1.0, 200)
    buf = rasterize(v, f, cam)
    # the 100 x 100 mm square covers the central 100 x 100 pixels
    assert buf.mask.sum() == 100 * 100
    assert buf.mask[50:150, 50:150].all() and not buf.mask[:50].any()
    # a second sheet 10 mm nearer the camera hides the first where they overlap
    v2 = v * [0.5, 0.5, 1.0] + [0, 0, 10.0]
    both = rasterize(np.vstack([v, v2]), np.vstack([f, f + len(v)]), cam)
    assert (both.face[75:125, 75:125] >= len(f)).all()
    assert np.allclose(both.depth[75:125, 75:125], 10.0)
    assert (both.face[55:70, 55:70] < len(f)).all()


def test_rasterize_matches_ray_casting_on_a_curved_surface():
    """Per pixel, the z-buffer sees the triangle the first ray hit sees, at the same depth."""
    v, f = _grid(25, 50.0, lambda x, y: 30.0 - (x ** 2 + y ** 2) / 150.0)
    cam = Camera(frame(np.array([0.2, 0.1, 1.0]), np.array([0.0, 1, 0])), np.zeros(3), 1.5, 120)
    buf = rasterize(v, f, cam)
    j, i = np.nonzero(buf.mask)
    half = cam.size / 2
    x = (i + 0.5 - half) / cam.pixels_per_mm
    y = (half - (j + 0.5)) / cam.pixels_per_mm
    origins = cam.center + x[:, None] * cam.rotation[0] + y[:, None] * cam.rotation[1] + 500.0 * cam.forward
    hit, t, face, _ = MeshRayCaster(v, f).cast(origins, np.tile(-cam.forward, (len(x), 1)))
    assert hit.mean() > 0.99
    assert np.allclose((500.0 - t)[hit], buf.depth[j, i][hit], atol=1e-6)
    assert (face[hit] == buf.face[j, i][hit]).mean() > 0.99  # ties on shared edges may differ


def test_rasterize_invalid_input():
    cam = Camera(np.eye(3), np.zeros(3), 1.0, 32)
    with pytest.raises(InputError, match="vertices"):
        rasterize(np.zeros((3, 2)), np.array([[0, 1, 2]]), cam)
    with pytest.raises(InputError, match="faces"):
        rasterize(np.zeros((3, 3)), np.array([[0, 1, 3]]), cam)


def test_shade_texture_colours_and_geometry():
    v, f = _grid(3, 10.0)
    cam = Camera(np.eye(3), np.zeros(3), 2.0, 64)
    buf = rasterize(v, f, cam)
    tex = np.zeros((4, 4, 3), np.uint8)
    tex[..., 1] = 200
    uv = (v[:, :2] + 10.0) / 20.0
    img = shade(buf, v, f, corner_uv=uv[f], texture=tex)
    assert (img[buf.mask] == [0, 200, 0]).all() and (img[~buf.mask] == 0).all()
    img = shade(buf, v, f, colors=np.tile([0.0, 0.0, 1.0], (len(v), 1)))
    assert (img[buf.mask] == [0, 0, 255]).all()
    img = shade(buf, v, f)                              # facing the camera: full Lambert
    assert (img[buf.mask] == 255).all()
    assert np.allclose(sample_image(np.arange(12, dtype=np.uint8).reshape(2, 2, 3), np.array([[0.25, 0.75]])),
                       [[0, 1, 2]])


def test_lifting_is_exact_on_a_plane_and_on_the_mesh_surface():
    """A point lifted from the image lies on the surface under the orthographic ray through it."""
    rng = np.random.default_rng(7)
    v, f = _grid(21, 50.0, lambda x, y: 0.3 * x - 0.2 * y + 5.0)
    cam = Camera(frame(np.array([-0.1, 0.2, 1.0]), np.array([0.0, 1, 0])), np.zeros(3), 2.0, 256)
    buf = rasterize(v, f, cam)
    uv = rng.uniform(60, 196, size=(200, 2))
    li = lift_points(uv, buf, v, f)
    assert (li.face >= 0).all() and li.inside.all()
    back, _ = cam.project(li.points)
    assert np.allclose(back, uv, atol=1e-9)                                 # on the ray through (u, v)
    assert np.allclose(li.points[:, 2], 0.3 * li.points[:, 0] - 0.2 * li.points[:, 1] + 5.0, atol=1e-9)
    n = np.array([-0.3, 0.2, 1.0]) / np.linalg.norm([-0.3, 0.2, 1.0])
    assert np.allclose(li.cosine, abs(n @ cam.forward))
    # a curved mesh: the lifted point is where the ray through it meets the triangles
    v, f = _grid(25, 50.0, lambda x, y: 30.0 - (x ** 2 + y ** 2) / 150.0)
    buf = rasterize(v, f, cam)
    li = lift_points(uv, buf, v, f)
    back, _ = cam.project(li.points)
    assert np.allclose(back, uv, atol=1e-9)
    # off the mesh: NaN
    off = lift_points(np.array([[1.0, 1.0], [np.nan, 3.0]]), buf, v, f)
    assert np.isnan(off.points).all() and (off.face == -1).all() and (off.cosine == 0).all()


@settings(max_examples=30, deadline=None)
@given(yaw=st.floats(-50, 50), pitch=st.floats(-50, 50), u=st.floats(40, 88), w=st.floats(40, 88))
def test_lifted_points_reproject_to_themselves(yaw, pitch, u, w):
    v, f = _grid(9, 40.0, lambda x, y: 0.01 * x * y)
    cam = Camera(turn(np.eye(3), yaw, pitch), np.zeros(3), 1.0, 128)
    buf = rasterize(v, f, cam)
    li = lift_points(np.array([[u, w]]), buf, v, f)
    if li.inside[0]:
        assert np.allclose(cam.project(li.points)[0], [[u, w]], atol=1e-7)


def test_fuse_views_drops_grazing_and_outlying_views():
    p = np.zeros((5, 2, 3))
    p[:, 0, 0] = [0.0, 0.2, 0.4, 30.0, 0.2]     # one view far off: hidden or mislocated
    p[:, 1, 0] = [1.0, 1.0, 1.0, 1.0, 9.0]
    cos = np.ones((5, 2))
    cos[4, 1] = 0.1                              # grazing
    fused = fuse_views(p, cos, min_cosine=0.3, inlier_mm=3.0)
    assert np.allclose(fused.points[:, 0], [0.2, 1.0])
    assert fused.views.tolist() == [4, 4]
    assert 0.7 < fused.confidence[0] < 0.8 and np.isclose(fused.confidence[1], 0.8)
    # a point no view saw
    p[:, 1] = np.nan
    fused = fuse_views(p, cos, min_cosine=0.3, inlier_mm=3.0)
    assert np.isnan(fused.points[1]).all() and fused.confidence[1] == 0 and fused.views[1] == 0
    # scattered views agree less
    spread = fuse_views(np.array([[[0.0, 0, 0]], [[2.5, 0, 0]]]), np.ones((2, 1)), min_cosine=0.3, inlier_mm=3.0)
    tight = fuse_views(np.array([[[0.0, 0, 0]], [[0.1, 0, 0]]]), np.ones((2, 1)), min_cosine=0.3, inlier_mm=3.0)
    assert spread.confidence[0] < tight.confidence[0]
    with pytest.raises(InputError, match="cosine"):
        fuse_views(np.zeros((2, 3, 3)), np.zeros((3, 2)), min_cosine=0.3, inlier_mm=3.0)
