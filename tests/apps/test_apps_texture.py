import numpy as np
import pytest

from anatoface.apps.texture import locate_uv, rasterize_uv, transfer_texture, transfer_vertex_colors
from anatoface.errors import InputError


def plane(n=20, size=100.0):
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    v = np.stack([i.ravel() * size / (n - 1), j.ravel() * size / (n - 1), np.zeros(n * n)], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    uv = v[:, :2] / size
    return v, f, uv[f]


def test_locate_uv_finds_containing_triangle(rng):
    v, f, cuv = plane(8)
    q = rng.uniform(0.01, 0.99, size=(500, 2))
    face, bary = locate_uv(cuv, q)
    assert (face >= 0).all()
    back = np.einsum("nk,nkj->nj", bary, cuv[face])
    assert np.allclose(back, q)


@pytest.mark.parametrize("budget", [1 << 22, 37])
def test_rasterize_uv_agrees_with_locate_uv(prototype, budget):
    """Every texel centre inside a prototype UV triangle is found once, in a triangle that holds it."""
    cuv = prototype.skin.corner_uv
    u_max = float(np.ceil(cuv[..., 0].max() - 1e-9))
    h = 64
    w = int(round(h * u_max))
    texel, face, bary = rasterize_uv(cuv, w, h, u_max, budget=budget)
    assert np.all(np.diff(texel) > 0)
    ys, xs = np.divmod(np.arange(w * h), w)
    uv = np.stack([(xs + 0.5) / w * u_max, 1.0 - (ys + 0.5) / h], axis=1)
    want, _ = locate_uv(cuv, uv, k=64)
    assert np.array_equal(texel, np.flatnonzero(want >= 0))
    back = np.einsum("nk,nkj->nj", bary, cuv[face])
    assert np.allclose(back, uv[texel], atol=1e-9)
    assert (bary >= -1e-9).all()


def test_transfer_reproduces_scan_texture():
    v, f, cuv = plane(15)
    # a scan of the same plane, 0.5 mm above, finer, with a stripe texture
    sv, sf, scuv = plane(31)
    sv = sv + [0, 0, 0.5]
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, :32] = [255, 0, 0]
    img[:, 32:] = [0, 0, 255]
    res = transfer_texture(v, f, cuv, sv, sf, scuv, img, height=64)
    assert res.mask.mean() > 0.95
    left = res.image[:, 5:25].reshape(-1, 3).mean(0)
    right = res.image[:, 40:60].reshape(-1, 3).mean(0)
    assert left[0] > 200 and left[2] < 50 and right[2] > 200 and right[0] < 50


def test_far_scan_gives_no_colour():
    v, f, cuv = plane(10)
    sv, sf, scuv = plane(10)
    img = np.full((8, 8, 3), 200, np.uint8)
    res = transfer_texture(v, f, cuv, sv + [0, 0, 50.0], sf, scuv, img, height=32, fill=False)
    assert not res.mask.any()


def _colour(p):
    """A smooth colour field over the 100 mm plane, 0–255."""
    return np.stack([2.55 * p[:, 0], 2.55 * p[:, 1], 255 - 1.2 * (p[:, 0] + p[:, 1])], axis=1)


@pytest.mark.parametrize("as_cloud", [False, True])
def test_vertex_colours_are_resampled_into_the_atlas(as_cloud):
    v, f, cuv = plane(15)
    sv, sf, _ = plane(61)  # a finer coloured scan of the same plane, 0.3 mm above
    sv = sv + [0, 0, 0.3]
    col = _colour(sv).astype(np.uint8)
    res = transfer_vertex_colors(v, f, cuv, sv, col, None if as_cloud else sf, height=64, k=1 if as_cloud else 4)
    assert res.mask.mean() > 0.95
    # each covered texel has the colour of its point on the plane (texel centre u, v -> x, y = 100 u, 100 v)
    ys, xs = np.nonzero(res.mask)
    p = np.stack([(xs + 0.5) / 64 * 100, (1 - (ys + 0.5) / 64) * 100, np.zeros(len(xs))], axis=1)
    err = np.abs(res.image[ys, xs].astype(float) - _colour(p))
    # a cloud gives its nearest point's colour (spacing 1.7 mm, about 4.3 colour levels per mm)
    assert np.median(err) < (4.0 if as_cloud else 1.0) and err.max() < (12 if as_cloud else 3)


def test_vertex_colours_in_0_1_floats_and_bad_colours():
    v, f, cuv = plane(8)
    sv, sf, _ = plane(20)
    a = transfer_vertex_colors(v, f, cuv, sv, _colour(sv) / 255.0, sf, height=32)
    b = transfer_vertex_colors(v, f, cuv, sv, np.rint(_colour(sv)).astype(np.uint8), sf, height=32)
    assert np.abs(a.image.astype(int) - b.image.astype(int)).max() <= 1
    with pytest.raises(InputError, match="scan_colors"):
        transfer_vertex_colors(v, f, cuv, sv, np.zeros((3, 3)), sf, height=32)
    with pytest.raises(InputError, match="NaN"):
        transfer_vertex_colors(v, f, cuv, sv, np.full((len(sv), 3), np.nan), sf, height=32)
    with pytest.raises(InputError, match="`k`"):
        transfer_vertex_colors(v, f, cuv, sv, _colour(sv) / 255.0, None, height=32, k=0)
    far = transfer_vertex_colors(v, f, cuv, sv + [0, 0, 10.0], _colour(sv) / 255.0, None, height=32)
    assert not far.mask.any()
