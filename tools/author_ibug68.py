"""Author the iBUG-68 prototype landmark set as ICT skin vertex indices.

Run once by a developer (``python tools/author_ibug68.py``); it writes the definitions into
``src/anatoface/prototype/data/ibug68.json``. The positions (read at run time, not stored) are ICT-FaceKit's own
Multi-PIE-68 vertices (``idx_to_landmark_verts`` in the fetched asset
``ict/vertex_indices.json``), which follow the iBUG-300W mark-up (Sagonas et al. 2013);
the prototype skin's vertex ``i`` is ICT vertex ``i``. The definitions are written
out per point (subject's right/left, as everywhere in anatoface).
"""

import json
import os
from pathlib import Path

os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
from anatoface import assets  # noqa: E402
from anatoface.prototype.skin import N_SKIN  # noqa: E402

ids = json.load(open(assets.fetch("ict/vertex_indices.json")))["idx_to_landmark_verts"]
if len(ids) != 68 or max(ids) >= N_SKIN:
    raise SystemExit("ict/vertex_indices.json: expected 68 skin vertex ids")


def jaw(i: int) -> str:
    if i == 8:
        return "menton/gnathion: lowest point of the chin on the jaw contour"
    side = "right" if i < 8 else "left"
    k = 8 - i if i < 8 else i - 8
    return (f"jaw contour, subject's {side}, {k} of 8 steps from the chin towards the ear "
            "(equal steps along the cheek/jaw outline from the ear-lobe level to the chin)")


DEF = {i: jaw(i) for i in range(17)}
for start, side in ((17, "right"), (22, "left")):
    order = ("outer end", "outer third", "peak (middle)", "inner third", "inner end")
    seq = order if side == "right" else order[::-1]
    for k, what in enumerate(seq):
        DEF[start + k] = f"eyebrow, subject's {side}: {what} of the brow's upper edge (eyebrow hair)"
for k, what in enumerate(("top of the nasal bridge, between the eyes (near nasion)", "upper third of the nasal bridge",
                          "lower third of the nasal bridge", "nose tip (pronasale)")):
    DEF[27 + k] = f"nose, midline: {what}"
DEF[31] = "nose base, subject's right: lateral end of the nostril at the alar base"
DEF[32] = "nose base, subject's right: midway between alar base and subnasale"
DEF[33] = "nose base, midline: subnasale"
DEF[34] = "nose base, subject's left: midway between subnasale and alar base"
DEF[35] = "nose base, subject's left: lateral end of the nostril at the alar base"
for start, side, outer_first in ((36, "right", True), (42, "left", False)):
    names = ["outer corner (exocanthion)", "upper lid, outer third", "upper lid, inner third",
             "inner corner (endocanthion)", "lower lid, inner third", "lower lid, outer third"]
    if not outer_first:
        names = ["inner corner (endocanthion)", "upper lid, inner third", "upper lid, outer third",
                 "outer corner (exocanthion)", "lower lid, outer third", "lower lid, inner third"]
    for k, what in enumerate(names):
        DEF[start + k] = f"eye, subject's {side}: {what} on the lid margin"
outer = ["right mouth corner (cheilion)", "upper lip outline, right, lateral", "upper lip outline, right philtrum peak",
         "upper lip outline, midline (labiale superius)", "upper lip outline, left philtrum peak",
         "upper lip outline, left, lateral", "left mouth corner (cheilion)", "lower lip outline, left, lateral",
         "lower lip outline, left, medial", "lower lip outline, midline (labiale inferius)",
         "lower lip outline, right, medial", "lower lip outline, right, lateral"]
for k, what in enumerate(outer):
    DEF[48 + k] = f"lips, outer (vermilion) contour: {what}"
inner = ["right inner mouth corner", "upper lip inner line, right", "upper lip inner line, midline",
         "upper lip inner line, left", "left inner mouth corner", "lower lip inner line, left",
         "lower lip inner line, midline", "lower lip inner line, right"]
for k, what in enumerate(inner):
    DEF[60 + k] = f"lips, inner contour (where the lips meet): {what}"

out = {
    "_comment": ("iBUG-68 (iBUG-300W mark-up, Sagonas et al. 2013): the written definition of each point, in iBUG "
                 "order, authored by tools/author_ibug68.py. The points' prototype skin vertices are ICT-FaceKit's "
                 "own Multi-PIE-68 vertices, read at run time from the fetched asset ict/vertex_indices.json "
                 "(idx_to_landmark_verts); ICT's data is not copied here. _R/_L the subject's right/left (-x/+x). "
                 "Points 17-26 mark eyebrow hair on a scan."),
    "definitions": [DEF[i] for i in range(68)],
}
path = Path(__file__).resolve().parents[1] / "src/anatoface/prototype/data/ibug68.json"
path.write_text(json.dumps(out, indent=1, ensure_ascii=False) + "\n")
print(f"wrote {path}")
