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


def test_a_region_model_ignores_what_lies_outside_it(rng):
    base = rng.normal(size=(80, 3)) * 40
    region = np.zeros(80, bool)
    region[:50] = True
    mode = rng.normal(size=(80, 3))
    mode /= np.linalg.norm(mode[region])
    shapes = base + (rng.normal(size=12) * 10.0)[:, None, None] * mode
    shapes = np.stack([s @ random_rotation(rng).T + rng.normal(size=3) * 10 for s in shapes])
    # the vertices outside the region are junk (an interpolated back of the head, say)
    shapes[:, ~region] += rng.normal(size=(12, 30, 3)) * 25.0
    model = fit_shape_model(shapes, n_modes=2, scale=False, region=region)
    alone = fit_shape_model(shapes[:, region], n_modes=2, scale=False)
    assert model.region is not None and np.array_equal(model.region, region)
    # inside the region: the model of the region's vertices alone (same modes up to sign, same variance)
    assert np.allclose(model.stdev, alone.stdev) and model.explained[0] > 0.99
    assert np.allclose(np.abs((model.modes[:, region] * alone.modes).sum((1, 2))), 1.0)
    # outside it: no variation, and the mean carries the vertices along by each face's alignment
    assert np.abs(model.modes[:, ~region]).max() == 0.0
    assert model.mean.shape == (80, 3) and np.isfinite(model.mean).all()
    # the junk does not leak into the coefficients either
    c = model.project(shapes[0])
    junk = shapes[0].copy()
    junk[~region] += 100.0
    assert np.allclose(model.project(junk), c)
    # the model without a region sees the junk as variation
    assert fit_shape_model(shapes, n_modes=2, scale=False).explained[0] < 0.9


def test_procrustes_and_asymmetry_on_a_region(rng, prototype):
    v = prototype.skin.vertices
    face = prototype.skin.face_region
    mirror = mirror_correspondence(v)
    skewed = v.copy()
    skewed[~face] += [6.0, 0.0, 0.0]  # the back of the head pushed sideways: asymmetric there only
    both = face & face[mirror]
    assert np.median(asymmetry(skewed, mirror, region=both)[both]) < 0.05
    assert np.median(asymmetry(skewed, mirror)[both]) > 0.5  # aligned on everything, the face looks skewed
    with pytest.raises(InputError, match="region"):
        procrustes_align(np.stack([v, v + 1.0]), region=np.ones(5, bool))
    with pytest.raises(InputError, match="at least 3"):
        procrustes_align(np.stack([v, v + 1.0]), region=np.zeros(len(v), bool))
