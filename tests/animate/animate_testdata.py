"""Test data for the animation tests: flat sheets, a synthetic skull, symmetric test muscles.

The synthetic skull is the skin itself offset inward along its normals by a smooth,
mirror-symmetric tissue depth (4 mm on the forehead up to 14 mm over the cheeks and
lips), so tests can run without the authored skull and are exactly symmetric.
Test muscles are placed from prototype landmarks and mirrored exactly, so the
symmetry test measures the solver and not the authoring.
"""

from __future__ import annotations

import numpy as np

from anatoface.mesh import MeshClosestPoint, vertex_normals
from anatoface.muscles.types import (
    Fibre,
    LinearMuscle,
    MuscleSet,
    SheetMuscle,
    SkinAnchor,
    SphincterMuscle,
)

MIRROR_X = np.array([-1.0, 1.0, 1.0])


def grid_sheet(n: int = 21, spacing: float = 2.0):
    """A flat square triangle sheet in the plane z = 0, (n*n, 3) mm, centred at 0."""
    g = (np.arange(n) - (n - 1) / 2) * spacing
    xx, yy = np.meshgrid(g, g, indexing="ij")
    v = np.c_[xx.ravel(), yy.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]].astype(np.int64)
    return v, f


#: muscle pairs of :func:`sheet_muscles`: name, insertion and attachment of the subject's left one (mm)
SHEET_MUSCLES = {
    "zygomaticus_major": ([4.0, 0.0, 0.0], [20.0, 12.0, -6.0]),
    "depressor_anguli_oris": ([6.0, -2.0, 0.0], [8.0, -20.0, -6.0]),
}


def sheet_muscles(v: np.ndarray, f: np.ndarray, names=("zygomaticus_major",)) -> MuscleSet:
    """Linear muscle pairs on a :func:`grid_sheet` (skull 6 mm below), mirrored in x (``_R`` at −x)."""
    cp = MeshClosestPoint(v, f)
    muscles = []
    for side, sgn in (("R", -1.0), ("L", 1.0)):
        for name in names:
            ins, att = (np.asarray(p) * [sgn, 1.0, 1.0] for p in SHEET_MUSCLES[name])
            fib = Fibre(att, anchor_at(v, f, ins, cp), anchor_at(v, f, att * [1, 1, 0], cp), np.array([0, 0, 6.0]))
            muscles.append(LinearMuscle(f"{name}_{side}", side, fib, 40.0, 1.0, 30.0))
    return MuscleSet(tuple(muscles))


def synthetic_skull(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Skin offset inward by a symmetric depth field, as a (vertices, faces) "skull"."""
    from scipy.spatial import cKDTree

    n = vertex_normals(vertices, faces)
    # vertex normals depend on the triangulation's diagonals: symmetrise them
    _, mir = cKDTree(vertices).query(vertices * MIRROR_X)
    if np.linalg.norm(vertices[mir] * MIRROR_X - vertices, axis=1).max() < 0.1:
        n = 0.5 * (n + n[mir] * MIRROR_X)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
    y = vertices[:, 1]
    depth = np.clip(4.0 + 10.0 * (1.0 / (1.0 + np.exp((y - 20.0) / 8.0))), 4.0, 14.0)
    return vertices - depth[:, None] * n, faces.copy()


def anchor_at(skin_v, skin_f, point, cp: MeshClosestPoint | None = None) -> SkinAnchor:
    cp = cp or MeshClosestPoint(skin_v, skin_f)
    _, _, face, bary = cp.query(np.asarray(point, dtype=np.float64)[None])
    return SkinAnchor(int(face[0]), bary[0])


def fibre(skin_v, skin_f, skull_v, skull_f, insertion_pt, attach_skin_pt, cp=None, cps=None) -> Fibre:
    """A fibre from the skull point under ``attach_skin_pt`` to the skin at ``insertion_pt``."""
    cp = cp or MeshClosestPoint(skin_v, skin_f)
    cps = cps or MeshClosestPoint(skull_v, skull_f)
    ins = anchor_at(skin_v, skin_f, insertion_pt, cp)
    att_s = anchor_at(skin_v, skin_f, attach_skin_pt, cp)
    skin_pt = att_s.position(skin_v, skin_f)
    q, _, _, _ = cps.query(skin_pt[None])
    return Fibre(q[0], ins, att_s, skin_pt - q[0])


def make_test_muscles(skin_v, skin_f, skull_v, skull_f, lm: dict[str, int]) -> MuscleSet:
    """Mirror-symmetric zygomaticus major, depressor anguli oris and frontalis pairs,
    plus an orbicularis oris, placed from prototype landmarks."""
    cp = MeshClosestPoint(skin_v, skin_f)
    cps = MeshClosestPoint(skull_v, skull_f)
    p = {k: skin_v[i] for k, i in lm.items()}
    out = []
    for side in ("R", "L"):
        # author on the right side (x < 0), mirror for the left
        def at(q, side=side):
            return np.asarray(q) * (MIRROR_X if side == "L" else 1.0)
        zyg = fibre(skin_v, skin_f, skull_v, skull_f, at(p["cheilion_R"] + [-3.0, 2.0, 0.0]),
                    at(0.5 * (p["zygion_R"] + p["exocanthion_R"]) + [0.0, -12.0, 10.0]), cp, cps)
        out.append(LinearMuscle(f"zygomaticus_major_{side}", side, zyg, 45.0, 1.2, 55.0))
        dao = fibre(skin_v, skin_f, skull_v, skull_f, at(p["cheilion_R"] + [-2.0, -2.0, 0.0]),
                    at(p["cheilion_R"] + [-10.0, -30.0, -8.0]), cp, cps)
        out.append(LinearMuscle(f"depressor_anguli_oris_{side}", side, dao, 60.0, 2.0, 34.0))
        fibres = []
        front = np.flatnonzero(skin_v[:, 2] > 60.0)

        def front_point(x, y, front=front):
            j = front[np.argmin((skin_v[front, 0] - x) ** 2 + (skin_v[front, 1] - y) ** 2)]
            return skin_v[j]

        for k in range(6):
            dx = -8.0 - 7.0 * k
            ins = front_point(dx, p["glabella"][1] - 4.0)
            att = front_point(dx, p["glabella"][1] + 45.0)
            fibres.append(fibre(skin_v, skin_f, skull_v, skull_f, at(ins), at(att), cp, cps))
        # the galea's mobile origin, as the prototype's frontalis (muscles.toml)
        out.append(SheetMuscle(f"frontalis_{side}", side, tuple(fibres), 8.0, 1.5, 58.0, mobile_origin=0.4))
    c = 0.5 * (p["cheilion_R"] + p["cheilion_L"]) + [0.0, 0.0, -4.0]
    c[0] = 0.0
    ru = anchor_at(skin_v, skin_f, c + [30.0, 0.0, 0.0], cp)
    rv = anchor_at(skin_v, skin_f, c + [0.0, 19.0, 0.0], cp)
    out.append(SphincterMuscle("orbicularis_oris", "M", c, np.array([1.0, 0.0, 0.0]),
                               np.array([0.0, 1.0, 0.0]), 30.0, 19.0, ru, rv, 1.0, 3.0))
    return MuscleSet(tuple(out))


