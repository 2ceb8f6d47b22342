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

import functools

import numpy as np
from scipy import sparse

from ..errors import InputError
from ..mesh import adjacency, edges, face_areas, face_normals, vertex_normals
from .raster import Buffers

#: ambient share of the Lambert shading used when a scan has neither texture nor colours
_AMBIENT = 0.15
#: cavity darkening of shaded geometry: (Gaussian sigma, mm; darkening per mm of depth below the surroundings).
#: A fine scale for the lid and lip lines and the nostrils, a coarse one for the eye sockets; the darkening brings
#: the detector's inner iBUG points on shaded geometry closer to the manual ones (``benchmarks/results_detect.md``)
CAVITY = ((2.0, 0.6), (6.0, 0.2))
#: Gaussian sigma over which :func:`cavity` averages a pixel's own depth, mm (range-scan noise along the ray)
DEPTH_NOISE_MM = 0.75
#: radius over which the shading normals of shaded geometry are averaged, mm (:func:`shading_normals`): a range
#: scan's noise along the ray (0.1-0.3 mm on ~0.6 mm spacing) tilts its triangles' normals by tens of degrees,
#: which Lambert-shades its skin as salt-and-pepper noise the 2D detector finds no face in
NORMAL_MM = 1.5
#: size of the holes painted over in shaded geometry, mm (:func:`_fill_holes`): a range scan's dropouts
HOLE_MM = 12.0
#: share of surface in a background pixel's neighbourhood that makes it a hole's
_HOLE_COVER = 0.6
#: most averaging steps of :func:`shading_normals` (a very fine mesh is averaged over a smaller radius)
_MAX_STEPS = 40


def shading_normals(vertices: np.ndarray, faces: np.ndarray, radius_mm: float = NORMAL_MM) -> np.ndarray | None:
    """Unit vertex normals for shading, averaged over about ``radius_mm`` of the surface; ``None`` on a coarse mesh.

    Area-weighted vertex normals, then ``n`` steps of area-weighted averaging over each vertex and its
    edge neighbours, ``n = floor((radius_mm / e)^2)`` for the median edge length ``e`` (a diffusion
    whose reach grows as the square root of its steps; at most :data:`_MAX_STEPS`). A mesh whose edges are
    longer than ``radius_mm`` (``n = 0``: a decimated or modelled mesh, not a raw range scan, whose noise lies
    below its spacing) keeps the flat shading of its own triangles: ``None``. Smooth shading of such meshes
    made the detector's points worse on james and DemoFace (ADR 021). Used for shading only: the geometry the
    landmarks are lifted onto is the scan's own.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    radius_mm : float
        Averaging radius, mm (0: ``None``).

    Returns
    -------
    (V, 3) float64 or None
        Unit normals (zero on vertices no face uses); ``None``: shade the triangles flat.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> shading_normals(v, np.array([[0, 1, 2]]))[0].tolist()
    [0.0, 0.0, 1.0]
    >>> shading_normals(10 * v, np.array([[0, 1, 2]])) is None
    True
    """
    if not radius_mm > 0 or len(faces) == 0:
        return None
    e = edges(faces)
    edge = float(np.median(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)))
    steps = int(min(_MAX_STEPS, np.floor((radius_mm / max(edge, 1e-9)) ** 2)))
    if steps == 0:
        return None
    n = vertex_normals(vertices, faces)
    area = np.bincount(np.asarray(faces).ravel(), weights=np.repeat(face_areas(vertices, faces), 3),
                       minlength=len(vertices))
    a = adjacency(faces, len(vertices)).tocsr()
    a.setdiag(1.0)
    a = a.multiply(area[None, :]).tocsr()                    # row i: area-weighted sum over i's 1-ring and i
    for _ in range(steps):
        n = a @ n
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return n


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


@functools.lru_cache(maxsize=16)
def _gaussian_matrix(n: int, sigma: float) -> sparse.csr_matrix:
    """(n, n) banded sparse matrix of a 1D Gaussian filter (sigma in pixels, taps to 4 sigma, zero outside the image).

    ``G @ a @ G.T`` blurs an (n, n) image as ``scipy.ndimage.gaussian_filter(a, sigma, mode='constant')`` does,
    without importing ``scipy.ndimage`` (a slow import) on every detection; stored as its band only (the taps
    within 4 sigma), so that a product costs the band's width, not the image's.
    """
    r = int(4.0 * sigma + 0.5)
    taps = np.exp(-0.5 * (np.arange(-r, r + 1) / max(sigma, 1e-9)) ** 2)
    taps = taps / taps.sum()
    k = min(r, n - 1)                                        # taps that can fall inside the image
    off = np.arange(-k, k + 1)
    rows = np.repeat(np.arange(n), len(off))
    cols = rows + np.tile(off, n)
    keep = (cols >= 0) & (cols < n)
    return sparse.csr_matrix((np.tile(taps[r - k:r + k + 1], n)[keep], (rows[keep], cols[keep])), shape=(n, n))


