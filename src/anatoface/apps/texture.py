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

#: allowed atlas heights in texels (the width follows the UV layout, twice the height for ICT);
#: time and memory grow with the texel count (benchmarks/bench_texture.py, results_texture.md)
MIN_HEIGHT, MAX_HEIGHT = 16, 8192

#: texels resampled at a time (bounds the working memory, whatever the atlas size)
_CHUNK = 1 << 16


def check_texture_options(height: int, max_distance_mm: float, *, names: tuple[str, str] = (
        "`height`", "`max_distance_mm`")) -> None:
    """Refuse an atlas height or distance threshold that cannot give a useful texture.

    Parameters
    ----------
    height : int
        Atlas height in texels, :data:`MIN_HEIGHT` to :data:`MAX_HEIGHT`.
    max_distance_mm : float
        Positive, finite distance threshold (mm).
    names : (str, str)
        How to name the two values in the message (``("--height", "--max-distance")`` on the
        command line).

    Raises
    ------
    InputError
        A value out of range.
    """
    if isinstance(height, bool) or not isinstance(height, (int, np.integer)) or not (
            MIN_HEIGHT <= height <= MAX_HEIGHT):
        raise InputError(f"{names[0]} should be an integer from {MIN_HEIGHT} to {MAX_HEIGHT} texels, got {height!r}")
    try:
        d = float(max_distance_mm)
    except (TypeError, ValueError):
        raise InputError(f"{names[1]} should be a positive number of mm, got {max_distance_mm!r}") from None
    if not (np.isfinite(d) and d > 0):
        raise InputError(f"{names[1]} should be a positive, finite number of mm, got {max_distance_mm!r}")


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
    for c in range(img.shape[2]):  # interpolated in double precision without converting the image
        ndimage.map_coordinates(img[..., c], [y, x], output=out[:, c], order=1, mode="nearest")
    return out


