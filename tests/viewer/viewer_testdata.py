"""Fabricated model folders for the viewer tests (no reconstruction needed).

The prototype skin is aligned to the real ``james`` scan by a landmark similarity,
its face vertices near the scan are pulled onto the scan (status 1), the rest keep
the aligned prototype (status 0); plus a few muscles and morph targets.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[3] / "shared" / "data"))

DATA = Path(os.environ["ANATOFACE_DATA"])
JAMES = DATA / "scans" / "james" / "james.obj"

# prototype landmark -> index into james.ljson's 68 points (menpo LJSON group order)
_JAMES_LM = {"nasion": 34, "pronasale": 37, "subnasale": 40, "alare_R": 38, "alare_L": 42,
             "exocanthion_R": 17, "endocanthion_R": 20, "endocanthion_L": 23, "exocanthion_L": 26,
             "cheilion_R": 48, "cheilion_L": 54, "labiale_superius": 51, "labiale_inferius": 57,
             "gnathion": 8}


def _similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Umeyama (1991) similarity mapping src onto dst, 4x4."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, s, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[-1] = -1
    r = u @ np.diag(d) @ vt
    scale = (s * d).sum() / (a ** 2).sum() * len(src)
    t = np.eye(4)
    t[:3, :3] = scale * r
    t[:3, 3] = md - scale * r @ ms
    return t


def fake_muscles(skin_v: np.ndarray, skin_f: np.ndarray, lm: dict[str, int]) -> dict:
    """A small muscle layer in the :meth:`MuscleSet.to_dict` schema (one of each kind, plus pairs)."""
    from anatoface.mesh import vertex_normals

    n = vertex_normals(skin_v, skin_f)
    vf = np.full(len(skin_v), -1)
    vf[skin_f[:, 0]] = np.arange(len(skin_f))

    def anchor(i):
        f = int(vf[i]) if vf[i] >= 0 else int(np.nonzero((skin_f == i).any(1))[0][0])
        bary = (skin_f[f] == i).astype(float)
        return {"face": f, "bary": bary.tolist()}

    def fibre(ins, att):
        return {"attachment": (skin_v[att] - 12 * n[att]).tolist(), "insertion": anchor(ins),
                "attachment_skin": anchor(att), "tissue_depth": (12 * n[att]).tolist()}

    out = []
    for side in ("R", "L"):
        out.append({"kind": "linear", "name": f"zygomaticus_major_{side}", "side": side,
                    "fibre": fibre(lm[f"cheilion_{side}"], lm[f"zygion_{side}"]),
                    "zone_angle_deg": 30.0, "falloff_start_mm": 10.0, "falloff_end_mm": 40.0})
    # five parallel fibres across the forehead, from the hairline down to the brows
    g = skin_v[lm["glabella"]]
    width = 0.25 * np.linalg.norm(skin_v[lm["zygion_L"]] - skin_v[lm["zygion_R"]])
    nearest = lambda p: int(np.argmin(((skin_v - p) ** 2).sum(1)))  # noqa: E731
    up = skin_v[lm["glabella"]] - skin_v[lm["labiale_superius"]]
    up /= np.linalg.norm(up)
    side = skin_v[lm["zygion_L"]] - skin_v[lm["zygion_R"]]
    side /= np.linalg.norm(side)
    fr = [fibre(nearest(g + dx * side), nearest(g + dx * side + 0.8 * width * up))
          for dx in np.linspace(-width, width, 5)]
    out.append({"kind": "sheet", "name": "frontalis_M", "side": "M", "fibres": fr, "band_width_mm": 20.0,
                "falloff_start_mm": 5.0, "falloff_end_mm": 30.0})
    c = 0.5 * (skin_v[lm["cheilion_R"]] + skin_v[lm["cheilion_L"]])
    u = skin_v[lm["cheilion_L"]] - c
    a = float(np.linalg.norm(u))
    out.append({"kind": "sphincter", "name": "orbicularis_oris", "side": "M", "centre": c.tolist(),
                "axis_u": (u / a).tolist(), "axis_v": [0.0, 1.0, 0.0], "semi_u_mm": a, "semi_v_mm": 12.0,
                "ref_u": anchor(lm["cheilion_L"]), "ref_v": anchor(lm["labiale_superius"])})
    return {"format": "anatoface-muscles", "version": 1, "muscles": out}


@functools.lru_cache(maxsize=2)
def _fabricated(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(similarity 4x4, aligned prototype, 'fitted' skin, status), cached per process."""
    from anatoface.mesh import MeshClosestPoint
    from anatoface.prototype import load_prototype
    from anatoface.viewer import load_scan

    rng = np.random.default_rng(seed)
    proto = load_prototype()
    pv = proto.skin.vertices
    lm = proto.landmarks
    scan = load_scan(JAMES)
    pts = np.asarray(json.loads((JAMES.with_suffix(".ljson")).read_text())["groups"]["LJSON"]["landmarks"]["points"])
    names = list(_JAMES_LM)
    t = _similarity(pv[[lm[n] for n in names]], pts[list(_JAMES_LM.values())])
    aligned = pv @ t[:3, :3].T + t[:3, 3]
    face = np.zeros(len(pv), bool)
    face[: min(9409, len(pv))] = True
    closest, dist, _, _ = MeshClosestPoint(scan.vertices, scan.faces).query(aligned[face])
    attach = np.zeros(len(pv), bool)
    attach[np.nonzero(face)[0][dist < 10.0]] = True
    skin = aligned.copy()
    skin[attach] = closest[dist < 10.0] + rng.normal(0, 0.3, (int(attach.sum()), 3))
    return t, aligned, skin, attach.astype(np.int8)


