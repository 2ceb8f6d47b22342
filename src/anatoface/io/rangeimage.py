"""Range images of the face-recognition databases: FRGC ``.abs`` and Bosphorus ``.bnt``.

Both formats hold one (H, W) grid of 3D points per scan, as the scanner measured it (a
Minolta VIVID 900/910 for FRGC, an Inspeck Mega Capturor II for Bosphorus), with a flag or
sentinel value where a pixel has no return, and a colour image of the same view beside it.
The readers keep the valid pixels as vertices, in row-major pixel order
(:attr:`Scan.source_index` is each vertex's pixel, ``row * W + column``), and triangulate them
the way scanner software does (:func:`triangulate_range_image`): neighbouring pixels are
joined unless a triangle edge spans a depth discontinuity, so the nose, the eye sockets and
the hairline keep their open rims. The colour image becomes the scan's texture through one
texture coordinate per pixel.

* **FRGC** (Face Recognition Grand Challenge, Phillips et al. 2005): ``NNNNNdNNN.abs``, or
  ``.abs.gz`` as distributed. ASCII: ``480 rows``, ``640 columns``, ``pixels (flag X Y Z):``,
  then the H × W flags (1: valid) and the X, Y and Z values of every pixel, mm, in the
  scanner's frame; invalid pixels hold -999999. The texture is the ``.ppm`` of the same name
  (any image format PIL reads with that stem), registered pixel to pixel.
* **Bosphorus** (Savran et al. 2008): ``bsNNN_*.bnt``. Little-endian binary: ``uint16`` rows,
  ``uint16`` columns, ``float64`` background value ``zmin``, ``uint16`` length and the name of
  the texture image, ``uint32`` count (5 × rows × columns), then five blocks of ``float64``: X,
  Y and Z (mm) and the image coordinates u and v (normalised to [0, 1], v down the image) of
  every pixel; background pixels hold ``zmin``.

References
----------
Phillips, P. J. et al. (2005). Overview of the Face Recognition Grand Challenge. CVPR 2005,
947–954. doi:10.1109/CVPR.2005.268

Savran, A. et al. (2008). Bosphorus Database for 3D Face Analysis. Biometrics and Identity
Management (BIOID 2008), LNCS 5372, 47–56. doi:10.1007/978-3-540-89991-4_6
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..mesh.grid import grid_triangles
from ._common import check_coordinates, scan_stem
from ._gzip import read_maybe_gzipped

#: FRGC's value of a coordinate with no return
FRGC_INVALID = -999999.0
#: triangle edges longer than this many pixel spacings are not made (as in the virtual scanner)
MAX_EDGE_PX = 5.0
_IMAGE_SUFFIXES = (".ppm", ".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def triangulate_range_image(xyz: np.ndarray, valid: np.ndarray, *, max_edge_px: float = MAX_EDGE_PX
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices and triangles of the valid pixels of a range image.

    Neighbouring valid pixels are joined by :func:`anatoface.mesh.grid.grid_triangles`; a
    triangle with an edge longer than ``max_edge_px`` pixel spacings is left out. The pixel
    spacing is estimated from the image itself (the median length of the edges between
    neighbouring valid pixels). When the points lie in the scanner's frame (the origin, where
    the sensor is, lies farther from every point than half the scan's size) the spacing grows
    in proportion to the range, as a camera's footprint does, and the triangles are turned to
    face the origin; otherwise the spacing is one number and the triangles are turned so that
    most of them face +z.

    Parameters
    ----------
    xyz : (H, W, 3) float64, mm
        Point of every pixel.
    valid : (H, W) bool
        Pixels with a return.
    max_edge_px : float
        Longest triangle edge, in pixel spacings (> 0).

    Returns
    -------
    vertices : (N, 3) float64
        The valid pixels' points, row-major.
    faces : (F, 3) int64
    pixel : (N,) int64
        Pixel of each vertex, ``row * W + column``.

    Examples
    --------
    >>> jj, ii = np.meshgrid(np.arange(4.0), np.arange(3.0))
    >>> xyz = np.stack([jj, -ii, np.full_like(jj, -600.0)], axis=-1)
    >>> v, f, pix = triangulate_range_image(xyz, np.ones((3, 4), bool))
    >>> len(v), len(f)
    (12, 12)
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if xyz.ndim != 3 or xyz.shape[2] != 3 or valid.shape != xyz.shape[:2]:
        raise InputError(f"`xyz` should be (H, W, 3) and `valid` (H, W), shapes are {xyz.shape} and {valid.shape}")
    if not max_edge_px > 0:
        raise InputError(f"`max_edge_px` should be > 0, got {max_edge_px}")
    h, w = valid.shape
    valid = valid & np.isfinite(xyz).all(axis=2)
    pixel = np.flatnonzero(valid.ravel())
    vertices = xyz.reshape(-1, 3)[pixel]
    index = np.full(h * w, -1, dtype=np.int64)
    index[pixel] = np.arange(len(pixel))
    index = index.reshape(h, w)
    if len(vertices) < 3:
        return vertices, np.zeros((0, 3), dtype=np.int64), pixel
    # edges between 4-neighbours, for the pixel spacing
    pairs = [np.stack([index[:, :-1].ravel(), index[:, 1:].ravel()], 1),
             np.stack([index[:-1, :].ravel(), index[1:, :].ravel()], 1)]
    pairs = np.concatenate(pairs)
    pairs = pairs[(pairs >= 0).all(axis=1)]
    if len(pairs) == 0:
        return vertices, np.zeros((0, 3), dtype=np.int64), pixel
    length = np.linalg.norm(vertices[pairs[:, 0]] - vertices[pairs[:, 1]], axis=1)
    rng = np.linalg.norm(vertices, axis=1)
    size = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    scanner_frame = float(rng.min()) > 0.5 * size
    if scanner_frame:
        angle = float(np.median(length / rng[pairs].mean(axis=1)))  # pixel spacing per mm of range
        limit = max_edge_px * angle * rng
    else:
        limit = max_edge_px * float(np.median(length))
    faces = grid_triangles(index, vertices, max_edge=limit)
    if len(faces):
        p = vertices[faces]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        towards = (-p.mean(axis=1)) if scanner_frame else np.array([0.0, 0.0, 1.0])
        if np.count_nonzero(np.einsum("ij,ij->i", n, np.broadcast_to(towards, n.shape)) < 0) > len(faces) / 2:
            faces = faces[:, [0, 2, 1]]
    return vertices, faces, pixel


def _texture_beside(path: Path, stem: str, named: str | None = None) -> Path | None:
    """The colour image of a range image: ``named`` (a file name the format records) or one with its stem."""
    if named:
        cand = path.parent / re.split(r"[\\/]", named)[-1]
        if cand.is_file():
            return cand
    for suffix in _IMAGE_SUFFIXES:
        for s in (suffix, suffix.upper()):
            cand = path.parent / (stem + s)
            if cand.is_file():
                return cand
    return None


def _grid_raw(path: Path, xyz: np.ndarray, valid: np.ndarray, uv_grid: np.ndarray, texture: Path | None) -> dict:
    """The raw scan fields of a range image (for :func:`anatoface.io.scans._finish`)."""
    check_coordinates(xyz[valid], str(path))
    vertices, faces, pixel = triangulate_range_image(xyz, valid)
    out: dict = {"vertices": vertices, "faces": faces if len(faces) else None, "source_index": pixel}
    if texture is not None:
        uv = uv_grid.reshape(-1, 2)[pixel]
        out.update(uv=uv, texture=texture, corner_uv=uv[faces] if len(faces) else None)
    return out


def read_abs(path: str | Path) -> dict:
    """Read an FRGC range image (``.abs``, or gzip-compressed ``.abs.gz``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        Raw scan fields: ``vertices`` (N, 3) float64 mm (the flagged pixels, row-major),
        ``faces`` (F, 3) int64 (:func:`triangulate_range_image`), ``source_index`` (N,) pixel
        of each vertex, and ``uv``/``corner_uv``/``texture`` when the colour image (the
        ``.ppm``, or another image of the same name) is beside the file.

    Raises
    ------
    InputError
        A file that is not an FRGC range image, or whose values do not fill its grid.
    """
    path = Path(path)
    raw = read_maybe_gzipped(path)
    head = raw[:512].decode("latin-1")
    m = re.match(r"\s*(\d+)\s+rows\s*\n\s*(\d+)\s+columns\s*\n[^\n]*pixels[^\n]*\n", head, re.IGNORECASE)
    if not m:
        raise InputError(f"{path}: not an FRGC range image (expected the lines 'N rows', 'M columns', "
                         "'pixels (flag X Y Z):')")
    h, w = int(m.group(1)), int(m.group(2))
    if h < 2 or w < 2:
        raise InputError(f"{path}: a range image of {h} x {w} pixels")
    body = raw[m.end():]
    try:
        values = np.array(body.split(), dtype=np.float64)
    except ValueError:
        raise InputError(f"{path}: a value that is not a number") from None
    if len(values) != 4 * h * w:
        raise InputError(f"{path}: {len(values)} values for a grid of {h} x {w} pixels "
                         f"(4 x {h * w} expected: flags, X, Y, Z)")
    flag, x, y, z = values.reshape(4, h, w)
    xyz = np.stack([x, y, z], axis=-1)
    valid = (flag > 0) & (xyz != FRGC_INVALID).all(axis=2)
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    uv = np.stack([(jj + 0.5) / w, 1.0 - (ii + 0.5) / h], axis=-1)  # OBJ convention, v up
    return _grid_raw(path, xyz, valid, uv, _texture_beside(path, scan_stem(path)))


def read_bnt(path: str | Path) -> dict:
    """Read a Bosphorus range image (``.bnt``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        Raw scan fields as :func:`read_abs` returns them; the texture is the image the file
        names (or one with its stem), through the file's own image coordinates.

    Raises
    ------
    InputError
        A file that is not a Bosphorus range image (a header that disagrees with its size).
    """
    path = Path(path)
    raw = path.read_bytes()
    bad = InputError(f"{path}: not a Bosphorus range image (the header does not match the file's size)")
    if len(raw) < 18:
        raise bad
    h, w = np.frombuffer(raw, "<u2", 2, 0)
    zmin = float(np.frombuffer(raw, "<f8", 1, 4)[0])
    n_name = int(np.frombuffer(raw, "<u2", 1, 12)[0])
    pos = 14 + n_name
    if len(raw) < pos + 4:
        raise bad
    name = raw[14:pos].split(b"\0")[0].decode("latin-1").strip()
    count = int(np.frombuffer(raw, "<u4", 1, pos)[0])
    pos += 4
    h, w = int(h), int(w)
    if h < 2 or w < 2 or count != 5 * h * w or len(raw) < pos + 8 * count:
        raise bad
    data = np.frombuffer(raw, "<f8", count, pos).reshape(5, h, w)
    xyz = np.stack(data[:3], axis=-1)
    valid = (xyz != zmin).all(axis=2)
    uv = np.stack([data[3], 1.0 - data[4]], axis=-1)  # the file's v runs down the image
    return _grid_raw(path, xyz, valid, uv, _texture_beside(path, scan_stem(path), name or None))


__all__ = ["FRGC_INVALID", "MAX_EDGE_PX", "read_abs", "read_bnt", "triangulate_range_image"]
