"""A vectorised z-buffer for the static pictures: which triangle each pixel shows, then layers composited.

The pictures (``preview.png``, ``anatomy.png``) are flat-shaded meshes, one colour per
triangle, seen orthographically. :func:`face_buffer` scan-converts every triangle into
the runs of pixel centres it covers on each pixel row (the row's crossing with the
triangle's edges, so no pixel of its bounding box is tested for nothing), interpolates
the depth of its plane at each of them, and keeps the nearest triangle per pixel with
one ``np.maximum.at`` on a key of (quantised depth, triangle). :func:`composite` lays a
layer's colours over an image with a constant opacity (the *over* operator), back to
front; :func:`downsample` box-filters a supersampled image (antialiasing).

This replaces drawing the triangles as a matplotlib ``PolyCollection`` (painter's
algorithm): the same picture for a surface seen from outside, without importing
matplotlib; timings are in ``benchmarks/results_pictures.md``.

Examples
--------
>>> xy = np.array([[1.0, 1], [7, 1], [1, 7], [7, 7]])
>>> ids = face_buffer(xy, np.zeros(4), np.array([[0, 1, 2], [1, 3, 2]]), (8, 8))
>>> ids.shape, sorted(set(ids.ravel().tolist())), int((ids >= 0).sum())
((8, 8), [-1, 0, 1], 36)
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

#: pixel candidates handled per chunk (bounds the memory: about 60 bytes each)
_CHUNK = 4_000_000
#: depth levels of the z-buffer key (the rest of an int64 holds the triangle index)
_DEPTH_BITS = 31


def _spans(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For runs of lengths ``n``: the run of each element and its offset in the run."""
    run = np.repeat(np.arange(len(n)), n)
    start = np.cumsum(n) - n
    return run, np.arange(int(n.sum())) - start[run]


