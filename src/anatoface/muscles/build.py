"""Build the prototype muscle layer from its authored definitions.

The definitions (``anatoface/prototype/data/muscles.toml``) name skin locations:
a muscle's insertion is a point on the skin, its attachment a skin location over
the bone. :func:`build_muscles` turns them into geometry on a skin and a skull:

- **insertion**: the skin location as (skin triangle, barycentric);
- **attachment**: the first hit of the inward skin-normal ray from the attachment's
  skin location on the skull (the closest skull point where it misses), so it lies
  on the skull surface;
- **skin counterpart**: the first hit on the skin of the ray from the attachment
  along the outward skull-surface normal (area-weighted mean face normal within
  :data:`SKULL_NORMAL_RADIUS_MM` of the attachment, so that the ray follows the
  bone's shape rather than one facet of the coarse skull mesh), with the closest skin
  point as fallback where that ray misses or runs much farther than the closest
  skin point (grazing rays, openings); the **tissue-depth vector** goes from the
  attachment to the counterpart;
- **sphincters**: an ellipse (centre, two unit half-axis directions, half-lengths)
  from landmarks, with its two reference points (the ends of the half-axes) stored
  as their closest skin points.

Bilateral muscles are authored for the subject's right side (``_R``, −x) and
mirrored (x → −x, landmark ``X_R`` → ``X_L``) for the left; the left linear and sheet
muscles are then rebuilt from the right ones' geometry mirrored (see
:func:`_mirror_left`), so both sides act alike even where the skull mesh is not
exactly symmetric.

References
----------
Waters, K. (1987). A muscle model for animating three-dimensional facial expression.
SIGGRAPH Computer Graphics 21(4), 17–24. https://doi.org/10.1145/37402.37405
Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based human face reconstruction using
multi-layer deformation. WSCG 2005, section 3.
"""

from __future__ import annotations

import functools
import logging
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import MeshClosestPoint, vertex_normals
from ..mesh.ray import MeshRayCaster
from ..mesh.threads import query_workers
from .types import (
    Fibre,
    LinearMuscle,
    MuscleSet,
    SheetMuscle,
    SkinAnchor,
    SphincterMuscle,
    behaviour_fields,
)

log = logging.getLogger(__name__)

#: longest inward ray from an attachment's skin location to the skull (mm)
MAX_ATTACH_RAY_MM = 45.0
#: longest ray from an attachment along the skull normal to the skin (mm)
MAX_COUNTERPART_RAY_MM = 60.0
#: radius over which the skull-surface normal at an attachment is averaged (mm): the skull
#: mesh is coarse and bumpy, and the counterpart ray should follow the bone's shape, not a facet
SKULL_NORMAL_RADIUS_MM = 9.0
#: a counterpart ray hit farther than this factor times the closest-skin distance (+ 5 mm) is rejected
_GRAZING_FACTOR = 2.0

REQUIRED_LINEAR: tuple[str, ...] = (
    "zygomaticus_major", "zygomaticus_minor", "levator_labii_superioris",
    "levator_labii_superioris_alaeque_nasi", "levator_anguli_oris", "risorius",
    "depressor_anguli_oris", "depressor_labii_inferioris", "mentalis", "corrugator_supercilii",
)


# ----------------------------------------------------------------------------- definitions


def load_definitions(text: str | None = None) -> dict:
    """The parsed muscle definitions.

    Parameters
    ----------
    text : str, optional
        TOML text; default the packaged ``prototype/data/muscles.toml``.

    Returns
    -------
    dict
        Keys ``meta``, ``linear``, ``sheet``, ``sphincter`` (lists of tables).
    """
    if text is None:
        text = resources.files("anatoface.prototype").joinpath("data/muscles.toml").read_text(encoding="utf-8")
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"muscle definitions are not valid TOML: {e}") from e
    for k in ("linear", "sheet", "sphincter"):
        d.setdefault(k, [])
    return d


def _mirror_name(name: str) -> str:
    if name.endswith("_R"):
        return name[:-2] + "_L"
    if name.endswith("_L"):
        return name[:-2] + "_R"
    return name


