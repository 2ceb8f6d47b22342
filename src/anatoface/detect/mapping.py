"""From the detector's 478 points to named landmark sets: the prototype's 23, iBUG-68, and contours.

The correspondences are authored data (``data/mediapipe_map.json``, with their sources):
each target point is the mean of one or two mediapipe points.

Examples
--------
>>> m = mediapipe_map()
>>> len(m.ibug68), m.prototype["exocanthion_R"], sorted(m.contours)[:2]
(68, (33,), ['brow_L_lower', 'brow_L_upper'])
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ..prototype.landmarks import LANDMARK_NAMES


@dataclass(frozen=True)
class MediapipeMap:
    """The authored correspondences.

    Attributes
    ----------
    prototype : dict of str to tuple of int
        Mediapipe points averaged for each of the 23 prototype landmarks.
    agreement : dict of str to float
        How closely each mediapipe stand-in matches the landmark's definition, in (0, 1].
    ibug68 : tuple of tuple of int
        Mediapipe points averaged for each iBUG-68 point, in iBUG order.
    contours : dict of str to tuple of int
        Ordered mediapipe points along the eyelids, lips and brows.
    closed : dict of str to bool
        Whether each contour is a loop.
    regions : dict of str to tuple of int
        iBUG-68 index range ``(start, stop)`` of each region (jaw, brows, nose, eyes, lips).
    """

    prototype: dict[str, tuple[int, ...]]
    agreement: dict[str, float]
    ibug68: tuple[tuple[int, ...], ...]
    contours: dict[str, tuple[int, ...]]
    closed: dict[str, bool]
    regions: dict[str, tuple[int, int]]


@functools.lru_cache(maxsize=1)
def mediapipe_map() -> MediapipeMap:
    """The correspondences of ``data/mediapipe_map.json``."""
    raw = json.loads(resources.files("anatoface.detect").joinpath("data/mediapipe_map.json").read_text())
    proto = {n: tuple(int(i) for i in raw["prototype"][n]["points"]) for n in LANDMARK_NAMES}
    agree = {n: float(raw["prototype"][n]["agreement"]) for n in LANDMARK_NAMES}
    ib = tuple(tuple(int(i) for i in row) for row in raw["ibug68"]["points"])
    cont = {k: tuple(int(i) for i in v["points"]) for k, v in raw["contours"].items() if not k.startswith("_")}
    closed = {k: bool(v["closed"]) for k, v in raw["contours"].items() if not k.startswith("_")}
    regions = {k: (int(v[0]), int(v[1])) for k, v in raw["regions_ibug68"].items() if not k.startswith("_")}
    return MediapipeMap(proto, agree, ib, cont, closed, regions)


def gather(points: np.ndarray, weights: np.ndarray, groups) -> tuple[np.ndarray, np.ndarray]:
    """Means of groups of points, and the smallest weight in each group.

    Parameters
    ----------
    points : (478, 3) float64, mm
        NaN rows for points not found.
    weights : (478,) float64
    groups : sequence of sequence of int

    Returns
    -------
    points : (G, 3) float64
    weights : (G,) float64
    """
    out = np.array([points[list(g)].mean(axis=0) for g in groups])
    w = np.array([weights[list(g)].min() for g in groups])
    return out, w
