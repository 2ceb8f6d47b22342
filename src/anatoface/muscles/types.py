"""Muscle data types: linear, sheet and sphincter muscles (after Waters 1987).

Points on the skin are stored as (skin triangle, barycentric) so they ride the skin
through any deformation; attachment points lie on the skull. Each attachment also
keeps its *skin counterpart* (where the skull-surface normal through it meets the
skin) and the *tissue-depth vector* from the attachment to that counterpart, which is
how the attachment is carried after the skin has been fitted to a scan
(Zhang, Sim & Sung 2005, section 3).

References
----------
Waters, K. (1987). A muscle model for animating three-dimensional facial expression.
SIGGRAPH Computer Graphics 21(4), 17–24. https://doi.org/10.1145/37402.37405
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Literal

import numpy as np

from ..errors import InputError

Side = Literal["R", "L", "M"]


def _vec(x: Any, n: int = 3) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(n)
    return a


@dataclass(frozen=True, eq=False)
class SkinAnchor:
    """A point on the skin as (triangle index, barycentric coordinates).

    Attributes
    ----------
    face : int
        Skin triangle index.
    bary : (3,) float64
        Barycentric coordinates (non-negative, sum 1).
    """

    face: int
    bary: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "bary", _vec(self.bary))

    def position(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Position on a skin with the anchor's topology, (3,) mm."""
        return self.bary @ vertices[faces[self.face]]

    def to_dict(self) -> dict:
        return {"face": int(self.face), "bary": self.bary.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> SkinAnchor:
        return cls(int(d["face"]), np.asarray(d["bary"], dtype=np.float64))


@dataclass(frozen=True, eq=False)
class Fibre:
    """One muscle fibre from a skull attachment to a skin insertion.

    Attributes
    ----------
    attachment : (3,) float64, mm
        Bony attachment (origin) on the skull surface.
    insertion : SkinAnchor
        Insertion into the skin.
    attachment_skin : SkinAnchor
        Skin counterpart of the attachment along the skull-surface normal.
    tissue_depth : (3,) float64, mm
        Vector from ``attachment`` to its skin counterpart (outward); its length is
        the soft-tissue depth there.
    """

    attachment: np.ndarray
    insertion: SkinAnchor
    attachment_skin: SkinAnchor
    tissue_depth: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "attachment", _vec(self.attachment))
        object.__setattr__(self, "tissue_depth", _vec(self.tissue_depth))

    def to_dict(self) -> dict:
        return {"attachment": self.attachment.tolist(), "insertion": self.insertion.to_dict(),
                "attachment_skin": self.attachment_skin.to_dict(),
                "tissue_depth": self.tissue_depth.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Fibre:
        return cls(np.asarray(d["attachment"]), SkinAnchor.from_dict(d["insertion"]),
                   SkinAnchor.from_dict(d["attachment_skin"]), np.asarray(d["tissue_depth"]))


@dataclass(frozen=True, eq=False)
class LinearMuscle:
    """A linear (vector) muscle after Waters (1987).

    Attributes
    ----------
    name : str
        E.g. ``"zygomaticus_major_R"``.
    side : {'R', 'L', 'M'}
    fibre : Fibre
    zone_angle_deg : float
        Half-angle Ω of the cone of influence around the fibre, at the attachment.
    falloff_start_mm, falloff_end_mm : float
        Radial fall-off start R_s and end R_f, distances from the attachment (mm).
    normal_share : float or None
        Share in [0, 1] of its pull's component along the skin normal that the muscle keeps
        (1: a straight pull toward the attachment, as of a deep muscle lying on the bone);
        ``None``: ``AnimParams.muscle_normal_share`` (a mimetic muscle of the superficial
        fascia pulls along the skin). Definitions: ``normal_share`` in ``muscles.toml``.
    """

    name: str
    side: Side
    fibre: Fibre
    zone_angle_deg: float
    falloff_start_mm: float
    falloff_end_mm: float
    normal_share: float | None = None
    kind: Literal["linear"] = field(default="linear", init=False)

    def __post_init__(self) -> None:
        _check_share(self.name, "normal_share", self.normal_share)

    def to_dict(self) -> dict:
        return {"kind": "linear", "name": self.name, "side": self.side, "fibre": self.fibre.to_dict(),
                "zone_angle_deg": self.zone_angle_deg, "falloff_start_mm": self.falloff_start_mm,
                "falloff_end_mm": self.falloff_end_mm, "normal_share": self.normal_share}


@dataclass(frozen=True, eq=False)
class SheetMuscle:
    """A sheet muscle: parallel fibres with a fall-off band (frontalis, platysma).

    Attributes
    ----------
    name : str
    side : {'R', 'L', 'M'}
    fibres : tuple of Fibre
        At least five, roughly parallel.
    band_width_mm : float
        Half-width of the influence band across the fibres.
    falloff_start_mm, falloff_end_mm : float
        Fall-off along the fibres, distances from the attachment line (mm).
    normal_share : float or None
        As :attr:`LinearMuscle.normal_share`.
    mobile_origin : float
        Share in [0, 1) of the fibre length, from the attachment line, whose skin is drawn toward
        the insertion instead of away from it: the upper attachment is a mobile aponeurosis
        (the frontalis arises from the galea aponeurotica, which slides over the pericranium),
        so the muscle shortens from both ends (:func:`anatoface.animate.mobile_origin`; ADR 022).
        0: a fixed origin. Definitions: ``mobile_origin`` in ``muscles.toml``.
    """

    name: str
    side: Side
    fibres: tuple[Fibre, ...]
    band_width_mm: float
    falloff_start_mm: float
    falloff_end_mm: float
    normal_share: float | None = None
    mobile_origin: float = 0.0
    kind: Literal["sheet"] = field(default="sheet", init=False)

    def __post_init__(self) -> None:
        _check_share(self.name, "normal_share", self.normal_share)
        m = self.mobile_origin
        if not (isinstance(m, int | float) and 0.0 <= m < 1.0):
            raise InputError(f"muscle {self.name!r}: `mobile_origin` should be a share in [0, 1), got {m!r}")

    def to_dict(self) -> dict:
        return {"kind": "sheet", "name": self.name, "side": self.side,
                "fibres": [f.to_dict() for f in self.fibres], "band_width_mm": self.band_width_mm,
                "falloff_start_mm": self.falloff_start_mm, "falloff_end_mm": self.falloff_end_mm,
                "normal_share": self.normal_share, "mobile_origin": self.mobile_origin}


@dataclass(frozen=True, eq=False)
class SphincterMuscle:
    """A sphincter muscle: a parametric ellipse contracting toward its epicentre.

    Attributes
    ----------
    name : str
    side : {'R', 'L', 'M'}
    centre : (3,) float64, mm
        Epicentre.
    axis_u, axis_v : (3,) float64
        Unit directions of the first and second half-axes (orthogonal).
    semi_u_mm, semi_v_mm : float
        Half-lengths along ``axis_u`` and ``axis_v``.
    ref_u, ref_v : SkinAnchor
        Skin counterparts of the reference points at the ends of the two half-axes
        (``centre + semi_u * axis_u`` and ``centre + semi_v * axis_v`` projected to the skin).
    falloff : float
        Elliptical fall-off exponent / shape parameter used by the contraction model.
    depth_mm : float
        Depth of the muscle ring below the skin (for drawing and tissue coupling).
    """

    name: str
    side: Side
    centre: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    semi_u_mm: float
    semi_v_mm: float
    ref_u: SkinAnchor
    ref_v: SkinAnchor
    falloff: float = 1.0
    depth_mm: float = 3.0
    kind: Literal["sphincter"] = field(default="sphincter", init=False)

    def __post_init__(self) -> None:
        for k in ("centre", "axis_u", "axis_v"):
            object.__setattr__(self, k, _vec(getattr(self, k)))

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the ellipse plane, ``axis_u × axis_v``."""
        n = np.cross(self.axis_u, self.axis_v)
        return n / np.linalg.norm(n)

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Orthonormal axes ``(u, v, n)`` of the ellipse: ``axis_u`` made orthogonal to the normal ``n``, ``v = n × u``."""
        n = self.normal
        u = self.axis_u - (self.axis_u @ n) * n
        u /= np.linalg.norm(u)
        return u, np.cross(n, u), n

    def polyline(self, n: int = 64) -> np.ndarray:
        """Points on the ellipse, (n, 3) mm."""
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        return (self.centre + np.cos(t)[:, None] * self.semi_u_mm * self.axis_u
                + np.sin(t)[:, None] * self.semi_v_mm * self.axis_v)

    def to_dict(self) -> dict:
        return {"kind": "sphincter", "name": self.name, "side": self.side,
                "centre": self.centre.tolist(), "axis_u": self.axis_u.tolist(),
                "axis_v": self.axis_v.tolist(), "semi_u_mm": self.semi_u_mm,
                "semi_v_mm": self.semi_v_mm, "ref_u": self.ref_u.to_dict(),
                "ref_v": self.ref_v.to_dict(), "falloff": self.falloff, "depth_mm": self.depth_mm,
                "polyline": self.polyline(48).tolist()}


Muscle = LinearMuscle | SheetMuscle | SphincterMuscle


def _check_share(name: str, key: str, value: float | None) -> None:
    """``value`` is None or a number in [0, 1], else an InputError naming the muscle and the field."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        raise InputError(f"muscle {name!r}: `{key}` should be a share in [0, 1] (or absent), got {value!r}")


#: the per-muscle behaviour fields of each kind, with their values where a definition leaves them out
BEHAVIOUR_DEFAULTS: dict[str, dict[str, float | None]] = {
    "linear": {"normal_share": None}, "sheet": {"normal_share": None, "mobile_origin": 0.0}}


def behaviour_fields(kind: str, d: dict) -> dict:
    """The behaviour fields a linear or sheet muscle definition (``muscles.toml`` table) sets, checked.

    ``normal_share`` (share in [0, 1] of the pull's normal part kept) and, for sheets, ``mobile_origin``
    (share in [0, 1) of the fibre length whose skin moves toward the insertion); see
    :class:`LinearMuscle` and :class:`SheetMuscle`. Raises InputError naming the muscle and the field.
    """
    name = d.get("name", "?")
    if kind == "linear" and "mobile_origin" in d:
        raise InputError(f"muscle {name!r}: `mobile_origin` is a sheet muscle's field, not a linear one's")
    out = {}
    for k in BEHAVIOUR_DEFAULTS.get(kind, {}):
        v = d.get(k)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise InputError(f"muscle {name!r}: `{k}` should be a number, got {v!r}")
        out[k] = float(v)
    return out


@functools.cache
def _packaged_behaviour() -> dict[str, dict]:
    """Behaviour fields of every linear and sheet muscle of the packaged definitions, by unsided name."""
    text = resources.files("anatoface.prototype").joinpath("data/muscles.toml").read_text(encoding="utf-8")
    defs = tomllib.loads(text)
    return {d["name"]: behaviour_fields(kind, d) for kind in ("linear", "sheet") for d in defs.get(kind, [])}


def _stored_behaviour(d: dict) -> dict:
    """The behaviour fields of a stored muscle (``Muscle.to_dict``).

    A muscle stored before these fields existed (a model bundle or ``muscles.json`` written earlier)
    takes them from the packaged definitions of its name, so it animates as it did.
    """
    defaults = BEHAVIOUR_DEFAULTS[d["kind"]]
    if all(k in d for k in defaults):
        return {k: d[k] for k in defaults}
    name = d["name"]
    known = _packaged_behaviour().get(name[:-2] if name.endswith(("_R", "_L")) else name, {})
    return {k: d[k] if k in d else known.get(k, v) for k, v in defaults.items()}


def muscle_from_dict(d: dict) -> Muscle:
    """Inverse of ``Muscle.to_dict``."""
    kind = d["kind"]
    if kind == "linear":
        return LinearMuscle(d["name"], d["side"], Fibre.from_dict(d["fibre"]), float(d["zone_angle_deg"]),
                            float(d["falloff_start_mm"]), float(d["falloff_end_mm"]), **_stored_behaviour(d))
    if kind == "sheet":
        return SheetMuscle(d["name"], d["side"], tuple(Fibre.from_dict(f) for f in d["fibres"]),
                           float(d["band_width_mm"]), float(d["falloff_start_mm"]), float(d["falloff_end_mm"]),
                           **_stored_behaviour(d))
    if kind == "sphincter":
        return SphincterMuscle(d["name"], d["side"], np.asarray(d["centre"]), np.asarray(d["axis_u"]),
                               np.asarray(d["axis_v"]), float(d["semi_u_mm"]), float(d["semi_v_mm"]),
                               SkinAnchor.from_dict(d["ref_u"]), SkinAnchor.from_dict(d["ref_v"]),
                               float(d.get("falloff", 1.0)), float(d.get("depth_mm", 3.0)))
    raise ValueError(f"unknown muscle kind {kind!r}")


@dataclass(frozen=True, eq=False)
class MuscleSet:
    """All muscles of a head, in a fixed order (the order of the activation vector).

    Attributes
    ----------
    muscles : tuple of Muscle
    """

    muscles: tuple[Muscle, ...]

    @property
    def names(self) -> list[str]:
        return [m.name for m in self.muscles]

    def __len__(self) -> int:
        return len(self.muscles)

    def __iter__(self):
        return iter(self.muscles)

    def __getitem__(self, name: str) -> Muscle:
        for m in self.muscles:
            if m.name == name:
                return m
        raise KeyError(name)

    def of_kind(self, kind: str) -> list[Muscle]:
        return [m for m in self.muscles if m.kind == kind]

    def to_dict(self) -> dict:
        """JSON-serialisable form (stored in the model bundle and ``muscles.json``)."""
        return {"format": "anatoface-muscles", "version": 1,
                "muscles": [m.to_dict() for m in self.muscles]}

    @classmethod
    def from_dict(cls, d: dict) -> MuscleSet:
        return cls(tuple(muscle_from_dict(m) for m in d["muscles"]))

    def transformed(self, matrix: np.ndarray) -> MuscleSet:
        """The muscle set under a similarity ``x -> s R x + t`` given as a (4, 4) matrix.

        Points (attachments, epicentres) are mapped, directions rotated, lengths
        (tissue-depth vectors, half-axes, fall-off distances) scaled by ``s``; skin
        anchors are unchanged (they are barycentric).
        """
        m = np.asarray(matrix, dtype=np.float64)
        a = m[:3, :3]
        t = m[:3, 3]
        s = float(np.cbrt(abs(np.linalg.det(a))))
        r = a / s

        def fib(f: Fibre) -> Fibre:
            return Fibre(a @ f.attachment + t, f.insertion, f.attachment_skin, a @ f.tissue_depth)

        out: list[Muscle] = []
        for mu in self.muscles:
            if isinstance(mu, LinearMuscle):
                out.append(LinearMuscle(mu.name, mu.side, fib(mu.fibre), mu.zone_angle_deg,
                                        mu.falloff_start_mm * s, mu.falloff_end_mm * s, mu.normal_share))
            elif isinstance(mu, SheetMuscle):
                out.append(SheetMuscle(mu.name, mu.side, tuple(fib(f) for f in mu.fibres),
                                       mu.band_width_mm * s, mu.falloff_start_mm * s, mu.falloff_end_mm * s,
                                       mu.normal_share, mu.mobile_origin))
            else:
                out.append(SphincterMuscle(mu.name, mu.side, a @ mu.centre + t, r @ mu.axis_u, r @ mu.axis_v,
                                           mu.semi_u_mm * s, mu.semi_v_mm * s, mu.ref_u, mu.ref_v,
                                           mu.falloff, mu.depth_mm * s))
        return MuscleSet(tuple(out))
