"""Colour images of rendered buffers: the scan's texture, its vertex colours, or shaded geometry.

Examples
--------
>>> from anatoface.detect.camera import Camera
>>> from anatoface.detect.raster import rasterize
>>> v = np.array([[-1.0, -1, 0], [1, -1, 0], [0, 1, 0]])
>>> buf = rasterize(v, np.array([[0, 1, 2]]), Camera(np.eye(3), np.zeros(3), 4.0, 16))
>>> img = shade(buf, v, np.array([[0, 1, 2]]), colors=np.array([[1.0, 0, 0]] * 3))
>>> img.shape, img.dtype.name, img[8, 8].tolist(), img[0, 0].tolist()
((16, 16, 3), 'uint8', [255, 0, 0], [0, 0, 0])
"""

from __future__ import annotations

import numpy as np

from ..mesh import face_normals
from .raster import Buffers

#: ambient share of the Lambert shading used when a scan has neither texture nor colours
_AMBIENT = 0.15


def sample_image(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of an image at texture coordinates (OBJ convention: ``v`` up, repeat outside [0, 1]).

    Parameters
    ----------
    image : (H, W, 3) uint8
    uv : (N, 2) float64

    Returns
    -------
    (N, 3) float64 in [0, 255]
    """
    h, w = image.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * w - 0.5
    y = (1.0 - np.mod(uv[:, 1], 1.0)) * h - 0.5
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0c, x1c = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    y0c, y1c = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    flat = image.reshape(h * w, -1)

    def px(yy: np.ndarray, xx: np.ndarray) -> np.ndarray:  # (np.take: 3x faster than image[yy, xx])
        return np.take(flat, yy * w + xx, axis=0)[:, :3].astype(np.float64)

    top = px(y0c, x0c) * (1 - fx) + px(y0c, x1c) * fx
    bottom = px(y1c, x0c) * (1 - fx) + px(y1c, x1c) * fx
    return top * (1 - fy) + bottom * fy


def shade(buffers: Buffers, vertices: np.ndarray, faces: np.ndarray, *, corner_uv: np.ndarray | None = None,
          texture: np.ndarray | None = None, colors: np.ndarray | None = None) -> np.ndarray:
    """The RGB image of a render: textured, vertex-coloured, or Lambert-shaded with a head light.

    Parameters
    ----------
    buffers : Buffers
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    corner_uv : (F, 3, 2) float64, optional
        Texture coordinates of every face corner (used with ``texture``).
    texture : (H, W, 3) uint8, optional
    colors : (V, 3) float64 in [0, 1], optional
        Vertex colours (used when there is no texture).

    Returns
    -------
    (S, S, 3) uint8
        Background black.
    """
    s = buffers.camera.size
    out = np.zeros((s * s, 3))
    m = buffers.face.ravel()
    on = np.nonzero(m >= 0)[0]
    t = m[on]
    bary = buffers.bary.reshape(-1, 3)[on]
    if texture is not None and corner_uv is not None:
        uv = np.einsum("ij,ijk->ik", bary, corner_uv[t])
        ok = np.isfinite(uv).all(axis=1)
        out[on[ok]] = sample_image(texture, uv[ok])
        on, t, bary = on[~ok], t[~ok], bary[~ok]    # corners without a uv: shaded below
    if colors is not None and len(on):
        out[on] = 255.0 * np.clip(np.einsum("ij,ijk->ik", bary, colors[faces[t]]), 0.0, 1.0)
    elif len(on):
        n = face_normals(vertices, faces)[t]
        lam = np.abs(n @ buffers.camera.forward)
        out[on] = 255.0 * (_AMBIENT + (1.0 - _AMBIENT) * lam)[:, None]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8).reshape(s, s, 3)
