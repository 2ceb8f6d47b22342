"""Waters muscle contraction fields: where a muscle pulls the skin, how hard, and toward what.

Each muscle is turned into a :class:`MuscleField` on the rest skin: the skin vertices it
acts on, a weight in ``(0, 1]`` per vertex (Waters' angular zone times radial fall-off,
the sheet band times its fall-off, or the sphincter's elliptical fall-off), and a *pull
point* per vertex, the point the vertex is drawn toward when the muscle shortens
(the bony attachment of a linear muscle; the vertex's own foot on the attachment line
of a sheet muscle; the epicentre of a sphincter, in the ellipse plane). Contraction
is a force, not a displacement (:func:`muscle_forces`): at activation ``a`` a vertex
feels ``a * stress * weight * area * unit(pull - x)`` (mN, with stress in mN/mm² and
the lumped vertex area in mm²); the skin's mass-spring system and the tissue springs
to the skull decide how far it moves (:mod:`anatoface.animate`).

Everything is computed from the muscle geometry in anatomical terms (attachment on the
skull, insertion on the skin, ellipse from its reference points), so the same
activation pulls the same anatomical region in the same direction on every face the
muscle layer was adapted to.

Fall-off conventions (as in Waters 1987, with distances from the attachment ``v1``):
``R = cos((1 - D/R_s)·π/2)`` for ``D < R_s`` (zero over the bony attachment, full at
``R_s``), ``R = cos((D - R_s)/(R_f - R_s)·π/2)`` for ``R_s ≤ D ≤ R_f``, zero beyond;
angular ``A = cos(μ/Ω·π/2)`` for the angle ``μ ≤ Ω`` between ``x - v1`` and the fibre.
As in Waters' own implementation (Parke & Waters' geoface ``muscle.c``, where a vertex
moves by its vector from the attachment times the fall-offs, and ``R_s`` is usually
tiny) the weight is also multiplied by the distance from the attachment, normalised by
the fibre length and capped at 1, so the pull vanishes over the bone and is strongest
toward the insertion.

References
----------
Waters, K. (1987). A muscle model for animating three-dimensional facial expression.
SIGGRAPH Computer Graphics 21(4), 17–24. https://doi.org/10.1145/37402.37405

Parke, F. I. & Waters, K. (2008). *Computer Facial Animation*, 2nd ed., ch. 9
(linear, sheet and sphincter muscle models). A K Peters. ISBN 978-1-56881-448-3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .types import LinearMuscle, Muscle, SheetMuscle, SphincterMuscle

_HALF_PI = 0.5 * np.pi


@dataclass(frozen=True, eq=False)
class MuscleField:
    """The skin region one muscle acts on, computed on the rest skin.

    Attributes
    ----------
    name : str
        Muscle name.
    kind : {'linear', 'sheet', 'sphincter'}
    index : (K,) int64
        Skin vertices with non-zero weight.
    weight : (K,) float64
        Influence in ``(0, 1]``.
    pull : (K, 3) float64, mm
        Point each vertex is drawn toward when the muscle contracts.
    """

    name: str
    kind: str
    index: np.ndarray
    weight: np.ndarray
    pull: np.ndarray

    def __post_init__(self) -> None:
        k = len(self.index)
        if self.weight.shape != (k,) or self.pull.shape != (k, 3):
            raise ValueError(f"MuscleField {self.name!r}: index, weight and pull disagree in length")


def radial_falloff(dist: np.ndarray, start: float, end: float) -> np.ndarray:
    """Waters' radial fall-off of a linear muscle.

    Parameters
    ----------
    dist : (N,) float64, mm
        Distance from the attachment.
    start, end : float, mm
        ``R_s`` (full effect) and ``R_f`` (no effect), ``0 <= start < end``.

    Returns
    -------
    (N,) float64 in [0, 1]

    Examples
    --------
    >>> radial_falloff(np.array([0.0, 10.0, 15.0, 20.0, 30.0]), 10.0, 20.0).round(3)
    array([0.   , 1.   , 0.707, 0.   , 0.   ])
    """
    d = np.asarray(dist, dtype=np.float64)
    out = np.zeros_like(d)
    if start > 0:
        inner = d < start
        out[inner] = np.cos((1.0 - d[inner] / start) * _HALF_PI)
    outer = (d >= start) & (d <= end)
    out[outer] = np.cos((d[outer] - start) / (end - start) * _HALF_PI)
    return np.clip(out, 0.0, 1.0)


def _reach(dist: np.ndarray, length: np.ndarray | float) -> np.ndarray:
    """Waters' distance factor: the pull grows with the distance from the attachment.

    In Waters' displacement model (Parke & Waters, geoface ``muscle.c``) a vertex moves
    by the vector from the attachment times the fall-offs, so the effect vanishes over
    the bony attachment and grows toward the insertion. As a force we keep that factor,
    normalised by the fibre length and capped at 1.
    """
    return np.clip(np.asarray(dist, dtype=np.float64) / length, 0.0, 1.0)


def _check_falloff(name: str, start: float, end: float) -> None:
    if not (np.isfinite(start) and np.isfinite(end) and 0.0 <= start < end):
        raise InputError(f"muscle {name!r}: fall-off should satisfy 0 <= start < end, got {start}, {end}")


def linear_field(muscle: LinearMuscle, vertices: np.ndarray, faces: np.ndarray) -> MuscleField:
    """Influence field of a linear muscle (Waters 1987).

    Parameters
    ----------
    muscle : LinearMuscle
    vertices : (V, 3) float64, mm
        Rest skin.
    faces : (F, 3) int64

    Returns
    -------
    MuscleField
        Pull point: the bony attachment.
    """
    _check_falloff(muscle.name, muscle.falloff_start_mm, muscle.falloff_end_mm)
    omega = np.deg2rad(muscle.zone_angle_deg)
    if not 0.0 < omega < np.pi:
        raise InputError(f"muscle {muscle.name!r}: zone angle should be in (0, 180) degrees")
    v1 = muscle.fibre.attachment
    v2 = muscle.fibre.insertion.position(vertices, faces)
    axis = v2 - v1
    la = np.linalg.norm(axis)
    if la < 1e-9:
        raise InputError(f"muscle {muscle.name!r}: attachment and insertion coincide")
    rel = vertices - v1
    d = np.linalg.norm(rel, axis=1)
    cosmu = rel @ axis / (la * np.maximum(d, 1e-12))
    mu = np.arccos(np.clip(cosmu, -1.0, 1.0))
    ang = np.where(mu <= omega, np.cos(mu / omega * _HALF_PI), 0.0)
    w = ang * radial_falloff(d, muscle.falloff_start_mm, muscle.falloff_end_mm) * _reach(d, la)
    idx = np.flatnonzero(w > 1e-6)
    return MuscleField(muscle.name, "linear", idx, w[idx], np.repeat(v1[None], len(idx), axis=0))


def sheet_field(muscle: SheetMuscle, vertices: np.ndarray, faces: np.ndarray) -> MuscleField:
    """Influence field of a sheet muscle: parallel fibres with a fall-off band.

    Each vertex is measured against every fibre segment (attachment ``a_f`` to
    insertion ``b_f``): its along-fibre distance ``s`` from the attachment and its
    distance ``r`` across the fibre. Across weight ``cos(r/band·π/2)``, along weight
    :func:`radial_falloff` of ``s``; the fibre with the largest product wins, and the
    vertex is pulled along that fibre toward its attachment line (pull point
    ``x0 - s·t_f`` with ``t_f`` the unit fibre direction).

    Parameters
    ----------
    muscle : SheetMuscle
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64

    Returns
    -------
    MuscleField
    """
    _check_falloff(muscle.name, muscle.falloff_start_mm, muscle.falloff_end_mm)
    if not muscle.band_width_mm > 0:
        raise InputError(f"muscle {muscle.name!r}: band width should be positive")
    if len(muscle.fibres) == 0:
        raise InputError(f"sheet muscle {muscle.name!r} has no fibres")
    a = np.array([f.attachment for f in muscle.fibres])
    b = np.array([f.insertion.position(vertices, faces) for f in muscle.fibres])
    t = b - a
    lt = np.linalg.norm(t, axis=1)
    if (lt < 1e-9).any():
        raise InputError(f"sheet muscle {muscle.name!r}: a fibre has zero length")
    t = t / lt[:, None]
    rel = vertices[:, None, :] - a[None]                       # (V, n, 3)
    s = np.einsum("vnk,nk->vn", rel, t)
    r = np.linalg.norm(rel - s[..., None] * t[None], axis=2)
    across = np.where(r < muscle.band_width_mm, np.cos(r / muscle.band_width_mm * _HALF_PI), 0.0)
    along = radial_falloff(np.maximum(s, 0.0).ravel(), muscle.falloff_start_mm,
                           muscle.falloff_end_mm).reshape(s.shape) * (s > 0)
    w_all = across * along * _reach(s, lt[None, :])
    best = np.argmax(w_all, axis=1)
    rows = np.arange(len(vertices))
    w = w_all[rows, best]
    idx = np.flatnonzero(w > 1e-6)
    fb = best[idx]
    pull = vertices[idx] - s[idx, fb][:, None] * t[fb]
    return MuscleField(muscle.name, "sheet", idx, w[idx], pull)


def sphincter_field(muscle: SphincterMuscle, vertices: np.ndarray, faces: np.ndarray) -> MuscleField:
    """Influence field of a sphincter muscle: elliptical fall-off toward the epicentre.

    With ``(u, v)`` the vertex's coordinates along the two half-axes and
    ``ρ = sqrt((u/l_u)² + (v/l_v)²)`` its elliptical radius, the weight is
    ``cos(ρ·π/2)**falloff`` inside the ellipse (``ρ < 1``), zero outside
    (Parke & Waters' elliptical sphincter). The pull point is the epicentre moved
    along the ellipse normal to the vertex's own height, so the ring tightens in its
    plane.

    Parameters
    ----------
    muscle : SphincterMuscle
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64

    Returns
    -------
    MuscleField
    """
    if not (muscle.semi_u_mm > 0 and muscle.semi_v_mm > 0):
        raise InputError(f"muscle {muscle.name!r}: ellipse half-lengths should be positive")
    if not muscle.falloff > 0:
        raise InputError(f"muscle {muscle.name!r}: fall-off should be positive")
    c = muscle.centre
    au, av, n = muscle.frame()
    rel = vertices - c
    u = rel @ au
    v = rel @ av
    h = rel @ n
    rho = np.sqrt((u / muscle.semi_u_mm) ** 2 + (v / muscle.semi_v_mm) ** 2)
    w = np.where(rho < 1.0, np.cos(np.minimum(rho, 1.0) * _HALF_PI) ** muscle.falloff, 0.0)
    # the ring lies close under the skin: ignore vertices far off the ellipse plane
    # (e.g. the back of the head) by a Gaussian in the normal offset
    scale = max(muscle.semi_u_mm, muscle.semi_v_mm)
    w = w * np.exp(-0.5 * (h / scale) ** 2)
    idx = np.flatnonzero(w > 1e-6)
    pull = c + h[idx, None] * n
    return MuscleField(muscle.name, "sphincter", idx, w[idx], pull)


def muscle_field(muscle: Muscle, vertices: np.ndarray, faces: np.ndarray) -> MuscleField:
    """Influence field of any muscle kind (dispatches on ``muscle.kind``).

    Parameters
    ----------
    muscle : LinearMuscle, SheetMuscle or SphincterMuscle
    vertices : (V, 3) float64, mm
        Rest skin.
    faces : (F, 3) int64

    Returns
    -------
    MuscleField
    """
    if muscle.kind == "linear":
        return linear_field(muscle, vertices, faces)  # type: ignore[arg-type]
    if muscle.kind == "sheet":
        return sheet_field(muscle, vertices, faces)  # type: ignore[arg-type]
    if muscle.kind == "sphincter":
        return sphincter_field(muscle, vertices, faces)  # type: ignore[arg-type]
    raise InputError(f"unknown muscle kind {muscle.kind!r}")


def muscle_forces(fields: list[MuscleField], activations: np.ndarray, stress: np.ndarray,
                  areas: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Skin forces of contracting muscles at the current skin positions.

    Parameters
    ----------
    fields : list of MuscleField, length M
    activations : (M,) float64 in [0, 1]
    stress : (M,) float64, mN/mm²
        Peak contractile stress per muscle.
    areas : (V,) float64, mm²
        Lumped rest vertex areas.
    x : (V, 3) float64, mm
        Current skin positions.

    Returns
    -------
    (V, 3) float64, mN

    Examples
    --------
    >>> f = MuscleField("m", "linear", np.array([0]), np.array([1.0]), np.array([[0.0, 10.0, 0.0]]))
    >>> muscle_forces([f], np.array([0.5]), np.array([2.0]), np.array([3.0]), np.zeros((2, 3)))
    array([[0., 3., 0.],
           [0., 0., 0.]])
    """
    out = np.zeros_like(x)
    for fld, a, s in zip(fields, activations, stress, strict=True):
        if a <= 0 or len(fld.index) == 0:
            continue
        d = fld.pull - x[fld.index]
        ln = np.linalg.norm(d, axis=1, keepdims=True)
        u = np.divide(d, ln, out=np.zeros_like(d), where=ln > 1e-9)
        mag = a * s * fld.weight * areas[fld.index]
        np.add.at(out, fld.index, mag[:, None] * u)
    return out


__all__ = ["MuscleField", "linear_field", "muscle_field", "muscle_forces", "radial_falloff",
           "sheet_field", "sphincter_field"]
