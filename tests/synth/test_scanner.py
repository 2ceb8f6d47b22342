"""Tests for anatoface.synth.scanner (virtual range scanner)."""

import numpy as np
import pytest
import trimesh
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.mesh import boundary_loops, face_normals
from anatoface.synth import cast_rays, look_at, orbit_pose, scan_mesh

RES = (80, 60)


def plane(half=400.0, z=0.0, n=4):
    """A square (2·half mm) in z=z facing +z, as an n×n grid of quads."""
    g = np.linspace(-half, half, n + 1)
    x, y = np.meshgrid(g, g)
    v = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], 1)
    i = np.arange(n * n).reshape(n, n) + np.arange(n)[:, None]
    a, b, c, d = i.ravel(), i.ravel() + 1, i.ravel() + n + 1, i.ravel() + n + 2
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return v, f.astype(np.int64)


def front(distance=600.0):
    return [look_at([0, 0, distance], [0, 0, 0])]


def test_flat_plane_depth_error_is_the_noise():
    v, f = plane()
    s = scan_mesh(v, f, views=front(), resolution=(160, 120), noise_mm=0.2,
                  grazing_dropout_deg=None, rng=1)
    np.testing.assert_allclose(s.true_points[:, 2], 0.0, atol=1e-9)
    err = s.points - s.true_points
    ray = s.true_points - s.cameras[0].position
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    along = np.einsum("ij,ij->i", err, ray)
    np.testing.assert_allclose(np.linalg.norm(err, axis=1), np.abs(along), atol=1e-9)  # noise is along the ray
    assert abs(along.mean()) < 0.01
    assert along.std() == pytest.approx(0.2, rel=0.05)


def test_noise_free_plane_fills_the_image_and_scales_with_resolution():
    v, f = plane()
    n = []
    for res in [(40, 30), (80, 60), (160, 120)]:
        s = scan_mesh(v, f, views=front(), resolution=res, noise_mm=0.0, rng=0)
        np.testing.assert_allclose(s.points[:, 2], 0.0, atol=1e-9)
        n.append(s.n_points)
        assert s.n_points == res[0] * res[1]  # the plane covers every pixel
    assert n[2] == 4 * n[1] == 16 * n[0]


def test_ground_truth_barycentrics_reproduce_the_hits():
    m = trimesh.creation.icosphere(subdivisions=3, radius=80.0)
    v, f = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    s = scan_mesh(v, f, views=3, resolution=RES, distance_mm=500, rng=2)
    p = np.einsum("ij,ijk->ik", s.barycentric, v[f[s.source_face]])
    np.testing.assert_allclose(p, s.true_points, atol=1e-9)
    assert (s.barycentric >= -1e-9).all()
    assert set(np.unique(s.view)) == {0, 1, 2}
    # range-image triangles never join two views and face their own camera
    assert (s.view[s.faces] == s.view[s.faces[:, :1]]).all()
    cam = np.array([c.position for c in s.cameras])[s.view[s.faces[:, 0]]]
    fn = face_normals(s.points, s.faces)
    assert (np.einsum("ij,ij->i", fn, cam - s.points[s.faces[:, 0]]) > 0).all()


def test_occlusion_keeps_the_first_hit():
    back_v, back_f = plane(half=400.0, z=0.0)
    fr_v, fr_f = plane(half=50.0, z=100.0, n=1)
    v = np.concatenate([back_v, fr_v])
    f = np.concatenate([back_f, fr_f + len(back_v)])
    n_back = len(back_f)
    s = scan_mesh(v, f, views=front(), resolution=RES, noise_mm=0.0, grazing_dropout_deg=None, rng=0)
    on_front = s.source_face >= n_back
    assert on_front.any() and (~on_front).any()
    np.testing.assert_allclose(s.true_points[on_front, 2], 100.0, atol=1e-9)
    # no return from the back plane inside the occluder's shadow cone
    back = s.true_points[~on_front]
    shadow = (np.abs(back[:, 0]) < 50 * 600 / 500 - 1) & (np.abs(back[:, 1]) < 50 * 600 / 500 - 1)
    assert not shadow.any()