def _mirror_spec(spec: Any) -> Any:
    """Mirror a point spec (or a landmark pair list) x -> -x."""
    if isinstance(spec, list) and all(isinstance(s, str) for s in spec):
        return [_mirror_name(s) for s in spec]
    if not isinstance(spec, dict):
        raise InputError(f"cannot mirror muscle point spec {spec!r}")
    out = dict(spec)
    if "front" in out:
        x, y = out["front"]
        out["front"] = [-float(x), float(y)]
    if "landmark" in out:
        out["landmark"] = _mirror_name(out["landmark"])
    if "landmarks" in out:
        out["landmarks"] = [_mirror_name(s) for s in out["landmarks"]]
    if "offset" in out:
        dx, dy, dz = out["offset"]
        out["offset"] = [-float(dx), float(dy), float(dz)]
    return out


_POINT_KEYS = ("attachment", "insertion", "attachment_from", "attachment_to", "insertion_from",
               "insertion_to", "centre", "axis_u", "up")


def expand_definitions(defs: dict) -> list[tuple[str, str, dict]]:
    """One entry per built muscle: (kind, side, definition with sided name and specs).

    Bilateral definitions become ``name_R`` (as authored) and ``name_L`` (mirrored),
    in that order; others keep their name and ``side`` (default ``'M'``).
    """
    out = []
    for kind in ("linear", "sheet", "sphincter"):
        for d in defs[kind]:
            if "name" not in d:
                raise InputError(f"a {kind} muscle definition has no `name`")
            if d.get("bilateral", False):
                right = dict(d, name=f"{d['name']}_R")
                left = dict(d, name=f"{d['name']}_L")
                for k in _POINT_KEYS:
                    if k in d:
                        left[k] = _mirror_spec(d[k])
                out.append((kind, "R", right))
                out.append((kind, "L", left))
            else:
                out.append((kind, d.get("side", "M"), dict(d)))
    return out


# ----------------------------------------------------------------------------- geometry


