"""The prototype skull, placed inside the prototype head by published soft-tissue depths.

The public skull mesh (odedstein/meshes, CC BY 3.0; cranium, mandible and teeth in
one closed surface, arbitrary units of about 16 mm, y up, z forward — the same
orientation as the prototype) is placed in two steps:

1. **Similarity** (Umeyama 1991): skull-side craniometric vertices (nasion,
   glabella, pogonion, menton, zygia, gonia; ``data/skull_landmarks.json``) are
   matched to their skin points moved inward along the skin normal by the target
   tissue depth.
2. **Warp** (:func:`anatoface.mesh.warp.fit_warp`, biharmonic): the skull is warped
   so that the depth measured at every tissue-depth point of ``data/tissue_depth.toml``
   (Rhine & Campbell 1980) equals its target; anchors on the cranial vault, far
   from every table point, hold it ``[vault] scalp_mm`` (6 mm, an assumption; the
   table has no vault point) under the scalp; extra control points push any skull
   vertex that comes closer than :data:`CLEARANCE_MM` to the skin back inward.
   This is iterated (up to 12 times) because the measured skull points move on the
   skull as it deforms; the warp is always fitted from the similarity placement.

Depth is measured per point as the table says (``measure`` in the TOML): ``'ray'``
along the inward skin normal to the first skull hit, like the needle probes of the
cadaver studies (forehead, nasion, orbits, zygoma, chin); ``'closest'`` to the
closest skull point where the normal line slips past a thin bony feature (end of
the nasals), runs through the mouth opening to the back of the teeth (philtrum and
lip margins) or passes the maxilla under the zygomatic arch (supra-M2 and the other
lateral points). Points over the mouth measure to the teeth and alveolar bone of
the skull mesh; the mouth itself is an opening of the skin.

The skull never pierces the skin: the skin's openings are capped (fans around each
boundary loop's centroid) so "inside" is defined everywhere, every skull vertex is
inside, and every vertex whose closest skin point is not next to an opening is at
least :data:`CLEARANCE_MM` under the skin.

The built skull is cached on disk (see :func:`load_skull`).

References
----------
Rhine, J. S. & Campbell, H. R. (1980). Thickness of facial tissues in American
Blacks. Journal of Forensic Sciences 25(4), 847–858.
Umeyama, S. (1991). Least-squares estimation of transformation parameters between
two point patterns. IEEE TPAMI 13(4), 376–380. https://doi.org/10.1109/34.88573
Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based human face reconstruction using
multi-layer deformation. WSCG.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Literal, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from .. import assets
from ..align import umeyama
from ..errors import FitError, InputError
from ..fsutil import atomic_path
from ..io.obj import read_obj
from ..mesh import (
    MeshClosestPoint,
    boundary_loops,
    boundary_vertices,
    point_triangle_closest,
    vertex_normals,
)
from ..mesh.ray import MeshRayCaster
from ..mesh.threads import query_workers
from ..mesh.warp import Warp, fit_warp
from .landmarks import landmark_indices
from .skin import load_skin

log = logging.getLogger(__name__)

#: minimum skin–skull distance enforced for every skull vertex (mm)
CLEARANCE_MM = 1.5
#: skull vertices whose closest skin point lies within this many mm of a skin boundary
#: (eye and mouth openings, neck cut) are tested by ray instead of by the skin normal
_BOUNDARY_MM = 4.0
_ASSET = {"low": "skull/skull_low_resolution.obj", "full": "skull/skull.obj"}
#: control-point spacing of the clearance constraints (mm)
_PUSH_SPACING_MM = 6.0
#: anchors keep the cranium where the similarity put it: skull points farther than this from any depth point (mm)
_ANCHOR_MIN_MM = 35.0
_ANCHOR_SPACING_MM = 22.0
_ITERATIONS = 12
#: warp regularisation (kernel-matrix diagonal) of depth constraints, vault anchors and
#: clearance pushes; all near-exact (softer anchors or pushes were tried: more folds)
_REG_DEPTH, _REG_ANCHOR, _REG_PUSH = 1e-6, 1e-6, 1e-6
#: vault anchors closer than this to a clearance push are dropped (mm)
_ANCHOR_PUSH_MM = 12.0
#: clearance pushes within this distance of a tissue-depth skin point go to 3/4 of its depth (mm)
_PUSH_NEAR_MM = 20.0
#: skull points nearer than this to a skin vertex get an exact closest-skin-point query (mm)
_EXACT_MM = 10.0


class DepthRow(NamedTuple):
    """One tissue-depth point of a placed skull.

    Attributes
    ----------
    name : str
        Point name (``_R``/``_L`` suffix for bilateral points).
    target_mm : float
        Published depth.
    achieved_mm : float
        Depth measured on the placed skull, by the point's ``measure``.
    skin_vertex : int
        Skin vertex index of the point.
    skull_point : (3,) float64, mm
        The skull point the depth is measured to.
    measure : {'ray', 'closest'}
        How ``achieved_mm`` is measured (see :class:`DepthPoint`).
    ray_mm, closest_mm : float
        Both measures, for comparison (``ray_mm`` is ``inf`` where the ray misses).
    """

    name: str
    target_mm: float
    achieved_mm: float
    skin_vertex: int
    skull_point: np.ndarray
    measure: str = "ray"
    ray_mm: float = float("nan")
    closest_mm: float = float("nan")


@dataclass(frozen=True, eq=False)
class Skull:
    """The prototype skull placed in the prototype head.

    Attributes
    ----------
    vertices : (S, 3) float64, mm
        Prototype frame (y up, z forward).
    faces : (G, 3) int64
    depth_table : tuple of DepthRow
        Target vs achieved soft-tissue depth per point.
    min_depth_mm : float
        Smallest skin–skull distance over all skull vertices tested (those not next to
        a skin opening), mm; at least about :data:`CLEARANCE_MM` by construction.
    transform : (4, 4) float64
        Similarity from the skull asset's units to prototype millimetres (before the
        warp): ``[x_mm, 1] = transform @ [x_asset, 1]``.
    warp : Warp
        The smooth warp applied after ``transform`` (for ``'full'``, a few local
        clearance corrections follow it, see :func:`_push_inside`).
    resolution : {'low', 'full'}
    """

    vertices: np.ndarray
    faces: np.ndarray
    depth_table: tuple[DepthRow, ...]
    min_depth_mm: float
    transform: np.ndarray
    warp: Warp
    resolution: str = "low"

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"`vertices` should have shape (S, 3), shape is {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= len(v))):
            raise InputError(f"`faces` should be (G, 3) indices into vertices, shape is {f.shape}")
        if np.asarray(self.transform).shape != (4, 4):
            raise InputError(f"`transform` should have shape (4, 4), shape is {np.asarray(self.transform).shape}")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)


# ----------------------------------------------------------------------------- data


@dataclass(frozen=True)
class DepthPoint:
    """A tissue-depth point definition: name, target (mm), skin vertex and how depth is measured.

    ``measure='ray'``: along the inward skin normal to the first skull hit (the
    needle of the cadaver studies); ``'closest'``: to the closest skull point (for
    points whose normal line slips past a thin bony feature or through the mouth).
    """

    name: str
    target_mm: float
    skin_vertex: int
    measure: str = "ray"

    def __post_init__(self) -> None:
        if self.measure not in ("ray", "closest"):
            raise InputError(f"depth point {self.name!r}: `measure` should be 'ray' or 'closest', got {self.measure!r}")


def _data_text(name: str) -> str:
    return resources.files("anatoface.prototype").joinpath(f"data/{name}").read_text(encoding="utf-8")


@functools.lru_cache(maxsize=1)
def tissue_depth_table() -> dict:
    """The parsed ``data/tissue_depth.toml`` (source, points)."""
    return tomllib.loads(_data_text("tissue_depth.toml"))


def depth_points(landmarks: dict[str, int] | None = None) -> tuple[DepthPoint, ...]:
    """The tissue-depth points, bilateral ones split into ``_R`` and ``_L``.

    Parameters
    ----------
    landmarks : dict of str to int, optional
        Prototype landmark indices (default :func:`landmark_indices`), used to resolve
        points given by landmark name.

    Returns
    -------
    tuple of DepthPoint
    """
    if landmarks is None:
        landmarks = landmark_indices()

    def resolve(ref) -> int:
        return int(landmarks[ref]) if isinstance(ref, str) else int(ref)

    out = []
    for row in tissue_depth_table()["point"]:
        how = row.get("measure", "ray")
        if "skin" in row:
            out.append(DepthPoint(row["name"], float(row["target_mm"]), resolve(row["skin"]), how))
        else:
            for side in ("R", "L"):
                out.append(DepthPoint(f"{row['name']}_{side}", float(row["target_mm"]),
                                      resolve(row[f"skin_{side}"]), how))
    return tuple(out)


@functools.lru_cache(maxsize=1)
def skull_landmarks() -> dict[str, dict]:
    """Skull-side craniometric vertices (low-resolution asset) and the depth point each pairs with."""
    return json.loads(_data_text("skull_landmarks.json"))["landmarks"]


# ----------------------------------------------------------------------------- geometry helpers


def ray_first_hit(origins: np.ndarray, directions: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                  *, t_min: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First intersection of rays with a triangle mesh (:class:`anatoface.mesh.ray.MeshRayCaster`).

    Parameters
    ----------
    origins, directions : (R, 3) float64
        Ray origins (mm) and unit directions.
    vertices : (V, 3) float64, faces : (F, 3) int64
    t_min : float
        Hits closer than this (mm) are ignored.

    Returns
    -------
    t : (R,) float64
        Distance to the first hit (``inf`` where the ray misses).
    face : (R,) int64
        Triangle hit (-1 on a miss).
    bary : (R, 3) float64
        Barycentric coordinates of the hit in that triangle (0 on a miss).
    """
    hit, t, face, bary = MeshRayCaster(vertices, faces).cast(origins, directions, t_min=t_min)
    return np.where(hit, t, np.inf), face, np.where(hit[:, None], bary, 0.0)


