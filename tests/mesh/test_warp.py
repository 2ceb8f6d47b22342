"""Tests of anatoface.mesh.warp (RBF space warps)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.mesh.warp import KERNELS, Warp, fit_warp, warp_system

_coord = st.floats(-100.0, 100.0, allow_nan=False, allow_infinity=False)


def _well_spread(p: np.ndarray) -> bool:
    """Distinct points that span 3D with a decent condition (hypothesis generates degenerate sets)."""
    c = p - p.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[-1] < 1e-2 * sv[0] or sv[0] < 1.0:
        return False
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    d[np.diag_indices(len(p))] = np.inf
    return d.min() > 1e-2 * sv[0]


# random point sets from hypothesis-chosen sizes, seeds and anisotropic scales; raw hypothesis
# arrays are mostly degenerate (coplanar, duplicate points) and would be filtered out wholesale
points = st.builds(
    lambda n, seed, sx, sy, sz: np.random.default_rng(seed).uniform(-1, 1, size=(n, 3)) * [sx, sy, sz],
    st.integers(5, 25), st.integers(0, 2**32 - 1),
    st.floats(10, 150), st.floats(10, 150), st.floats(10, 150),
).filter(_well_spread)


@settings(max_examples=30, deadline=None)
@given(points, st.sampled_from(KERNELS))
def test_identity_when_source_equals_target(src: np.ndarray, kernel: str) -> None:
    w = fit_warp(src, src, kernel=kernel)
    q = np.random.default_rng(0).uniform(-150, 150, size=(50, 3))
    np.testing.assert_allclose(w(q), q, atol=1e-8)
    assert not np.any(np.abs(w.weights) > 1e-9)


@settings(max_examples=30, deadline=None)
@given(points, st.sampled_from(KERNELS), st.integers(0, 2**31 - 1))
def test_reproduces_affine_maps(src: np.ndarray, kernel: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = np.eye(3) + 0.5 * rng.normal(size=(3, 3))
    b = rng.normal(scale=20.0, size=3)
    w = fit_warp(src, src @ a.T + b, kernel=kernel)
    q = rng.uniform(-150, 150, size=(50, 3))
    scale = 1.0 + np.abs(q @ a.T + b).max()
    np.testing.assert_allclose(w(q), q @ a.T + b, atol=1e-7 * scale)


@settings(max_examples=30, deadline=None)
@given(points, st.sampled_from(("biharmonic", "thin_plate")), st.booleans(), st.integers(0, 2**31 - 1))
def test_interpolates_control_points(src: np.ndarray, kernel: str, affine: bool, seed: int) -> None:
    rng = np.random.default_rng(seed)
    tgt = src + rng.normal(scale=5.0, size=src.shape)
    if not affine and kernel == "thin_plate":
        kernel = "biharmonic"  # r² log r alone is only conditionally positive definite
    w = fit_warp(src, tgt, kernel=kernel, affine=affine)
    np.testing.assert_allclose(w(src), tgt, atol=1e-6 * (1 + np.abs(tgt).max()))


def test_gaussian_interpolates_and_is_local() -> None:
    rng = np.random.default_rng(1)
    src = rng.uniform(-50, 50, size=(30, 3))
    tgt = src.copy()
    tgt[0] += [3.0, 0.0, 0.0]
    w = fit_warp(src, tgt, kernel="gaussian", affine=False, width=10.0)
    np.testing.assert_allclose(w(src), tgt, atol=1e-8)
    far = np.array([[1000.0, 1000.0, 1000.0]])
    np.testing.assert_allclose(w(far), far, atol=1e-9)


def test_regularization_smooths_instead_of_interpolating() -> None:
    rng = np.random.default_rng(2)
    src = rng.uniform(-50, 50, size=(40, 3))
    tgt = src + rng.normal(scale=2.0, size=src.shape)
    exact = fit_warp(src, tgt)
    smooth = fit_warp(src, tgt, regularization=10.0)
    res_exact = np.abs(exact(src) - tgt).max()
    res_smooth = np.abs(smooth(src) - tgt).max()
    assert res_exact < 1e-6
    assert res_smooth > 0.1
    # smoother: smaller kernel weights
    assert np.abs(smooth.weights).sum() < np.abs(exact.weights).sum()


def test_per_point_regularization() -> None:
    """Hard points (0) are interpolated while soft points (large value) are only approximated."""
    rng = np.random.default_rng(6)
    src = rng.uniform(-50, 50, size=(30, 3))
    tgt = src + rng.normal(scale=2.0, size=src.shape)
    reg = np.where(np.arange(30) < 10, 0.0, 5.0)
    w = fit_warp(src, tgt, regularization=reg)
    res = np.linalg.norm(w(src) - tgt, axis=1)
    assert res[:10].max() < 1e-6
    assert res[10:].max() > 0.1
    # duplicates are fine when the duplicate is soft
    fit_warp(np.vstack([src, src[10:11]]), np.vstack([tgt, tgt[10:11] + 1.0]), regularization=np.r_[reg, 5.0])


def test_chunked_evaluation_matches_direct(monkeypatch: pytest.MonkeyPatch) -> None:
    import anatoface.mesh.warp as wm

    rng = np.random.default_rng(3)
    src = rng.uniform(-50, 50, size=(20, 3))
    w = fit_warp(src, src + rng.normal(size=src.shape))
    q = rng.uniform(-80, 80, size=(1001, 3))
    full = w(q)
    monkeypatch.setattr(wm, "_CHUNK_ENTRIES", 20 * 7)
    np.testing.assert_allclose(w(q), full, atol=1e-12)


def test_kernel_part_decays_far_from_the_data() -> None:
    """Far from the centres a biharmonic warp with affine part tends to its affine part."""
    rng = np.random.default_rng(4)
    src = rng.uniform(-10, 10, size=(30, 3))
    tgt = src + [5.0, -2.0, 1.0] + rng.normal(scale=0.5, size=src.shape)
    w = fit_warp(src, tgt)
    near = np.abs(w.displacement(src) - (src @ w.affine[:3] + w.affine[3])).max()
    far = np.array([[0.0, 0.0, 1000.0], [700.0, -700.0, 0.0]])
    far_kernel = np.abs(w.displacement(far) - (far @ w.affine[:3] + w.affine[3])).max()
    assert near > 0.2
    assert far_kernel < 0.05 * near


def test_invalid_input() -> None:
    src = np.random.default_rng(5).normal(size=(6, 3))
    with pytest.raises(InputError, match="shape"):
        fit_warp(src[:, :2], src[:, :2])
    with pytest.raises(InputError, match="same shape"):
        fit_warp(src, src[:5])
    with pytest.raises(InputError, match="kernel"):
        fit_warp(src, src, kernel="cubic")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="regularization"):
        fit_warp(src, src, regularization=-1.0)
    with pytest.raises(InputError, match="regularization"):
        fit_warp(src, src, regularization=np.zeros(4))
    with pytest.raises(InputError, match="NaN"):
        fit_warp(np.full((5, 3), np.nan), src[:5])
    with pytest.raises(InputError, match="duplicate"):
        fit_warp(np.vstack([src, src[:1]]), np.vstack([src, src[:1] + 1]))
    planar = np.c_[src[:, :2], np.zeros(6)]
    with pytest.raises(InputError, match="non-coplanar"):
        fit_warp(planar, planar)
    with pytest.raises(InputError, match="non-coplanar"):
        fit_warp(src[:3], src[:3])
    fit_warp(planar, planar + 1.0, affine=False)  # fine without the affine part
    with pytest.raises(InputError, match="width"):
        fit_warp(src, src, kernel="gaussian", width=0.0)
    w = fit_warp(src, src)
    with pytest.raises(InputError, match="points"):
        w(np.zeros((4, 2)))
    with pytest.raises(InputError, match="affine"):
        Warp(centres=src, weights=src, affine=np.zeros((3, 3)))


@pytest.mark.parametrize("kernel", ["biharmonic", "thin_plate", "gaussian"])
def test_smoothing_moves_monotonically_towards_the_affine_fit(kernel):
    """More regularisation: larger residual at the points, never a blow-up, and in the limit
    the affine least-squares fit (the sign of the diagonal term matters for ``r``)."""
    rng = np.random.default_rng(3)
    src = rng.normal(size=(23, 3)) * 50.0
    tgt = src + rng.normal(size=(23, 3)) * 2.0
    res = []
    for lam in (0.0, 0.01, 0.1, 1.0, 10.0, 1e4):
        w = fit_warp(src, tgt, kernel=kernel, regularization=lam)
        res.append(float(np.linalg.norm(w(src) - tgt, axis=1).mean()))
    assert res[0] < 1e-6
    assert all(b >= a - 1e-9 for a, b in zip(res[:-1], res[1:], strict=True)), res
    a, *_ = np.linalg.lstsq(np.hstack([src, np.ones((23, 1))]), tgt, rcond=None)
    affine_res = float(np.linalg.norm(np.hstack([src, np.ones((23, 1))]) @ a - tgt, axis=1).mean())
    assert res[-1] == pytest.approx(affine_res, rel=0.02)


@settings(max_examples=30, deadline=None)
@given(points, st.sampled_from(KERNELS), st.booleans(), st.integers(0, 2**31 - 1))
def test_factorised_system_fits_the_warps_fit_warp_fits(src: np.ndarray, kernel: str, affine: bool,
                                                        seed: int) -> None:
    # one factorisation, several targets: the solution of fit_warp's own solve for each (the same LAPACK
    # factors and back-substitution); the affine part's offset to rounding (a 3-term dot product, whose
    # last bit numpy's SIMD loop may round by the arrays' memory alignment)
    rng = np.random.default_rng(seed)
    reg = rng.uniform(0.0, 0.1, size=len(src)) if seed % 2 else 0.05
    system = warp_system(src, kernel=kernel, regularization=reg, affine=affine)
    for _ in range(3):
        tgt = src + rng.normal(scale=5.0, size=src.shape)
        a, b = system.fit(tgt), fit_warp(src, tgt, kernel=kernel, regularization=reg, affine=affine)
        assert np.array_equal(a.weights, b.weights) and np.array_equal(a.affine[:3], b.affine[:3])
        np.testing.assert_allclose(a.affine[3], b.affine[3], rtol=1e-13, atol=1e-12)
        assert (a.kernel, a.scale, a.width, a.regularization) == (b.kernel, b.scale, b.width, b.regularization)
        assert np.array_equal(a.centres, b.centres)


def test_factorised_system_checks_like_fit_warp() -> None:
    src = np.random.default_rng(1).normal(size=(10, 3))
    with pytest.raises(InputError, match="same shape"):
        warp_system(src).fit(src[:5])
    with pytest.raises(InputError, match="NaN"):
        warp_system(src).fit(np.full_like(src, np.nan))
    with pytest.raises(InputError, match="duplicate"):
        warp_system(np.vstack([src, src[:1]]))
    with pytest.raises(InputError, match="non-coplanar"):
        warp_system(src * [1.0, 1.0, 0.0])


@settings(max_examples=20, deadline=None)
@given(points, st.sampled_from(KERNELS), st.integers(0, 2**31 - 1))
def test_fixed_points_warp_as_the_warp_warps_them(src: np.ndarray, kernel: str, seed: int) -> None:
    # the kernel matrix of fixed points evaluated once: the positions the warp gives, bit for bit, over
    # more than one of its chunks
    rng = np.random.default_rng(seed)
    system = warp_system(src, kernel=kernel, regularization=0.01)
    q = rng.uniform(-150, 150, size=(30_000, 3))
    at = system.at(q)
    for _ in range(2):
        w = system.fit(src + rng.normal(scale=5.0, size=src.shape))
        assert np.array_equal(at.warped(w), w(q))
    with pytest.raises(InputError, match="not fitted by this system"):
        at.warped(fit_warp(src[:-1], src[:-1], kernel=kernel, regularization=0.01))
