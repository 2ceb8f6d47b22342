"""Midline landmarks by their definitions, found on the scan's own midsagittal profile.

A 2D face-mesh point is a place on a learnt 2D layout, not an anatomical definition: on james
mediapipe's point 168 (the nasion's stand-in) lies 9 mm below the annotated top of the nasal bridge,
and its subnasale (point 2), seen from the front at a grazing angle, lifts 7 mm in front of the
annotated one (``benchmarks/results_detect.md``). The midline landmarks are defined by the profile's
shape instead: the nasion is its deepest point between the eyes and the brows, the pronasale its most
prominent point, and so on. :func:`profile_landmarks` applies to the scan the same rules that placed
the prototype's landmarks (``tools/author_landmarks.py``, after Farkas 1994), in the prototype's frame
as the detected landmarks place it on the scan (:func:`anatoface.align.umeyama`), with the rules'
windows scaled by the similarity's scale. The detected points only say where to look.

The profile is the scan's section by the midsagittal plane (the points where mesh edges cross it),
kept near the detected midline points so that the back of the head or the inside of a hollow scan
does not count.

Examples
--------
>>> v = np.array([[-1.0, 0, 0], [1, 0, 0], [0, 1, 1]])
>>> midsagittal_section(v, np.array([[0, 1, 2]]), np.zeros(3), np.array([1.0, 0, 0])).tolist()
[[0.0, 0.0, 0.0], [0.0, 1.0, 1.0]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

#: mediapipe face-mesh points on the midline, from the forehead to the chin (the profile is kept near them)
MIDLINE_POINTS = (10, 151, 9, 8, 168, 6, 197, 195, 5, 4, 1, 19, 94, 2, 164, 0, 11, 12, 13, 14, 15, 16, 17,
                  18, 200, 199, 175, 152)
#: landmarks placed on the profile (the rest keep their detected points)
PROFILE_NAMES = ("pronasale", "nasion", "glabella", "subnasale", "sublabiale", "pogonion")
#: section points kept within this distance of a detected midline point, mm at the prototype's scale
_NEAR_MM = 12.0


@dataclass(frozen=True)
class ProfileLandmarks:
    """Midline landmarks placed on a scan's profile.

    Attributes
    ----------
    points : dict of str to (3,) float64, mm
        Positions on the scan surface of the :data:`PROFILE_NAMES` found.
    section : (M, 3) float64, mm
        The profile's points (the midsagittal section near the face).
    height, depth : (M,) float64, mm
        Their coordinates along the prototype's up and forward axes placed on the scan, from ``origin``.
    origin : (3,) float64, mm
        A point of the midsagittal plane (the detected midline points' mean).
    """

    points: dict[str, np.ndarray]
    section: np.ndarray
    height: np.ndarray
    depth: np.ndarray
    origin: np.ndarray

    def at_height(self, y: float, *, band: float = 8.0) -> np.ndarray:
        """The profile's front surface at height ``y`` (mm along the up axis from ``origin``), interpolated.

        The front points are those with no section point more than 2 mm in front of them within
        2 mm of their height; the nearest front point at or below ``y`` and the nearest above it
        (each within ``band`` mm) are interpolated. NaN where either side has none.
        """
        h, d = self.height, self.depth
        near = np.abs(h[:, None] - h[None]) <= 2.0
        front = d >= np.where(near, d[None], -np.inf).max(axis=1) - 2.0
        below = np.flatnonzero(front & (h <= y) & (h >= y - band))
        above = np.flatnonzero(front & (h > y) & (h <= y + band))
        if not len(below) or not len(above):
            return np.full(3, np.nan)
        i, j = below[np.argmax(h[below])], above[np.argmin(h[above])]
        t = (y - h[i]) / (h[j] - h[i])
        return (1.0 - t) * self.section[i] + t * self.section[j]


def midsagittal_section(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, normal: np.ndarray
                        ) -> np.ndarray:
    """Where the mesh's edges cross a plane.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    origin : (3,) float64, mm
        A point of the plane.
    normal : (3,) float64
        The plane's normal (need not be unit).

    Returns
    -------
    (M, 3) float64, mm
        One point per crossing edge (and per vertex lying on the plane), unordered.
    """
    n = np.asarray(normal, dtype=np.float64)
    if not np.linalg.norm(n) > 1e-12:
        raise InputError("`normal` should be a non-zero vector")
    d = (np.asarray(vertices, dtype=np.float64) - origin) @ (n / np.linalg.norm(n))
    f = np.asarray(faces, dtype=np.int64)
    df = d[f]
    f = f[(df.min(axis=1) < 0) & (df.max(axis=1) > 0)]   # every crossing edge is an edge of a crossing face
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    da, db = d[e[:, 0]], d[e[:, 1]]
    cross = (da * db < 0)
    t = da[cross] / (da[cross] - db[cross])
    a, b = vertices[e[cross, 0]], vertices[e[cross, 1]]
    on = np.flatnonzero(d == 0.0)
    return np.concatenate([a + t[:, None] * (b - a), vertices[on]])


def _pick(mask: np.ndarray, score: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return None if not len(idx) else int(idx[np.argmax(score[idx])])


def profile_landmarks(vertices: np.ndarray, faces: np.ndarray, *, axes: np.ndarray, scale: float,
                      midline: np.ndarray, guess: dict[str, np.ndarray]) -> ProfileLandmarks:
    """Place the midline landmarks on the scan's profile by the prototype's rules.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    axes : (3, 3) float64
        Rows: the prototype's x (towards the subject's left), up and forward axes in scan coordinates.
    scale : float
        The scan face's size relative to the prototype's (the rules' windows are scaled by it).
    midline : (K, 3) float64, mm
        Detected midline points (NaN rows ignored): the plane passes through their mean, and the
        profile is kept within 12 mm (times ``scale``) of them.
    guess : dict of str to (3,) float64
        Detected ``endocanthion_R``, ``endocanthion_L``, ``pronasale`` and ``labiale_superius`` (where
        to look), and ``labiale_inferius`` for the sublabiale and pogonion (left out without it).

    Returns
    -------
    ProfileLandmarks
        Landmarks whose window holds no profile point are left out.

    Notes
    -----
    The rules (``tools/author_landmarks.py``; heights ``y`` and depths ``z`` along the axes, ``s`` the
    scale): pronasale, the most prominent point within ``15 s`` of the detected one; nasion, the
    deepest point with ``y`` from ``2 s`` below the inner eye corners to ``20 s`` above them;
    glabella, the most prominent point ``5 s`` to ``25 s`` above the nasion; subnasale, the point
    between the pronasale and the labiale superius farthest behind the line through them (where
    the columella meets the lip); sublabiale, the deepest point ``2 s`` to ``22 s`` below the
    labiale inferius; pogonion, the most prominent point ``2 s`` to ``30 s`` below the sublabiale.
    """
    ax = np.asarray(axes, dtype=np.float64)
    mid = np.asarray(midline, dtype=np.float64)
    mid = mid[np.isfinite(mid).all(axis=1)]
    def given(n: str) -> bool:
        return n in guess and bool(np.isfinite(guess[n]).all())

    need = ("endocanthion_R", "endocanthion_L", "pronasale", "labiale_superius")
    if len(mid) < 3 or not all(given(n) for n in need):
        raise InputError("profile landmarks need 3 midline points and the detected eye corners, nose tip and "
                         "upper lip")
    origin = mid.mean(axis=0)
    sec = midsagittal_section(vertices, faces, origin, ax[0])
    if len(sec):
        gap = np.min(np.linalg.norm(sec[:, None] - mid[None], axis=2), axis=1)
        sec = sec[gap <= _NEAR_MM * scale]
    y, z = (sec - origin) @ ax[1], (sec - origin) @ ax[2]
    g = {n: ((np.asarray(p, dtype=np.float64) - origin) @ ax[1], (np.asarray(p, dtype=np.float64) - origin) @ ax[2])
         for n, p in guess.items()}
    s = float(scale)
    got: dict[str, int | None] = {}
    prn_g = np.asarray(guess["pronasale"], dtype=np.float64)
    got["pronasale"] = _pick(np.linalg.norm(sec - prn_g, axis=1) <= 15.0 * s, z)
    en_y = 0.5 * (g["endocanthion_R"][0] + g["endocanthion_L"][0])
    got["nasion"] = _pick((y > en_y - 2 * s) & (y < en_y + 20 * s), -z)
    if got["nasion"] is not None:
        ny = y[got["nasion"]]
        got["glabella"] = _pick((y > ny + 5 * s) & (y < ny + 25 * s), z)
    if got["pronasale"] is not None:
        p0 = np.array([y[got["pronasale"]], z[got["pronasale"]]])
        p1 = np.array(g["labiale_superius"])
        chord = p1 - p0
        if np.linalg.norm(chord) > 1e-9:
            chord = chord / np.linalg.norm(chord)
            rel = np.column_stack([y, z]) - p0
            along = rel @ chord
            # the chord runs down and back; behind it is the side of its normal with negative depth
            normal = np.array([chord[1], -chord[0]])
            normal = normal if normal[1] < 0 else -normal
            length = float(np.linalg.norm(p1 - p0))
            got["subnasale"] = _pick((along > 0) & (along < length) & (y < p0[0]) & (y > p1[0]), rel @ normal)
    if given("labiale_inferius"):  # the chin's points hang from the lower lip; the rest do not need it
        li_y = g["labiale_inferius"][0]
        got["sublabiale"] = _pick((y > li_y - 22 * s) & (y < li_y - 2 * s), -z)
    if got.get("sublabiale") is not None:
        sl_y = y[got["sublabiale"]]
        got["pogonion"] = _pick((y > sl_y - 30 * s) & (y < sl_y - 2 * s), z)
    pts = {n: sec[i].copy() for n, i in got.items() if i is not None}
    return ProfileLandmarks(pts, sec, y, z, origin)
