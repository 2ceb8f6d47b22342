"""The 23 prototype landmarks, authored as skin vertex indices.

``_R``/``_L`` are the subject's right/left (−x / +x in the prototype frame).
Definitions follow Farkas (1994), *Anthropometry of the Head and Face*.
The indices live in ``data/landmarks.json`` (written by ``tools/author_landmarks.py``).
"""

from __future__ import annotations

import functools
import json
from importlib import resources

LANDMARK_NAMES: tuple[str, ...] = (
    "glabella", "nasion", "pronasale", "subnasale", "alare_R", "alare_L",
    "endocanthion_R", "endocanthion_L", "exocanthion_R", "exocanthion_L",
    "orbitale_R", "orbitale_L", "labiale_superius", "labiale_inferius",
    "cheilion_R", "cheilion_L", "sublabiale", "pogonion", "gnathion",
    "zygion_R", "zygion_L", "gonion_R", "gonion_L",
)

#: left/right partner of each landmark (midline points map to themselves)
MIRROR: dict[str, str] = {
    n: (n[:-2] + ("_L" if n.endswith("_R") else "_R")) if n[-2:] in ("_R", "_L") else n
    for n in LANDMARK_NAMES
}


@functools.lru_cache(maxsize=1)
def landmark_indices() -> dict[str, int]:
    """Skin vertex index of each prototype landmark, in :data:`LANDMARK_NAMES` order.

    Returns
    -------
    dict of str to int
    """
    raw = json.loads(resources.files("anatoface.prototype").joinpath("data/landmarks.json").read_text())
    lm = raw["landmarks"]
    return {n: int(lm[n]) for n in LANDMARK_NAMES}
