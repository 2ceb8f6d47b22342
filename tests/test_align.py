"""Tests of anatoface.align: Umeyama similarity and robust rigid ICP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from anatoface.align import Similarity, rigid_icp, umeyama
from anatoface.errors import FitError, InputError
from anatoface.params import CorrespondenceParams


def _random_similarity(rng, scale=True):
    r = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    s = float(rng.uniform(0.5, 2.0)) if scale else 1.0
    return Similarity(s, r, rng.normal(scale=50, size=3))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 30))
def test_umeyama_recovers_similarity(seed, n):
    rng = np.random.default_rng(seed)
    a = rng.normal(scale=40, size=(n, 3))
    T = _random_similarity(rng)
    est = umeyama(a, T.apply(a))
    assert est.scale == pytest.approx(T.scale, rel=1e-8)
    assert np.allclose(est.rotation, T.rotation, atol=1e-8)
    assert np.allclose(est.translation, T.translation, atol=1e-6)


def test_umeyama_rigid_and_weights():
    rng = np.random.default_rng(1)
    a = rng.normal(scale=30, size=(10, 3))
    T = _random_similarity(rng, scale=False)
    b = T.apply(a)
    b[0] += 100.0  # an outlier, weighted out
    w = np.ones(10)
    w[0] = 0.0
    est = umeyama(a, b, scale=False, weights=w)
    assert est.scale == 1.0
    assert np.allclose(est.apply(a[1:]), b[1:], atol=1e-8)
    assert np.linalg.det(est.rotation) == pytest.approx(1.0)


def test_similarity_algebra():
    rng = np.random.default_rng(2)
    T, U = _random_similarity(rng), _random_similarity(rng)
    p = rng.normal(size=(5, 3))
    assert np.allclose(T.inverse().apply(T.apply(p)), p)
    assert np.allclose(T.compose(U).apply(p), T.apply(U.apply(p)))
    M = Similarity.from_matrix(T.matrix)
    assert np.allclose(M.matrix, T.matrix)
    assert np.allclose((T.matrix @ np.c_[p, np.ones(5)].T).T[:, :3], T.apply(p))


def test_invalid_input():
    a = np.random.default_rng(0).normal(size=(5, 3))
    with pytest.raises(InputError, match="at least 3"):
        umeyama(a[:2], a[:2])
    with pytest.raises(InputError, match="shape"):
        umeyama(a, a[:4])
    bad = a.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        umeyama(bad, a)
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(FitError) as exc:
        umeyama(line, line + 1)
    assert exc.value.code == "DEGENERATE_INPUT"
    with pytest.raises(InputError):
        Similarity(-1.0)
    with pytest.raises(InputError):
        rigid_icp(a, a, trim=0.0)


def _sheet(n=60, amp=8.0, normals=False):
    u, v = np.meshgrid(np.linspace(-50, 50, n), np.linspace(-50, 50, n))
    z = amp * np.sin(u / 15.0) * np.cos(v / 20.0)
    p = np.c_[u.ravel(), v.ravel(), z.ravel()]
    if not normals:
        return p
    dzu = (amp / 15.0 * np.cos(u / 15.0) * np.cos(v / 20.0)).ravel()
    dzv = (-amp / 20.0 * np.sin(u / 15.0) * np.sin(v / 20.0)).ravel()
    n_ = np.c_[-dzu, -dzv, np.ones_like(dzu)]
    return p, n_ / np.linalg.norm(n_, axis=1, keepdims=True)


def test_rigid_icp_recovers_small_motion_with_outliers():
    rng = np.random.default_rng(3)
    target, normals = _sheet(normals=True)
    outliers = rng.uniform(-60, 60, size=(300, 3)) + [0, 0, 40]
    target_all = np.vstack([target, outliers])
    out_n = rng.normal(size=(300, 3))
    normals_all = np.vstack([normals, out_n / np.linalg.norm(out_n, axis=1, keepdims=True)])
    src = target[rng.choice(len(target), 800, replace=False)]
    T = Similarity(1.0, Rotation.from_euler("xyz", [3, -2, 4], degrees=True).as_matrix(), np.array([2.0, -1.5, 1.0]))
    moved = T.inverse().apply(src)  # source displaced away from the target
    res = rigid_icp(moved, target_all, target_normals=normals_all, iterations=60, trim=0.9, huber_mm=1.0,
                    pairs=CorrespondenceParams(max_distance_mm=15.0))
    err = np.linalg.norm(res.transform.apply(moved) - src, axis=1)
    assert err.mean() < 0.3
    assert res.rms_mm < 1.0


def test_rigid_icp_needs_overlap():
    src = _sheet(10)
    with pytest.raises(FitError) as exc:
        rigid_icp(src, src + 1000.0, pairs=CorrespondenceParams(max_distance_mm=5.0))
    assert exc.value.code == "INSUFFICIENT_DATA"


def test_landmark_warp_interpolates_and_declines_small_sets():
    from anatoface.align import landmark_warp

    rng = np.random.default_rng(5)
    src = rng.normal(size=(23, 3)) * 40.0
    tgt = src + rng.normal(size=(23, 3)) * 3.0
    exact = landmark_warp(src, tgt, smoothing=0.0)
    assert np.allclose(exact(src), tgt, atol=1e-6)
    smooth = landmark_warp(src, tgt, smoothing=0.1)
    r_exact = np.linalg.norm(exact(src) - tgt, axis=1).mean()
    r_smooth = np.linalg.norm(smooth(src) - tgt, axis=1).mean()
    assert r_exact < r_smooth < 3.0 * np.sqrt(3)
    assert landmark_warp(src[:4], tgt[:4]) is None  # too few for a warp with an affine part
    flat = src.copy()
    flat[:, 2] = 0.0
    assert landmark_warp(flat, tgt) is None  # coplanar


def test_landmark_warp_fades_away_from_the_landmarks():
    """A central landmark set moves its own neighbourhood, not points far outside it."""
    from anatoface.align import landmark_warp

    rng = np.random.default_rng(6)
    src = rng.normal(size=(12, 3)) * 15.0
    tgt = src * np.array([1.3, 1.0, 1.0])  # a lateral stretch: its affine part extrapolates
    far = np.array([[120.0, 0.0, 0.0]])
    w = landmark_warp(src, tgt, smoothing=0.0, falloff_mm=30.0)
    wide = landmark_warp(src, tgt, smoothing=0.0, falloff_mm=np.inf)
    assert np.linalg.norm(wide.displacement(far)) > 20.0
    assert np.linalg.norm(w.displacement(far)) < 1e-3
    assert np.allclose(w(src), tgt, atol=1e-6)  # at the landmarks the fall-off weight is 1
    with pytest.raises(InputError):
        landmark_warp(src, tgt, falloff_mm=0.0)


def test_axis_rotations_are_the_cube_group():
    from anatoface.align import axis_rotations

    r = axis_rotations()
    assert r.shape == (24, 3, 3) and np.allclose(r[0], np.eye(3))
    assert np.allclose(np.einsum("bij,bkj->bik", r, r), np.eye(3)) and np.allclose(np.linalg.det(r), 1.0)
    assert len({tuple(np.round(m).astype(int).ravel()) for m in r}) == 24


@pytest.mark.parametrize("k", [0, 5, 13, 22])
def test_search_pose_finds_the_prototype_in_any_frame(prototype, k):
    """The face samples find the whole skin turned by a cube rotation and 20° more, moved, 8 % larger."""
    from scipy.spatial.transform import Rotation

    from anatoface.align import axis_rotations, pose_score, search_pose
    from anatoface.mesh import vertex_normals

    skin = prototype.skin
    nrm = vertex_normals(skin.vertices, skin.faces)
    rng = np.random.default_rng(k)
    idx = rng.choice(np.flatnonzero(skin.face_region & ~skin.boundary), 400, replace=False)
    axis = rng.normal(size=3)
    rot = Rotation.from_rotvec(np.radians(20.0) * axis / np.linalg.norm(axis)).as_matrix() @ axis_rotations()[k]
    tgt = 1.08 * skin.vertices @ rot.T + rng.uniform(-500, 500, 3)
    res = search_pose(skin.vertices[idx], nrm[idx], tgt, nrm @ rot.T)
    angle = np.degrees(np.arccos(np.clip((np.trace(res.transform.rotation.T @ rot) - 1) / 2, -1, 1)))
    assert angle < 3.0 and abs(res.transform.scale - 1.08) < 0.02
    assert res.score > 0.9 and res.runner_up < res.score and res.ranked[0][0] == res.score
    from scipy.spatial import cKDTree

    assert pose_score(res.transform, skin.vertices[idx], nrm[idx], cKDTree(tgt), nrm @ rot.T) == pytest.approx(res.score)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2 ** 16), share=st.floats(0.0, 1.0))
def test_symmetrise_landmarks_on_the_prototype(prototype, seed, share):
    """Through any similarity: a symmetric set stays, noise shrinks by the share, 1 makes the set symmetric."""
    from anatoface.align import symmetrise_landmarks
    from anatoface.prototype import LANDMARK_NAMES

    rng = np.random.default_rng(seed)
    names = list(LANDMARK_NAMES)
    T = Similarity(float(rng.uniform(0.8, 1.2)), Rotation.random(random_state=seed).as_matrix(),
                   rng.uniform(-100, 100, 3))
    true = T.apply(prototype.landmark_positions(names))  # the prototype is mirror-symmetric (to 0.05 mm)
    assert np.abs(symmetrise_landmarks(names, true, T, share) - true).max() < 0.1
    noisy = true + rng.normal(size=true.shape)
    out = symmetrise_landmarks(names, noisy, T, share)
    if share == 0:
        assert np.array_equal(out, noisy)
    # the asymmetric part shrinks by (1 - share); the symmetric part stays
    mirror = symmetrise_landmarks(names, noisy, T, 1.0)
    assert np.allclose(out, noisy + share * (mirror - noisy))
    # a fully symmetrised set is its own mirror image
    assert np.allclose(symmetrise_landmarks(names, mirror, T, 1.0), mirror, atol=1e-9)


def test_symmetrise_landmarks_keeps_a_side_without_its_partner():
    from anatoface.align import symmetrise_landmarks

    p = np.array([[30.0, 1.0, 0.0], [0.5, 5.0, 2.0]])
    out = symmetrise_landmarks(["cheilion_L", "pronasale"], p, Similarity(), 1.0)
    assert np.array_equal(out[0], p[0])
    assert np.allclose(out[1], [0.0, 5.0, 2.0])