def locate_uv(corner_uv: np.ndarray, uv: np.ndarray, *, k: int = 12,
              tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Find the triangle holding each UV point.

    Parameters
    ----------
    corner_uv : (F, 3, 2) float64
        Per-corner texture coordinates of a mesh.
    uv : (N, 2) float64
        Query points in UV space.
    k : int
        Candidate triangles per query (nearest UV centroids).
    tree : scipy.spatial.cKDTree, optional
        KD-tree of the triangles' UV centroids (``corner_uv.mean(axis=1)``), to reuse it over
        several calls; built when not given.

    Returns
    -------
    face : (N,) int64
        Triangle index, -1 where no triangle contains the point.
    bary : (N, 3) float64
    """
    cen = corner_uv.mean(axis=1)
    k = min(k, len(cen))
    if tree is None:
        tree = cKDTree(cen)
    _, cand = tree.query(uv, k=k, workers=-1)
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


def rasterize_uv(corner_uv: np.ndarray, width: int, height: int, u_max: float = 1.0, *,
                 budget: int = 1 << 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangle under each texel centre of a ``height`` x ``width`` atlas.

    Texel ``(y, x)`` (row 0 at the top, v = 1) has its centre at
    ``u = (x + 0.5) / width * u_max``, ``v = 1 - (y + 0.5) / height``. Every triangle is
    scanned over the texels of its bounding box, so the work is about twice the covered area.

    Parameters
    ----------
    corner_uv : (F, 3, 2) float64
        Per-corner texture coordinates.
    width, height : int
        Atlas size in texels.
    u_max : float
        The u range the width spans (UDIM-style atlases run past 1).
    budget : int
        Texel-triangle pairs per batch (memory bound).

    Returns
    -------
    texel : (M,) int64
        Flat texel indices (``y * width + x``) inside a triangle, each once, ascending.
    face : (M,) int64
        The triangle holding each (the lowest index where several share an edge).
    bary : (M, 3) float64

    Examples
    --------
    >>> cuv = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    >>> texel, face, bary = rasterize_uv(cuv, 4, 4)
    >>> len(texel), bool(np.allclose(bary.sum(axis=1), 1))
    (10, True)
    """
    cuv = np.asarray(corner_uv, dtype=np.float64)
    px = np.empty(cuv.shape)
    px[..., 0] = cuv[..., 0] * (width / u_max) - 0.5
    px[..., 1] = (1.0 - cuv[..., 1]) * height - 0.5
    lo = np.ceil(px.min(axis=1) - 1e-9).astype(np.int64)
    hi = np.floor(px.max(axis=1) + 1e-9).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [width - 1, height - 1])
    nx = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    ny = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    count = nx * ny
    ends = np.cumsum(count)
    texels, faces, barys = [], [], []
    f0 = 0
    while f0 < len(cuv):  # batches of whole triangles of about ``budget`` pairs
        base = ends[f0 - 1] if f0 else 0
        f1 = max(f0 + 1, int(np.searchsorted(ends, base + budget, side="right")))
        f = np.repeat(np.arange(f0, f1), count[f0:f1])
        if len(f):
            k = np.arange(len(f)) + base - np.repeat(ends[f0:f1] - count[f0:f1], count[f0:f1])
            x = lo[f, 0] + k % nx[f]
            y = lo[f, 1] + k // nx[f]
            a, b, c = (np.pad(px[f, i], ((0, 0), (0, 1))) for i in range(3))
            w = barycentric(np.stack([x, y, np.zeros(len(x))], axis=1).astype(np.float64), a, b, c)
            inside = (w >= -1e-9).all(axis=1)
            texels.append((y * width + x)[inside])
            faces.append(f[inside])
            barys.append(w[inside])
        f0 = f1
    if not texels:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    texel, face, bary = np.concatenate(texels), np.concatenate(faces), np.concatenate(barys)
    order = np.lexsort((face, texel))
    texel, face, bary = texel[order], face[order], bary[order]
    first = np.ones(len(texel), dtype=bool)
    first[1:] = texel[1:] != texel[:-1]
    return texel[first], face[first], bary[first]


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
        Atlas height in texels (width follows the UV extent), :data:`MIN_HEIGHT` to
        :data:`MAX_HEIGHT`.
    max_distance_mm : float
        Texels whose skin point is farther than this from the scan get no colour (mm,
        positive and finite).
    fill : bool
        Fill uncovered texels from the nearest covered one (so seams and holes do not show black).

    Returns
    -------
    TextureTransfer

    Raises
    ------
    InputError
        ``height`` or ``max_distance_mm`` out of range (:func:`check_texture_options`), skin
        triangles and ``corner_uv`` that do not match, or a scan without faces or an RGB texture.
    """
    check_texture_options(height, max_distance_mm)
    faces = np.asarray(faces)
    if np.shape(corner_uv) != (len(faces), 3, 2):
        raise InputError(f"`corner_uv` should be (F, 3, 2) for the {len(faces):,} skin triangles, shape is "
                         f"{np.shape(corner_uv)}; the fitted skin must be in the prototype's topology")
    if faces.size and not (0 <= faces.min() and faces.max() < len(fitted_vertices)):
        raise InputError(f"`faces` index vertices outside the {len(fitted_vertices):,} fitted vertices")
    if scan_faces is None or len(scan_faces) == 0:
        raise InputError("texture transfer needs a scan mesh with faces and UVs")
    if scan_image.ndim != 3:
        raise InputError("scan texture must be an RGB image")
    height = int(height)
    u_max = float(np.ceil(corner_uv[..., 0].max() - 1e-9))
    width = int(round(height * u_max))
    n = height * width
    all_texels, all_faces, all_bary = rasterize_uv(corner_uv, width, height, u_max)
    closest = MeshClosestPoint(scan_vertices, scan_faces)
    p3 = np.einsum("nk,nkj->nj", all_bary, fitted_vertices[faces[all_faces]])
    # the texels of one skin triangle lie close together: one candidate search per triangle; exact up
    # to max_distance_mm (farther texels are dropped anyway, so the search stops early)
    _, all_dist, all_sf, all_sb = closest.query_clustered(p3, all_faces, max_distance=max_distance_mm)
    img = np.zeros((n, 3), dtype=np.uint8)
    mask = np.zeros(n, dtype=bool)
    for start in range(0, len(all_texels), _CHUNK):  # the colours in chunks (bounded working memory)
        texel = all_texels[start:start + _CHUNK]
        dist, sf, sb = all_dist[start:start + _CHUNK], all_sf[start:start + _CHUNK], all_sb[start:start + _CHUNK]
        sf = np.maximum(sf, 0)  # out of reach (face -1): dropped below by the distance
        suv = np.einsum("nk,nkj->nj", sb, scan_corner_uv[sf])
        col = _sample_bilinear(scan_image[..., :3], suv)
        ok = dist <= max_distance_mm
        idx = texel[ok]
        img[idx] = np.clip(col[ok], 0, 255).astype(np.uint8)
        mask[idx] = True
    img = img.reshape(height, width, 3)
    mask = mask.reshape(height, width)
    if fill and mask.any():
        iy, ix = ndimage.distance_transform_edt(~mask, return_distances=False, return_indices=True)
        img = img[iy, ix]
    return TextureTransfer(img, mask, u_max)
