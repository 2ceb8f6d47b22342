"""Author the skull placement data: skull-side craniometric vertices and tissue-depth skin points.

Run once by a developer (``python tools/author_skull.py``); it writes
``src/anatoface/prototype/data/skull_landmarks.json`` and
``src/anatoface/prototype/data/tissue_depth.toml``.

Rules (skull asset units: y up, z forward, x to the subject's left, like the prototype):

- skull-side points for the similarity (low-resolution asset vertex indices), from the
  midline profile (``|x| < 0.3``) and lateral extrema: nasion = most posterior midline
  point between glabella and the nasal bones; glabella = most anterior midline point
  of the frontal bone above it; pogonion = most anterior midline chin point; menton =
  lowest midline point; zygion = most lateral point of the zygomatic arch; gonion =
  point of the mandibular angle farthest down-and-back.
- skin points of Rhine & Campbell's table: a prototype landmark where one matches the
  definition; otherwise the skin vertex whose inward normal line passes closest to a
  skull feature found by a rule below (the probe's needle hits the feature), with the
  skull placed by the similarity plus a first warp on the craniometric pairs only; or
  a skin rule (mid-philtrum, lateral orbit). Bilateral points are authored on the
  subject's right and mirrored (x → −x) onto the symmetric skin.
- ``measure`` per point: ``ray`` (along the inward skin normal) unless the normal line
  misses the bone or runs through the mouth (see ``MEASURE``), then ``closest``.

The result was checked on pictures (front and side, skin translucent).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
from anatoface import assets  # noqa: E402
from anatoface.align import umeyama  # noqa: E402
from anatoface.io.obj import read_obj  # noqa: E402
from anatoface.mesh import boundary_vertices, vertex_normals  # noqa: E402
from anatoface.mesh.warp import fit_warp  # noqa: E402
from anatoface.prototype import load_prototype  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "src" / "anatoface" / "prototype" / "data"

# Rhine & Campbell (1980), adult male, normal build (mm), in the order of their table
TABLE = [
    ("glabella", 5.3, False), ("nasion", 6.5, False), ("end_of_nasals", 3.1, False),
    ("mid_philtrum", 10.0, False), ("upper_lip_margin", 9.8, False), ("lower_lip_margin", 11.0, False),
    ("chin_lip_fold", 10.8, False), ("mental_eminence", 11.3, False), ("beneath_chin", 7.3, False),
    ("frontal_eminence", 4.3, True), ("supraorbital", 8.3, True), ("suborbital", 5.8, True),
    ("inferior_malar", 13.3, True), ("lateral_orbit", 10.0, True), ("zygomatic_arch", 7.0, True),
    ("supraglenoid", 8.5, True), ("gonion", 11.5, True), ("supra_m2", 19.5, True),
    ("occlusal_line", 18.3, True), ("sub_m2", 16.0, True),
]

proto = load_prototype()
skin = proto.skin
sv, sf = skin.vertices, skin.faces
L = proto.landmarks
svn = vertex_normals(sv, sf)
ok_skin = ~boundary_vertices(sf, len(sv))
low = read_obj(assets.fetch("skull/skull_low_resolution.obj"))
v = low.vertices
x, y, z = v[:, 0], v[:, 1], v[:, 2]
mid = np.abs(x) < 0.3


def pick(mask: np.ndarray, score: np.ndarray) -> int:
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        raise RuntimeError("empty selection")
    return int(idx[np.argmax(score[idx])])


# ---- skull-side craniometric points (asset units)
S: dict[str, int] = {}
S["glabella"] = pick(mid & (y > 7.8) & (y < 9.5), z)
S["nasion"] = pick(mid & (y > 6.9) & (y < y[S["glabella"]]) & (z > 5), -z)
S["pogonion"] = pick(mid & (y > 0.5) & (y < 2.5), z)
S["menton"] = pick(mid & (z > 3), -y)
S["zygion_R"] = pick((y > 5) & (y < 7) & (z > 0) & (x < 0), -x)
S["zygion_L"] = pick((y > 5) & (y < 7) & (z > 0) & (x > 0), x)
S["gonion_R"] = pick((y < 3) & (x < -2), -y - z)
S["gonion_L"] = pick((y < 3) & (x > 2), -y - z)
PAIR = {"glabella": "glabella", "nasion": "nasion", "pogonion": "mental_eminence", "menton": "beneath_chin",
        "zygion_R": "zygomatic_arch_R", "zygion_L": "zygomatic_arch_L", "gonion_R": "gonion_R",
        "gonion_L": "gonion_L"}
SKIN_OF_PAIR = {"glabella": "glabella", "nasion": "nasion", "pogonion": "pogonion", "menton": "gnathion",
                "zygion_R": "zygion_R", "zygion_L": "zygion_L", "gonion_R": "gonion_R", "gonion_L": "gonion_L"}
DEPTH = {n: d for n, d, _ in TABLE}
depth_of_pair = {"glabella": 5.3, "nasion": 6.5, "pogonion": 11.3, "menton": 7.3, "zygion_R": 7.0,
                 "zygion_L": 7.0, "gonion_R": 11.5, "gonion_L": 11.5}
src = v[list(S.values())]
dst = np.array([sv[L[SKIN_OF_PAIR[n]]] - depth_of_pair[n] * svn[L[SKIN_OF_PAIR[n]]] for n in S])
T = umeyama(src, dst, scale=True).matrix
w_sim = v @ T[:3, :3].T + T[:3, 3]
# a first warp on these pairs only, so that skull features are found roughly where the final skull has them
w = fit_warp(w_sim[list(S.values())], dst)(w_sim)


def skin_near(p: np.ndarray) -> int:
    """Closest non-boundary skin vertex to a point (mm)."""
    idx = np.flatnonzero(ok_skin & skin.face_region)
    return int(idx[np.argmin(np.linalg.norm(sv[idx] - p, axis=1))])


def skin_over(p: np.ndarray, *, max_mm: float = 35.0, normal_y_below: float = 1.0) -> int:
    """Skin vertex whose inward normal line passes closest to a skull point (the probe's needle)."""
    idx = np.flatnonzero(ok_skin & skin.face_region & (np.linalg.norm(sv - p, axis=1) < max_mm)
                        & (svn[:, 1] < normal_y_below))
    r = p - sv[idx]
    along = -np.einsum("ij,ij->i", r, svn[idx])
    perp = np.linalg.norm(r + along[:, None] * svn[idx], axis=1)
    perp[along <= 0] = np.inf
    return int(idx[np.argmin(perp + 0.05 * along)])


def mirror(i: int) -> int:
    return skin_near(sv[i] * [-1.0, 1.0, 1.0])


def skull_feature(mask: np.ndarray, score: np.ndarray) -> np.ndarray:
    return w[pick(mask, score)]


# ---- skin points
P: dict[str, object] = {
    "glabella": "glabella", "nasion": "nasion", "upper_lip_margin": "labiale_superius",
    "lower_lip_margin": "labiale_inferius", "chin_lip_fold": "sublabiale", "mental_eminence": "pogonion",
}
F = {}  # skull features (asset-unit rules), subject's right side for bilateral points
F["end_of_nasals"] = skull_feature(mid & (y > 6.0) & (y < 7.5), z)               # tip of the nasal bones
F["beneath_chin"] = w[S["menton"]]
F["frontal_eminence"] = skull_feature((np.abs(x + 1.7) < 0.3) & (np.abs(y - (y[S["nasion"]] + 2.4)) < 0.3), z)
F["supraorbital"] = skull_feature((np.abs(x + 1.45) < 0.25) & (y > 7.5) & (y < 8.3), z)   # upper orbital rim
F["suborbital"] = skull_feature((np.abs(x + 1.45) < 0.25) & (y > 5.6) & (y < 6.3), z)     # lower orbital rim
F["inferior_malar"] = skull_feature((np.abs(x + 2.6) < 0.3) & (y > 4.6) & (y < 5.3), z)    # maxilla below zygoma
F["supraglenoid"] = skull_feature((np.abs(z - 0.4) < 0.4) & (y > 6.4) & (y < 7.2) & (x < 0), -x)
F["supra_m2"] = skull_feature((z > 3.0) & (z < 3.6) & (y > 3.8) & (y < 4.4) & (x < 0), -x)  # upper alveolus
F["occlusal_line"] = skull_feature((z > 1.5) & (z < 2.3) & (y > 3.0) & (y < 3.4) & (x < 0), -x)  # ramus
F["sub_m2"] = skull_feature((z > 3.0) & (z < 3.6) & (y > 1.6) & (y < 2.2) & (x < 0), -x)     # mandible body
for n, p in F.items():
    P[n] = skin_over(p, normal_y_below=-0.5) if n == "beneath_chin" else skin_over(p)
# skin rules
mp = 0.5 * (sv[L["subnasale"]] + sv[L["labiale_superius"]])
P["mid_philtrum"] = skin_near(mp + [0.0, 0.0, 5.0])
ex = sv[L["exocanthion_R"]]
P["lateral_orbit"] = skin_near(ex + [-8.0, 0.0, -6.0])   # horizontally behind the outer canthus
P["zygomatic_arch"] = ("zygion_R", "zygion_L")
P["gonion"] = ("gonion_R", "gonion_L")

# points measured to the closest skull point rather than along the skin normal: the normal
# line slips past the thin nasal bones, runs through the mouth to the back of the teeth, or
# passes the maxilla under the zygomatic arch (supra-M2) or behind the ramus
MEASURE = {"end_of_nasals": "closest", "mid_philtrum": "closest", "upper_lip_margin": "closest",
           "lower_lip_margin": "closest",
           "beneath_chin": "closest", "supra_m2": "closest",
           "occlusal_line": "closest", "sub_m2": "closest", "supraglenoid": "closest",
           "inferior_malar": "closest", "supraorbital": "closest", "gonion": "closest"}

lines = [
    "# Soft-tissue depths at craniometric points, and where each point is on the prototype skin.",
    "# Written by tools/author_skull.py (edit the rules there, not this file).",
    "",
    "[source]",
    'citation = "Rhine, J. S. & Campbell, H. R. (1980). Thickness of facial tissues in American Blacks. '
    'Journal of Forensic Sciences 25(4), 847-858."',
    'sample = "adult male, normal build"',
    'units = "mm"',
    'measured = "measure=ray: along the inward skin normal at the skin point to the first skull hit; '
    'measure=closest: to the closest skull point"',
    "",
    "# The cranial vault is not in the table: skull points above the glabella by more than",
    "# above_glabella_mm and far from every point below are held scalp_mm under the skin",
    "# (an assumption: adult scalp over the vault is about 5-7 mm thick).",
    "[vault]",
    "scalp_mm = 6.0",
    "above_glabella_mm = 20.0",
    "",
    "# skin: a prototype landmark name or a skin vertex index (midline points);",
    "# skin_R / skin_L: the subject's right (-x) and left (+x) for bilateral points.",
]
for name, depth, bilateral in TABLE:
    lines += ["", "[[point]]", f'name = "{name}"', f"target_mm = {depth}", f'measure = "{MEASURE.get(name, "ray")}"']
    ref = P[name]
    if not bilateral:
        lines.append(f'skin = "{ref}"' if isinstance(ref, str) else f"skin = {ref}")
    elif isinstance(ref, tuple):
        lines += [f'skin_R = "{ref[0]}"', f'skin_L = "{ref[1]}"']
    else:
        lines += [f"skin_R = {ref}", f"skin_L = {mirror(ref)}"]
(DATA / "tissue_depth.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")

out = {
    "_comment": "Skull-side craniometric vertices of skull/skull_low_resolution.obj (odedstein/meshes) and the "
                "tissue-depth point each is matched with for the similarity placement; written by "
                "tools/author_skull.py.",
    "landmarks": {n: {"vertex": S[n], "depth_point": PAIR[n]} for n in S},
}
(DATA / "skull_landmarks.json").write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
print("skull vertices:", S)
print("skin points:", P)
