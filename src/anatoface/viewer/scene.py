"""What the viewer and the preview show, gathered from a model bundle.

Pure array work shared by :mod:`anatoface.viewer.html` (the interactive page) and
:mod:`anatoface.viewer.preview` (the PNG): scan-to-model distances, the muscle layer
as line segments, morph targets, the viewing frame. Reading files is left to
:mod:`anatoface.io` (the scan) and :func:`load_morph_targets` (``expressions.npz``).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..io import read_scan
from ..mesh import local_closest_points, surface_distances
from ..model import model_file

log = logging.getLogger(__name__)

#: muscle kinds the viewer draws, in legend order
MUSCLE_KINDS = ("linear", "sheet", "sphincter")


@dataclass(frozen=True, eq=False)
class ScanMesh:
    """A scan as the viewer needs it.

    Attributes
    ----------
    vertices : (N, 3) float64, mm
    faces : (F, 3) int64
        May be empty (point cloud).
    uv : (N, 2) float64 or None
        Per-vertex texture coordinates (seams already split).
    colors : (N, 3) float64 in [0, 1] or None
        Per-vertex colours (used when there is no texture).
    texture : Path or None
        Texture image file.
    path : Path or None
        Where the scan was read from.
    texture_image : (H, W, 3) uint8 or None
        Texture pixels when there is no file (e.g. embedded in a GLB).
    normals : (N, 3) float64 or None
        Per-vertex unit normals as read (file normals, or those the reader estimated); used to
        shade scans drawn as points.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    colors: np.ndarray | None = None
    texture: Path | None = None
    path: Path | None = None
    texture_image: np.ndarray | None = None
    normals: np.ndarray | None = None

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"scan vertices should have shape (N, 3), shape is {v.shape}")
        f = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        for name in ("uv", "colors", "normals"):
            a = getattr(self, name)
            if a is not None:
                a = np.asarray(a, dtype=np.float64)
                if len(a) != len(v):
                    a = None
                object.__setattr__(self, name, a)
        if self.texture is not None:
            object.__setattr__(self, "texture", Path(self.texture))


def as_scan_mesh(scan: Any) -> ScanMesh:
    """Turn a :class:`anatoface.io.Scan` (or anything shaped like one) into a :class:`ScanMesh`.

    Accepts objects with ``vertices``, ``faces`` and optionally per-vertex ``uv``,
    ``colors``, a texture path (``texture``, ``texture_path`` or ``texture_file``) or
    pixels (``texture_image``). UVs given per triangle corner (``corner_uv`` (F, 3, 2)
    values, or ``face_uv`` indices into ``uv``) are resolved by splitting the vertices
    at seams.
    """
    if isinstance(scan, ScanMesh):
        return scan
    v = np.asarray(scan.vertices, dtype=np.float64)
    f = getattr(scan, "faces", None)
    f = np.zeros((0, 3), np.int64) if f is None else np.asarray(f, dtype=np.int64).reshape(-1, 3)
    uv = getattr(scan, "uv", None)
    face_uv = getattr(scan, "face_uv", None)
    corner_uv = getattr(scan, "corner_uv", None)
    colors = getattr(scan, "colors", None)
    tex = None
    for name in ("texture", "texture_path", "texture_file"):
        t = getattr(scan, name, None)
        if isinstance(t, (str, Path)) and str(t):
            tex = Path(t)
            break
    img = getattr(scan, "texture_image", None)
    img = np.asarray(img) if img is not None else None
    normals = getattr(scan, "normals", None)  # dropped when seam splitting changes the vertices
    if corner_uv is not None and len(f) and np.shape(corner_uv) == (len(f), 3, 2):
        cu = np.asarray(corner_uv, dtype=np.float64).reshape(-1, 2)
        bad = ~np.isfinite(cu).all(axis=1)
        if bad.any():
            fallback = np.asarray(uv, dtype=np.float64)[f.reshape(-1)] if uv is not None and len(uv) == len(v) \
                else np.zeros_like(cu)
            cu[bad] = fallback[bad]
        cu = np.nan_to_num(cu)
        per_vertex = None if uv is None or len(uv) != len(v) else np.nan_to_num(np.asarray(uv, dtype=np.float64))
        if per_vertex is not None and np.array_equal(per_vertex[f.reshape(-1)], cu):
            # no seams (a range image's texture): the vertices the faces use, in their order, as a split gives
            used = np.unique(f)
            keep = np.zeros(len(v), dtype=np.int64)
            keep[used] = np.arange(len(used))
            v, f, uv = v[used], keep[f], per_vertex[used]
            colors = None if colors is None else np.asarray(colors)[used]
            if normals is not None and len(normals) == len(keep):
                normals = np.asarray(normals)[used]
        else:
            # one complex number per (u, v) pair: a 1-D unique, far faster than unique(axis=0) on rows
            table, idx = np.unique(np.ascontiguousarray(cu).view(np.complex128).ravel(), return_inverse=True)
            table = np.column_stack([table.real, table.imag])
            v, f, uv, colors = split_seams(v, f, table, idx.reshape(-1, 3), colors)
            normals = None
    elif uv is not None:
        uv = np.asarray(uv, dtype=np.float64)
        if face_uv is not None and len(uv) and len(f) and (len(uv) != len(v) or not _uv_consistent(f, face_uv)):
            v, f, uv, colors = split_seams(v, f, uv, np.asarray(face_uv), colors)
            normals = None
        elif len(uv) != len(v):
            uv = None
    if uv is not None:
        uv = np.nan_to_num(np.asarray(uv, dtype=np.float64))
    return ScanMesh(v, f, uv, colors, tex, getattr(scan, "path", None), img, normals)


