"""Texture images: a path to an image file or an (H, W, 3|4) uint8 array, as encoded bytes."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import InputError

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


def check_image_array(name: str, img) -> np.ndarray:
    """``img`` as an (H, W, 3) or (H, W, 4) uint8 array."""
    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InputError(f"`{name}` should be an (H, W, 3) or (H, W, 4) image, shape is {arr.shape}")
    if arr.dtype != np.uint8:
        raise InputError(f"`{name}` should be a uint8 image, dtype is {arr.dtype}")
    return arr


def encode_png(img: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3|4) uint8 image."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def texture_bytes(texture, name: str = "texture") -> tuple[bytes, str, str]:
    """Encode a texture argument.

    Parameters
    ----------
    texture : str, Path or (H, W, 3|4) uint8 array
        A PNG/JPEG file (copied byte for byte), any other image file PIL can read
        (re-encoded as PNG), or pixels (encoded as PNG).

    Returns
    -------
    data : bytes
    mime : {'image/png', 'image/jpeg'}
    suffix : {'.png', '.jpg'}
    """
    if isinstance(texture, (str, Path)):
        p = Path(texture)
        if not p.is_file():
            raise InputError(f"`{name}`: no such image file: {p}")
        suffix = p.suffix.lower()
        if suffix in _MIME:
            data = p.read_bytes()
            return data, _MIME[suffix], ".png" if suffix == ".png" else ".jpg"
        try:
            from PIL import Image

            with Image.open(p) as im:
                arr = np.asarray(im.convert("RGBA" if "A" in im.mode else "RGB"))
        except Exception as exc:  # PIL raises many types for bad images
            raise InputError(f"`{name}`: cannot read image {p} ({type(exc).__name__})") from None
        return encode_png(arr), "image/png", ".png"
    arr = check_image_array(name, texture)
    return encode_png(arr), "image/png", ".png"
