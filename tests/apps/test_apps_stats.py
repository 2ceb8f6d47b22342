import numpy as np
import pytest

from anatoface.apps.morph import morph
from anatoface.apps.stats import (
    asymmetry,
    fit_shape_model,
    mirror_correspondence,
    procrustes_align,
    similarity_to,
)
from anatoface.errors import InputError


def random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_similarity_recovers_transform(rng):
    x = rng.normal(size=(40, 3)) * 30
    r = random_rotation(rng)
    y = 1.7 * x @ r.T + [3, -4, 5]
    s, r2, t = similarity_to(x, y)
    assert np.isclose(s, 1.7) and np.allclose(r2, r) and np.allclose(t, [3, -4, 5])


def test_shape_model_finds_planted_modes(rng):
    base = rng.normal(size=(60, 3)) * 40
    m1 = rng.normal(size=(60, 3))
    m1 /= np.linalg.norm(m1)
    m2 = rng.normal(size=(60, 3))
    m2 -= (m2 * m1).sum() * m1
    m2 /= np.linalg.norm(m2)
    coeffs = rng.normal(size=(30, 2)) * [20.0, 5.0]
    shapes = base + coeffs[:, [0], None] * m1 + coeffs[:, [1], None] * m2
    shapes = np.stack([s @ random_rotation(rng).T + rng.normal(size=3) * 10 for s in shapes])
    model = fit_shape_model(shapes, n_modes=3, scale=False)
    assert model.explained[:2].sum() > 0.99
    # the first mode is the planted one (up to sign), in the frame of the consensus
    _, r, _ = similarity_to(base, model.mean, scale=False)
    assert abs((model.modes[0] * (m1 @ r.T)).sum()) > 0.95
    c = model.project(shapes[0])
    assert np.allclose(model.reconstruct(c), procrustes_align(shapes, scale=False)[0][0], atol=0.5)


def test_asymmetry_of_symmetric_face_is_zero(prototype):
    v = prototype.skin.vertices
    mirror = mirror_correspondence(v)
    a = asymmetry(v, mirror)
    assert np.median(a) < 0.05
    bumped = v.copy()
    bumped[v[:, 0] > 20] += [0, 0, 2.0]
    assert np.median(asymmetry(bumped, mirror)[v[:, 0] > 20]) > 1.0


def test_morph_endpoints_and_invalid():
    a = np.zeros((5, 3))
    b = np.arange(15.0).reshape(5, 3)
    seq = morph(a, b, np.linspace(0, 1, 3), align=False)
    assert np.allclose(seq[0], a) and np.allclose(seq[-1], b) and np.allclose(seq[1], b / 2)
    with pytest.raises(InputError):
        morph(a, b[:4], 0.5)
    with pytest.raises(InputError):
        fit_shape_model(np.zeros((1, 5, 3)))
