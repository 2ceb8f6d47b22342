"""Regions of the prototype skin found from its geometry: the nostril linings.

The ICT-FaceKit head models the nasal vestibules: each nostril is a pocket about 2 cm deep
lined with skin vertices. No range scanner sees into it, so a lining vertex's closest scan
point lies on the outside of the nose (an ala, the columella, the upper lip); with the
relaxed last stages of the fit those pairs drag the lining out of the nostril. The fit
(``FitParams.nostril_data``) therefore gives these vertices no data force: they follow the
elastic skin and the fill of unobserved regions instead.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..mesh.topology import adjacency
from ..mesh.visibility import openness
from .landmarks import LANDMARK_NAMES

#: lining vertices are seen from at most this share of the directions they face (:func:`anatoface.mesh.visibility.openness`)
LINING_OPENNESS = 0.1
#: occluders and candidates: the skin within this distance of the alare midpoint, mm
NOSE_RADIUS_MM = 50.0
#: the landmarks whose neighbourhoods (nearest landmark, rest frame) make a pocket a nostril
NOSTRIL_LANDMARKS = ("alare_R", "alare_L", "subnasale")


def nostril_lining(vertices: np.ndarray, faces: np.ndarray, landmarks: dict[str, int]) -> np.ndarray:
    """The skin vertices that line the nostrils (hidden from any scanner).

    The skin around the nose (within :data:`NOSE_RADIUS_MM` of the midpoint of the alare
    landmarks) is tested for openness from 48 directions at 1 mm resolution; the connected
    pockets of vertices with openness ≤ :data:`LINING_OPENNESS` whose vertices lie mostly in
    the neighbourhoods of :data:`NOSTRIL_LANDMARKS` (vertices grouped by nearest landmark)
    are the linings. The other pockets there (where the lips touch, the mouth corners) are
    left out: an open mouth shows them to the scanner.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
        The prototype skin in its rest frame.
    faces : (F, 3) int64
    landmarks : dict of str to int
        Skin vertex index per landmark name (all of :data:`LANDMARK_NAMES`).

    Returns
    -------
    (V,) bool
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    lm = np.array([landmarks[nm] for nm in LANDMARK_NAMES])
    centre = 0.5 * (v[landmarks["alare_R"]] + v[landmarks["alare_L"]])
    near = np.linalg.norm(v - centre, axis=1) <= NOSE_RADIUS_MM
    sub_f = f[near[f].all(axis=1)]
    keep = np.unique(sub_f)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    low = np.zeros(len(v), dtype=bool)
    low[keep] = openness(v[keep], remap[sub_f]) <= LINING_OPENNESS
    # pockets: connected parts of the low-openness vertices
    idx = np.flatnonzero(low)
    _, lab = connected_components(adjacency(sub_f, len(v))[idx][:, idx], directed=False)
    nearest = cKDTree(v[lm]).query(v[idx])[1]
    nostril = np.isin(nearest, [LANDMARK_NAMES.index(nm) for nm in NOSTRIL_LANDMARKS])
    share = np.bincount(lab, weights=nostril) / np.bincount(lab)
    out = np.zeros(len(v), dtype=bool)
    out[idx[share[lab] > 0.5]] = True
    return out


__all__ = ["LINING_OPENNESS", "NOSE_RADIUS_MM", "NOSTRIL_LANDMARKS", "nostril_lining"]
