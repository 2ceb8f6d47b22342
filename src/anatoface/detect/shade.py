"""Colour images of rendered buffers: the scan's texture, its vertex colours, or shaded geometry.

Shaded geometry is Lambert-shaded with a head light and darkened where the surface lies below its
surroundings (:func:`cavity`, a screen-space measure in mm): the palpebral fissures, the nostrils, the
lip line and the eye sockets then read dark as they do in a photograph (lashes, shadow, the lip line),
which the 2D face detector, trained on photographs, expects.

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

from ..errors import InputError
from ..mesh import face_normals
from .raster import Buffers

#: ambient share of the Lambert shading used when a scan has neither texture nor colours
_AMBIENT = 0.15
#: cavity darkening of shaded geometry: (Gaussian sigma, mm; darkening per mm of depth below the surroundings).
#: A fine scale for the lid and lip lines and the nostrils, a coarse one for the eye sockets; the darkening brings
#: the detector's inner iBUG points on shaded geometry closer to the manual ones (``benchmarks/results_detect.md``)
CAVITY = ((2.0, 0.6), (6.0, 0.2))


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

    def px(yy: np.ndarray, xx: np.ndarray) -> np.ndarray:  # (np.take: faster than image[yy, xx])
        return np.take(flat, yy * w + xx, axis=0)[:, :3].astype(np.float64)

    top = px(y0c, x0c) * (1 - fx) + px(y0c, x1c) * fx
    bottom = px(y1c, x0c) * (1 - fx) + px(y1c, x1c) * fx
    return top * (1 - fy) + bottom * fy


def _gaussian_matrix(n: int, sigma: float) -> np.ndarray:
    """(n, n) matrix of a 1D Gaussian filter (sigma in pixels, taps to 4 sigma, zero outside the image).

    ``G @ a @ G.T`` blurs an (n, n) image as ``scipy.ndimage.gaussian_filter(a, sigma, mode='constant')`` does,
    without importing ``scipy.ndimage`` (a slow import) on every detection.
    """
    r = int(4.0 * sigma + 0.5)
    k = np.arange(n)
    off = k[:, None] - k[None, :]
    g = np.where(np.abs(off) <= r, np.exp(-0.5 * (off / max(sigma, 1e-9)) ** 2), 0.0)
    return g / np.exp(-0.5 * (np.arange(-r, r + 1) / max(sigma, 1e-9)) ** 2).sum()


def cavity(buffers: Buffers, sigma_mm: float) -> np.ndarray:
    """How far each pixel's surface lies behind the Gaussian-weighted mean of its surroundings, mm.

    A screen-space measure (of the depth buffer, so independent of the mesh's resolution): positive in
    creases and pits seen by the camera, negative on ridges and bumps; the background is left out of the
    mean (normalised convolution).

    Parameters
    ----------
    buffers : Buffers
    sigma_mm : float
        Gaussian sigma of the surroundings, mm (> 0).

    Returns
    -------
    (S, S) float64, mm
        0 on the background.

    Examples
    --------
    >>> from anatoface.detect.camera import Camera
    >>> from anatoface.detect.raster import rasterize
    >>> x, y = np.meshgrid(np.linspace(-10, 10, 41), np.linspace(-10, 10, 41))
    >>> v = np.column_stack([x.ravel(), y.ravel(), -2.0 * np.exp(-(x**2 + y**2).ravel() / 2)])
    >>> i = np.arange(41 * 41).reshape(41, 41)
    >>> f = np.concatenate([np.column_stack([i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()]),
    ...                     np.column_stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()])])
    >>> c = cavity(rasterize(v, f, Camera(np.eye(3), np.zeros(3), 3.0, 48)), 2.0)
    >>> bool(c[24, 24] > 1.0), bool(abs(c[24, 3]) < 0.05)
    (True, True)
    """
    if not (np.isfinite(sigma_mm) and sigma_mm > 0):
        raise InputError(f"`sigma_mm` should be > 0, got {sigma_mm!r}")
    m = buffers.face >= 0
    d = np.where(m, buffers.depth, 0.0)
    g = _gaussian_matrix(m.shape[0], float(sigma_mm) * buffers.camera.pixels_per_mm)
    both = g @ np.hstack([d, m.astype(np.float64)])              # the columns' pass, then the rows'
    s = m.shape[1]
    total, weight = both[:, :s] @ g.T, both[:, s:] @ g.T
    mean = total / np.maximum(weight, 1e-9)
    return np.where(m, mean - d, 0.0)


def shade(buffers: Buffers, vertices: np.ndarray, faces: np.ndarray, *, corner_uv: np.ndarray | None = None,
          texture: np.ndarray | None = None, colors: np.ndarray | None = None,
          cavities: tuple[tuple[float, float], ...] = CAVITY) -> np.ndarray:
    """The RGB image of a render: textured, vertex-coloured, or shaded geometry.

    Shaded geometry: Lambert with a head light (flat faces), times ``exp(-sum k * max(cavity, 0))``
    over the ``(sigma_mm, k)`` of ``cavities`` (:func:`cavity`).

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
    cavities : tuple of (float, float)
        Cavity darkening of shaded geometry: Gaussian sigma (mm) and darkening per mm; ``()`` for
        none (plain Lambert).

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
        grey = _AMBIENT + (1.0 - _AMBIENT) * lam
        if cavities:
            dark = sum(k * np.maximum(cavity(buffers, sig), 0.0) for sig, k in cavities).ravel()[on]
            grey = grey * np.exp(-dark)
        out[on] = 255.0 * grey[:, None]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8).reshape(s, s, 3)
