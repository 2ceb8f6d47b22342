"""The pictures' PNG writer (viewer.png): Pillow reads back the exact pixels."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from anatoface.errors import InputError
from anatoface.viewer.png import PNG_SIGNATURE, encode_png, write_png


@pytest.mark.parametrize("shape", [(1, 1), (7, 13), (120, 90)])
@pytest.mark.parametrize("level", [0, 3, 9])
def test_pillow_reads_back_the_pixels(shape, level):
    rgb = np.random.default_rng(3).integers(0, 256, size=(*shape, 3), dtype=np.uint8)
    rgb[: shape[0] // 2] = (12, 200, 7)  # flat rows too, as the pictures' background
    data = encode_png(rgb, level=level)
    assert data.startswith(PNG_SIGNATURE)
    with Image.open(io.BytesIO(data)) as im:
        im.load()
        assert im.mode == "RGB" and im.size == (shape[1], shape[0])
        assert np.array_equal(np.asarray(im), rgb)


def test_write_png_replaces_the_file(tmp_path):
    path = tmp_path / "a.png"
    path.write_bytes(b"old")
    rgb = np.zeros((4, 5, 3), dtype=np.uint8)
    rgb[1, 2] = (255, 128, 1)
    assert write_png(path, rgb) == path
    assert np.array_equal(np.asarray(Image.open(path)), rgb)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]


@pytest.mark.parametrize("bad", [np.zeros((4, 5), np.uint8), np.zeros((4, 5, 4), np.uint8), np.zeros((4, 5, 3)),
                                 np.zeros((0, 5, 3), np.uint8)])
def test_rejects_what_is_not_an_rgb8_image(bad):
    with pytest.raises(InputError):
        encode_png(bad)


def test_rejects_a_level_outside_zlib_levels():
    with pytest.raises(InputError):
        encode_png(np.zeros((2, 2, 3), np.uint8), level=10)
