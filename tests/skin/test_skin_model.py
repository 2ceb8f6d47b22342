"""Tests of anatoface.skin.model and anatoface.skin.forces."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.mesh import face_areas
from anatoface.skin.forces import (
    bending_forces,
    build_features,
    shape_forces,
    spring_forces,
    zero_length_forces,
)
from anatoface.skin.model import SkinModel


def grid(n=8, h=1.0):
    """A flat n×n vertex sheet in the xy plane, (V, 3) mm and (F, 3) faces."""
    u, v = np.meshgrid(np.arange(n) * h, np.arange(n) * h)
    verts = np.c_[u.ravel(), v.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    return verts, faces


def test_model_structure():
    v, f = grid(5)
    m = SkinModel.from_mesh(v, f, density=2e-6)
    d = m.incidence @ v
    assert np.allclose(np.linalg.norm(d, axis=1), m.rest_lengths)
    assert np.allclose(m.laplacian @ np.ones(len(v)), 0)
    assert m.masses.sum() == pytest.approx(2e-6 * face_areas(v, f).sum())
    assert m.boundary.sum() == 16  # the rim of a 5×5 grid
    assert m.degree.max() == 6


def test_invalid_input():
    v, f = grid(3)
    with pytest.raises(InputError):
        SkinModel.from_mesh(v, None)
    with pytest.raises(InputError):
        SkinModel.from_mesh(v, f, density=0.0)
    with pytest.raises(InputError):
        SkinModel.from_mesh(v[:, :2], f)


def test_forces_vanish_at_rest():
    v, f = grid(6)
    m = SkinModel.from_mesh(v, f)
    for fn in (spring_forces, shape_forces, bending_forces):
        force, energy = fn(m, v, 1.0)
        assert np.abs(force).max() < 1e-12
        assert energy == pytest.approx(0.0, abs=1e-20)


@pytest.mark.parametrize("fn", [spring_forces, shape_forces, bending_forces])
def test_forces_are_minus_energy_gradient(fn):
    rng = np.random.default_rng(0)
    v, f = grid(5)
    m = SkinModel.from_mesh(v, f)
    x = v + rng.normal(scale=0.2, size=v.shape)
    force, _ = fn(m, x, 0.7)
    eps = 1e-6
    for i, c in [(3, 0), (12, 2), (20, 1)]:
        xp, xm = x.copy(), x.copy()
        xp[i, c] += eps
        xm[i, c] -= eps
        g = (fn(m, xp, 0.7)[1] - fn(m, xm, 0.7)[1]) / (2 * eps)
        assert force[i, c] == pytest.approx(-g, rel=1e-5, abs=1e-8)


def test_zero_length_force_is_paper_eq2():
    # Eq. 2: alpha * (|x - p| / H) * unit(p - x) == (alpha / H) * (p - x)
    rng = np.random.default_rng(1)
    x, p = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    alpha, h = 2.0, 0.5
    f, _ = zero_length_forces(x, p, np.full(4, alpha / h))
    d = np.linalg.norm(p - x, axis=1, keepdims=True)
    assert np.allclose(f, alpha * (d / h) * (p - x) / d)


def test_features_drag_neighbourhood():
    v, f = grid(9)
    m = SkinModel.from_mesh(v, f)
    centre = 40  # middle vertex of a 9×9 grid
    s = v[centre] + [0.0, 0.0, 2.0]
    feat = build_features(m, np.array([[centre] * 3]), np.array([[1.0, 0, 0]]), s[None], ("x",), q_ref=2)
    target, k = feat.targets(v, 3.0)
    assert np.allclose(target[centre], s)
    assert k[centre] == pytest.approx(3.0)
    near = feat.vertex[feat.falloff > 0]
    assert len(near) == len(set(near.tolist()))
    assert np.allclose(target[near] - v[near], [0, 0, 2.0])  # the neighbourhood translates
    far = np.setdiff1d(np.arange(len(v)), feat.vertex)
    assert np.all(k[far] == 0)
    # falloff decreases with hops and is zero beyond q_ref
    assert feat.falloff.max() == 1.0 and feat.falloff.min() == pytest.approx(1 / 3)
