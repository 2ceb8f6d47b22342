"""Texture transfer: resample a scan's texture into the prototype's UV atlas.

Because every reconstruction shares the prototype's UV layout, a texture transferred
this way can be put on any other reconstructed face (texture swapping), averaged over
a population, or edited once for all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import MeshClosestPoint, barycentric
from ..paramspec import positive_mm

#: allowed atlas heights in texels (the width follows the UV layout, twice the height for ICT);
#: time and memory grow with the texel count (benchmarks/bench_texture.py, results_texture.md)
MIN_HEIGHT, MAX_HEIGHT = 16, 8192

#: texels resampled at a time (bounds the working memory, whatever the atlas size)
_CHUNK = 1 << 16


def check_texture_options(height: int, reach_mm: float, *, names: tuple[str, str] = (
        "`height`", "`reach_mm`")) -> None:
    """Refuse an atlas height or texel reach that cannot give a useful texture.

    Parameters
    ----------
    height : int
        Atlas height in texels, :data:`MIN_HEIGHT` to :data:`MAX_HEIGHT`.
    reach_mm : float
        Texel-to-scan distance beyond which texels take no scan colour (mm), positive and finite.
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
    positive_mm(reach_mm, names[1], role="the texels' reach")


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
    from scipy import ndimage  # (LAZY) 0.15 s of imports, for a texture only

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
                     scan_image: np.ndarray, *, height: int = 1024, reach_mm: float = 3.0,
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
    reach_mm : float
        The texels' reach (mm, positive and finite): texels whose skin point is farther than
        this from the scan take no colour from it (left unfilled, or filled from their
        neighbours with ``fill``). Not a correspondence limit: the fit's own distance limit
        (:class:`anatoface.params.CorrespondenceParams`) plays no part here.
    fill : bool
        Fill uncovered texels from the nearest covered one (so seams and holes do not show black).

    Returns
    -------
    TextureTransfer

    Raises
    ------
    InputError
        ``height`` or ``reach_mm`` out of range (:func:`check_texture_options`), skin
        triangles and ``corner_uv`` that do not match, or a scan without faces or an RGB texture.
    """
    if scan_faces is None or len(scan_faces) == 0:
        raise InputError("texture transfer needs a scan mesh with faces and UVs")
    if scan_image.ndim != 3:
        raise InputError("scan texture must be an RGB image")
    atlas = _Atlas.of(fitted_vertices, faces, corner_uv, height, reach_mm)
    closest = MeshClosestPoint(scan_vertices, scan_faces)
    # the texels of one skin triangle lie close together: one candidate search per triangle; exact up
    # to reach_mm (farther texels are dropped anyway, so the search stops early)
    _, all_dist, all_sf, all_sb = closest.query_clustered(atlas.points, atlas.faces, max_distance=reach_mm)

    def colours(sl: slice) -> tuple[np.ndarray, np.ndarray]:
        sf = np.maximum(all_sf[sl], 0)  # out of reach (face -1): dropped by the distance
        suv = np.einsum("nk,nkj->nj", all_sb[sl], scan_corner_uv[sf])
        return _sample_bilinear(scan_image[..., :3], suv), all_dist[sl] <= reach_mm

    return atlas.paint(colours, fill=fill)


def transfer_vertex_colors(fitted_vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray,
                           scan_vertices: np.ndarray, scan_colors: np.ndarray, scan_faces: np.ndarray | None = None,
                           *, height: int = 1024, reach_mm: float = 3.0, k: int = 4,
                           fill: bool = True) -> TextureTransfer:
    """Resample a scan's per-vertex colours into the prototype's UV atlas through a reconstruction.

    For scans that carry colour per point instead of a texture image (structured-light and
    photogrammetry exports, coloured point clouds). For every texel of the prototype atlas: its
    3D point on the fitted skin, then on a mesh the closest surface point and the colours of that
    triangle's corners interpolated there; on a point cloud the inverse-distance weighted colour
    of the ``k`` nearest scan points within ``reach_mm``.

    Parameters
    ----------
    fitted_vertices, faces, corner_uv
        The reconstructed skin (mm, scan frame), the prototype's triangles and per-corner UVs, as in
        :func:`transfer_texture`.
    scan_vertices : (N, 3) float64, mm
    scan_colors : (N, 3) float64 in [0, 1], or uint8
        Colour of each scan point.
    scan_faces : (G, 3) int64, optional
        Scan triangles; ``None`` or empty for a point cloud.
    height, reach_mm, fill
        As in :func:`transfer_texture`.
    k : int
        Point clouds: neighbours averaged per texel (1 = the nearest point's colour).

    Returns
    -------
    TextureTransfer

    Raises
    ------
    InputError
        Colours that do not match the scan points, or options out of range.
    """
    sv = np.asarray(scan_vertices, dtype=np.float64)
    col = np.asarray(scan_colors)
    if col.shape != (len(sv), 3):
        raise InputError(f"`scan_colors` should be ({len(sv)}, 3), shape is {col.shape}")
    col = col.astype(np.float64) if col.dtype == np.uint8 else np.asarray(col, dtype=np.float64) * 255.0
    if not np.isfinite(col).all():
        raise InputError("`scan_colors` contains NaN or infinite values")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= 64:
        raise InputError(f"`k` should be an integer from 1 to 64, got {k!r}")
    atlas = _Atlas.of(fitted_vertices, faces, corner_uv, height, reach_mm)
    if scan_faces is not None and len(scan_faces):
        sf_all = np.asarray(scan_faces, dtype=np.int64)
        _, all_dist, all_sf, all_sb = MeshClosestPoint(sv, sf_all).query_clustered(
            atlas.points, atlas.faces, max_distance=reach_mm)

        def colours(sl: slice) -> tuple[np.ndarray, np.ndarray]:
            sf = np.maximum(all_sf[sl], 0)
            return np.einsum("nk,nkj->nj", all_sb[sl], col[sf_all[sf]]), all_dist[sl] <= reach_mm
    else:
        tree = cKDTree(sv)
        kk = int(min(k, len(sv)))

        def colours(sl: slice) -> tuple[np.ndarray, np.ndarray]:
            d, j = tree.query(atlas.points[sl], k=kk, distance_upper_bound=reach_mm, workers=-1)
            d, j = d.reshape(len(d), kk), j.reshape(len(j), kk)
            ok = np.isfinite(d)
            w = np.where(ok, 1.0 / np.maximum(d, 1e-3), 0.0)
            wsum = w.sum(axis=1)
            c = np.einsum("nk,nkj->nj", w, col[np.where(ok, j, 0)]) / np.maximum(wsum, 1e-300)[:, None]
            return c, ok[:, 0]

    return atlas.paint(colours, fill=fill)


@dataclass(frozen=True, eq=False)
class _Atlas:
    """The prototype atlas's texels inside a skin triangle and their points on the fitted skin."""

    height: int
    width: int
    u_max: float
    texels: np.ndarray   # (M,) flat texel index
    faces: np.ndarray    # (M,) skin triangle
    points: np.ndarray   # (M, 3) mm, on the fitted skin

    @classmethod
    def of(cls, fitted_vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray, height: int,
           reach_mm: float) -> _Atlas:
        check_texture_options(height, reach_mm)
        faces = np.asarray(faces)
        if np.shape(corner_uv) != (len(faces), 3, 2):
            raise InputError(f"`corner_uv` should be (F, 3, 2) for the {len(faces):,} skin triangles, shape is "
                             f"{np.shape(corner_uv)}; the fitted skin must be in the prototype's topology")
        if faces.size and not (0 <= faces.min() and faces.max() < len(fitted_vertices)):
            raise InputError(f"`faces` index vertices outside the {len(fitted_vertices):,} fitted vertices")
        height = int(height)
        u_max = float(np.ceil(corner_uv[..., 0].max() - 1e-9))
        width = int(round(height * u_max))
        texels, tri, bary = rasterize_uv(corner_uv, width, height, u_max)
        points = np.einsum("nk,nkj->nj", bary, np.asarray(fitted_vertices, dtype=np.float64)[faces[tri]])
        return cls(height, width, u_max, texels, tri, points)

    def paint(self, colours: Callable[[slice], tuple[np.ndarray, np.ndarray]], *, fill: bool) -> TextureTransfer:
        """The atlas image from ``colours(texel slice) -> (colour 0–255 (m, 3), has-colour (m,))``."""
        n = self.height * self.width
        img = np.zeros((n, 3), dtype=np.uint8)
        mask = np.zeros(n, dtype=bool)
        for start in range(0, len(self.texels), _CHUNK):  # in chunks (bounded working memory)
            sl = slice(start, start + _CHUNK)
            col, ok = colours(sl)
            idx = self.texels[sl][ok]
            img[idx] = np.clip(np.rint(col[ok]), 0, 255).astype(np.uint8)
            mask[idx] = True
        img = img.reshape(self.height, self.width, 3)
        mask = mask.reshape(self.height, self.width)
        if fill and mask.any():
            from scipy import ndimage  # (LAZY) as in _sample_bilinear

            iy, ix = ndimage.distance_transform_edt(~mask, return_distances=False, return_indices=True)
            img = img[iy, ix]
        return TextureTransfer(img, mask, self.u_max)


def atlas_uv(uv: np.ndarray) -> np.ndarray:
    """Texture coordinates of the prototype's UV layout on one image of its atlas, (V, 2) or (F, 3, 2).

    The ICT layout spans two tiles (u in [0, 2]) and :func:`transfer_texture` draws both into one
    image twice as wide as high; an OBJ or GLB that carries that image needs u divided by the
    number of tiles, so that a reader's [0, 1] spans the whole image.

    Examples
    --------
    >>> atlas_uv(np.array([[0.5, 0.25], [1.5, 0.75]])).tolist()
    [[0.25, 0.25], [0.75, 0.75]]
    """
    out = np.array(uv, dtype=np.float64)
    tiles = max(1.0, float(np.ceil(out[..., 0].max() - 1e-9)))
    out[..., 0] /= tiles
    return out
