"""Texture transfer: resample a scan's texture into the prototype's UV atlas.

Because every reconstruction shares the prototype's UV layout, a texture transferred
this way can be put on any other reconstructed face (texture swapping), averaged over
a population, or edited once for all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import MeshClosestPoint, barycentric


@dataclass(frozen=True, eq=False)
class TextureTransfer:
    """Result of :func:`transfer_texture`.

    Attributes
    ----------
    image : (H, W, 3) uint8
        Texture in the prototype UV atlas (u in [0, u_max], v in [0, 1], row 0 = v 1).
    mask : (H, W) bool
        Texels that got colour from the scan (others were filled from neighbours).
    u_max : float
        Atlas width in UV units (the ICT layout uses two tiles, u in [0, 2]).
    """

    image: np.ndarray
    mask: np.ndarray
    u_max: float


def _sample_bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x = np.clip(uv[:, 0] % 1.0 * (w - 1), 0, w - 1)
    y = np.clip((1.0 - uv[:, 1] % 1.0) * (h - 1), 0, h - 1)
    out = np.empty((len(uv), img.shape[2]))
    for c in range(img.shape[2]):
        out[:, c] = ndimage.map_coordinates(img[..., c].astype(np.float64), [y, x], order=1, mode="nearest")
    return out


def locate_uv(corner_uv: np.ndarray, uv: np.ndarray, *, k: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Find the triangle holding each UV point.

    Parameters
    ----------
    corner_uv : (F, 3, 2) float64
        Per-corner texture coordinates of a mesh.
    uv : (N, 2) float64
        Query points in UV space.
    k : int
        Candidate triangles per query (nearest UV centroids).

    Returns
    -------
    face : (N,) int64
        Triangle index, -1 where no triangle contains the point.
    bary : (N, 3) float64
    """
    cen = corner_uv.mean(axis=1)
    k = min(k, len(cen))
    _, cand = cKDTree(cen).query(uv, k=k, workers=-1)
    cand = cand.reshape(len(uv), k)
    a = np.zeros((len(uv) * k, 3))
    b = np.zeros_like(a)
    c = np.zeros_like(a)
    tri = corner_uv[cand.ravel()]
    a[:, :2], b[:, :2], c[:, :2] = tri[:, 0], tri[:, 1], tri[:, 2]
    p = np.zeros_like(a)
    p[:, :2] = np.repeat(uv, k, axis=0)
    w = barycentric(p, a, b, c).reshape(len(uv), k, 3)
    inside = (w >= -1e-9).all(axis=2)
    first = np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
    rows = np.arange(len(uv))
    face = np.where(first >= 0, cand[rows, np.maximum(first, 0)], -1)
    bary = w[rows, np.maximum(first, 0)]
    return face.astype(np.int64), bary


def transfer_texture(fitted_vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray,
                     scan_vertices: np.ndarray, scan_faces: np.ndarray, scan_corner_uv: np.ndarray,
                     scan_image: np.ndarray, *, height: int = 1024, max_distance_mm: float = 3.0,
                     fill: bool = True) -> TextureTransfer:
    """Resample a textured scan into the prototype's UV atlas through a reconstruction.

    For every texel of the prototype atlas: find its skin triangle in UV space, the 3D
    point on the fitted skin, the closest point on the scan, that point's scan UV, and
    the colour of the scan texture there.

    Parameters
    ----------
    fitted_vertices : (V, 3) float64, mm
        Reconstructed skin (scan frame).
    faces : (F, 3) int64
        Prototype skin triangles.
    corner_uv : (F, 3, 2) float64
        Prototype per-corner UVs (:attr:`anatoface.prototype.Skin.corner_uv`).
    scan_vertices : (N, 3) float64, mm
    scan_faces : (G, 3) int64
    scan_corner_uv : (G, 3, 2) float64
        Scan per-corner UVs.
    scan_image : (h, w, 3) uint8
        Scan texture.
    height : int
        Atlas height in texels (width follows the UV extent).
    max_distance_mm : float
        Texels whose skin point is farther than this from the scan get no colour.
    fill : bool
        Fill uncovered texels from the nearest covered one (so seams and holes do not show black).

    Returns
    -------
    TextureTransfer
    """
    if scan_faces is None or len(scan_faces) == 0:
        raise InputError("texture transfer needs a scan mesh with faces and UVs")
    if scan_image.ndim != 3:
        raise InputError("scan texture must be an RGB image")
    u_max = float(np.ceil(corner_uv[..., 0].max() - 1e-9))
    width = int(round(height * u_max))
    ys, xs = np.mgrid[0:height, 0:width]
    uv = np.stack([(xs.ravel() + 0.5) / width * u_max, 1.0 - (ys.ravel() + 0.5) / height], axis=1)
    face, bary = locate_uv(corner_uv, uv)
    hit = face >= 0
    p3 = np.einsum("nk,nkj->nj", bary[hit], fitted_vertices[faces[face[hit]]])
    _, dist, sf, sb = MeshClosestPoint(scan_vertices, scan_faces).query(p3)
    suv = np.einsum("nk,nkj->nj", sb, scan_corner_uv[sf])
    col = _sample_bilinear(scan_image[..., :3], suv)
    ok = dist <= max_distance_mm
    img = np.zeros((height * width, 3))
    mask = np.zeros(height * width, dtype=bool)
    idx = np.flatnonzero(hit)[ok]
    img[idx] = col[ok]
    mask[idx] = True
    img = img.reshape(height, width, 3)
    mask = mask.reshape(height, width)
    if fill and mask.any():
        _, (iy, ix) = ndimage.distance_transform_edt(~mask, return_indices=True)
        img = img[iy, ix]
    return TextureTransfer(np.clip(img, 0, 255).astype(np.uint8), mask, u_max)