def _uv_consistent(faces: np.ndarray, face_uv: np.ndarray) -> bool:
    return bool(np.array_equal(np.asarray(face_uv).reshape(faces.shape), faces))


def split_seams(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, face_uv: np.ndarray,
                colors: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """One vertex per distinct (position, texture coordinate) pair.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    uv : (T, 2) float64
    face_uv : (F, 3) int64
        Index into ``uv`` per corner, -1 where absent.
    colors : (V, 3) or None

    Returns
    -------
    vertices : (W, 3), faces : (F, 3), uv : (W, 2), colors : (W, 3) or None

    Examples
    --------
    >>> v = np.zeros((3, 3)); f = np.array([[0, 1, 2], [0, 2, 1]])
    >>> uv = np.arange(8.0).reshape(4, 2); fu = np.array([[0, 1, 2], [3, 2, 1]])
    >>> w, g, t, _ = split_seams(v, f, uv, fu)
    >>> len(w), int(g.max())
    (4, 3)
    """
    face_uv = np.where(face_uv < 0, 0, face_uv)
    # one int64 key per (vertex, uv) pair, ordered as the pairs would be: vertex first, then uv
    key = faces.ravel().astype(np.int64) * max(len(uv), 1) + face_uv.ravel().astype(np.int64)
    uniq, inv = np.unique(key, return_inverse=True)
    vi, ti = np.divmod(uniq, max(len(uv), 1))
    new_v = vertices[vi]
    new_uv = uv[ti]
    new_c = None if colors is None else np.asarray(colors)[vi]
    return new_v, inv.reshape(-1, 3).astype(np.int64), new_uv, new_c


def load_scan(path: str | Path) -> ScanMesh:
    """Read a scan for display with :func:`anatoface.io.read_scan`.

    Raises
    ------
    InputError
        The file does not exist or cannot be read.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"scan not found: {path}")
    mesh = as_scan_mesh(read_scan(path))
    if mesh.path is None:
        mesh = dataclasses.replace(mesh, path=path)
    return mesh


def bundle_scan(bundle: Any, *, model_dir: str | Path | None = None) -> ScanMesh | None:
    """The scan a bundle was fitted to, from ``meta['scan_path']``, only when it lies inside the model folder.

    A model folder is not trusted: a path it stores is opened only when it is relative and
    resolves inside ``model_dir`` (:func:`anatoface.model.model_file`); any other scan is
    one the user names (``--scan``). None when unknown, outside or missing.
    """

    sp = (bundle.meta or {}).get("scan_path") or (bundle.meta or {}).get("scan")
    if not sp:
        return None
    c = model_file(model_dir, sp) if model_dir is not None else None
    if c is None:
        log.warning("the scan %s named in the model is not inside the model folder, so it is not opened; "
                    "showing the model only (name the scan with --scan to overlay it)", sp)
        return None
    try:
        return load_scan(c)
    except InputError as exc:
        log.warning("cannot read the scan %s: %s", c, exc)
        return None


def skin_distance(bundle: Any, scan: ScanMesh | None) -> np.ndarray | None:
    """Distance of every skin vertex to the scan surface, (V,) float64 mm.

    Uses ``bundle.extra['skin_distance']`` when present (NaN where unknown), else measures it on ``scan``
    (:func:`surface_distance`). None without either.
    """
    v = np.asarray(bundle.skin_vertices, dtype=np.float64)
    d = (bundle.extra or {}).get("skin_distance")
    if d is not None:
        d = np.asarray(d, dtype=np.float64).reshape(-1)
        if len(d) == len(v):
            return np.abs(d)
        log.warning("ignoring skin_distance of length %d for %d skin vertices", len(d), len(v))
    if scan is None:
        return None
    return surface_distance(scan.vertices, scan.faces, v)


def surface_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *,
                     max_distance: float = 20.0) -> np.ndarray:
    """Distance from points to a triangle mesh, for colouring (mm).

    Exact up to ``max_distance`` (:func:`anatoface.mesh.surface_distances`: the distances of
    :class:`anatoface.mesh.MeshClosestPoint` on an index built for one batch of queries); beyond it
    the value is the distance to a near triangle, never less than ``max_distance`` — colours
    saturate long before. Scans of more than :data:`LOCAL_SEARCH_FACES` triangles (and far fewer
    query points) are measured over the triangles around the nearest vertices instead
    (:func:`anatoface.mesh.local_closest_points`). Point clouds (no faces) give the distance to the surface the
    cloud samples (:func:`cloud_distance`), not to the nearest point, which would add the point spacing.

    Parameters
    ----------
    vertices : (N, 3) float64, mm
    faces : (F, 3) int64, may be empty
    points : (P, 3) float64, mm
    max_distance : float, mm

    Returns
    -------
    (P,) float64, mm

    Examples
    --------
    >>> v = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]); f = np.array([[0, 1, 2]])
    >>> surface_distance(v, f, np.array([[2.0, 2, 3]])).round(6).tolist()
    [3.0]
    """

    vertices = np.asarray(vertices, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0)
    if len(faces) == 0:
        return cloud_distance(vertices, points, tree=cKDTree(vertices))
    if len(faces) > LOCAL_SEARCH_FACES and len(points) * 20 < len(faces):
        return local_closest_points(vertices, faces, points)[0]
    return surface_distances(vertices, faces, points, max_distance=max_distance)


#: scans with more triangles than this (and 20 times as many as there are query points) are measured by
#: :func:`~anatoface.mesh.local_closest_points`: indexing every triangle (:class:`~anatoface.mesh.MeshClosestPoint`) costs
#: far more there than the skin's few thousand queries
LOCAL_SEARCH_FACES = 500_000


def cloud_distance(cloud: np.ndarray, points: np.ndarray, *, k: int = 8, tree: Any = None) -> np.ndarray:
    """Distance from points to the surface a point cloud samples (mm).

    Each query point's ``k`` nearest cloud points stand for a patch of the surface: their best-fit
    plane (PCA), bounded by the patch's radius around its centroid. The distance is to that disc
    (the height above the plane for points over the patch, plus the overshoot beyond its rim, in
    the point's direction, for points beside it), capped by the distance to the nearest point. On
    a densely sampled smooth surface this is the point-to-surface distance; the nearest point's
    distance alone would add up to half the point spacing between the points.

    Parameters
    ----------
    cloud : (N, 3) float64, mm
    points : (P, 3) float64, mm
    k : int
        Cloud points per patch (fewer when the cloud is smaller; one gives the nearest-point distance).
    tree : scipy.spatial.cKDTree, optional
        KD-tree of ``cloud``, to reuse.

    Returns
    -------
    (P,) float64, mm

    Examples
    --------
    A plane sampled every 2 mm, and a point 1 mm above it, between samples:

    >>> g = np.stack(np.meshgrid(np.arange(0, 20, 2.0), np.arange(0, 20, 2.0)), -1).reshape(-1, 2)
    >>> cloud = np.c_[g, np.zeros(len(g))]
    >>> round(float(cloud_distance(cloud, np.array([[9.0, 9.0, 1.0]]))[0]), 6)
    1.0
    """
    cloud = np.asarray(cloud, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    tree = tree if tree is not None else cKDTree(cloud)
    k = int(min(k, len(cloud)))
    d, j = tree.query(points, k=k, workers=-1)
    if k < 3:
        return d if k == 1 else d[:, 0]
    nb = cloud[j]                                   # (P, k, 3)
    c = nb.mean(axis=1)
    q = nb - c[:, None]
    _, vec = np.linalg.eigh(np.einsum("pki,pkj->pij", q, q))
    n = vec[:, :, 0]                                # smallest-variance direction: the patch normal
    r = points - c
    h = np.einsum("ij,ij->i", r, n)
    tv = r - h[:, None] * n                         # in-plane offset from the patch's centroid
    t = np.linalg.norm(tv, axis=1)
    # how far the patch reaches towards the point: its rim in that direction
    rim = np.einsum("pkj,pj->pk", q, tv / np.maximum(t, 1e-12)[:, None]).max(axis=1)
    # a curved surface bends away from the plane of a sparse patch: the nearest point's distance,
    # an upper bound of the distance to a surface through the points, caps the estimate
    return np.minimum(np.sqrt(h * h + np.maximum(t - rim, 0.0) ** 2), d[:, 0])


def distance_range(dist: np.ndarray | None, status: np.ndarray | None = None) -> float:
    """Upper end of the distance colour scale, mm: the 95th percentile over data-attached vertices.

    Rounded up to a 'nice' number (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8 × 10^k), at least 0.5 mm.
    """
    if dist is None or len(dist) == 0:
        return 5.0
    d = np.asarray(dist, dtype=np.float64)
    if status is not None and len(status) == len(dist) and np.any(np.asarray(status) > 0):
        d = d[np.asarray(status) > 0]
    d = d[np.isfinite(d)]
    p = float(np.percentile(d, 95)) if len(d) else 5.0
    p = max(p, 0.5)
    k = 10.0 ** np.floor(np.log10(p))
    for m in (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0):
        if p <= m * k + 1e-12:
            return float(m * k)
    return float(10 * k)  # pragma: no cover


def view_frame(bundle: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre, forward (out of the face) and up directions of the head in the bundle frame.

    The prototype frame has y up and z forward; ``bundle.transform`` carries them into the scan frame.

    Returns
    -------
    centre : (3,) mm, forward : (3,) unit, up : (3,) unit
    """
    v = np.asarray(bundle.skin_vertices, dtype=np.float64)
    t = np.asarray(bundle.transform, dtype=np.float64) if bundle.transform is not None else np.eye(4)
    a = t[:3, :3]
    s = np.cbrt(abs(np.linalg.det(a))) or 1.0
    r = a / s
    fwd = r @ np.array([0.0, 0.0, 1.0])
    up = r @ np.array([0.0, 1.0, 0.0])
    fwd /= np.linalg.norm(fwd) or 1.0
    up = up - fwd * (up @ fwd)
    up /= np.linalg.norm(up) or 1.0
    status = np.asarray(bundle.status)
    sel = v[status > 0] if np.any(status > 0) else v
    centre = 0.5 * (sel.min(0) + sel.max(0))
    return centre, fwd, up


# --------------------------------------------------------------------------- muscles

def _anchor_position(a: Any, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray | None:
    """Position of a skin anchor ``{'face', 'bary'}`` or a plain 3-vector; None if unusable."""
    if a is None:
        return None
    if isinstance(a, dict):
        if "face" in a and "bary" in a:
            fi = int(a["face"])
            if not 0 <= fi < len(faces):
                return None
            b = np.asarray(a["bary"], dtype=np.float64).reshape(3)
            return b @ vertices[faces[fi]]
        for k in ("position", "point", "xyz"):
            if k in a:
                return _anchor_position(a[k], vertices, faces)
        return None
    p = np.asarray(a, dtype=np.float64).reshape(-1)
    return p if p.shape == (3,) and np.all(np.isfinite(p)) else None


def _fibre_segment(f: dict, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray | None:
    start = None
    for k in ("attachment", "origin", "start"):
        if k in f:
            start = _anchor_position(f[k], vertices, faces)
            break
    end = None
    for k in ("insertion", "end"):
        if k in f:
            end = _anchor_position(f[k], vertices, faces)
            break
    if start is None or end is None:
        return None
    return np.stack([start, end])


def _ellipse(m: dict, vertices: np.ndarray, faces: np.ndarray, n: int = 48) -> np.ndarray | None:
    if "polyline" in m:
        p = np.asarray(m["polyline"], dtype=np.float64)
        if p.ndim == 2 and p.shape[1] == 3 and len(p) >= 3:
            return p
    try:
        c = np.asarray(m["centre"], dtype=np.float64).reshape(3)
        u = np.asarray(m["axis_u"], dtype=np.float64).reshape(3)
        w = np.asarray(m["axis_v"], dtype=np.float64).reshape(3)
        a, b = float(m["semi_u_mm"]), float(m["semi_v_mm"])
    except (KeyError, TypeError, ValueError):
        return None
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return c + np.cos(t)[:, None] * a * u + np.sin(t)[:, None] * b * w


def muscle_lines(muscles: dict | None, skin_vertices: np.ndarray, skin_faces: np.ndarray
                 ) -> dict[str, dict[str, Any]]:
    """The muscle layer as line segments per kind, for drawing.

    Linear and sheet fibres become segments from the skull attachment to the skin
    insertion; sphincters become closed ellipse polylines. Unknown or malformed
    entries are skipped with a log message (the schema is that of
    :meth:`anatoface.muscles.MuscleSet.to_dict`).

    Parameters
    ----------
    muscles : dict or None
        ``{'muscles': [{'kind': 'linear'|'sheet'|'sphincter', 'name': ..., ...}, ...]}``.
    skin_vertices : (V, 3) float64, mm
        Skin the insertions are anchored to.
    skin_faces : (F, 3) int64

    Returns
    -------
    dict
        ``kind -> {'segments': (S, 2, 3) float64 mm, 'owner': (S,) int, 'names': list of str}``
        for each kind in :data:`MUSCLE_KINDS` that has at least one segment;
        ``owner`` indexes ``names``.

    Examples
    --------
    >>> v = np.eye(3); f = np.array([[0, 1, 2]])
    >>> m = {"muscles": [{"kind": "linear", "name": "m", "fibre": {
    ...     "attachment": [0, 0, -5], "insertion": {"face": 0, "bary": [1, 0, 0]}}}]}
    >>> muscle_lines(m, v, f)["linear"]["segments"].tolist()
    [[[0.0, 0.0, -5.0], [1.0, 0.0, 0.0]]]
    """
    out: dict[str, dict[str, Any]] = {}
    if not muscles:
        return out
    items = muscles.get("muscles", []) if isinstance(muscles, dict) else muscles
    if isinstance(items, dict):  # name -> muscle
        items = [dict(v, name=v.get("name", k)) for k, v in items.items() if isinstance(v, dict)]
    vertices = np.asarray(skin_vertices, dtype=np.float64)
    faces = np.asarray(skin_faces, dtype=np.int64)
    acc: dict[str, tuple[list, list, list]] = {k: ([], [], []) for k in MUSCLE_KINDS}
    for m in items:
        if not isinstance(m, dict):
            continue
        kind = str(m.get("kind", "")).lower()
        name = str(m.get("name", f"{kind}_{len(acc.get(kind, ([], [], []))[2])}"))
        segs: list[np.ndarray] = []
        if kind == "linear":
            fib = m.get("fibre") or (m.get("fibres") or [None])[0] or m
            s = _fibre_segment(fib, vertices, faces) if isinstance(fib, dict) else None
            if s is not None:
                segs.append(s)
        elif kind == "sheet":
            for fib in m.get("fibres", []) or []:
                s = _fibre_segment(fib, vertices, faces) if isinstance(fib, dict) else None
                if s is not None:
                    segs.append(s)
        elif kind == "sphincter":
            p = _ellipse(m, vertices, faces)
            if p is not None:
                segs.extend(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
        else:
            log.info("viewer: skipping muscle %r of unknown kind %r", name, kind)
            continue
        if not segs:
            log.info("viewer: muscle %r has no drawable geometry", name)
            continue
        s_list, o_list, n_list = acc[kind]
        n_list.append(name)
        s_list.extend(segs)
        o_list.extend([len(n_list) - 1] * len(segs))
    for kind, (s_list, o_list, n_list) in acc.items():
        if s_list:
            out[kind] = {"segments": np.asarray(s_list, dtype=np.float64).reshape(-1, 2, 3),
                         "owner": np.asarray(o_list, dtype=np.int64), "names": n_list}
    return out


# --------------------------------------------------------------------------- morph targets

@dataclass(frozen=True, eq=False)
class MorphTargets:
    """Precomputed skin displacements that the page blends with sliders.

    Attributes
    ----------
    names : list of str
    deltas : (n, V, 3) float32, mm
        Displacement of every skin vertex at full activation.
    groups : list of str
        ``'muscle'`` or ``'expression'`` per target.
    """

    names: list[str]
    deltas: np.ndarray
    groups: list[str]


def _as_deltas(arr: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """Displacements from either displacements or absolute positions, (n, V, 3)."""
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[None]
    # absolute positions are close to the skin; displacements are close to zero
    if np.median(np.abs(arr - skin[None]).mean(axis=(1, 2))) < np.median(np.abs(arr).mean(axis=(1, 2))) * 0.5:
        arr = arr - skin[None]
    return arr


def _own_file(model_dir: str | Path, name: str) -> Path | None:

    return model_file(model_dir, name)


def load_morph_targets(bundle: Any, model_dir: str | Path | None = None) -> MorphTargets | None:
    """Morph targets of a bundle: ``extra['morph_names'/'morph_targets']`` or ``expressions.npz``.

    ``expressions.npz`` beside ``model.npz`` may hold ``names`` + one of
    ``targets``/``deltas``/``displacements``/``positions`` (n, V, 3), or one (V, 3) array
    per name; targets whose names are muscle names go to the ``'muscle'`` group
    (also when ``kinds``/``groups`` say so). Absolute positions are turned into
    displacements. Malformed data is logged and ignored (returns None).
    """
    skin = np.asarray(bundle.skin_vertices, dtype=np.float64)
    nv = len(skin)
    names: list[str] = []
    arr = None
    groups = None
    extra = bundle.extra or {}
    if "morph_targets" in extra and "morph_names" in extra:
        names = [str(n) for n in np.asarray(extra["morph_names"]).reshape(-1)]
        arr = np.asarray(extra["morph_targets"])
        if "morph_groups" in extra:
            groups = [str(g) for g in np.asarray(extra["morph_groups"]).reshape(-1)]
    elif model_dir is not None and _own_file(model_dir, "expressions.npz") is not None:
        p = _own_file(model_dir, "expressions.npz")  # not a symbolic link out of the folder
        try:
            with np.load(p, allow_pickle=False) as z:
                keys = list(z.files)
                data_key = next((k for k in ("targets", "deltas", "displacements", "morph_targets",
                                             "positions", "vertices") if k in keys), None)
                name_key = next((k for k in ("names", "morph_names", "expressions") if k in keys), None)
                if data_key is not None and name_key is not None:
                    names = [str(n) for n in np.asarray(z[name_key]).reshape(-1)]
                    arr = np.asarray(z[data_key])
                    gk = next((k for k in ("groups", "kinds", "morph_groups") if k in keys), None)
                    if gk is not None:
                        groups = [str(g) for g in np.asarray(z[gk]).reshape(-1)]
                else:
                    per = [(k, z[k]) for k in keys if z[k].shape == (nv, 3)]
                    names = [k for k, _ in per]
                    arr = np.stack([a for _, a in per]) if per else None
        except Exception as exc:  # noqa: BLE001 - a broken optional file must not break the page
            log.warning("ignoring %s: %s", p, exc)
            return None
    if arr is None or not names:
        return None
    if arr.ndim != 3 or arr.shape[1:] != (nv, 3) or arr.shape[0] != len(names):
        log.warning("ignoring morph targets of shape %s for %d names and %d skin vertices",
                    arr.shape, len(names), nv)
        return None
    deltas = _as_deltas(arr, skin).astype(np.float32)
    muscle_names = set()
    if bundle.muscles:
        items = bundle.muscles.get("muscles", []) if isinstance(bundle.muscles, dict) else []
        muscle_names = {m.get("name") for m in items if isinstance(m, dict)}
    if groups is None or len(groups) != len(names):
        groups = ["muscle" if n in muscle_names else "expression" for n in names]
    else:
        groups = ["muscle" if g.lower().startswith("muscle") else "expression" for g in groups]
    return MorphTargets(names, deltas, groups)