def _blur_pair(a: np.ndarray, b: np.ndarray, sigma_px: float) -> tuple[np.ndarray, np.ndarray]:
    """``G a G^T`` and ``G b G^T`` of two (n, n) images (:func:`_gaussian_matrix`): the columns' pass, then the rows'."""
    g = _gaussian_matrix(a.shape[0], float(sigma_px))
    n = a.shape[1]
    both = g @ np.hstack([a, b])
    back = g @ np.hstack([both[:, :n].T, both[:, n:].T])
    return back[:, :n].T, back[:, n:].T


def cavity(buffers: Buffers, sigma_mm: float, depth_noise_mm: float = 0.0) -> np.ndarray:
    """How far each pixel's surface lies behind the Gaussian-weighted mean of its surroundings, mm.

    A screen-space measure (of the depth buffer, so independent of the mesh's resolution): positive in
    creases and pits seen by the camera, negative on ridges and bumps; the background is left out of the
    mean (normalised convolution).

    Parameters
    ----------
    buffers : Buffers
    sigma_mm : float
        Gaussian sigma of the surroundings, mm (> 0).
    depth_noise_mm : float
        The pixel's own depth is its Gaussian-weighted mean over this sigma, mm (a range scan's noise
        along the ray would otherwise read as pits and bumps pixel by pixel; :data:`DEPTH_NOISE_MM`); 0 for
        the raw depth.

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
    mean = _blur(d, m, float(sigma_mm) * buffers.camera.pixels_per_mm)
    if depth_noise_mm > 0:  # the pixel's own depth, averaged over the scanner's noise
        d = _blur(d, m, float(depth_noise_mm) * buffers.camera.pixels_per_mm)
    return np.where(m, mean - d, 0.0)


def _blur(d: np.ndarray, m: np.ndarray, sigma_px: float) -> np.ndarray:
    """Normalised Gaussian convolution of ``d`` over the pixels ``m`` (the background left out)."""
    total, weight = _blur_pair(d, m.astype(np.float64), sigma_px)
    return total / np.maximum(weight, 1e-9)


def _fill_holes(out: np.ndarray, buffers: Buffers, hole_mm: float) -> None:
    """Paint background pixels that the surface surrounds with the normalised-convolution mean grey, in place.

    A background pixel is a hole's when the share of surface pixels in its Gaussian neighbourhood (sigma
    ``hole_mm``) exceeds :data:`_HOLE_COVER` (outside a convex silhouette the share stays below one half).
    """
    m = buffers.face >= 0
    grey = out[:, 0].reshape(m.shape)
    total, weight = _blur_pair(np.where(m, grey, 0.0), m.astype(np.float64),
                               float(hole_mm) * buffers.camera.pixels_per_mm)
    hole = ~m & (weight > _HOLE_COVER)
    out[hole.ravel()] = (total[hole] / weight[hole])[:, None]


def hole_depth(buffers: Buffers, hole_mm: float) -> np.ndarray:
    """Depth interpolated over the scan's holes (the pixels :func:`_fill_holes` paints), mm.

    Parameters
    ----------
    buffers : Buffers
    hole_mm : float
        As :func:`shade`'s (> 0).

    Returns
    -------
    (S, S) float64, mm
        The normalised-convolution mean depth around each hole pixel; NaN elsewhere (on the surface and on
        the background outside it).
    """
    m = buffers.face >= 0
    total, weight = _blur_pair(np.where(m, buffers.depth, 0.0), m.astype(np.float64),
                               float(hole_mm) * buffers.camera.pixels_per_mm)
    hole = ~m & (weight > _HOLE_COVER)
    return np.where(hole, total / np.maximum(weight, 1e-9), np.nan)


def shade(buffers: Buffers, vertices: np.ndarray, faces: np.ndarray, *, corner_uv: np.ndarray | None = None,
          texture: np.ndarray | None = None, colors: np.ndarray | None = None,
          cavities: tuple[tuple[float, float], ...] = CAVITY, normals: np.ndarray | None = None,
          hole_mm: float = 0.0, depth_noise_mm: float = 0.0) -> np.ndarray:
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
    normals : (V, 3) float64, optional
        Vertex normals of shaded geometry, interpolated over each triangle (e.g.
        :func:`shading_normals`); by default each triangle's own (flat shading).
    hole_mm : float
        Shaded geometry only: paint the scan's holes up to about this size (background pixels the surface
        surrounds) with the grey around them, mm (:func:`_fill_holes`); 0 for none (holes stay black, and
        a dark blob in a cheek reads as an eye to the 2D detector).
    depth_noise_mm : float
        Shaded geometry only: :func:`cavity`'s ``depth_noise_mm``.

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
        if normals is None:
            n = face_normals(vertices, faces)[t]
        else:
            n = np.einsum("ij,ijk->ik", bary, normals[faces[t]])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        lam = np.abs(n @ buffers.camera.forward)
        grey = _AMBIENT + (1.0 - _AMBIENT) * lam
        if cavities:
            dark = sum(k * np.maximum(cavity(buffers, sig, depth_noise_mm), 0.0) for sig, k in cavities).ravel()[on]
            grey = grey * np.exp(-dark)
        out[on] = 255.0 * grey[:, None]
        if hole_mm > 0:
            _fill_holes(out, buffers, hole_mm)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8).reshape(s, s, 3)