def test_grazing_dropout_removes_steep_parts():
    m = trimesh.creation.icosphere(subdivisions=4, radius=80.0)
    v, f = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)

    def incidence(s):
        n = s.true_points / 80.0
        ray = s.true_points - s.cameras[0].position
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        return np.degrees(np.arccos(np.clip(-np.einsum("ij,ij->i", ray, n), -1, 1)))

    full = scan_mesh(v, f, resolution=(160, 120), distance_mm=500, noise_mm=0.0,
                     grazing_dropout_deg=None, rng=0)
    cut = scan_mesh(v, f, resolution=(160, 120), distance_mm=500, noise_mm=0.0,
                    grazing_dropout_deg=(60.0, 70.0), rng=0)
    a_full, a_cut = incidence(full), incidence(cut)
    assert (a_full > 75).any()
    assert a_cut.max() < 71.0  # sphere facets vs the smooth normal: 1° slack
    assert (a_cut < 60).sum() >= 0.97 * (a_full < 60).sum()  # gentle parts stay
    between = (a_full > 62) & (a_full < 68)
    kept_between = ((a_cut > 62) & (a_cut < 68)).sum()
    assert 0 < kept_between < between.sum()  # a probability ramp, not a hard cut


def test_holes_make_boundary_loops():
    v, f = plane()
    kw = dict(views=front(), resolution=(160, 120), noise_mm=0.1, rng=5)
    plain = scan_mesh(v, f, **kw)
    holed = scan_mesh(v, f, holes=3, hole_radius_mm=10.0, **kw)
    assert len(boundary_loops(plain.faces)) == 1
    assert len(boundary_loops(holed.faces)) >= 2
    assert holed.n_points < plain.n_points


def test_seeded_rng_is_deterministic():
    m = trimesh.creation.icosphere(subdivisions=3, radius=80.0)
    v, f = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    a = scan_mesh(v, f, views=2, resolution=RES, holes=2, rng=7)
    b = scan_mesh(v, f, views=2, resolution=RES, holes=2, rng=7)
    c = scan_mesh(v, f, views=2, resolution=RES, holes=2, rng=8)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)


def test_orbit_pose_looks_at_target():
    cam = orbit_pose(45.0, target=np.array([0.0, 10.0, 0.0]), distance_mm=600.0)
    np.testing.assert_allclose(np.linalg.norm(cam.position - [0, 10, 0]), 600.0)
    assert cam.position[0] > 0  # positive yaw: towards +x
    np.testing.assert_allclose(cam.forward, -(cam.position - [0, 10, 0]) / 600.0, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-60, 60), min_size=6, max_size=6), st.floats(-40, 40))
def test_cast_rays_hits_lie_on_the_triangle(xy, z):
    tri = np.array([[xy[0], xy[1], z], [xy[2], xy[3], z + 5.0], [xy[4], xy[5], z - 5.0]])
    # a triangle seen (nearly) edge-on has ill-conditioned barycentric coordinates; the
    # scanner's grazing-angle dropout removes those, so the property is for proper triangles
    e1, e2 = tri[1, :2] - tri[0, :2], tri[2, :2] - tri[0, :2]
    assume(abs(e1[0] * e2[1] - e1[1] * e2[0]) > 1.0)
    f = np.array([[0, 1, 2]])
    ri = cast_rays(tri, f, look_at([0, 0, 500.0], [0, 0, 0]), resolution=(48, 36), fov_deg=20)
    hit = ri.face >= 0
    p = ri.camera.position + ri.depth[hit][:, None] * ri.directions[hit]
    q = np.einsum("ij,jk->ik", ri.bary[hit], tri)
    np.testing.assert_allclose(p, q, atol=1e-6)
    assert (ri.bary[hit] >= -1e-6).all()
    assert np.isinf(ri.depth[~hit]).all()


def test_invalid_input():
    v, f = plane()
    with pytest.raises(InputError, match="no faces"):
        scan_mesh(v, np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(InputError, match="resolution"):
        scan_mesh(v, f, resolution=(1, 10))
    with pytest.raises(InputError, match="holes"):
        scan_mesh(v, f, holes=-1)
    with pytest.raises(InputError, match="noise_mm"):
        scan_mesh(v, f, noise_mm=(0.3, 0.1))
    with pytest.raises(InputError, match="views"):
        scan_mesh(v, f, views=0)
    with pytest.raises(InputError, match="grazing"):
        scan_mesh(v, f, grazing_dropout_deg=(80, 95))
