"""The iBUG-68 landmark set on the prototype, beside the 23 anthropometric landmarks.

The 68 points of the iBUG-300W mark-up (Sagonas et al. 2013), 0-based in the standard
order (jaw 0–16 from the subject's right to left, brows 17–26, nose 27–35, eyes 36–47,
lips 48–67), authored as prototype skin vertex indices in ``data/ibug68.json``
(ICT-FaceKit's own Multi-PIE-68 vertices, written by ``tools/author_ibug68.py``), each
with a written definition.

On a scan the brow points (17–26) mark eyebrow *hair*, not skin, and the jaw points
(0–16) a silhouette that depends on the view the annotator used; report them apart.

:data:`IBUG68_CONTOURS` names the point chains that follow one feature line (lid margins,
lip outlines, the jaw line, the brows): :func:`contour_polylines` turns them into dense
vertex paths on the prototype, the prototype side of :mod:`anatoface.skin.contours`.

References
----------
Sagonas, C., Tzimiropoulos, G., Zafeiriou, S. & Pantic, M. (2013). 300 Faces in-the-Wild
Challenge: the first facial landmark localization challenge. ICCV Workshops.
doi:10.1109/ICCVW.2013.59
"""

from __future__ import annotations

import functools
import json
from importlib import resources

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from .. import assets
from ..mesh import edges as mesh_edges
from ._cache import array_bytes, cached_arrays, code_bytes
from .skin import load_skin

#: number of points of the iBUG-300W mark-up
N_IBUG68 = 68
#: names of the points, as :mod:`anatoface.io.landmarks` gives them (``ibug_00`` .. ``ibug_67``)
IBUG68_POINT_NAMES: tuple[str, ...] = tuple(f"ibug_{i:02d}" for i in range(N_IBUG68))

#: iBUG-68 indices of each region (subject's right/left); the brows are eyebrow hair on a scan
IBUG68_REGIONS: dict[str, tuple[int, ...]] = {
    "jaw": tuple(range(0, 17)),
    "brow_R": tuple(range(17, 22)),
    "brow_L": tuple(range(22, 27)),
    "nose": tuple(range(27, 36)),
    "eye_R": tuple(range(36, 42)),
    "eye_L": tuple(range(42, 48)),
    "lips_outer": tuple(range(48, 60)),
    "lips_inner": tuple(range(60, 68)),
}

#: ordered point chains along one feature line each (closed ones repeat their first point)
IBUG68_CONTOURS: dict[str, tuple[int, ...]] = {
    "jaw": tuple(range(0, 17)),
    "brow_R": tuple(range(17, 22)),
    "brow_L": tuple(range(22, 27)),
    "nose_bridge": (27, 28, 29, 30),
    "nose_base": (31, 32, 33, 34, 35),
    "upper_lid_R": (36, 37, 38, 39),
    "lower_lid_R": (39, 40, 41, 36),
    "upper_lid_L": (42, 43, 44, 45),
    "lower_lid_L": (45, 46, 47, 42),
    "upper_lip_outer": (48, 49, 50, 51, 52, 53, 54),
    "lower_lip_outer": (54, 55, 56, 57, 58, 59, 48),
    "upper_lip_inner": (60, 61, 62, 63, 64),
    "lower_lip_inner": (64, 65, 66, 67, 60),
}

#: contours a fit takes no constraint from, whether the points come from a landmark file or the detector:
#: the nose bridge is no line to slide along, and the jaw points trace the silhouette of a view (the
#: annotator's or the detector's), not a line on the skin (benchmarks/results_real.md: with the jaw,
#: james's held-out points got worse; without it slightly better)
FIT_CONTOURS_LEFT_OUT = ("nose_bridge", "jaw")


def region_of(index: int) -> str:
    """The region (a key of :data:`IBUG68_REGIONS`) of an iBUG-68 point.

    >>> region_of(30), region_of(17), region_of(45)
    ('nose', 'brow_R', 'eye_L')
    """
    for name, idx in IBUG68_REGIONS.items():
        if index in idx:
            return name
    raise ValueError(f"iBUG-68 index should be in 0..67, got {index}")


@functools.lru_cache(maxsize=1)
def _raw() -> dict:
    """The authored definitions, and the 68 vertices from ICT-FaceKit's fetched ``vertex_indices.json``."""
    raw = json.loads(resources.files("anatoface.prototype").joinpath("data/ibug68.json").read_text())
    if len(raw["definitions"]) != N_IBUG68:
        raise ValueError("prototype/data/ibug68.json: expected 68 definitions")
    return {**raw, "vertices": _ict_vertices()}


@functools.lru_cache(maxsize=2)
def _ict_vertices_at(path: str) -> tuple[int, ...]:
    ids = json.loads(open(path, encoding="utf-8").read())["idx_to_landmark_verts"]
    if len(ids) != N_IBUG68:
        raise ValueError(f"{path}: expected 68 Multi-PIE-68 landmark vertices, got {len(ids)}")
    return tuple(int(i) for i in ids)


def _ict_vertices() -> tuple[int, ...]:
    """ICT-FaceKit's Multi-PIE-68 vertex ids (= prototype skin vertices), from the pinned asset."""
    return _ict_vertices_at(str(assets.fetch("ict/vertex_indices.json")))


def ibug68_indices() -> np.ndarray:
    """Prototype skin vertex index of each iBUG-68 point, (68,) int64, in iBUG order.

    >>> ibug68_indices().shape
    (68,)
    """
    return np.asarray(_raw()["vertices"], dtype=np.int64).copy()


