"""The pictures' z-buffer and compositing (viewer.raster), on analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.viewer.canvas import fit_view, nice_ticks, tick_labels
from anatoface.viewer.colormap import colormap_rgb
from anatoface.viewer.raster import composite, downsample, face_buffer, line_quads


def _square(x0: float, y0: float, x1: float, y1: float, z: float, base: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xy = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    return xy, np.full(4, z), np.array([[0, 1, 2], [1, 3, 2]]) + base


def _two_squares(z_back: float, z_front: float, *, front_first: bool):
    """A 20 x 20 square (triangles 0, 1 or 2, 3) and a 10 x 10 one inside it."""
    big = _square(0, 0, 20, 20, z_back, 0)
    small = _square(5, 5, 15, 15, z_front, 4)
    parts = (small, big) if front_first else (big, small)
    xy = np.vstack([parts[0][0], parts[1][0]])
    z = np.concatenate([parts[0][1], parts[1][1]])
    f = np.vstack([parts[0][2] - parts[0][2].min(), parts[1][2] - parts[1][2].min() + 4])
    return xy, z, f


@pytest.mark.parametrize("front_first", [False, True])
def test_the_nearest_square_wins_whatever_the_drawing_order(front_first):
    xy, z, f = _two_squares(0.0, 5.0, front_first=front_first)
    ids = face_buffer(xy, z, f, (20, 20))
    small = {0, 1} if front_first else {2, 3}
    inner = np.zeros((20, 20), bool)
    inner[5:15, 5:15] = True
    assert set(np.unique(ids[inner]).tolist()) == small
    assert not (set(np.unique(ids[~inner]).tolist()) & small) and (ids >= 0).all()
    # the same squares with the depths swapped: the big one is in front everywhere
    ids = face_buffer(xy, -z, f, (20, 20))
    assert not (set(np.unique(ids).tolist()) & small)


def test_two_triangles_sharing_an_edge_cover_a_square_once_without_cracks():
    xy, z, f = _square(0.0, 0.0, 37.0, 37.0, 0.0, 0)
    rot = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    xy = (xy - 18.5) @ rot.T + 32.0  # a tilted square: the shared diagonal crosses many pixel centres
    ids = face_buffer(xy, z, f, (64, 64))
    # as many pixel centres as the square's area, to within its perimeter's pixels
    assert abs(int((ids >= 0).sum()) - 37 * 37) < 4 * 37 * 0.5
    # no pixel inside the square (away from its border) is missed
    c = np.stack(np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5), axis=-1).reshape(-1, 2)
    local = (c - 32.0) @ rot  # back into the square's frame (centred)
    inside = (np.abs(local) < 18.5 - 0.75).all(axis=1).reshape(64, 64)
    assert (ids[inside] >= 0).all()


def test_depth_is_interpolated_per_pixel():
    """Two planes crossing along x = 10: each wins on its own side (a per-triangle depth could not)."""
    xy = np.array([[0.0, 0], [20, 0], [0, 10], [20, 10]])
    # plane A: z = x - 10 (nearer on the right); plane B: z = 10 - x (nearer on the left)
    xy2 = np.vstack([xy, xy])
    z = np.r_[xy[:, 0] - 10, 10 - xy[:, 0]]
    f = np.array([[0, 1, 2], [1, 3, 2], [4, 5, 6], [5, 7, 6]])
    ids = face_buffer(xy2, z, f, (10, 20))
    assert (ids[:, 11:] <= 1).all() and (ids[:, :9] >= 2).all()


def test_same_pixels_as_the_detection_rasteriser():
    """On a sphere's front faces (no ties in depth), the nearest triangle per pixel is detect.raster's."""
    import trimesh

    from anatoface.detect.camera import Camera
    from anatoface.detect.raster import rasterize

    m = trimesh.creation.icosphere(subdivisions=3, radius=80.0)
    v, f = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    rot = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    rot *= np.sign(np.linalg.det(rot))
    cam = Camera(rot, np.zeros(3), 0.9, 160)
    uv, depth = cam.project(v)
    ids = face_buffer(uv, depth, f, (160, 160))
    ref = rasterize(v, f, cam).face
    assert (ids >= 0).sum() > 0.5 * np.pi * 72**2
    assert (ids == ref).mean() > 0.999


def test_composite_blends_with_the_layer_opacity():
    img = np.full((2, 3, 3), 0.5)
    ids = np.array([[0, 1, -1], [-1, -1, -1]])
    rgb = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    composite(img, ids, rgb, alpha=0.1)
    np.testing.assert_allclose(img[0, 0], [0.55, 0.45, 0.45])
    np.testing.assert_allclose(img[0, 1], [0.45, 0.45, 0.55])
    np.testing.assert_allclose(img[1], 0.5)
    composite(img, ids, rgb)  # opaque: the layer's colour
    np.testing.assert_allclose(img[0, :2], rgb)
    # 8-bit images round to the nearest level
    b = np.full((1, 1, 3), 100, np.uint8)
    composite(b, np.zeros((1, 1), np.int64), np.array([[200.0, 0.0, 255.0]]), alpha=0.25)
    assert b[0, 0].tolist() == [125, 75, 139]


def test_thick_lines_cover_their_width_and_their_joints():
    xy, f = line_quads([np.array([[0.0, 2], [8, 2]])], 2.0)
    ids = face_buffer(xy, np.zeros(len(xy)), f, (6, 10))
    assert (ids >= 0).sum() == 16 and (ids[1:3, :8] >= 0).all()  # 2 rows of 8 pixel centres
    # a right-angled polyline: the corner pixel is covered (the segments are extended by half the width there)
    xy, f = line_quads([np.array([[1.0, 1], [9, 1], [9, 9]])], 2.0)
    ids = face_buffer(xy, np.zeros(len(xy)), f, (12, 12))
    assert ids[0, 9] >= 0 and ids[1, 9] >= 0 and ids[0, 8] >= 0
    assert line_quads([np.zeros((1, 2))], 2.0)[1].shape == (0, 3)


def test_downsample_averages_blocks():
    img = np.zeros((4, 4, 3))
    img[:2, :2] = 1.0
    img[0, 2] = 1.0
    out = downsample(img, 2)
    np.testing.assert_allclose(out[..., 0], [[1.0, 0.25], [0.0, 0.0]])


def test_viridis_is_matplotlibs():
    from matplotlib import colormaps

    x = np.linspace(0, 1, 1001)
    np.testing.assert_array_equal(colormap_rgb("viridis", x), np.asarray(colormaps["viridis"](x))[:, :3])
    np.testing.assert_array_equal(colormap_rgb("magma", x), np.asarray(colormaps["magma"](x))[:, :3])


def test_ticks_and_views():
    assert nice_ticks(-0.3, 7.2) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    assert tick_labels([0.0, 0.5, 1.0]) == ["0.0", "0.5", "1.0"]
    v = fit_view(np.array([-10.0, -5]), np.array([10.0, 5]), (100, 100, 300, 300))
    np.testing.assert_allclose(v.px(np.array([[-10.0, 5], [10, -5], [0, 0]])), [[100, 150], [300, 250], [200, 200]])


def test_invalid_input():
    with pytest.raises(InputError, match="`xy`"):
        face_buffer(np.zeros((3, 3)), np.zeros(3), np.array([[0, 1, 2]]), (4, 4))
    with pytest.raises(InputError, match="`faces`"):
        face_buffer(np.zeros((3, 2)), np.zeros(3), np.array([[0, 1, 3]]), (4, 4))
    with pytest.raises(InputError, match="`shape`"):
        face_buffer(np.zeros((3, 2)), np.zeros(3), np.array([[0, 1, 2]]), (0, 4))
    with pytest.raises(InputError, match="`alpha`"):
        composite(np.zeros((1, 1, 3)), np.zeros((1, 1), np.int64), np.ones((1, 3)), alpha=1.5)
    with pytest.raises(InputError, match="multiple"):
        downsample(np.zeros((3, 4, 3)), 2)
    with pytest.raises(InputError, match="colour map"):
        colormap_rgb("no-such-map", np.zeros(2))
