"""Skin–skull clearance of an adapted skull: the measure, and a smooth correction that makes it hold.

The skull warp of :func:`anatoface.muscles.adapt.adapt_skull` keeps the prototype's tissue depths
where its control points are; between and beyond them it can bring bone up to the skin or through
it. This module says where, and moves the bone back.

Definitions (:func:`check_skull`)
---------------------------------
under the skin
    A skull vertex ``p`` lies under the skin when the ray from ``p`` along the outward skin normal
    ``n`` at its nearest skin vertex first meets the skin from the inside (the hit triangle's
    outward normal faces along the ray), within ``max_ray_mm``. Its **clearance** is the distance
    along that ray. Skull vertices behind an opening (eyes, mouth, neck), where the ray leaves
    through the hole, or far from the skin are not under it and are not judged; nor are those
    whose nearest skin vertex has no bone under it (``boneless_skin``: the external ears, whose
    canal skin lies right on the bone of the meatus).
outside the skin
    A skull vertex on the outer side of its nearest skin vertex ``q`` (``(p - q) · n > 0``) whose ray
    back along ``-n`` enters the skin from the outside: the bone pierces the skin there. Not judged
    where ``q`` lies within :data:`OPENING_MM` of an opening (the teeth stand in the mouth opening,
    in front of the lips' inner rim).
ray leaving through the skull
    A skin vertex whose inward-normal ray (the needle of tissue-depth studies, as
    :func:`anatoface.muscles.adapt.tissue_depth_stats` casts it) first meets the skull from the
    inside of the bone: the skin vertex lies inside the bone. The nostril linings (skin folded
    into the nose, whose inward rays run along the nasal cavity; ``Prototype.nostril_lining``) are
    not judged: their rays meet the cavity's inner walls on the prototype itself; nor are the
    ears (``Prototype.ears``: cartilage, with no bone under it).
stretched triangle
    A skull triangle one of whose edges is longer than ``stretch_limit`` times the same edge of the
    prototype skull (lengths divided by the similarity scale between the frames).

Correction (:func:`enforce_clearance`)
--------------------------------------
Each round finds the skull vertices closer than their clearance to the skin (or outside it) and
the skin vertices whose inward ray meets the bone closer than the clearance (or leaves it), and
gives each a target: the vertex moved along the skin's inward normal by what it lacks; the three corners of
the triangle a short ray meets, moved inward along the ray by what it lacks. The correction field
is then the minimiser of ``Σ w |D_i - d_i|² + λ Σ_edges |D_a - D_b|² + μ Σ |D_i|²`` over the
skull's edge graph (a sparse SPD solve): the field decays smoothly around the targets
(geometrically with the edge hops: about 0.8 per hop with the defaults, so a push fades over some
20 mm of a 5 mm-edged skull), and the bone moves as a patch instead of as single vertices (which
crumples the mesh and stretches its triangles). Targets accumulate over
the rounds, so a vertex once pushed stays pushed. Where the failures stop falling for two rounds
(a pocket of skin wrapped round the bone, such as a fitted ear canal pulled out of the head), the
rounds stop and the one with the fewest failures is kept. Skull vertices it still leaves outside
the skin (a fitted skin folded round the bone) are then put the largest clearance under their
closest skin point; the check of the result says what is left.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np
import qdldl as _qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import adjacency, boundary_vertices, check_mesh, face_normals, vertex_normals
from ..mesh.closest import MeshClosestPoint
from ..mesh.ray import MeshRayCaster
from ..mesh.threads import query_workers

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClearanceParams:
    """Options of :func:`check_skull` and :func:`enforce_clearance`.

    Attributes
    ----------
    min_clearance_mm : float
        Smallest skin–skull distance accepted (mm, in the frame of the meshes given).
    stretch_limit : float
        A skull edge longer than this times its prototype length stretches its triangles.
    max_ray_mm : float
        Rays longer than this, and skull vertices farther than this from the skin, are not judged (mm).
    margin_mm : float
        :func:`enforce_clearance` aims this much deeper than ``min_clearance_mm`` (mm), so that the
        smoothed field still meets the minimum.
    smoothing : float
        ``λ / w``: weight of the edge-difference term against the targets.
    decay : float
        ``μ / w``: weight that pulls the correction to zero away from the targets.
    rounds : int
        Most correction rounds (it also stops after two rounds without fewer failures).
    """

    min_clearance_mm: float = 1.0
    stretch_limit: float = 3.0
    max_ray_mm: float = 40.0
    margin_mm: float = 0.25
    smoothing: float = 0.1
    decay: float = 0.02
    rounds: int = 8

    def __post_init__(self) -> None:
        for k in ("min_clearance_mm", "margin_mm", "smoothing", "decay"):
            if not getattr(self, k) >= 0:
                raise InputError(f"`{k}` should be >= 0, got {getattr(self, k)!r}")
        for k in ("stretch_limit", "max_ray_mm"):
            if not getattr(self, k) > 0:
                raise InputError(f"`{k}` should be > 0, got {getattr(self, k)!r}")
        if not (isinstance(self.rounds, int) and self.rounds >= 1):
            raise InputError(f"`rounds` should be an int >= 1, got {self.rounds!r}")


@dataclass(frozen=True)
class SkullCheck:
    """How an adapted skull lies under its skin (``report.json``'s ``skull``; see the module docstring).

    Attributes
    ----------
    vertices_under : int
        Skull vertices under the skin.
    clearance_mm : dict
        ``min``, ``p05`` and ``median`` clearance of those vertices (mm; None when there are none).
    below_min : int
        Of them, those with clearance under ``min_clearance_mm``.
    outside : int
        Skull vertices outside the skin.
    rays : int
        Skin vertices whose inward ray meets the skull (nostril linings left out).
    rays_leaving : int
        Of them, those whose ray leaves through the skull.
    ray_depth_min_mm : float or None
        Smallest depth along the other rays (mm).
    rays_below_min : int
        Rays (not leaving) shorter than ``min_clearance_mm``.
    stretched_triangles : int
        Skull triangles with an edge over ``stretch_limit`` times its prototype length.
    max_stretch : float
        Largest edge-length ratio (adapted / prototype).
    min_clearance_mm, stretch_limit : float
        The thresholds used.
    """

    vertices_under: int
    clearance_mm: dict
    below_min: int
    outside: int
    rays: int
    rays_leaving: int
    ray_depth_min_mm: float | None
    rays_below_min: int
    stretched_triangles: int
    max_stretch: float
    min_clearance_mm: float
    stretch_limit: float

    @property
    def ok(self) -> bool:
        """No vertex under the minimum, none outside, no ray leaving or short, no stretched triangle."""
        return not (self.below_min or self.outside or self.rays_leaving or self.rays_below_min
                    or self.stretched_triangles)

    def to_dict(self) -> dict:
        """JSON-able form, with ``ok``."""
        return {"ok": self.ok, "vertices_under": self.vertices_under, "clearance_mm": dict(self.clearance_mm),
                "below_min": self.below_min, "outside": self.outside, "rays": self.rays,
                "rays_leaving": self.rays_leaving, "ray_depth_min_mm": self.ray_depth_min_mm,
                "rays_below_min": self.rays_below_min, "stretched_triangles": self.stretched_triangles,
                "max_stretch": self.max_stretch, "min_clearance_mm": self.min_clearance_mm,
                "stretch_limit": self.stretch_limit}


# ----------------------------------------------------------------------------- input


def _mesh(vertices, faces, name: str) -> tuple[np.ndarray, np.ndarray]:
    v, f = check_mesh(vertices, faces, name=name)
    if len(f) == 0:
        raise InputError(f"{name}: has no faces")
    return v, f


def _mask(m, n: int, name: str) -> np.ndarray:
    if m is None:
        return np.zeros(n, dtype=bool)
    out = np.asarray(m, dtype=bool)
    if out.shape != (n,):
        raise InputError(f"`{name}` should have shape ({n},), shape is {out.shape}")
    return out


# ----------------------------------------------------------------------------- geometry


#: skull vertices whose nearest skin vertex lies within this of a skin boundary (eyes, mouth, neck)
#: are not judged outside: the teeth lie in front of the lips' rim, inside the mouth opening (mm)
OPENING_MM = 4.0
#: a skin vertex deeper than this inside the bone is not pushed out of it (mm)
_INSIDE_MM = 10.0


class _Skin:
    """One skin's vertex normals, vertex tree and boundary (eye, mouth, neck) tree, built once; its
    face normals, ray caster, triangle radii and exact closest-point search, built when first used.

    The rays of :func:`check_skull` and the closest points of :func:`_near_skin` share it.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, boneless: np.ndarray | None = None) -> None:
        self.v, self.f = vertices, faces
        self.boneless = np.zeros(len(vertices), dtype=bool) if boneless is None else boneless
        self.vn = vertex_normals(vertices, faces)
        # unbalanced, uncompacted: the skull's nearest skin vertices, 5-40 mm inside the skin, are found
        # in half the time of the default tree's search (the same nearest vertices), and it builds faster
        self.tree = cKDTree(vertices, balanced_tree=False, compact_nodes=False)
        bnd = boundary_vertices(faces, len(vertices))
        self.boundary = cKDTree(vertices[bnd]) if bnd.any() else None

    @functools.cached_property
    def fn(self) -> np.ndarray:
        """(F, 3) unit face normals."""
        return face_normals(self.v, self.f)

    @functools.cached_property
    def rays(self) -> MeshRayCaster:
        return MeshRayCaster(self.v, self.f)

    @functools.cached_property
    def vrad(self) -> np.ndarray:
        """(V,) largest radius (centroid to corner) of the triangles around each vertex."""
        tri = self.v[self.f]
        rad = np.linalg.norm(tri - tri.mean(axis=1)[:, None], axis=2).max(axis=1)
        out = np.zeros(len(self.v))
        np.maximum.at(out, self.f.ravel(), np.repeat(rad, 3))
        return out

    @functools.cached_property
    def search(self) -> MeshClosestPoint:
        """Exact closest points; MeshClosestPoint subdivides the few stretched triangles of a fit so
        they do not widen every point's search."""
        return MeshClosestPoint(self.v, self.f)

    def near_opening(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: points within :data:`OPENING_MM` of a boundary vertex."""
        if self.boundary is None:
            return np.zeros(len(points), dtype=bool)
        # a search bounded at OPENING_MM: the same answer, without finding the far rims of the points beyond
        return self.boundary.query(points, distance_upper_bound=OPENING_MM,
                                   workers=query_workers(len(points)))[0] < OPENING_MM


def outward_face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Face normals (not unit) of a closed mesh, turned outward by the sign of its volume.

    Parameters
    ----------
    vertices : (S, 3) float64
    faces : (G, 3) int64

    Returns
    -------
    (G, 3) float64
    """
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    return -fn if vol < 0 else fn


def _vertex_clearance(skull_vertices: np.ndarray, skin: _Skin, max_ray_mm: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per skull vertex: under the skin, its clearance, outside the skin, nearest skin vertex and normal.

    Returns
    -------
    under : (S,) bool
    clearance : (S,) float64, mm
        Along the outward ray (NaN where not under).
    outside : (S,) bool
    closest, normal : (S, 3) float64
        Nearest skin vertex and its outward normal (the ray's direction).
    """
    p = skull_vertices
    d, nn = skin.tree.query(p, workers=query_workers(len(p)))
    q, n = skin.v[nn], skin.vn[nn]
    near = (d <= max_ray_mm) & ~skin.boneless[nn]
    clearance = np.full(len(p), np.nan)
    under = np.zeros(len(p), dtype=bool)
    outside = np.zeros(len(p), dtype=bool)
    idx = np.flatnonzero(near)
    if len(idx) == 0:
        return under, clearance, outside, q, n
    hit, t, fh, _ = skin.rays.cast(p[idx], n[idx], max_distance=max_ray_mm)
    exits = np.zeros(len(idx), dtype=bool)
    exits[hit] = np.einsum("ij,ij->i", skin.fn[fh[hit]], n[idx][hit]) > 0
    under[idx[exits]] = True
    clearance[idx[exits]] = t[exits]
    above = np.einsum("ij,ij->i", p[idx] - q[idx], n[idx]) > 0
    cand = idx[above & ~exits & ~skin.near_opening(q[idx])]
    if len(cand):
        h2, _, f2, _ = skin.rays.cast(p[cand], -n[cand], max_distance=max_ray_mm)
        enters = np.zeros(len(cand), dtype=bool)
        enters[h2] = np.einsum("ij,ij->i", skin.fn[f2[h2]], -n[cand][h2]) < 0
        outside[cand[enters]] = True
    return under, clearance, outside, q, n


def _skin_rays(skin: _Skin, judged: np.ndarray, skull_vertices: np.ndarray, skull_faces: np.ndarray,
               max_ray_mm: float, caster: MeshRayCaster | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inward-normal rays of the judged skin vertices against the skull (``caster``: the skull's, if built).

    Returns
    -------
    idx : (R,) int64
        Skin vertices whose ray meets the skull within ``max_ray_mm``.
    depth : (R,) float64, mm
    face : (R,) int64
        Skull triangle met.
    leaving : (R,) bool
        The ray meets that triangle from the inside of the bone, and the ray the other way (along
        the outward normal) leaves the bone too: the skin vertex lies inside the bone. (A ray that
        slips through the nasal aperture and meets an inner wall of the cavity from behind is not
        leaving: outward, it finds no bone.)
    inward : (R, 3) float64
        The ray directions.
    back : (R,) float64, mm
        For a leaving ray, the distance back out along the outward normal to the bone's surface
        (NaN elsewhere).
    """
    idx = np.flatnonzero(judged)
    inward = -skin.vn[idx]
    caster = MeshRayCaster(skull_vertices, skull_faces) if caster is None else caster
    hit, t, fh, _ = caster.cast(skin.v[idx], inward, max_distance=max_ray_mm)
    fn = outward_face_normals(skull_vertices, skull_faces)
    idx, t, fh, inward = idx[hit], t[hit], fh[hit], inward[hit]
    leaving = np.einsum("ij,ij->i", fn[fh], inward) > 0
    back = np.full(len(idx), np.nan)
    lv = np.flatnonzero(leaving)
    if len(lv):
        h2, t2, f2, _ = caster.cast(skin.v[idx[lv]], -inward[lv], max_distance=max_ray_mm)
        inside = np.zeros(len(lv), dtype=bool)
        inside[h2] = np.einsum("ij,ij->i", fn[f2[h2]], -inward[lv][h2]) > 0
        leaving[lv[~inside]] = False
        back[lv[inside]] = t2[inside]
    return idx, t, fh, leaving, inward, back


def edge_stretch(skull_vertices: np.ndarray, reference_vertices: np.ndarray, skull_faces: np.ndarray, *,
                 scale: float = 1.0) -> np.ndarray:
    """Largest edge-length ratio (adapted / reference) of each triangle.

    Parameters
    ----------
    skull_vertices, reference_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64
    scale : float
        Similarity scale from the reference's frame to the adapted skull's (lengths are divided by it).

    Returns
    -------
    (G,) float64

    Examples
    --------
    >>> v0 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]); f = np.array([[0, 1, 2]])
    >>> v1 = v0 * [3.0, 1.0, 1.0]
    >>> edge_stretch(v1, v0, f).round(3).tolist(), edge_stretch(2 * v0, v0, f, scale=2.0).tolist()
    ([3.0], [1.0])
    """
    t1, t0 = skull_vertices[skull_faces], reference_vertices[skull_faces]
    l1 = np.linalg.norm(t1 - np.roll(t1, -1, axis=1), axis=2) / scale
    l0 = np.linalg.norm(t0 - np.roll(t0, -1, axis=1), axis=2)
    return (l1 / np.maximum(l0, 1e-12)).max(axis=1)


class _State:
    """One measurement of a skull under a skin: what :func:`check_skull` reports and the correction needs."""

    def __init__(self, k: np.ndarray, kf: np.ndarray, skin: _Skin, skip: np.ndarray, max_ray_mm: float) -> None:
        self.under, self.clear, self.outside, self.q, self.n = _vertex_clearance(k, skin, max_ray_mm)
        #: the skull's ray caster (its Embree scene and sample tree), for later rays on this skull
        self.rays = MeshRayCaster(k, kf)
        (self.ridx, self.depth, self.face, self.leaving, self.inward,
         self.back) = _skin_rays(skin, ~skip, k, kf, max_ray_mm, self.rays)

    def summary(self, k: np.ndarray, kf: np.ndarray, reference: np.ndarray | None, report_scale: float,
                params: ClearanceParams) -> SkullCheck:
        c = self.clear[self.under] * report_scale
        good = self.depth[~self.leaving] * report_scale
        stretch = np.ones(len(kf)) if reference is None else edge_stretch(k, reference, kf)
        lo = params.min_clearance_mm
        return SkullCheck(
            vertices_under=int(self.under.sum()),
            clearance_mm={"min": float(c.min()), "p05": float(np.percentile(c, 5)), "median": float(np.median(c))}
            if len(c) else {"min": None, "p05": None, "median": None},
            below_min=int((c < lo).sum()), outside=int(self.outside.sum()), rays=int(len(self.ridx)),
            rays_leaving=int(self.leaving.sum()), ray_depth_min_mm=float(good.min()) if len(good) else None,
            rays_below_min=int((good < lo).sum()), stretched_triangles=int((stretch > params.stretch_limit).sum()),
            max_stretch=float(stretch.max()), min_clearance_mm=float(lo), stretch_limit=float(params.stretch_limit))


def _inputs(skull_vertices, skull_faces, skin_vertices, skin_faces, reference_vertices, skip_skin, report_scale,
            boneless_skin=None):
    k, kf = _mesh(skull_vertices, skull_faces, "skull")
    s, f = _mesh(skin_vertices, skin_faces, "skin")
    skip = _mask(skip_skin, len(s), "skip_skin")
    boneless = _mask(boneless_skin, len(s), "boneless_skin")
    ref = None
    if reference_vertices is not None:
        ref = check_mesh(reference_vertices, name="reference_vertices")[0]
        if ref.shape != k.shape:
            raise InputError(f"`reference_vertices` should have shape {k.shape}, shape is {ref.shape}")
    if not (np.isfinite(report_scale) and report_scale > 0):
        raise InputError(f"`report_scale` should be > 0, got {report_scale!r}")
    return k, kf, _Skin(s, f, boneless), skip, ref


def check_skull(skull_vertices: np.ndarray, skull_faces: np.ndarray, skin_vertices: np.ndarray,
                skin_faces: np.ndarray, *, reference_vertices: np.ndarray | None = None,
                skip_skin: np.ndarray | None = None, boneless_skin: np.ndarray | None = None,
                report_scale: float = 1.0, params: ClearanceParams | None = None) -> SkullCheck:
    """Measure how an adapted skull lies under its skin (see the module docstring for the definitions).

    Parameters
    ----------
    skull_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64
        Closed skull surface.
    skin_vertices : (V, 3) float64, mm
    skin_faces : (F, 3) int64
        Outward-oriented skin.
    reference_vertices : (S, 3) float64, mm, optional
        The prototype skull in the same frame (same faces), for the stretch; without it no
        triangle is stretched.
    skip_skin : (V,) bool, optional
        Skin vertices whose rays are not judged (the nostril linings, the ears).
    boneless_skin : (V,) bool, optional
        Skin vertices with no bone under them (the ears): skull vertices whose nearest skin
        vertex is one of them are not judged.
    report_scale : float
        Lengths are reported, and compared with ``params.min_clearance_mm``, multiplied by this:
        the similarity scale to the scan frame when the meshes are in the prototype's.
    params : ClearanceParams, optional

    Returns
    -------
    SkullCheck

    Raises
    ------
    InputError
        Bad shapes, NaN, or a scale that is not positive.

    Examples
    --------
    >>> import trimesh
    >>> skin = trimesh.creation.icosphere(3, radius=50.0); bone = trimesh.creation.icosphere(3, radius=45.0)
    >>> c = check_skull(bone.vertices, bone.faces, skin.vertices, skin.faces, reference_vertices=bone.vertices)
    >>> c.ok, c.vertices_under == len(bone.vertices), round(c.clearance_mm["min"], 1)
    (True, True, 5.0)
    """
    params = ClearanceParams() if params is None else params
    k, kf, skin, skip, ref = _inputs(skull_vertices, skull_faces, skin_vertices, skin_faces, reference_vertices,
                                     skip_skin, report_scale, boneless_skin)
    return _State(k, kf, skin, skip, params.max_ray_mm).summary(k, kf, ref, report_scale, params)


def failing_rays(skull_vertices: np.ndarray, skull_faces: np.ndarray, skin_vertices: np.ndarray,
                 skin_faces: np.ndarray, *, params: ClearanceParams | None = None) -> np.ndarray:
    """Skin vertices whose depth ray leaves through the skull or is shorter than the minimum.

    On the prototype these are the nostril linings: :func:`enforce_clearance` leaves them out
    (``skip_skin``) where no other mask is given, so the prototype adapted to itself is unchanged.

    Parameters
    ----------
    skull_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64
    skin_vertices : (V, 3) float64, mm
    skin_faces : (F, 3) int64
    params : ClearanceParams, optional

    Returns
    -------
    (V,) bool
    """
    params = ClearanceParams() if params is None else params
    k, kf, skin, skip, _ = _inputs(skull_vertices, skull_faces, skin_vertices, skin_faces, None, None, 1.0)
    ridx, depth, _, leaving, _, _ = _skin_rays(skin, ~skip, k, kf, params.max_ray_mm)
    out = np.zeros(len(skin.v), dtype=bool)
    out[ridx[leaving | (depth < params.min_clearance_mm)]] = True
    return out


# ----------------------------------------------------------------------------- correction


class _Smoother:
    """Factorised ``W + λ L + μ I`` of the skull's edge graph (uniform Laplacian), for one weight vector after another.

    The Laplacian is built once; every matrix has its pattern (the full diagonal and the edges), so after
    the first qdldl factorisation (AMD ordering, symbolic and numeric) the later ones are numeric only,
    on the same ordering: the same factors as a fresh factorisation.
    """

    def __init__(self, skull_faces: np.ndarray, nv: int, params: ClearanceParams) -> None:
        a = adjacency(skull_faces, nv).tocsr()
        a.data[:] = 1.0
        self.lap = sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a
        self.params = params
        self._qd = None
        self._pattern: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))

    def __call__(self, weights: np.ndarray):
        """The solve ``rhs (S,) -> (S,)`` of the matrix with these weights ``W`` (S,)."""
        params = self.params
        m = sp.diags(weights + params.decay) + params.smoothing * self.lap
        if params.decay > 0:  # symmetric positive definite: qdldl's LDLᵀ (cheaper than SuperLU's LU; results_speed.md)
            upper = sp.triu(m, format="csc")
            try:
                if (self._qd is not None and np.array_equal(upper.indptr, self._pattern[0])
                        and np.array_equal(upper.indices, self._pattern[1])):
                    self._qd.update(upper, upper=True)
                else:
                    self._qd = _qdldl.Solver(upper, upper=True)
                    self._pattern = (upper.indptr.copy(), upper.indices.copy())
            except Exception as exc:  # a zero pivot in floating point: SuperLU below
                log.debug("qdldl failed on the skull smoother (%s); using SuperLU", exc)
                self._qd = None
            else:
                solver = self._qd
                return lambda rhs: solver.solve(np.ascontiguousarray(rhs, dtype=np.float64))
        return spla.factorized(m.tocsc())


def _needs(st: _State, k: np.ndarray, kf: np.ndarray, c_v: np.ndarray, margin: float
           ) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Displacement each skull vertex still needs (S, 3), which need one, and the counts of short
    vertices and of short or leaving rays."""
    need = np.zeros((len(k), 3))
    goal = c_v + margin
    short = (st.under & (st.clear < c_v)) | st.outside
    # along the skin's inward normal by what the vertex lacks (outside: its height over the skin too)
    lack = np.where(st.under, goal - np.nan_to_num(st.clear), goal + np.einsum("ij,ij->i", k - st.q, st.n))
    need[short] = -lack[short, None] * st.n[short]
    want = short.copy()
    c_f = c_v[kf[st.face]].max(axis=1)
    bad = st.leaving | (st.depth < c_f)
    if bad.any():
        # a short ray: its triangle's corners go inward by what the ray lacks; a ray leaving the
        # bone: by the skin vertex's distance back out to the bone's outer side plus the clearance
        back = np.where(st.back <= _INSIDE_MM, st.back, 0.0)
        ray_lack = np.where(st.leaving, back + c_f, c_f - st.depth) + margin
        corner = kf[st.face[bad]].ravel()
        push = np.repeat(ray_lack[bad, None] * st.inward[bad], 3, axis=0)
        order = np.argsort(np.einsum("ij,ij->i", push, push), kind="stable")  # the deepest push wins
        extra = np.zeros((len(k), 3))
        extra[corner[order]] = push[order]
        got = np.einsum("ij,ij->i", extra, extra) > 0
        keep = np.einsum("ij,ij->i", need[got], need[got]) >= np.einsum("ij,ij->i", extra[got], extra[got])
        need[got] = np.where(keep[:, None], need[got], extra[got])
        want |= got
    return need, want, int(short.sum()), int(bad.sum())


def _near_skin(points: np.ndarray, skin: _Skin, clearance: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest skin points of the points that may be within ``clearance`` of the skin or outside it.

    Candidates are found cheaply from the nearest skin *vertex* (distance within
    ``clearance`` plus twice the largest radius of the triangles around it, or on
    the outer side of its normal); only those get an exact closest-point search
    (:class:`anatoface.mesh.closest.MeshClosestPoint`).

    Returns
    -------
    idx : (M,) int64
        Candidate points.
    signed : (M,) float64, mm
        Signed distance, negative inside the skin (by the interpolated vertex normal).
    closest, normal : (M, 3) float64
    near_opening : (M,) bool
        The closest point lies within :data:`OPENING_MM` of a skin boundary (eye, mouth, neck),
        where the normal side test is not reliable.
    """
    d_nn, i_nn = skin.tree.query(points, workers=query_workers(len(points)))
    outer = np.einsum("ij,ij->i", points - skin.v[i_nn], skin.vn[i_nn]) > 0
    cand = np.where(outer | (d_nn <= clearance + 2.0 * skin.vrad[i_nn]))[0]
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool))
    if len(cand) == 0:
        return empty
    p = points[cand]
    q, d, fi, w = skin.search.query(p)
    n = np.einsum("nk,nkj->nj", w, skin.vn[skin.f[fi]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    sd = np.where(np.einsum("nj,nj->n", p - q, n) >= 0, d, -d)
    return cand, sd, q, n, skin.near_opening(q)


def _push_outside_in(skull: np.ndarray, skin_vertices: np.ndarray, faces: np.ndarray, clearance: float,
                     *, rounds: int = 8, skin: _Skin | None = None) -> tuple[np.ndarray, int]:
    """Skull vertices outside the skin put ``clearance`` (mm) under their closest skin point.

    Vertices whose closest point lies next to an opening (eyes, mouth, neck) are left, as
    :func:`anatoface.muscles.adapt.skull_outside_skin` leaves them. A few rounds settle vertices in narrow places, where
    one push brings a vertex near another part of the skin. Returns the skull and the number of
    pushes. ``skin``: the :class:`_Skin` of these skin vertices and faces, if one is built.
    """
    skin = _Skin(skin_vertices, faces) if skin is None else skin
    active = np.arange(len(skull))  # the skin is fixed: only moved vertices can change status
    total = 0
    for _ in range(rounds):
        sub, sd, q, n, near = _near_skin(skull[active], skin, clearance)
        idx = active[sub]
        bad = (~near) & (sd > 0.0)
        if not bad.any():
            break
        total += int(bad.sum())
        skull = skull.copy()
        skull[idx[bad]] = q[bad] - clearance * n[bad]
        active = idx[bad]
    if total:
        log.info("adapted skull: %d vertices outside the skin pushed under it", total)
    return skull, total


def enforce_clearance(skull_vertices: np.ndarray, skull_faces: np.ndarray, skin_vertices: np.ndarray,
                      skin_faces: np.ndarray, *, clearance_mm: float | np.ndarray | None = None,
                      reference_vertices: np.ndarray | None = None, skip_skin: np.ndarray | None = None,
                      boneless_skin: np.ndarray | None = None, report_scale: float = 1.0,
                      params: ClearanceParams | None = None) -> tuple[np.ndarray, SkullCheck]:
    """Move the skull smoothly inward where it comes closer than its clearance to the skin.

    Parameters
    ----------
    skull_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64
    skin_vertices : (V, 3) float64, mm
    skin_faces : (F, 3) int64
    clearance_mm : float or (S,) float64, mm, optional
        Required clearance per skull vertex in the reported frame (default
        ``params.min_clearance_mm``); the skin rays use the largest value of the triangle they
        meet. The targets add ``params.margin_mm``.
    reference_vertices : (S, 3) float64, mm, optional
        The prototype skull in this frame, for the check's stretch.
    skip_skin : (V,) bool, optional
        Skin vertices whose rays are not used (the nostril linings, the ears).
    boneless_skin : (V,) bool, optional
        As in :func:`check_skull`: skull vertices nearest these skin vertices are not moved for them.
    report_scale : float
        As in :func:`check_skull`: the clearance is held in the reported frame's millimetres.
    params : ClearanceParams, optional

    Returns
    -------
    vertices : (S, 3) float64, mm
        The corrected skull: the round with the fewest failures (the last one, and clear, unless
        the rounds stalled); vertices that met their clearance and lie far from any that did not
        are unchanged (a push fades geometrically with the edge hops).
    check : SkullCheck
        :func:`check_skull` of that skull.

    Examples
    --------
    >>> import trimesh
    >>> skin = trimesh.creation.icosphere(3, radius=50.0); bone = trimesh.creation.icosphere(3, radius=49.5)
    >>> out, check = enforce_clearance(bone.vertices, bone.faces, skin.vertices, skin.faces)
    >>> bool(np.linalg.norm(out, axis=1).max() <= 49.0), check.ok
    (True, True)
    """
    k, check, _ = _enforce_clearance(skull_vertices, skull_faces, skin_vertices, skin_faces, clearance_mm=clearance_mm,
                                     reference_vertices=reference_vertices, skip_skin=skip_skin,
                                     boneless_skin=boneless_skin, report_scale=report_scale, params=params)
    return k, check


def _enforce_clearance(skull_vertices: np.ndarray, skull_faces: np.ndarray, skin_vertices: np.ndarray,
                       skin_faces: np.ndarray, *, clearance_mm: float | np.ndarray | None = None,
                       reference_vertices: np.ndarray | None = None, skip_skin: np.ndarray | None = None,
                       boneless_skin: np.ndarray | None = None, report_scale: float = 1.0,
                       params: ClearanceParams | None = None) -> tuple[np.ndarray, SkullCheck, MeshRayCaster]:
    """:func:`enforce_clearance`, and the ray caster of the skull it returns (built for its check)."""
    params = ClearanceParams() if params is None else params
    k0, kf, skin, skip, ref = _inputs(skull_vertices, skull_faces, skin_vertices, skin_faces, reference_vertices,
                                      skip_skin, report_scale, boneless_skin)
    c_v = np.broadcast_to(np.asarray(params.min_clearance_mm if clearance_mm is None else clearance_mm,
                                     dtype=np.float64), (len(k0),)).copy()
    if not (np.isfinite(c_v).all() and (c_v >= 0).all()):
        raise InputError("`clearance_mm` should be finite and >= 0")
    c_v /= report_scale
    margin = params.margin_mm / report_scale
    target = np.zeros((len(k0), 3))  # accumulated displacement targets
    weight = np.zeros(len(k0))
    k = k0
    targets = 0
    st = _State(k, kf, skin, skip, params.max_ray_mm)
    best, stalled = None, 0
    smoother = None
    for r in range(params.rounds + 1):
        need, want, n_short, n_rays = _needs(st, k, kf, c_v, margin)
        log.debug("clearance round: %d vertices short, %d rays short or leaving", n_short, n_rays)
        # two rounds without fewer failures: a pocket of the skin (a fitted ear canal wrapped round the
        # bone) that no push along its normals clears; stop there and keep the round that failed least
        if best is None or n_short + n_rays < best[0]:
            best, stalled = (n_short + n_rays, k, st), 0
        else:
            stalled += 1
        if not want.any() or stalled >= 2 or r == params.rounds:
            break
        targets += int(want.sum())
        # the smoothed field meets a target only in part: a vertex that still lacks clearance raises its
        # target by what it lacks (a new one starts from where it is), so the rounds converge on it
        fresh = want & (weight == 0)
        target[fresh] = (k - k0)[fresh]
        target[want] += need[want]
        weight[want] = 1.0
        smoother = smoother if smoother is not None else _Smoother(kf, len(k0), params)
        solve = smoother(weight)
        rhs = weight[:, None] * target
        k = k0 + np.column_stack([solve(rhs[:, j]) for j in range(3)])
        st = _State(k, kf, skin, skip, params.max_ray_mm)
    if targets:
        log.info("adapted skull: %d clearance targets over the rounds", targets)
    _, k, st = best
    check = st.summary(k, kf, ref, report_scale, params)
    if check.outside:  # a fitted skin folded round the bone: no smooth field clears it
        k, moved = _push_outside_in(k, skin.v, skin.f, float(c_v.max()), skin=skin)
        if moved:
            st = _State(k, kf, skin, skip, params.max_ray_mm)
            check = st.summary(k, kf, ref, report_scale, params)
    return k, check, st.rays


__all__ = ["ClearanceParams", "SkullCheck", "check_skull", "edge_stretch", "enforce_clearance", "failing_rays",
           "outward_face_normals"]