def make_model_dir(folder: Path, *, with_scan: bool = True, muscles: bool = True, morphs: bool = True,
                   skull: bool = False, seed: int = 0) -> Path:
    """Write ``folder/model.npz`` (a fabricated reconstruction of the james scan) and return ``folder``."""
    from anatoface.model import ModelBundle
    from anatoface.prototype import load_prototype

    proto = load_prototype()
    pv, pf = proto.skin.vertices, proto.skin.faces
    lm = proto.landmarks
    t, aligned, skin, status = _fabricated(seed)
    rng = np.random.default_rng(seed + 1)
    lm_names = list(proto.landmarks)
    lm_model = skin[[lm[n] for n in lm_names]]
    lm_scan = lm_model + rng.normal(0, 1.5, lm_model.shape)
    extra = {}
    if morphs:
        d = np.zeros((3, len(pv), 3))
        mouth = np.linalg.norm(skin - skin[lm["labiale_inferius"]], axis=1)
        d[0, :, 1] = -12 * np.exp(-(mouth / 25) ** 2)         # jaw drop
        smile_r = np.linalg.norm(skin - skin[lm["cheilion_R"]], axis=1)
        d[1] = np.exp(-(smile_r / 15) ** 2)[:, None] * (skin[lm["zygion_R"]] - skin[lm["cheilion_R"]]) * 0.15
        d[2, :, 2] = 4 * np.exp(-(np.linalg.norm(skin - skin[lm["glabella"]], axis=1) / 20) ** 2)
        extra = {"morph_names": np.array(["jaw_open", "zygomaticus_major_R", "brow_raise"]),
                 "morph_targets": d.astype(np.float32)}
    sk_v = sk_f = None
    if skull:
        sk_v = aligned[: 9409] * 0.9 + t[:3, 3] * 0.1
        keep = (pf < 9409).all(axis=1)
        sk_f = pf[keep]
    bundle = ModelBundle(
        skin_vertices=skin, skin_faces=pf, ict_index=np.arange(len(pv)), status=status, transform=t,
        prototype_vertices=aligned, skin_uv=None, landmark_names=lm_names, landmarks_scan=lm_scan,
        landmarks_model=lm_model, skull_vertices=sk_v, skull_faces=sk_f,
        muscles=fake_muscles(skin, pf, lm) if muscles else None,
        report={"scan_to_model_mm": {"median": 0.2, "p95": 3.2},
                "landmark_rms_mm": 1.5, "coverage": float(status.mean()), "seconds": {"total": 12.5},
                "converged": True},
        meta={"scan_path": str(JAMES) if with_scan else "", "name": "james (fabricated)"},
        extra=extra)
    folder.mkdir(parents=True, exist_ok=True)
    bundle.save(folder / "model.npz")
    return folder


def grid_mesh(n: int = 12, size: float = 100.0, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat n x n vertex sheet in the z = const plane, centred on the origin (mm)."""
    x, y = np.meshgrid(np.linspace(-size / 2, size / 2, n), np.linspace(-size / 2, size / 2, n))
    v = np.stack([x.ravel(), y.ravel(), np.full(n * n, z)], axis=1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f.astype(np.int64)


def small_bundle(*, lift_mm: float = 2.0, holes: bool = True, **kw):
    """A sheet 'skin' lifted ``lift_mm`` above a sheet 'scan' (analytic distance), plus landmarks."""
    from anatoface.model import ModelBundle

    v, f = grid_mesh(12, z=lift_mm)
    status = np.ones(len(v), np.int8)
    if holes:
        status[:12] = 0
    lm = v[[0, 50, 100]]
    fields = dict(skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)), status=status,
                  landmark_names=["a", "b", "c"], landmarks_model=lm, landmarks_scan=lm + [0, 0, -lift_mm],
                  report={"scan_to_model_mm": {"median": lift_mm}, "iterations": 7}, meta={"name": "sheet"})
    fields.update(kw)
    return ModelBundle(**fields)
