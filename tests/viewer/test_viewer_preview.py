"""preview.png: front and side views, shaded and error-coloured (matplotlib)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from viewer_testdata import grid_mesh, small_bundle

from anatoface.errors import InputError
from anatoface.viewer import ScanMesh, render_preview
from anatoface.viewer.preview import shaded_polygons, view_basis


def _sphere(n: int = 24) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=80.0)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def test_shaded_polygons_cull_back_faces_and_sort_far_to_near():
    v, f = _sphere()
    polys, rgb = shaded_polygons(v, f, np.ones((len(f), 3)), np.eye(3))
    # about half of a sphere faces the camera
    assert 0.4 * len(f) < len(polys) < 0.6 * len(f)
    # Lambert: the triangle facing the camera most directly is the brightest and drawn last (nearest)
    brightness = rgb.mean(axis=1)
    assert brightness.max() <= 1.0 and brightness.min() >= 0.0
    centre_dist = np.linalg.norm(polys.mean(axis=1), axis=1)
    assert centre_dist[-len(polys) // 20:].mean() < centre_dist[: len(polys) // 20].mean()


def test_basis_is_orthonormal_and_right_handed():
    b = view_basis(np.array([0.0, 0, 2]), np.array([0.0, 1, 0.3]))
    np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(b[0], [1, 0, 0], atol=1e-12)
    assert np.linalg.det(b) > 0


def test_render_preview_writes_an_error_coloured_png(tmp_path):
    v, f = _sphere()
    status = np.ones(len(v), np.int8)
    status[v[:, 1] > 60] = 0  # a 'hole' at the top
    dist = np.clip(v[:, 0] / 80 + 1, 0, 2)  # distance grows from -x to +x
    b = small_bundle().replace(skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)), status=status,
                               landmarks_model=v[:3], landmarks_scan=v[:3] * 1.02, extra={"skin_distance": dist})
    out = render_preview(b, tmp_path / "preview.png", size_px=(800, 420))
    assert out == tmp_path / "preview.png" and not list(tmp_path.glob(".tmp-*"))
    img = np.asarray(Image.open(out).convert("RGB")).astype(float)
    assert img.shape == (420, 800, 3)
    left = img[:, 40:380]
    bg = img[5, 5]
    fg = np.abs(left - bg).sum(axis=2) > 30
    assert 0.15 < fg.mean() < 0.9  # the front view shows the head, not an empty or full frame
    # viridis: low distance (screen left on the front view, -x) bluish, high distance (+x) yellowish
    rows = slice(170, 260)
    cols = np.nonzero(fg[rows].any(axis=0))[0]
    lo = left[rows, cols[0] + 8: cols[0] + 30].reshape(-1, 3)
    hi = left[rows, cols[-1] - 30: cols[-1] - 8].reshape(-1, 3)
    assert lo[:, 2].mean() > lo[:, 0].mean()      # blue > red at low distance
    assert hi[:, 0].mean() > hi[:, 2].mean()      # red > blue at high distance (yellow)


def test_render_preview_measures_distance_on_a_scan(tmp_path):
    scan_v, scan_f = grid_mesh(20, size=140.0, z=0.0)
    b = small_bundle(lift_mm=1.5)
    out = render_preview(b, tmp_path / "p.png", scan=ScanMesh(scan_v, scan_f), size_px=(600, 320))
    assert Image.open(out).size == (600, 320)


def test_invalid_input(tmp_path):
    b = small_bundle()
    with pytest.raises(InputError, match="skin should be"):
        render_preview(b.replace(skin_faces=np.zeros((0, 3), np.int64)), tmp_path / "x.png")
    with pytest.raises(InputError, match="skin should be"):
        render_preview(b.replace(skin_vertices=np.zeros((5, 2))), tmp_path / "x.png")