def ibug68_definitions() -> tuple[str, ...]:
    """The written definition of each iBUG-68 point, in iBUG order.

    >>> ibug68_definitions()[30]
    'nose, midline: nose tip (pronasale)'
    """
    return tuple(_raw()["definitions"])


def contour_polylines(vertices: np.ndarray, faces: np.ndarray, *,
                      contours: dict[str, tuple[int, ...]] | None = None) -> dict[str, np.ndarray]:
    """Dense vertex paths on a mesh in the prototype's topology along the iBUG-68 contours.

    Consecutive iBUG points of a contour are joined by the shortest edge path between their
    vertices (Dijkstra on the edge lengths of ``vertices``), so a contour follows the lid
    margin or lip line the points were placed on rather than cutting across it.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
        The prototype skin (or any mesh in its topology and vertex order).
    faces : (F, 3) int64
    contours : dict of str to tuple of int, optional
        Point chains (iBUG indices); :data:`IBUG68_CONTOURS` by default.

    Returns
    -------
    dict of str to (M,) int64
        Vertex path of each contour (M ≥ 2), iBUG points included in order.
    """
    v = np.asarray(vertices, dtype=np.float64)
    e = mesh_edges(np.asarray(faces, dtype=np.int64))
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(v), len(v))).tocsr()
    ids = ibug68_indices()
    chains = IBUG68_CONTOURS if contours is None else contours
    starts = sorted({int(ids[c[k]]) for c in chains.values() for k in range(len(c) - 1)})
    _, pred = dijkstra(g, directed=False, indices=starts, return_predecessors=True)
    row = {s: i for i, s in enumerate(starts)}
    out = {}
    for name, chain in chains.items():
        path = [int(ids[chain[0]])]
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            va, vb = int(ids[a]), int(ids[b])
            seg = [vb]
            p = pred[row[va]]
            while seg[-1] != va:
                nxt = int(p[seg[-1]])
                if nxt < 0:
                    raise ValueError(f"contour {name!r}: iBUG points {a} and {b} are not connected on the mesh")
                seg.append(nxt)
            path.extend(seg[::-1][1:])
        out[name] = np.asarray(path, dtype=np.int64)
    return out


def ibug68_contour_points(points, *, contours: dict[str, tuple[int, ...]] | None = None,
                          skip: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Scan points per iBUG-68 contour, for :func:`anatoface.reconstruct`'s ``contours``.

    Parameters
    ----------
    points : (68, 3) array_like or dict of ``ibug_NN`` to (3,), mm
        iBUG-68 positions (missing or NaN points are left out).
    contours : dict of str to tuple of int, optional
        :data:`IBUG68_CONTOURS` by default.
    skip : tuple of str
        Contours to leave out (e.g. ``('brow_R', 'brow_L')``).

    Returns
    -------
    dict of str to (P, 3) float64
        Contours with at least one finite point.

    >>> pts = np.zeros((68, 3)); pts[17:22] = np.nan
    >>> sorted(ibug68_contour_points(pts))[:3]
    ['brow_L', 'jaw', 'lower_lid_L']
    """
    if isinstance(points, dict):
        arr = np.full((N_IBUG68, 3), np.nan)
        for i, name in enumerate(IBUG68_POINT_NAMES):
            if name in points:
                arr[i] = np.asarray(points[name], dtype=np.float64).reshape(3)
    else:
        arr = np.asarray(points, dtype=np.float64)
        if arr.shape != (N_IBUG68, 3):
            raise ValueError(f"iBUG-68 points should have shape (68, 3), shape is {arr.shape}")
    out = {}
    for name, chain in (IBUG68_CONTOURS if contours is None else contours).items():
        if name in skip:
            continue
        p = arr[list(dict.fromkeys(chain))]
        p = p[np.isfinite(p).all(axis=1)]
        if len(p):
            out[name] = p
    return out


@functools.lru_cache(maxsize=1)
def _cached_paths(location: str | None) -> dict[str, np.ndarray]:
    """The prototype's contour paths; ``location`` (the asset mirror) only keys the memory cache."""
    skin = load_skin()
    names = tuple(IBUG68_CONTOURS)
    disk_key = (array_bytes(skin.vertices, skin.faces), code_bytes("anatoface.prototype", "ibug68.py"),
                json.dumps(_raw()).encode(), code_bytes("anatoface.mesh", "topology.py"))

    def build() -> dict[str, np.ndarray]:
        paths = contour_polylines(skin.vertices, skin.faces)
        return {f"c{i}": paths[n] for i, n in enumerate(names)}

    z = cached_arrays("ibug68-paths", disk_key, build)  # (Dijkstra from every point: 0.3 s)
    return {n: z[f"c{i}"] for i, n in enumerate(names)}


def prototype_contour_paths() -> dict[str, np.ndarray]:
    """:func:`contour_polylines` on the prototype skin (cached per asset location)."""
    m = assets.mirror_dir()
    return {k: v.copy() for k, v in _cached_paths(None if m is None else str(m)).items()}


__all__ = ["FIT_CONTOURS_LEFT_OUT", "IBUG68_CONTOURS", "IBUG68_POINT_NAMES", "IBUG68_REGIONS", "N_IBUG68", "contour_polylines",
           "ibug68_contour_points", "ibug68_definitions", "ibug68_indices", "prototype_contour_paths", "region_of"]