def face_buffer(xy: np.ndarray, depth: np.ndarray, faces: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The nearest triangle at every pixel centre (a z-buffer of triangle ids).

    Parameters
    ----------
    xy : (V, 2) float64
        Pixel coordinates of the vertices: ``x`` to the right, ``y`` down; pixel ``(row, col)``
        covers ``[col, col + 1) x [row, row + 1)``, its centre is ``(col + 0.5, row + 0.5)``.
    depth : (V,) float64
        Depth of the vertices, any unit; larger is nearer to the viewer.
    faces : (F, 3) int64
        Triangles to draw (both orientations; cull back faces before, if wanted).
    shape : (H, W)
        Image size, pixels.

    Returns
    -------
    (H, W) int64
        Index into ``faces`` of the triangle nearest to the viewer at each pixel centre, ``-1``
        where none covers it. A centre on an edge shared by two triangles is covered by both
        (no cracks); zero-area triangles draw nothing.

    Raises
    ------
    InputError
        Bad shapes or face indices out of range.

    Examples
    --------
    A square in front of a larger one: the front one wins where they overlap.

    >>> xy = np.array([[0.0, 0], [4, 0], [0, 4], [4, 4], [1, 1], [3, 1], [1, 3], [3, 3]])
    >>> f = np.array([[0, 1, 2], [1, 3, 2], [4, 5, 6], [5, 7, 6]])
    >>> ids = face_buffer(xy, np.r_[np.zeros(4), np.ones(4)], f, (4, 4))
    >>> (ids >= 2).astype(int).tolist()
    [[0, 0, 0, 0], [0, 1, 1, 0], [0, 1, 1, 0], [0, 0, 0, 0]]
    """
    xy = np.asarray(xy, dtype=np.float64)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    f = np.asarray(faces)
    h, w = (int(s) for s in shape)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(z) != len(xy):
        raise InputError(f"`xy` should be (V, 2) and `depth` (V,), shapes are {xy.shape} and {z.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= len(xy))):
        raise InputError(f"`faces` should be (F, 3) indices into {len(xy)} vertices, shape is {f.shape}")
    if h < 1 or w < 1:
        raise InputError(f"`shape` should be (H, W) of at least one pixel, got {shape}")
    f = f.astype(np.int64)
    buf = np.full(h * w, -1, dtype=np.int64)
    if not len(f):
        return buf.reshape(h, w)
    tx, ty, tz = xy[f, 0], xy[f, 1], z[f]
    # the plane z = a x + b y + c of each triangle (from its 2-D double area: zero for edge-on ones)
    e1x, e1y, e1z = tx[:, 1] - tx[:, 0], ty[:, 1] - ty[:, 0], tz[:, 1] - tz[:, 0]
    e2x, e2y, e2z = tx[:, 2] - tx[:, 0], ty[:, 2] - ty[:, 0], tz[:, 2] - tz[:, 0]
    area = e1x * e2y - e1y * e2x
    ok = np.abs(area) > 1e-12
    safe = np.where(ok, area, 1.0)
    a = -(e1y * e2z - e1z * e2y) / safe
    b = -(e1z * e2x - e1x * e2z) / safe
    c = tz[:, 0] - a * tx[:, 0] - b * ty[:, 0]
    # vertices top to bottom, so that an edge two triangles share is crossed by the same formula in both
    o = np.argsort(ty, axis=1, kind="stable")
    sx, sy = np.take_along_axis(tx, o, axis=1), np.take_along_axis(ty, o, axis=1)
    r0 = np.maximum(np.ceil(sy[:, 0] - 0.5), 0).astype(np.int64)
    r1 = np.minimum(np.floor(sy[:, 2] - 0.5), h - 1).astype(np.int64)
    rows = np.where(ok, np.maximum(r1 - r0 + 1, 0), 0)
    zlo = float(tz.min())
    zscale = (2**_DEPTH_BITS - 1) / max(float(tz.max()) - zlo, 1e-12)
    fbits = max(int(len(f) - 1).bit_length(), 1)
    # rows of the triangles, in chunks of triangles whose rows stay under the candidate budget
    live = np.flatnonzero(rows)
    # an upper bound of each triangle's pixels: its rows times its width
    width = np.ceil(tx.max(axis=1) - tx.min(axis=1)).astype(np.int64) + 1
    cost = np.cumsum(rows[live] * width[live])
    lo = 0
    while lo < len(live):
        hi = max(int(np.searchsorted(cost, (cost[lo - 1] if lo else 0) + _CHUNK, side="right")), lo + 1)
        ids = live[lo:hi]
        lo = hi
        run, off = _spans(rows[ids])
        t = ids[run]
        row = r0[t] + off
        yc = row + 0.5
        x0, x1, x2 = sx[t, 0], sx[t, 1], sx[t, 2]
        y0, y1, y2 = sy[t, 0], sy[t, 1], sy[t, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xl = x0 + (yc - y0) * (x2 - x0) / np.where(y2 > y0, y2 - y0, 1.0)
            upper = yc < y1
            xs = np.where(upper, x0 + (yc - y0) * (x1 - x0) / np.where(y1 > y0, y1 - y0, 1.0),
                          x1 + (yc - y1) * (x2 - x1) / np.where(y2 > y1, y2 - y1, 1.0))
        c0 = np.maximum(np.ceil(np.minimum(xl, xs) - 0.5), 0).astype(np.int64)
        c1 = np.minimum(np.floor(np.maximum(xl, xs) - 0.5), w - 1).astype(np.int64)
        n = np.maximum(c1 - c0 + 1, 0)
        keep = n > 0
        t, row, c0, n, yc = t[keep], row[keep], c0[keep], n[keep], yc[keep]
        # depth at the first pixel of each run, then one step of the plane per pixel
        zs = a[t] * (c0 + 0.5) + b[t] * yc + c[t]
        span, off = _spans(n)
        zp = zs[span] + off * a[t][span]
        q = np.clip((zp - zlo) * zscale, 0, 2**_DEPTH_BITS - 1).astype(np.int64)
        key = (q << fbits) | t[span]
        np.maximum.at(buf, row[span] * w + c0[span] + off, key)
    hit = buf >= 0
    buf[hit] &= (1 << fbits) - 1
    return buf.reshape(h, w)


def line_quads(polylines: list[np.ndarray], width: float) -> tuple[np.ndarray, np.ndarray]:
    """Thick polylines as triangles: two per segment, ``width`` pixels across, for :func:`face_buffer`.

    Interior joints are covered by extending each segment by half the width there (matplotlib's
    ``projecting`` cap, at the joints only); the ends are cut square (its ``butt`` cap).

    Parameters
    ----------
    polylines : list of (P_k, 2) float64
        Pixel coordinates of each line's points.
    width : float
        Line width, pixels.

    Returns
    -------
    xy : (4 S, 2) float64
        Quad corners of the ``S`` segments.
    faces : (2 S, 3) int64
        Two triangles per segment.

    Examples
    --------
    >>> xy, f = line_quads([np.array([[0.0, 2], [8, 2]])], 2.0)
    >>> xy.tolist(), f.shape
    ([[0.0, 1.0], [8.0, 1.0], [8.0, 3.0], [0.0, 3.0]], (2, 3))
    """
    lines = [p for p in (np.asarray(q, dtype=np.float64).reshape(-1, 2) for q in polylines) if len(p) >= 2]
    if not lines:
        return np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64)
    # every line's points in one array, without a loop over the lines: segments start at each point but a
    # line's last; the first and last segment of each line take no cap
    pts = np.concatenate(lines)
    lens = np.array([len(p) for p in lines])
    ends = np.cumsum(lens)
    first_pt = np.zeros(len(pts), dtype=bool)
    first_pt[ends - lens] = True
    last_pt = np.zeros(len(pts), dtype=bool)
    last_pt[ends - 1] = True
    i = np.flatnonzero(~last_pt)
    firsts, lasts = first_pt[i], last_pt[i + 1]
    seg = np.stack([pts[i], pts[i + 1]], axis=1)                 # (S, 2, 2)
    d = seg[:, 1] - seg[:, 0]
    length = np.linalg.norm(d, axis=1)
    u = d / np.where(length > 0, length, 1.0)[:, None]
    n = np.column_stack([-u[:, 1], u[:, 0]]) * (width / 2)
    a = seg[:, 0] - u * np.where(firsts, 0.0, width / 2)[:, None]
    b = seg[:, 1] + u * np.where(lasts, 0.0, width / 2)[:, None]
    xy = np.stack([a - n, b - n, b + n, a + n], axis=1).reshape(-1, 2)
    k = 4 * np.arange(len(seg))[:, None]
    faces = np.concatenate([k + [0, 1, 2], k + [0, 2, 3]], axis=1).reshape(-1, 3)
    return xy, faces


def composite(image: np.ndarray, ids: np.ndarray, face_rgb: np.ndarray, alpha: float = 1.0) -> np.ndarray:
    """Lay a layer over an image: ``out = alpha * colour + (1 - alpha) * image`` where the layer shows.

    Parameters
    ----------
    image : (H, W, 3) float or uint8
        What lies behind; updated in place (rounded to the nearest level when integer) and returned.
    ids : (H, W) int64
        The layer's triangle per pixel (:func:`face_buffer`), ``-1`` where it shows nothing.
    face_rgb : (F, 3) float
        Colour of each triangle, on the image's scale ([0, 1], or [0, 255] for uint8).
    alpha : float
        Opacity of the layer, in [0, 1].

    Returns
    -------
    (H, W, 3)
        ``image``.

    Examples
    --------
    >>> img = np.zeros((1, 2, 3)); ids = np.array([[0, -1]])
    >>> composite(img, ids, np.ones((1, 3)), alpha=0.25)[0].tolist()
    [[0.25, 0.25, 0.25], [0.0, 0.0, 0.0]]
    """
    if not 0.0 <= alpha <= 1.0:
        raise InputError(f"`alpha` should be in [0, 1], got {alpha}")
    r, c = np.nonzero(ids >= 0)  # the covered pixels only: a sparse layer (thin lines) costs little
    col = np.asarray(face_rgb, dtype=np.float64)[ids[r, c]]
    if alpha < 1.0:
        col = image[r, c] * (1.0 - alpha) + col * alpha
    image[r, c] = (col + 0.5).astype(image.dtype) if np.issubdtype(image.dtype, np.integer) else col
    return image


def downsample(image: np.ndarray, factor: int) -> np.ndarray:
    """Box-filter an image by an integer factor (the mean of each ``factor x factor`` block).

    Parameters
    ----------
    image : (H, W, C) float
        ``H`` and ``W`` multiples of ``factor``.
    factor : int

    Returns
    -------
    (H // factor, W // factor, C) float

    Examples
    --------
    >>> downsample(np.arange(16.0).reshape(4, 4, 1), 2)[..., 0].tolist()
    [[2.5, 4.5], [10.5, 12.5]]
    """
    if factor == 1:
        return image
    h, w, ch = image.shape
    if h % factor or w % factor:
        raise InputError(f"image size {w}x{h} should be a multiple of the factor {factor}")
    return image.reshape(h // factor, factor, w // factor, factor, ch).mean(axis=(1, 3))
