"""Author the 23 prototype landmarks as ICT skin vertex indices.

Run once by a developer (``python tools/author_landmarks.py``); it writes
``src/anatoface/prototype/data/landmarks.json``. Placement rules follow the
craniofacial definitions (Farkas 1994, *Anthropometry of the Head and Face*):
points that the ICT Multi-PIE landmark set already marks are taken from it,
the others are found geometrically on the prototype skin (midline profile
extrema, lateral extrema). The result was checked on the export picture.
"""

import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
from anatoface import assets  # noqa: E402
from anatoface.prototype.skin import load_skin  # noqa: E402

skin = load_skin()
v = skin.vertices
face = skin.face_region
ibug = np.array(json.load(open(assets.fetch("ict/vertex_indices.json")))["idx_to_landmark_verts"])
mid = face & (np.abs(v[:, 0]) < 0.6)
P = {}
P["exocanthion_R"], P["exocanthion_L"] = ibug[36], ibug[45]
P["endocanthion_R"], P["endocanthion_L"] = ibug[39], ibug[42]
P["cheilion_R"], P["cheilion_L"] = ibug[48], ibug[54]
P["labiale_superius"], P["labiale_inferius"] = ibug[51], ibug[57]
P["subnasale"] = ibug[33]


def pick(mask, score):
    idx = np.flatnonzero(mask)
    return int(idx[np.argmax(score[idx])])


y, z = v[:, 1], v[:, 2]
P["pronasale"] = pick(mid, z)
en_y = v[[P["endocanthion_R"], P["endocanthion_L"]], 1].mean()
# nasion: deepest midline point between the eyes and the brow
P["nasion"] = pick(mid & (y > en_y - 2) & (y < en_y + 20), -z)
ny = v[P["nasion"], 1]
# glabella: most prominent midline point above nasion, at brow level
P["glabella"] = pick(mid & (y > ny + 5) & (y < ny + 25), z)
li = v[P["labiale_inferius"]]
lower = mid & (y < li[1] - 2)
# sublabiale: deepest point of the labiomental fold
P["sublabiale"] = pick(lower & (y > li[1] - 22), -z)
sl = v[P["sublabiale"]]
P["pogonion"] = pick(lower & (y < sl[1] - 2) & (y > sl[1] - 30), z)
pg = v[P["pogonion"]]
# gnathion: lowest-most anterior point, bisecting pogonion and menton (45 degrees)
P["gnathion"] = pick(mid & (y < pg[1]) & (y > pg[1] - 25), -y + z)
sn = v[P["subnasale"]]
prn = v[P["pronasale"]]
for side, sgn in (("R", -1), ("L", 1)):
    # alare: most lateral point of the alar wing
    nose = face & (y > sn[1] - 2) & (y < prn[1] + 5) & (z > sn[2] - 11.5) & (sgn * v[:, 0] > 0) & (np.abs(v[:, 0]) < 25)
    P[f"alare_{side}"] = pick(nose, sgn * v[:, 0] + 0.0 * z)
    ex = v[P[f"exocanthion_{side}"]]
    en = v[P[f"endocanthion_{side}"]]
    cx = 0.5 * (ex[0] + en[0])
    cy = 0.5 * (ex[1] + en[1])
    # orbitale: lowest point of the infraorbital margin, below the pupil (~9 mm under the eye axis)
    band = face & (np.abs(v[:, 0] - cx) < 2.5) & (y < cy - 6) & (y > cy - 14) & (z > ex[2] - 5)
    P[f"orbitale_{side}"] = pick(band, -np.abs(y - (cy - 10)) + 0.01 * z)
    # zygion: most lateral point of the zygomatic arch
    arch = face & (np.abs(y - (cy - 12)) < 6) & (z < ex[2] - 10) & (z > ex[2] - 40) & (sgn * v[:, 0] > 0)
    P[f"zygion_{side}"] = pick(arch, sgn * v[:, 0])
    # gonion: angle of the mandible, furthest from the line chin--ear on the jaw contour
    # (midway along the Multi-PIE jaw contour between its points 3 and 4, resp. 13 and 12)
    jaw = ibug[[3, 4]] if side == "R" else ibug[[13, 12]]
    target = v[jaw].mean(axis=0)
    P[f"gonion_{side}"] = pick(face, -np.linalg.norm(v - target, axis=1))

order = ["glabella", "nasion", "pronasale", "subnasale", "alare_R", "alare_L", "endocanthion_R",
         "endocanthion_L", "exocanthion_R", "exocanthion_L", "orbitale_R", "orbitale_L",
         "labiale_superius", "labiale_inferius", "cheilion_R", "cheilion_L", "sublabiale",
         "pogonion", "gnathion", "zygion_R", "zygion_L", "gonion_R", "gonion_L"]
out = {"_comment": "Prototype landmarks as skin vertex indices (= ICT-FaceKit vertex ids); "
       "authored by tools/author_landmarks.py; _R/_L are the subject's right/left (-x/+x).",
       "landmarks": {k: int(P[k]) for k in order}}
path = Path(__file__).resolve().parents[1] / "src/anatoface/prototype/data/landmarks.json"
path.write_text(json.dumps(out, indent=2) + "\n")
for k in order:
    print(f"{k:18s} {P[k]:6d} {np.round(v[P[k]], 1)}")
