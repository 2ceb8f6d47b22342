"""Regions of the prototype skin found from its geometry: the nostril linings; the ears; the neck.

The ICT-FaceKit head models the nasal vestibules: each nostril is a pocket about 2 cm deep
lined with skin vertices. No range scanner sees into it, so a lining vertex's closest scan
point lies on the outside of the nose (an ala, the columella, the upper lip); with the
relaxed last stages of the fit those pairs drag the lining out of the nostril. The fit
(``CorrespondenceParams.nostril_data``) therefore gives these vertices no data force: they follow the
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
#: the external ears: skin this far lateral of the skull's widest point (the scalp over the temporal
#: bone is thinner), mm
EAR_LATERAL_MM = 6.0
#: the ears: edge rings added round that lateral part (the root of the auricle, the canal's mouth)
EAR_RINGS = 2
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


def ears(vertices: np.ndarray, faces: np.ndarray, skull_vertices: np.ndarray) -> np.ndarray:
    """The skin of the external ears: the auricles and the mouths of the ear canals.

    The auricle is cartilage standing out of the side of the head, with no bone under it. On each
    side (x < 0: right, x > 0: left) the largest connected part of the skin that lies more than
    :data:`EAR_LATERAL_MM` lateral of the skull's widest point (|x| beyond the skull's largest
    |x|), above the skull's lowest point (not the shoulders), is that side's auricle; the ear is
    that part and :data:`EAR_RINGS` edge rings round it.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
        The prototype skin in its rest frame (x: the subject's left).
    faces : (F, 3) int64
    skull_vertices : (S, 3) float64, mm
        The prototype skull, placed under that skin.

    Returns
    -------
    (V,) bool

    Examples
    --------
    >>> import trimesh
    >>> head = trimesh.creation.icosphere(3, radius=76.0)
    >>> ear = trimesh.creation.icosphere(2, radius=8.0)
    >>> v = np.vstack([head.vertices, ear.vertices + [92.0, 0, 0]])
    >>> f = np.vstack([head.faces, ear.faces + len(head.vertices)])
    >>> m = ears(v, f, 0.95 * head.vertices)  # a skull 72 mm wide of the midline
    >>> bool(m[len(head.vertices):].all()), int(m[:len(head.vertices)].sum())
    (True, 0)
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    k = np.asarray(skull_vertices, dtype=np.float64)
    lateral = (np.abs(v[:, 0]) > np.abs(k[:, 0]).max() + EAR_LATERAL_MM) & (v[:, 1] > k[:, 1].min())
    a = adjacency(f, len(v))
    out = np.zeros(len(v), dtype=bool)
    for side in (v[:, 0] < 0, v[:, 0] > 0):
        idx = np.flatnonzero(lateral & side)
        if len(idx) == 0:
            continue
        _, lab = connected_components(a[idx][:, idx], directed=False)
        out[idx[lab == np.argmax(np.bincount(lab))]] = True
    for _ in range(EAR_RINGS):
        out |= (a @ out.astype(np.float64)) > 0
    return out


def below_mandible(vertices: np.ndarray, landmarks: dict[str, int]) -> np.ndarray:
    """The skin below the lower border of the mandible: the neck and the underside of the chin.

    The mandible's lower border is taken as the plane through gonion_R, gonion_L and gnathion
    (Farkas 1994: the jaw angles and the lowest point of the chin); a vertex is below it when it
    lies on the side of that plane away from nasion, by more than a micrometre (the three
    landmark vertices themselves lie on the plane: above it). No landmark of the 23 lies below it, so
    there nothing but the elastic skin and the surface's shape sets where along the surface a
    vertex belongs.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
        A skin in the prototype's vertex order (any pose: the plane is built from its own
        landmark vertices).
    landmarks : dict of str to int
        Skin vertex index of gonion_R, gonion_L, gnathion and nasion (at least).

    Returns
    -------
    (V,) bool

    Examples
    --------
    >>> v = np.array([[-50.0, 0, 0], [50, 0, 0], [0, -10, 80], [0, 90, 90], [0, -60, 20]])
    >>> below_mandible(v, {"gonion_R": 0, "gonion_L": 1, "gnathion": 2, "nasion": 3}).tolist()
    [False, False, False, False, True]
    """
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = (v[landmarks[n]] for n in ("gonion_R", "gonion_L", "gnathion"))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    if (v[landmarks["nasion"]] - a) @ n < 0:
        n = -n
    return (v - a) @ n < -1e-3


__all__ = ["EAR_LATERAL_MM", "EAR_RINGS", "LINING_OPENNESS", "NOSE_RADIUS_MM", "NOSTRIL_LANDMARKS", "below_mandible",
           "ears", "nostril_lining"]