@dataclass(frozen=True, eq=False)
class _Surface:
    """Closest-point, ray and normal queries on one mesh."""

    vertices: np.ndarray
    faces: np.ndarray

    @functools.cached_property
    def closest(self) -> MeshClosestPoint:
        return MeshClosestPoint(self.vertices, self.faces)

    @functools.cached_property
    def rays(self) -> MeshRayCaster:
        return MeshRayCaster(self.vertices, self.faces)

    @functools.cached_property
    def vnormals(self) -> np.ndarray:
        return vertex_normals(self.vertices, self.faces)

    def normal_at(self, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        n = np.einsum("nk,nkj->nj", bary, self.vnormals[self.faces[face]])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    @functools.cached_property
    def _face_data(self) -> tuple[np.ndarray, np.ndarray, cKDTree]:
        tri = self.vertices[self.faces]
        area_n = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        cen = tri.mean(axis=1)
        return area_n, cen, cKDTree(cen)

    def smooth_normal(self, points: np.ndarray, radius: float) -> np.ndarray:
        """Area-weighted mean face normal over the faces with centroids within ``radius`` (unit, (N, 3))."""
        area_n, cen, tree = self._face_data
        near = tree.query_ball_point(points, radius, workers=query_workers(len(points)))
        lens = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(near))
        _, nearest = tree.query(points, workers=query_workers(len(points)))
        out = area_n[nearest].copy()
        if lens.sum():
            rows = np.repeat(np.arange(len(points)), lens)
            cols = np.concatenate([np.asarray(x, dtype=np.int64) for x in near if len(x)])
            acc = np.zeros((len(points), 3))
            np.add.at(acc, rows, area_n[cols])
            has = lens > 0
            out[has] = acc[has]
        return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)

    def point(self, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        return np.einsum("nk,nkj->nj", bary, self.vertices[self.faces[face]])


def _resolve_skin_points(specs: list[dict], skin: _Surface, landmarks: dict[str, int]
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Skin locations of point specs: (points (N,3), faces (N,), bary (N,3))."""
    n = len(specs)
    target = np.zeros((n, 3))
    front = np.zeros(n, dtype=bool)
    for i, s in enumerate(specs):
        if not isinstance(s, dict):
            raise InputError(f"muscle point spec should be a table, got {s!r}")
        off = np.asarray(s.get("offset", [0.0, 0.0, 0.0]), dtype=np.float64)
        if "front" in s:
            x, y = s["front"]
            target[i] = [x, y, 0.0]
            front[i] = True
        elif "landmark" in s or "landmarks" in s:
            names = [s["landmark"]] if "landmark" in s else list(s["landmarks"])
            unknown = [m for m in names if m not in landmarks]
            if unknown:
                raise InputError(f"muscle point spec names unknown landmark(s) {unknown}")
            target[i] = skin.vertices[[landmarks[m] for m in names]].mean(axis=0) + off
        else:
            raise InputError(f"muscle point spec needs `front` or `landmark(s)`, got {s!r}")
    pts = np.zeros((n, 3))
    face = np.zeros(n, dtype=np.int64)
    bary = np.zeros((n, 3))
    if front.any():
        z0 = skin.vertices[:, 2].max() + 50.0
        o = target[front].copy()
        o[:, 2] = z0
        d = np.tile([0.0, 0.0, -1.0], (len(o), 1))
        hit, t, f, w = skin.rays.cast(o, d)
        if not hit.all():
            bad = [specs[i] for i in np.where(front)[0][~hit]]
            raise InputError(f"muscle front point(s) {bad} miss the skin")
        pts[front], face[front], bary[front] = o + t[:, None] * d, f, w
    rest = ~front
    if rest.any():
        q, _, f, w = skin.closest.query(target[rest])
        pts[rest], face[rest], bary[rest] = q, f, w
    return pts, face, bary


def _attachments(skin_pts: np.ndarray, skin_face: np.ndarray, skin_bary: np.ndarray, skin: _Surface,
                 skull: _Surface) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Skull attachments of attachment skin locations, and their counterparts.

    Returns (attachment (N,3), counterpart face (N,), counterpart bary (N,3),
    counterpart point (N,3), tissue depth (N,3)).
    """
    inward = -skin.normal_at(skin_face, skin_bary)
    hit, t, f, w = skull.rays.cast(skin_pts, inward, max_distance=MAX_ATTACH_RAY_MM)
    att = np.where(hit[:, None], skin_pts + np.nan_to_num(t)[:, None] * inward, 0.0)
    att_face = np.where(hit, f, 0)
    att_bary = np.where(hit[:, None], w, 0.0)
    if (~hit).any():
        log.info("%d muscle attachment rays missed the skull; using the closest skull point", (~hit).sum())
        q, _, f2, w2 = skull.closest.query(skin_pts[~hit])
        att[~hit], att_face[~hit], att_bary[~hit] = q, f2, w2
    n_skull = skull.smooth_normal(att, SKULL_NORMAL_RADIUS_MM)
    # orient the skull normal toward the skin (the skull mesh's orientation is not trusted)
    flip = np.einsum("ij,ij->i", n_skull, skin_pts - att) < 0
    n_skull[flip] *= -1
    hit2, t2, f3, w3 = skin.rays.cast(att, n_skull, max_distance=MAX_COUNTERPART_RAY_MM, t_min=1e-6)
    qc, dc, fc, wc = skin.closest.query(att)
    ok = hit2 & (np.nan_to_num(t2, nan=np.inf) <= _GRAZING_FACTOR * dc + 5.0)
    if (~ok).any():
        log.info("%d counterpart rays missed the skin or grazed it; using the closest skin point", (~ok).sum())
    cf = np.where(ok, f3, fc)
    cb = np.where(ok[:, None], w3, wc)
    cp = skin.point(cf, cb)
    return att, cf, cb, cp, cp - att


def _fibre_objects(att: np.ndarray, ins_face: np.ndarray, ins_bary: np.ndarray, cf: np.ndarray,
                   cb: np.ndarray, depth: np.ndarray) -> list[Fibre]:
    return [Fibre(att[i], SkinAnchor(int(ins_face[i]), ins_bary[i]), SkinAnchor(int(cf[i]), cb[i]), depth[i])
            for i in range(len(att))]


def _interp_spec(a: dict, b: dict, s: float) -> dict:
    if "front" in a and "front" in b:
        fa, fb = np.asarray(a["front"], float), np.asarray(b["front"], float)
        return {"front": ((1 - s) * fa + s * fb).tolist()}
    raise InputError("sheet muscle fibre ends must be given as `front` points")


def _falloff(d: dict, name: str) -> tuple[float, float]:
    fo = d.get("falloff")
    if fo is None or len(fo) != 2 or not (0 <= fo[0] < fo[1]):
        raise InputError(f"muscle {name!r}: `falloff` should be [start, end] with 0 <= start < end, got {fo!r}")
    return float(fo[0]), float(fo[1])


def build_muscles(skin_vertices: np.ndarray, skin_faces: np.ndarray, landmarks: dict[str, int],
                  skull_vertices: np.ndarray, skull_faces: np.ndarray, *,
                  definitions: dict | None = None) -> MuscleSet:
    """Build a muscle layer on a skin and skull from authored definitions.

    Parameters
    ----------
    skin_vertices : (V, 3) float64, mm
    skin_faces : (F, 3) int64
    landmarks : dict of str to int
        Skin vertex index per landmark name.
    skull_vertices : (S, 3) float64, mm
        Skull placed inside the skin.
    skull_faces : (G, 3) int64
    definitions : dict, optional
        Parsed definitions (:func:`load_definitions`); default the packaged ones.

    Returns
    -------
    MuscleSet
        Linear, sheet and sphincter muscles in definition order (``_R`` before ``_L``).

    Raises
    ------
    InputError
        Malformed definitions (unknown landmark, missing field, point off the skin).
    """
    sv = np.asarray(skin_vertices, dtype=np.float64)
    sf = np.asarray(skin_faces, dtype=np.int64)
    kv = np.asarray(skull_vertices, dtype=np.float64)
    kf = np.asarray(skull_faces, dtype=np.int64)
    for name, a, k in (("skin_vertices", sv, 3), ("skull_vertices", kv, 3)):
        if a.ndim != 2 or a.shape[1] != k:
            raise InputError(f"`{name}` should have shape (N, 3), shape is {a.shape}")
    skin = _Surface(sv, sf)
    skull = _Surface(kv, kf)
    defs = load_definitions() if definitions is None else definitions
    entries = expand_definitions(defs)

    # gather every fibre's (attachment spec, insertion spec) and every sphincter reference
    att_specs: list[dict] = []
    ins_specs: list[dict] = []
    owner: list[int] = []
    for j, (kind, _side, d) in enumerate(entries):
        if kind == "linear":
            att_specs.append(d["attachment"])
            ins_specs.append(d["insertion"])
            owner.append(j)
        elif kind == "sheet":
            n = int(d.get("fibres", 5))
            if n < 2:
                raise InputError(f"sheet muscle {d['name']!r} needs at least 2 fibres, got {n}")
            for s in np.linspace(0.0, 1.0, n):
                att_specs.append(_interp_spec(d["attachment_from"], d["attachment_to"], float(s)))
                ins_specs.append(_interp_spec(d["insertion_from"], d["insertion_to"], float(s)))
                owner.append(j)
    owner_a = np.asarray(owner, dtype=np.int64)
    fibres: list[Fibre] = []
    if att_specs:
        a_pts, a_face, a_bary = _resolve_skin_points(att_specs, skin, landmarks)
        _, i_face, i_bary = _resolve_skin_points(ins_specs, skin, landmarks)
        att, cf, cb, _, depth = _attachments(a_pts, a_face, a_bary, skin, skull)
        fibres = _fibre_objects(att, i_face, i_bary, cf, cb, depth)

    muscles = []
    for j, (kind, side, d) in enumerate(entries):
        name = d["name"]
        if kind in ("linear", "sheet"):
            fs = [fibres[i] for i in np.where(owner_a == j)[0]]
            lengths = np.array([np.linalg.norm(f.insertion.position(sv, sf) - f.attachment) for f in fs])
            f0, f1 = _falloff(d, name)
            length = float(lengths.mean())
            if kind == "linear":
                muscles.append(LinearMuscle(name, side, fs[0], float(d["zone_angle_deg"]), f0 * length, f1 * length,
                                            **behaviour_fields(kind, d)))
            else:
                muscles.append(SheetMuscle(name, side, tuple(fs), float(d.get("band_width_mm", 8.0)),
                                           f0 * length, f1 * length, **behaviour_fields(kind, d)))
        else:
            muscles.append(_sphincter(name, side, d, skin, landmarks))
    return MuscleSet(tuple(_mirror_left(muscles, entries, skin, skull)))


def _mirror_left(muscles: list, entries: list[tuple[str, str, dict]], skin: _Surface, skull: _Surface) -> list:
    """Rebuild the ``_L`` linear and sheet muscles of bilateral definitions as mirrors of ``_R``.

    Built from mirrored specifications, the left muscles would differ from the right
    ones wherever the skull (a real, slightly asymmetric skull) or the skin normals
    (which depend on the triangulation's diagonals) differ between the sides: up to
    2 mm in attachment and 2.7 mm in tissue depth on the prototype. Here every left
    fibre is the right fibre mirrored (x -> -x): attachment = the skull point closest
    to the mirrored right attachment (on the skull, off the exact mirror image only by
    the skull's own asymmetry there), insertion and skin counterpart = the skin points
    closest to the mirrored right ones, tissue depth = counterpart - attachment; the
    fall-off distances (mm), zone angle, band width and behaviour fields are the right muscle's.
    """
    by_name = {m.name: i for i, m in enumerate(muscles)}
    todo = [(by_name[d["name"]], by_name[d["name"][:-2] + "_R"]) for kind, side, d in entries
            if side == "L" and kind in ("linear", "sheet") and d.get("bilateral", False)]
    if not todo:
        return muscles
    mirror = np.array([-1.0, 1.0, 1.0])
    right = [list(muscles[r].fibres) if muscles[r].kind == "sheet" else [muscles[r].fibre] for _, r in todo]
    flat = [fb for fs in right for fb in fs]
    att = np.array([fb.attachment for fb in flat]) * mirror
    ins = np.array([fb.insertion.position(skin.vertices, skin.faces) for fb in flat]) * mirror
    cp = np.array([fb.attachment + fb.tissue_depth for fb in flat]) * mirror
    att_q = skull.closest.query(att)[0]
    _, _, i_face, i_bary = skin.closest.query(ins)
    c_q, _, c_face, c_bary = skin.closest.query(cp)
    out = list(muscles)
    k = 0
    for (li, ri), fs in zip(todo, right, strict=True):
        n = len(fs)
        sl = slice(k, k + n)
        k += n
        fibres = _fibre_objects(att_q[sl], i_face[sl], i_bary[sl], c_face[sl], c_bary[sl], c_q[sl] - att_q[sl])
        r, left = muscles[ri], muscles[li]
        if r.kind == "linear":
            out[li] = LinearMuscle(left.name, left.side, fibres[0], r.zone_angle_deg, r.falloff_start_mm,
                                   r.falloff_end_mm, r.normal_share)
        else:
            out[li] = SheetMuscle(left.name, left.side, tuple(fibres), r.band_width_mm, r.falloff_start_mm,
                                  r.falloff_end_mm, r.normal_share, r.mobile_origin)
    return out


def _sphincter(name: str, side: str, d: dict, skin: _Surface, landmarks: dict[str, int]) -> SphincterMuscle:
    for k in ("centre", "axis_u", "up", "semi_u_mm", "semi_v_mm"):
        if k not in d:
            raise InputError(f"sphincter muscle {name!r} has no `{k}`")
    c = d["centre"]
    names = [c["landmark"]] if "landmark" in c else list(c["landmarks"])
    pairs = [list(d["axis_u"]), list(d["up"])]
    for m in names + pairs[0] + pairs[1]:
        if m not in landmarks:
            raise InputError(f"sphincter muscle {name!r} names unknown landmark {m!r}")
    lm = skin.vertices
    centre = lm[[landmarks[m] for m in names]].mean(axis=0) + np.asarray(c.get("offset", [0, 0, 0]), float)
    u = lm[landmarks[pairs[0][1]]] - lm[landmarks[pairs[0][0]]]
    up = lm[landmarks[pairs[1][1]]] - lm[landmarks[pairs[1][0]]]
    u /= np.linalg.norm(u)
    v = up - (up @ u) * u
    nv = np.linalg.norm(v)
    if nv < 1e-9:
        raise InputError(f"sphincter muscle {name!r}: `up` is parallel to `axis_u`")
    v /= nv
    su, svv = float(d["semi_u_mm"]), float(d["semi_v_mm"])
    if not (su > 0 and svv > 0):
        raise InputError(f"sphincter muscle {name!r}: half-lengths must be positive")
    ends = np.stack([centre + su * u, centre + svv * v])
    _, _, f, w = skin.closest.query(ends)
    return SphincterMuscle(name, side, centre, u, v, su, svv, SkinAnchor(int(f[0]), w[0]),
                           SkinAnchor(int(f[1]), w[1]), float(d.get("falloff", 1.0)), float(d.get("depth_mm", 3.0)))


__all__ = ["REQUIRED_LINEAR", "build_muscles", "expand_definitions", "load_definitions"]
