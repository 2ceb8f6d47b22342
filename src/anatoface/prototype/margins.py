"""Lip and eyelid margins: the boundary loops of the mouth and eye openings, split into their two halves.

The prototype skin (ICT-FaceKit topology) is open at the mouth and at both eyes; each opening is one
boundary loop. Its two corners (the mouth corners, the canthi) split it into an upper and a lower
margin. Each margin vertex is paired with the point of the opposite margin at the same position along
the corner-to-corner axis (at rest), so the *gap* of a fissure is a linear function of the skin
vertices: the distance of the upper margin above the lower one, along the fissure's rest "up"
direction. A negative gap is a crossing (the lips or the eyelids passed through each other); a gap
near zero all along the fissure is a closed eye or closed lips.

Examples
--------
>>> import numpy as np
>>> from anatoface.prototype.margins import fissure_gaps, Fissure
>>> f = Fissure("slit", np.array([0]), np.array([[1, 2]]), np.array([0.5]), np.array([0.0, 1.0, 0.0]),
...             np.array([True]), np.zeros(3))
>>> x = np.array([[0.0, 2.0, 0.0], [-1.0, 0.5, 0.0], [1.0, 0.5, 0.0]])
>>> float(fissure_gaps(f, x)[0])
1.5
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..mesh import boundary_loops

#: fissure name -> (landmarks of its two corners, distinguishing the opening's loop)
FISSURES = {
    "lips": ("cheilion_R", "cheilion_L"),
    "eye_R": ("exocanthion_R", "endocanthion_R"),
    "eye_L": ("endocanthion_L", "exocanthion_L"),
}
#: a loop counts as an opening's when it passes this close to both corners' landmarks (mm)
LOOP_TOL_MM = 15.0


@dataclass(frozen=True, eq=False)
class Fissure:
    """One opening's margin pairs.

    Attributes
    ----------
    name : str
        ``'lips'``, ``'eye_R'`` or ``'eye_L'``.
    vertex : (P,) int64
        Margin vertex of each pair (on either margin).
    opposite : (P, 2) int64
        The two vertices of the opposite margin's segment it faces.
    t : (P,) float64
        Position on that segment (0 at ``opposite[:, 0]``).
    up : (P, 3) float64 or (3,) float64
        Unit direction from the lower to the upper margin at rest, per pair or shared; the gap of a
        pair whose vertex lies on the lower margin is measured with ``-up``, so that a positive gap
        is always an open fissure (this is folded into the sign of ``up`` per pair).
    upper : (P,) bool
        Whether the pair's vertex lies on the upper margin.
    centre : (3,) float64, mm
        Midpoint of the two corners at rest.
    """

    name: str
    vertex: np.ndarray
    opposite: np.ndarray
    t: np.ndarray
    up: np.ndarray
    upper: np.ndarray
    centre: np.ndarray

    def stencil(self) -> tuple[np.ndarray, np.ndarray]:
        """The gap as a linear map: vertices (P, 3) int64 and coefficients (P, 3, 3) with
        ``gap_p = sum_k coef[p, k] · x[verts[p, k]]``."""
        up = np.broadcast_to(self.up, (len(self.vertex), 3))
        verts = np.c_[self.vertex, self.opposite]
        coef = np.stack([up, -(1 - self.t)[:, None] * up, -self.t[:, None] * up], axis=1)
        return verts, coef


def fissure_gaps(fissure: Fissure, x: np.ndarray) -> np.ndarray:
    """Signed gap (mm) of every margin pair at skin positions ``x`` (V, 3): negative where the margins crossed."""
    verts, coef = fissure.stencil()
    return np.einsum("pkj,pkj->p", coef, x[verts])


def _split(loop: np.ndarray, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """The two arcs of a closed loop between positions ``a`` and ``b`` (both arcs include both ends)."""
    n = len(loop)
    r = np.roll(loop, -a)
    k = (b - a) % n
    return r[: k + 1], np.r_[r[k:], r[0]]


def _pairs(arc: np.ndarray, other: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pair the interior vertices of ``arc`` with the segment of ``other`` at the same axis coordinate ``s``."""
    so = s[other]
    order = np.argsort(so, kind="stable")
    oo, so = other[order], so[order]
    inner = arc[1:-1]
    j = np.clip(np.searchsorted(so, s[inner], side="right") - 1, 0, len(oo) - 2)
    t = np.clip((s[inner] - so[j]) / np.maximum(so[j + 1] - so[j], 1e-9), 0.0, 1.0)
    return inner, np.c_[oo[j], oo[j + 1]], t


def find_fissures(vertices: np.ndarray, faces: np.ndarray, landmarks: Mapping[str, int]) -> dict[str, Fissure]:
    """The lip and eyelid margins of a skin with open mouth and eyes.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
        Rest skin.
    faces : (F, 3) int64
    landmarks : mapping of str to int
        Skin vertex per landmark; needs the corners of :data:`FISSURES`.

    Returns
    -------
    dict of str to Fissure
        The fissures whose opening loop was found (empty for a closed skin).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    loops = [np.asarray(lp, dtype=np.int64) for lp in boundary_loops(f)]
    out: dict[str, Fissure] = {}
    for name, (ca, cb) in FISSURES.items():
        if ca not in landmarks or cb not in landmarks or not loops:
            continue
        pa, pb = v[int(landmarks[ca])], v[int(landmarks[cb])]
        mid = 0.5 * (pa + pb)
        # the opening's loop passes close to both corners
        dist = [max(np.linalg.norm(v[lp] - pa, axis=1).min(), np.linalg.norm(v[lp] - pb, axis=1).min())
                for lp in loops]
        i = int(np.argmin(dist))
        if dist[i] > LOOP_TOL_MM or len(loops[i]) < 6:
            continue
        loop = loops[i]
        axis = (pb - pa) / max(np.linalg.norm(pb - pa), 1e-12)
        s = v @ axis
        ka, kb = int(np.argmin(s[loop])), int(np.argmax(s[loop]))
        arc1, arc2 = _split(loop, ka, kb)
        up = v[arc1].mean(axis=0) - v[arc2].mean(axis=0)
        up -= (up @ axis) * axis
        if np.linalg.norm(up) < 1e-9:
            continue
        up /= np.linalg.norm(up)
        upper, lower = (arc1, arc2) if (v[arc1] @ up).mean() > (v[arc2] @ up).mean() else (arc2, arc1)
        iu, ou, tu = _pairs(upper, lower, s)
        il, ol, tl = _pairs(lower, upper, s)
        ups = np.r_[np.tile(up, (len(iu), 1)), np.tile(-up, (len(il), 1))]
        upper_flag = np.r_[np.ones(len(iu), bool), np.zeros(len(il), bool)]
        out[name] = Fissure(name, np.r_[iu, il], np.r_[ou, ol], np.r_[tu, tl], ups, upper_flag, mid)
    return out


def margin_vertices(fissure: Fissure) -> np.ndarray:
    """All vertices of a fissure's two margins, (M,) int64."""
    return np.unique(np.r_[fissure.vertex, fissure.opposite.ravel()])


__all__ = ["FISSURES", "Fissure", "find_fissures", "fissure_gaps", "margin_vertices"]
