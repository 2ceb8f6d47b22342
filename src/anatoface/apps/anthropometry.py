"""Anthropometric measurements of faces (Farkas' linear distances and indices).

Every reconstruction carries the prototype's 23 landmarks at fixed skin vertices, so the classic
caliper measurements of craniofacial anthropometry (Farkas 1994) can be read off any model in
the same way, including at landmarks nobody placed on the scan: the fit put them there. Distances
are straight lines between two landmarks (mm, in the model's own frame: the scan's size); indices
are ratios of two distances (%). ``_R``/``_L`` are the subject's right and left; paired
measurements are given for each side, so their difference is a measure of asymmetry.

A measurement on a reconstruction inherits the fit's correspondence error at its landmarks. On the
fit benchmark's cases (landmarks with 1 mm noise per coordinate), the distances measured on the
reconstructions err by 1.03 mm on average, against 1.21 mm for the same distances taken on the
noisy landmarks themselves (``benchmarks/bench_anthropometry.py``, ``results_anthropometry.md``).

References
----------
Farkas, L. G. (1994). *Anthropometry of the Head and Face*, 2nd ed. Raven Press, New York.
Kolar, J. C. & Salter, E. M. (1997). *Craniofacial Anthropometry: Practical Measurement of the
Head and Face for Clinical, Surgical and Research Use*. Charles C Thomas, Springfield.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class Distance:
    """A straight-line distance between two landmarks.

    Attributes
    ----------
    key : str
        Short name, Farkas' landmark abbreviations (``'en_en'``).
    label : str
        What it measures, with the landmark pair as Farkas writes it.
    a, b : str
        Prototype landmark names.
    """

    key: str
    label: str
    a: str
    b: str


@dataclass(frozen=True)
class Index:
    """A proportion index: ``100 × numerator / denominator`` of two :class:`Distance` keys (%).

    Attributes
    ----------
    key : str
    label : str
    numerator, denominator : str
        Keys of :data:`DISTANCES`.
    """

    key: str
    label: str
    numerator: str
    denominator: str


#: the linear measurements the 23 prototype landmarks support (Farkas 1994)
DISTANCES: tuple[Distance, ...] = (
    Distance("en_en", "intercanthal width (en–en)", "endocanthion_R", "endocanthion_L"),
    Distance("ex_ex", "biocular width (ex–ex)", "exocanthion_R", "exocanthion_L"),
    Distance("en_ex_R", "eye fissure length, right (en–ex)", "endocanthion_R", "exocanthion_R"),
    Distance("en_ex_L", "eye fissure length, left (en–ex)", "endocanthion_L", "exocanthion_L"),
    Distance("al_al", "nose width (al–al)", "alare_R", "alare_L"),
    Distance("n_sn", "nose height (n–sn)", "nasion", "subnasale"),
    Distance("n_prn", "nasal bridge length (n–prn)", "nasion", "pronasale"),
    Distance("sn_prn", "nasal tip protrusion (sn–prn)", "subnasale", "pronasale"),
    Distance("ch_ch", "mouth width (ch–ch)", "cheilion_R", "cheilion_L"),
    Distance("sn_ls", "cutaneous upper lip height (sn–ls)", "subnasale", "labiale_superius"),
    Distance("ls_li", "vermilion height of both lips (ls–li)", "labiale_superius", "labiale_inferius"),
    Distance("li_sl", "cutaneous lower lip height (li–sl)", "labiale_inferius", "sublabiale"),
    Distance("sl_gn", "chin height (sl–gn)", "sublabiale", "gnathion"),
    Distance("sn_gn", "lower face height (sn–gn)", "subnasale", "gnathion"),
    Distance("n_gn", "morphological face height (n–gn)", "nasion", "gnathion"),
    Distance("zy_zy", "face width (zy–zy)", "zygion_R", "zygion_L"),
    Distance("go_go", "mandible width (go–go)", "gonion_R", "gonion_L"),
    Distance("go_gn_R", "mandible body length, right (go–gn)", "gonion_R", "gnathion"),
    Distance("go_gn_L", "mandible body length, left (go–gn)", "gonion_L", "gnathion"),
)

#: proportion indices of those distances (Farkas 1994)
INDICES: tuple[Index, ...] = (
    Index("facial_index", "facial index (n–gn / zy–zy)", "n_gn", "zy_zy"),
    Index("nasal_index", "nasal index (al–al / n–sn)", "al_al", "n_sn"),
    Index("mouth_face_width_index", "mouth–face width index (ch–ch / zy–zy)", "ch_ch", "zy_zy"),
    Index("intercanthal_index", "intercanthal index (en–en / ex–ex)", "en_en", "ex_ex"),
    Index("jaw_face_width_index", "zygomandibular index (go–go / zy–zy)", "go_go", "zy_zy"),
)


def labels() -> dict[str, str]:
    """Label of every measurement key (distances first, then indices), with its unit.

    Examples
    --------
    >>> labels()["en_en"]
    'intercanthal width (en–en), mm'
    """
    out = {d.key: f"{d.label}, mm" for d in DISTANCES}
    out.update({i.key: f"{i.label}, %" for i in INDICES})
    return out


def measure(landmarks: Mapping[str, np.ndarray]) -> dict[str, float]:
    """The distances (mm) and indices (%) that the given landmarks support.

    Parameters
    ----------
    landmarks : mapping of str to (3,) float64, mm
        Prototype landmark names to positions. Measurements whose landmarks are missing are
        left out; other names are ignored.

    Returns
    -------
    dict of str to float
        :data:`DISTANCES` keys (mm), then :data:`INDICES` keys (%), in that order.

    Raises
    ------
    InputError
        A position that is not three finite numbers.

    Examples
    --------
    >>> m = measure({"endocanthion_R": [-16.0, 0, 0], "endocanthion_L": [16.0, 0, 0],
    ...              "exocanthion_R": [-45.0, 0, 0], "exocanthion_L": [45.0, 0, -5]})
    >>> round(m["en_en"], 1), round(m["ex_ex"], 1), round(m["intercanthal_index"], 1)
    (32.0, 90.1, 35.5)
    >>> "ch_ch" in m
    False
    """
    pts: dict[str, np.ndarray] = {}
    for name, p in landmarks.items():
        a = np.asarray(p, dtype=np.float64)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise InputError(f"landmark {name}: should be three finite coordinates (mm), got {p!r:.60}")
        pts[name] = a
    out = {d.key: float(np.linalg.norm(pts[d.a] - pts[d.b])) for d in DISTANCES if d.a in pts and d.b in pts}
    for i in INDICES:
        if i.numerator in out and i.denominator in out and out[i.denominator] > 0:
            out[i.key] = 100.0 * out[i.numerator] / out[i.denominator]
    return out


def depends_on(key: str) -> tuple[str, ...]:
    """The landmarks a measurement key depends on (an index: those of both its distances).

    Examples
    --------
    >>> depends_on("nasal_index")
    ('alare_R', 'alare_L', 'nasion', 'subnasale')
    """
    dist = {d.key: d for d in DISTANCES}
    if key in dist:
        return (dist[key].a, dist[key].b)
    for i in INDICES:
        if i.key == key:
            return depends_on(i.numerator) + depends_on(i.denominator)
    raise KeyError(key)


def model_landmarks(skin_vertices: np.ndarray, landmark_index: Mapping[str, int]) -> dict[str, np.ndarray]:
    """The landmark positions of a skin in the prototype's vertex order.

    Parameters
    ----------
    skin_vertices : (V, 3) float64, mm
        A reconstruction's skin (prototype topology).
    landmark_index : mapping of str to int
        Landmark name to skin vertex (:attr:`anatoface.prototype.Prototype.landmarks`).

    Returns
    -------
    dict of str to (3,) float64

    Raises
    ------
    InputError
        An index outside the skin.
    """
    v = np.asarray(skin_vertices, dtype=np.float64)
    bad = [n for n, i in landmark_index.items() if not 0 <= int(i) < len(v)]
    if bad:
        raise InputError(f"the skin has {len(v)} vertices, too few for the landmark(s) {', '.join(bad)}")
    return {n: v[int(i)] for n, i in landmark_index.items()}


__all__ = ["DISTANCES", "INDICES", "Distance", "Index", "depends_on", "labels", "measure", "model_landmarks"]