def _fps(points: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of a farthest-point sample of ``points``: every point is within ``spacing``
    of a sample, and samples are at least ``spacing`` apart (mm)."""
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    chosen = [0]
    dist = np.linalg.norm(points - points[0], axis=1)
    while True:  # one pass per sample (tens to a few hundred), each vectorised over the points
        j = int(np.argmax(dist))
        if dist[j] < spacing:
            break
        chosen.append(j)
        dist = np.minimum(dist, np.linalg.norm(points - points[j], axis=1))
    return np.sort(np.array(chosen, dtype=np.int64))


class _SkinSide:
    """Signed distance to the skin, negative inside the head.

    The skin is open (eye and mouth openings, neck cut); each boundary loop is capped
    by a fan of triangles around its centroid so that "inside" is defined everywhere
    (behind an opening counts as inside). The closest skin point is searched among the
    triangles around the ``k`` nearest skin vertices (exact near the skin, which is
    where it matters; the nearest vertex beyond :data:`_EXACT_MM`), plus every cap
    triangle for points near an opening. (:class:`anatoface.mesh.MeshClosestPoint` is
    exact but slow here because the neck cut has a few very large triangles.)
    The sign comes from the area-weighted vertex normals of the capped skin,
    interpolated at the closest point.
    """

    def __init__(self, skin_v: np.ndarray, skin_f: np.ndarray, *, k: int = 6) -> None:
        nv = len(skin_v)
        loops = boundary_loops(skin_f)
        cents = np.array([skin_v[lp].mean(axis=0) for lp in loops]).reshape(-1, 3)
        caps = [np.column_stack([np.roll(lp, -1), lp, np.full(len(lp), nv + i)]) for i, lp in enumerate(loops)]
        self.cap_f = np.vstack(caps).astype(np.int64) if caps else np.zeros((0, 3), dtype=np.int64)
        self.v = np.vstack([skin_v, cents])
        self.f = np.vstack([skin_f, self.cap_f])
        self.n_skin_faces = len(skin_f)
        self.k = k
        self.vn = vertex_normals(self.v, self.f)
        self.tree = cKDTree(skin_v)
        rows = skin_f.ravel()
        order = np.argsort(rows, kind="stable")
        counts = np.bincount(rows, minlength=nv)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        slot = np.arange(len(rows)) - np.repeat(start, counts)
        table = np.full((nv, int(counts.max())), -1, dtype=np.int64)
        table[rows[order], slot] = (np.arange(len(rows)) // 3)[order]
        self.vertex_faces = table
        bnd = np.flatnonzero(boundary_vertices(skin_f, nv))
        self.bnd_tree = cKDTree(skin_v[bnd])
        # the two cap triangles at each rim vertex (cap faces are (next, this, centre) per rim vertex)
        rim = np.full((nv, 2), -1, dtype=np.int64)
        for col in (0, 1):
            vv = self.cap_f[:, col]
            rim[vv, col] = np.arange(len(self.cap_f))
        rim[rim[:, 0] < 0, 0] = rim[rim[:, 0] < 0, 1]
        rim[rim[:, 1] < 0, 1] = rim[rim[:, 1] < 0, 0]
        self.rim_faces = np.maximum(rim[bnd], 0)
        self.cap_tree = cKDTree(self.v[self.cap_f].mean(axis=1) if len(self.cap_f) else np.zeros((1, 3)))

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(closest point, distance, face, bary) on the capped skin; faces index :attr:`f`."""

        p = np.asarray(points, dtype=np.float64)
        d0, n0 = self.tree.query(p, workers=query_workers(len(p)))
        q = self.v[n0].copy()
        dist = d0.copy()
        face = self.vertex_faces[n0, 0].copy()
        bary = (self.f[face] == n0[:, None]).astype(np.float64)
        near = d0 < _EXACT_MM
        if near.any():
            q[near], dist[near], face[near], bary[near] = self._among(p[near], self._candidates(p[near]))
        near_cap = self.bnd_tree.query(p, workers=query_workers(len(p)))[0] < 2 * _EXACT_MM
        if near_cap.any() and len(self.cap_f):
            # cap triangles next to the nearest rim vertices, and those with the nearest centroids
            pc = p[near_cap]
            kb = min(8, self.bnd_tree.n)
            _, nb = self.bnd_tree.query(pc, k=kb, workers=query_workers(len(pc)))
            by_rim = self.rim_faces[nb.reshape(len(pc), -1)].reshape(len(pc), -1)
            kc = min(8, self.cap_tree.n)
            _, nc = self.cap_tree.query(pc, k=kc, workers=query_workers(len(pc)))
            cand = self.n_skin_faces + np.hstack([by_rim, nc.reshape(len(pc), -1)])
            qc, dc, fc, bc = self._among(pc, cand)
            better = dc < dist[near_cap]
            idx = np.flatnonzero(near_cap)[better]
            q[idx], dist[idx], face[idx], bary[idx] = qc[better], dc[better], fc[better], bc[better]
        return q, dist, face, bary

    def _candidates(self, p: np.ndarray) -> np.ndarray:
        _, nn = self.tree.query(p, k=self.k, workers=query_workers(len(p)))
        cand = self.vertex_faces[nn].reshape(len(p), -1)
        return np.where(cand >= 0, cand, cand.max(axis=1, keepdims=True))

    def _among(self, p: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        m = cand.shape[1]
        out = [np.zeros((len(p), 3)), np.zeros(len(p)), np.zeros(len(p), dtype=np.int64), np.zeros((len(p), 3))]
        step = max(1, 400_000 // m)
        for s in range(0, len(p), step):
            pp_ = p[s:s + step]
            cc = np.ascontiguousarray(cand[s:s + step]).ravel()
            tri = self.f[cc]
            pp = np.repeat(pp_, m, axis=0)
            q, w = point_triangle_closest(pp, self.v[tri[:, 0]], self.v[tri[:, 1]], self.v[tri[:, 2]])
            d = np.linalg.norm(q - pp, axis=1).reshape(len(pp_), m)
            j = np.argmin(d, axis=1)
            flat = np.arange(len(pp_)) * m + j
            sl = slice(s, s + len(pp_))
            out[0][sl], out[1][sl], out[2][sl], out[3][sl] = q[flat], d[np.arange(len(pp_)), j], cc[flat], w[flat]
        return out[0], out[1], out[2], out[3]

    def signed(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(signed distance mm, outward normal at the closest point, near-opening mask)."""
        q, dist, face, bary = self.closest(points)
        n = np.einsum("nk,nkj->nj", bary, self.vn[self.f[face]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        side = np.einsum("nj,nj->n", points - q, n)
        sd = np.where(side >= 0, dist, -dist)
        near_bnd = (face >= self.n_skin_faces) | (self.bnd_tree.query(q, workers=query_workers(len(q)))[0] < _BOUNDARY_MM)
        return sd, n, near_bnd


def _measure(skin_pts: np.ndarray, inward: np.ndarray, use_ray: np.ndarray, sv: np.ndarray, sf: np.ndarray,
             *, target: np.ndarray | None = None, trust_mm: float = 8.0
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tissue depth at skin points, by ray (``use_ray``) or to the closest skull point.

    Returns
    -------
    depth : (P,) mm
        ``inf`` for a ray point whose ray misses the skull.
    direction : (P, 3)
        Unit vector along which the depth is measured (inward normal for ray points;
        toward the closest skull point otherwise, or the inward normal where that
        points out of the skin).
    face, bary : (P,), (P, 3)
        The measured skull point as (triangle, barycentric). During the fit
        (``target`` given), a ray point whose ray misses or lands farther than
        ``trust_mm`` from its target depth reports its closest skull point instead,
        so that the warp pulls the nearest bone onto the normal line.
    """
    q, d, face, bary = MeshClosestPoint(sv, sf).query(skin_pts)
    u = (q - skin_pts) / np.maximum(d, 1e-12)[:, None]
    bad = np.einsum("ij,ij->i", u, inward) < 0.2
    u[bad] = inward[bad]
    if use_ray.any():
        r = np.flatnonzero(use_ray)
        t, fr, br = ray_first_hit(skin_pts[r], inward[r], sv, sf)
        d, u = d.copy(), u.copy()
        d[r], u[r] = t, inward[r]
        ok = np.isfinite(t) if target is None else np.isfinite(t) & (np.abs(t - target[r]) < trust_mm)
        face[r[ok]], bary[r[ok]] = fr[ok], br[ok]
    return d, u, face, bary


def ray_depths(skin_pts: np.ndarray, inward: np.ndarray, sv: np.ndarray, sf: np.ndarray) -> np.ndarray:
    """Depth along the inward skin normal to the first skull hit, (P,) mm (``inf`` on a miss)."""
    return ray_first_hit(skin_pts, inward, sv, sf)[0]


# ----------------------------------------------------------------------------- build


def _place(skull_units: np.ndarray, skull_faces: np.ndarray, skin_v: np.ndarray, skin_f: np.ndarray,
           points: tuple[DepthPoint, ...], sl: dict[str, dict], *, scalp_mm: float, vault_above_mm: float,
           clearance: float = CLEARANCE_MM, iterations: int = _ITERATIONS,
           debug: list | None = None) -> tuple[np.ndarray, Warp, np.ndarray, float]:
    """Similarity then iterated warp; returns (transform, warp, placed vertices, min clearance).

    Each iteration measures every depth point (closest skull point), and adds the
    material skull point it found, moved onto the sphere of radius ``target`` around
    the skin point, to that point's constraints (kept from earlier iterations, so a
    concave spot where the closest point alternates between two bony regions gets
    both). Skull vertices closer than ``clearance`` to the skin are pushed inward by
    further constraints; vault anchors sit ``scalp_mm`` under the skin. The warp is
    always fitted from the similarity-placed skull, so constraints compose exactly.
    """
    vn = vertex_normals(skin_v, skin_f)
    by_name = [p.name for p in points]
    sp_idx = np.array([p.skin_vertex for p in points])
    skin_pts = skin_v[sp_idx]
    inward = -vn[sp_idx]
    target = np.array([p.target_mm for p in points])
    use_ray = np.array([p.measure == "ray" for p in points])
    goal0 = skin_pts + target[:, None] * inward

    names = list(sl)
    src = skull_units[[sl[n]["vertex"] for n in names]]
    dst = np.array([goal0[by_name.index(sl[n]["depth_point"])] for n in names])

    transform = umeyama(src, dst, scale=True).matrix
    v0 = skull_units @ transform[:3, :3].T + transform[:3, 3]

    side = _SkinSide(skin_v, skin_f)
    tri0 = v0[skull_faces]
    centre = v0.mean(axis=0)
    point_tree = cKDTree(skin_pts)
    # anchors: the cranial vault far from every depth point is held at scalp depth below the skin;
    # the rest of the skull (base, occiput, inside of the face) follows the warp freely
    far = cKDTree(goal0).query(v0)[0] > _ANCHOR_MIN_MM
    vault = far & (v0[:, 1] > vault_above_mm)
    anchor_src = v0[vault][_fps(v0[vault], _ANCHOR_SPACING_MM)]
    dep_src = np.zeros((0, 3))
    dep_dst = np.zeros((0, 3))
    dep_owner = np.zeros(0, dtype=np.int64)
    push_src = np.zeros((0, 3))
    push_dst = np.zeros((0, 3))
    warp = Warp(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((4, 3)))  # identity until the first fit
    v = v0
    min_clear = -np.inf
    history: list[float] = []
    for it in range(iterations):
        depth, u, face, bary = _measure(skin_pts, inward, use_ray, v, skull_faces, target=target)
        err = np.abs(depth - target)
        hit0 = np.einsum("nk,nkj->nj", bary, tri0[face])
        sd, n_out, near_bnd = side.signed(v)
        testable = ~near_bnd
        bad = (testable & (sd > -clearance)) | (sd > 0)
        min_clear = float(-sd[testable].max())
        log.debug("skull warp iteration %d: max depth error %.2f mm (%s), %d clearance violators, "
                  "min clearance %.2f mm", it, err.max(), by_name[int(np.argmax(err))], bad.sum(), min_clear)
        if debug is not None:
            debug.append({"depth": depth.copy(), "hit0": hit0.copy(), "bad": np.flatnonzero(bad), "v": v.copy()})
        if not bad.any() and (err.max() < 0.05 or (len(history) >= 2 and history[-2] - err.max() < 0.02)):
            break
        history.append(float(err.max()) if not bad.any() else np.inf)
        # depth constraints: add the new closest points (replacing any within 2 mm of the same owner)
        # move the measured skull point along the measuring direction by the depth error (for
        # a ray point whose ray is not trusted, the closest skull point onto the normal line)
        cur = np.einsum("nk,nkj->nj", bary, v[skull_faces[face]])
        trusted = np.isfinite(depth) & (np.abs(depth - target) < 8.0)
        corr = np.where(trusted, target - np.where(trusted, depth, 0.0), 0.0)
        new_goal = np.where(trusted[:, None], cur + corr[:, None] * u, skin_pts + target[:, None] * u)
        if len(dep_src):
            same = np.zeros(len(dep_src), dtype=bool)
            for j in range(len(points)):  # 31 points, not a hot loop
                own = dep_owner == j
                same[own] = np.linalg.norm(dep_src[own] - hit0[j], axis=1) < 2.0
            dep_src, dep_dst, dep_owner = dep_src[~same], dep_dst[~same], dep_owner[~same]
        dep_src = np.vstack([dep_src, hit0])
        dep_dst = np.vstack([dep_dst, new_goal])
        dep_owner = np.concatenate([dep_owner, np.arange(len(points))])
        if bad.any():
            # push violators (thinned) inward to 1.3x the clearance along the skin normal, accumulated
            idx = np.flatnonzero(bad)
            keep = idx[_fps(v[idx], _PUSH_SPACING_MM)]
            # along the inward skin normal, tilted toward the head centre where that normal is
            # nearly tangential to the escape route (nasal septum between the two nostril pockets)
            to_c = centre - v[keep]
            to_c /= np.linalg.norm(to_c, axis=1, keepdims=True)
            dirn = -n_out[keep] + to_c
            dirn /= np.linalg.norm(dirn, axis=1, keepdims=True)
            # push to at least 1.3x the clearance, deeper near a table point with a deeper target
            # (a bony bump 8 mm from the glabella should not sit at 2 mm while the glabella is at 5.3)
            dn, jn = point_tree.query(v[keep])
            depth_goal = np.maximum(1.3 * clearance, np.where(dn < _PUSH_NEAR_MM, 0.75 * target[jn], 0.0))
            need = sd[keep] + depth_goal
            step = np.minimum(need / np.maximum(np.einsum("ij,ij->i", dirn, -n_out[keep]), 0.3), 4.0)
            dst_new = v[keep] + step[:, None] * dirn
            if len(push_src):
                close = cKDTree(v0[keep]).query(push_src)[0] < 0.5 * _PUSH_SPACING_MM
                push_src, push_dst = push_src[~close], push_dst[~close]
            push_src = np.vstack([push_src, v0[keep]])
            push_dst = np.vstack([push_dst, dst_new])
        # vault anchors: closest skin point of their current position, scalp depth inward
        q, _, fa, ba = side.closest(warp(anchor_src))
        n_a = np.einsum("nk,nkj->nj", ba, side.vn[side.f[fa]])
        n_a /= np.linalg.norm(n_a, axis=1, keepdims=True)
        anchor_dst = q - scalp_mm * n_a
        # drop anchors and pushes too close to depth constraints (keep the system well posed)
        tree_dep = cKDTree(dep_src)
        a_ok = tree_dep.query(anchor_src)[0] > 5.0
        p_ok = tree_dep.query(push_src)[0] > 3.0 if len(push_src) else np.zeros(0, dtype=bool)
        if len(push_src):
            a_ok &= cKDTree(push_src).query(anchor_src)[0] > _ANCHOR_PUSH_MM
        src = np.vstack([dep_src, anchor_src[a_ok], push_src[p_ok]])
        dst = np.vstack([dep_dst, anchor_dst[a_ok], push_dst[p_ok]])
        reg = np.concatenate([np.full(len(dep_src), _REG_DEPTH), np.full(int(a_ok.sum()), _REG_ANCHOR),
                              np.full(int(p_ok.sum()), _REG_PUSH)])
        warp = fit_warp(src, dst, kernel="biharmonic", regularization=reg)
        v = warp(v0)
    return transform, warp, v, min_clear


def _push_inside(v: np.ndarray, side: _SkinSide, clearance: float, *, iterations: int = 8
                 ) -> tuple[np.ndarray, float]:
    """Local correction warps that push the few vertices closer than ``clearance`` inward.

    Used for the full-resolution skull, whose finer detail (nasal cavity, teeth) can
    stand out of the low-resolution surface the placement was fitted on. Each
    correction is a biharmonic warp pinned to the identity 8–20 mm from the violators
    and applied only within 20 mm of them.

    Returns
    -------
    (vertices, min clearance mm)
    """
    centre = v.mean(axis=0)
    min_clear = -np.inf
    for _ in range(iterations):
        sd, n_out, near = side.signed(v)
        bad = (~near & (sd > -clearance)) | (sd > 0)
        min_clear = float(-sd[~near].max())
        if not bad.any():
            break
        idx = np.flatnonzero(bad)
        keep = idx[_fps(v[idx], 3.0)]
        to_c = centre - v[keep]
        to_c /= np.linalg.norm(to_c, axis=1, keepdims=True)
        dirn = -n_out[keep] + to_c
        dirn /= np.linalg.norm(dirn, axis=1, keepdims=True)
        need = sd[keep] + 1.3 * clearance
        step = np.minimum(need / np.maximum(np.einsum("ij,ij->i", dirn, -n_out[keep]), 0.3), 4.0)
        # the correction acts within 20 mm of the violators and is pinned to the identity on
        # a shell 8-20 mm away; everything beyond is left as it is
        dv = cKDTree(v[idx]).query(v)[0]
        shell = np.flatnonzero((dv > 8.0) & (dv < 20.0))
        fixed = shell[_fps(v[shell], 6.0)]
        src = np.vstack([v[keep], v[fixed]])
        dst = np.vstack([v[keep] + step[:, None] * dirn, v[fixed]])
        local = dv < 20.0
        v = v.copy()
        v[local] = fit_warp(src, dst, kernel="biharmonic", regularization=1e-6)(v[local])
    return v, min_clear


def _build(resolution: str) -> Skull:
    skin, landmarks = load_skin(), landmark_indices()
    points = depth_points(landmarks)
    low = read_obj(assets.fetch(_ASSET["low"]))
    vault = tissue_depth_table()["vault"]
    vault_above = float(skin.vertices[landmarks["glabella"], 1]) + float(vault["above_glabella_mm"])
    transform, warp, v_low, min_clear = _place(low.vertices, low.faces, skin.vertices, skin.faces, points,
                                                skull_landmarks(), scalp_mm=float(vault["scalp_mm"]),
                                                vault_above_mm=vault_above)
    if resolution == "low":
        v, f = v_low, low.faces
    else:
        full = read_obj(assets.fetch(_ASSET["full"]))
        f = full.faces
        v = warp(full.vertices @ transform[:3, :3].T + transform[:3, 3])
        v, min_clear = _push_inside(v, _SkinSide(skin.vertices, skin.faces), CLEARANCE_MM)
    vn = vertex_normals(skin.vertices, skin.faces)
    idx = np.array([p.skin_vertex for p in points])
    use_ray = np.array([p.measure == "ray" for p in points])
    depth, _, face, bary = _measure(skin.vertices[idx], -vn[idx], use_ray, v, f)
    ray = ray_depths(skin.vertices[idx], -vn[idx], v, f)
    closest = MeshClosestPoint(v, f).query(skin.vertices[idx])[1]
    hits = np.einsum("nk,nkj->nj", bary, v[f[face]])
    rows = tuple(DepthRow(p.name, p.target_mm, float(d), p.skin_vertex, h, p.measure, float(r), float(c))
                 for p, d, h, r, c in zip(points, depth, hits, ray, closest, strict=True))
    if not np.isfinite(min_clear):
        raise FitError("skull placement failed: no skull vertex could be tested against the skin",
                       code="DEGENERATE_INPUT")
    return Skull(v, f, rows, min_clear, transform, warp, resolution)


def _cache_key(resolution: str) -> str:
    """Hash of everything the built skull depends on: code, data files, asset checksums."""
    h = hashlib.sha256(resolution.encode())
    here = resources.files("anatoface.prototype")
    for part in ("skull.py", "data/tissue_depth.toml", "data/skull_landmarks.json", "data/landmarks.json",
                 "skin.py"):
        h.update(here.joinpath(part).read_bytes())
    for part in ("warp.py", "closest.py", "geometry.py", "topology.py", "ray.py"):
        h.update(resources.files("anatoface.mesh").joinpath(part).read_bytes())
    h.update(resources.files("anatoface.io").joinpath("obj.py").read_bytes())
    for key in ("ict/generic_neutral_mesh.obj", _ASSET[resolution]):
        h.update(str(assets.ASSETS[key].sha256).encode())
    return h.hexdigest()[:24]


def _cache_path(resolution: str):
    return assets.cache_dir() / "skull" / f"skull-{resolution}-{_cache_key(resolution)}.npz"


def _save(skull: Skull, path) -> None:

    t = skull.depth_table
    arrays = dict(
        vertices=skull.vertices, faces=skull.faces, transform=skull.transform, min_depth_mm=skull.min_depth_mm,
        w_centres=skull.warp.centres, w_weights=skull.warp.weights, w_affine=skull.warp.affine,
        w_params=np.array([skull.warp.scale, skull.warp.width, skull.warp.regularization]),
        w_kernel=np.array(skull.warp.kernel), resolution=np.array(skull.resolution),
        d_name=np.array([r.name for r in t]), d_target=np.array([r.target_mm for r in t]),
        d_achieved=np.array([r.achieved_mm for r in t]), d_vertex=np.array([r.skin_vertex for r in t]),
        d_point=np.array([r.skull_point for r in t]).reshape(-1, 3), d_measure=np.array([r.measure for r in t]),
        d_ray=np.array([r.ray_mm for r in t]), d_closest=np.array([r.closest_mm for r in t]),
    )
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def _load(path) -> Skull:
    with np.load(path, allow_pickle=False) as z:
        rows = tuple(DepthRow(str(n), float(tg), float(a), int(vi), np.array(pt), str(m), float(r), float(c))
                     for n, tg, a, vi, pt, m, r, c in zip(z["d_name"], z["d_target"], z["d_achieved"], z["d_vertex"],
                                                          z["d_point"], z["d_measure"], z["d_ray"], z["d_closest"], strict=True))
        sc, wd, rg = z["w_params"].tolist()
        warp = Warp(z["w_centres"], z["w_weights"], z["w_affine"], str(z["w_kernel"]), sc, wd, rg)
        return Skull(z["vertices"], z["faces"], rows, float(z["min_depth_mm"]), z["transform"], warp,
                     str(z["resolution"]))


@functools.lru_cache(maxsize=4)
def _cached(resolution: str, mirror: str | None, use_disk: bool) -> Skull:
    if not use_disk:
        return _build(resolution)
    path = _cache_path(resolution)
    if path.is_file():
        try:
            return _load(path)
        except (OSError, KeyError, ValueError) as exc:  # a stale or broken cache file: rebuild
            log.warning("ignoring unreadable skull cache %s: %s", path, exc)
    skull = _build(resolution)
    try:
        _save(skull, path)
    except OSError as exc:
        log.warning("could not write the skull cache %s: %s", path, exc)
    return skull


def load_skull(*, resolution: Literal["low", "full"] = "low", cache: bool = True) -> Skull:
    """The prototype skull placed in the prototype head (cached in memory and on disk).

    Building takes about 10 s on 2 cores; the result is cached in the user cache
    (``pooch.os_cache("anatoface")/skull/``) under a hash of this module, the warp
    module, the data files and the asset checksums, so any change rebuilds it.

    Parameters
    ----------
    resolution : {'low', 'full'}
        ``'low'``: the 5,154-vertex asset; ``'full'``: the 50k-vertex asset, carried
        by the transform and warp fitted on the low-resolution one.
    cache : bool
        Use the on-disk cache (``False`` always rebuilds, still cached in memory).

    Returns
    -------
    Skull

    Examples
    --------
    >>> skull = load_skull()            # doctest: +SKIP
    >>> skull.vertices.shape            # doctest: +SKIP
    (5154, 3)
    """
    if resolution not in _ASSET:
        raise InputError(f"`resolution` should be 'low' or 'full', got {resolution!r}")
    m = assets.mirror_dir()
    return _cached(resolution, None if m is None else str(m), bool(cache))


def depth_report(skull: Skull) -> list[dict]:
    """Target vs achieved soft-tissue depth per point.

    Parameters
    ----------
    skull : Skull

    Returns
    -------
    list of dict
        One dict per point: ``name``, ``target_mm``, ``achieved_mm``, ``error_mm``
        (achieved − target), ``skin_vertex``, ``skull_point`` (list of 3 floats, mm),
        ``measure``, ``ray_mm`` and ``closest_mm`` (both measures, for comparison).
    """
    return [
        {"name": r.name, "target_mm": r.target_mm, "achieved_mm": round(r.achieved_mm, 3),
         "error_mm": round(r.achieved_mm - r.target_mm, 3), "skin_vertex": r.skin_vertex,
         "skull_point": [round(float(x), 3) for x in r.skull_point], "measure": r.measure,
         "ray_mm": round(r.ray_mm, 3), "closest_mm": round(r.closest_mm, 3)}
        for r in skull.depth_table
    ]


__all__ = ["CLEARANCE_MM", "DepthPoint", "DepthRow", "Skull", "depth_points", "depth_report", "load_skull",
           "ray_first_hit", "skull_landmarks", "tissue_depth_table"]
