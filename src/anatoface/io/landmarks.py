"""Read, check and write 3D landmarks.

Formats
-------
* JSON ``{"name": [x, y, z]}``, or ``{"name": {"xyz": [x, y, z], ...}}`` as written by
  ``anatoface prototype export`` (optionally wrapped as ``{"landmarks": {...}}``).
* CSV ``name,x,y,z`` rows, with an optional header line. Headerless ``x,y,z`` rows
  without names (MeshMonk's ``TemplateLandmarks.csv``) are named ``point_00``,
  ``point_01``, ... in file order, or by the ``names`` argument; ``point_NN`` names
  are not prototype landmarks, so :func:`validate_landmarks` rejects them until
  they are renamed.
* MeshLab picked points ``.pp`` (XML ``<point x= y= z= name= active=/>``; points with
  ``active="0"`` are skipped).
* menpo ``.ljson`` (points under ``landmarks.points``, or under
  ``groups.<group>.landmarks.points`` in older files; ``null`` points become NaN).
  68 points are the iBUG-300W mark-up and are named ``ibug_00`` .. ``ibug_67`` in
  the standard iBUG order: when the file's labels group the points differently
  (older menpo files list chin, leye, reye, leyebrow, nose, reyebrow, mouth), the
  label masks are used to put them into iBUG order. Other counts are ``point_NN``.

* Bosphorus ``.lm3`` (a header line, an optional ``*``-started information block, ``N
  landmarks:``, then a label line and an ``x y z`` line per point), under the database's own
  labels (``Outer left eye corner``, ``Nose tip``, ...); :func:`bosphorus_to_prototype` maps
  them.
* 3D Slicer markups: ``.mrk.json`` point lists (``markups[].controlPoints[]``, each with
  a ``label`` and a ``position``; points whose ``positionStatus`` is ``missing`` or
  ``undefined`` become NaN) and legacy ``.fcsv`` files. Slicer stores positions in LPS
  or RAS (the file says which); they are brought into the scan's coordinates: those it
  declares (``SPACE=`` in a Slicer mesh header, :attr:`anatoface.io.Scan.space`), else
  those Slicer saved its meshes in when it wrote the markups (LPS since 4.11, RAS
  before). Generic labels (``F-1``, ``F-2``, ...) can be replaced by ``names``.

:func:`load_landmarks_for_fit` reads any of these and returns prototype-named
landmarks (converting iBUG-68 with :func:`ibug68_to_prototype` and Bosphorus labels with
:func:`bosphorus_to_prototype`), validated.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_write_text
from ..prototype.landmarks import LANDMARK_NAMES
from ._warn import ScanWarning, UnitsWarning, warn
from ._xml import parse_xml
from .scans import Units, check_space, check_units
from .structured import capped, loads_json

log = logging.getLogger(__name__)

LANDMARK_SUFFIXES = (".json", ".csv", ".pp", ".ljson", ".fcsv", ".lm3", ".pts")

#: iBUG-68 index of each prototype landmark whose definition agrees (0-based;
#: iBUG 36-41 is the subject's right eye, the jaw 0..16 runs from the subject's right to left)
IBUG68_TO_PROTOTYPE: dict[str, int] = {
    "exocanthion_R": 36, "exocanthion_L": 45,
    "endocanthion_R": 39, "endocanthion_L": 42,
    "pronasale": 30, "subnasale": 33,
    "cheilion_R": 48, "cheilion_L": 54,
    "labiale_superius": 51, "labiale_inferius": 57,
    "nasion": 27, "gnathion": 8,
}

IBUG68_NAMES: tuple[str, ...] = tuple(f"ibug_{i:02d}" for i in range(68))

#: prototype name of each Bosphorus landmark label whose definition agrees (the labels' "left" and
#: "right" are settled from the points' geometry by :func:`bosphorus_to_prototype`); the eyebrows, the
#: nose saddle, the inner lip points and the ear lobes have no prototype counterpart
BOSPHORUS_TO_PROTOTYPE: dict[str, str] = {
    "Outer left eye corner": "exocanthion_L", "Inner left eye corner": "endocanthion_L",
    "Inner right eye corner": "endocanthion_R", "Outer right eye corner": "exocanthion_R",
    "Left nose peak": "alare_L", "Right nose peak": "alare_R", "Nose tip": "pronasale",
    "Left mouth corner": "cheilion_L", "Right mouth corner": "cheilion_R",
    "Upper lip outer middle": "labiale_superius", "Lower lip outer middle": "labiale_inferius",
    "Chin middle": "pogonion",
}
#: every label of the Bosphorus mark-up (Savran et al. 2008), mapped or not
BOSPHORUS_LABELS: tuple[str, ...] = (
    "Outer left eyebrow", "Middle left eyebrow", "Inner left eyebrow", "Inner right eyebrow",
    "Middle right eyebrow", "Outer right eyebrow", "Outer left eye corner", "Inner left eye corner",
    "Inner right eye corner", "Outer right eye corner", "Nose saddle left", "Nose saddle right",
    "Left nose peak", "Nose tip", "Right nose peak", "Left mouth corner", "Upper lip outer middle",
    "Right mouth corner", "Upper lip inner middle", "Lower lip inner middle", "Lower lip outer middle",
    "Chin middle", "Left ear lobe", "Right ear lobe",
)


#: the names :func:`read_landmarks` gives the rows of a file without names (``point_00``), and the
#: generic labels of 3D Slicer (list name, dash or underscore, number: ``F-1``, ``F_1``) and of
#: numbered landmark templates (``1``, ``2``, ...); no prototype name ends in a number
_UNNAMED = re.compile(r"(?!ibug_)[A-Za-z][A-Za-z0-9]*[-_]\d+|\d+")


def _point_names(n: int) -> list[str]:
    width = max(2, len(str(n - 1)))
    return [f"point_{i:0{width}d}" for i in range(n)]


#: largest landmark coordinate accepted (1 km in mm; inf and overflowing values are refused)
MAX_COORDINATE = 1e6


def _xyz(value, where: str) -> np.ndarray:
    """A (3,) float64 from a list/tuple of three numbers (None -> NaN)."""
    if isinstance(value, Mapping):
        if "xyz" in value:
            value = value["xyz"]
        elif all(k in value for k in ("x", "y", "z")):
            value = [value["x"], value["y"], value["z"]]
        else:
            raise InputError(f"{where}: expected [x, y, z] or {{'xyz': [x, y, z]}}")
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise InputError(f"{where}: expected three coordinates, got {value!r:.60}")
    out = []
    for c in value:
        if c is None:
            out.append(math.nan)
        elif isinstance(c, bool) or not isinstance(c, (int, float, str)):
            raise InputError(f"{where}: coordinate {c!r:.30} is not a number")
        else:
            try:
                out.append(float(c))
            except ValueError:
                raise InputError(f"{where}: coordinate {c!r:.30} is not a number") from None
            if abs(out[-1]) > MAX_COORDINATE:
                raise InputError(f"{where}: coordinate {c!r:.30} is beyond {MAX_COORDINATE:g} (in any unit "
                                 "far outside a face)")
    return np.asarray(out, dtype=np.float64)


#: iBUG-68 groups: first standard index, size, and the label names menpo files use for them
#: (menpo's "left" is the image's left, i.e. the subject's right)
_IBUG_GROUPS: tuple[tuple[int, int, tuple[str, ...]], ...] = (
    (0, 17, ("jaw", "chin")),
    (17, 5, ("left_eyebrow", "leyebrow")),
    (22, 5, ("right_eyebrow", "reyebrow")),
    (27, 9, ("nose",)),
    (36, 6, ("left_eye", "leye")),
    (42, 6, ("right_eye", "reye")),
    (48, 20, ("mouth",)),
)


def _ibug_order(labels, path: Path) -> np.ndarray | None:
    """Index into the file's 68 points for each standard iBUG index, from the ljson labels.

    Older menpo files (e.g. menpo3d's ``james.ljson``) store the 68 points grouped as
    chin, leye, reye, leyebrow, nose, reyebrow, mouth, not in iBUG order; the label
    masks say which file points form which group. ``None`` when the labels are
    absent or not the iBUG groups (the file order is then taken as iBUG order).
    """
    if not isinstance(labels, list) or not labels:
        return None
    masks: dict[str, list] = {}
    for lab in labels:
        if isinstance(lab, Mapping) and isinstance(lab.get("label"), str) and isinstance(lab.get("mask"), list):
            masks[lab["label"].lower()] = lab["mask"]
    order = np.full(68, -1, dtype=np.int64)
    known = sum(any(a in masks for a in aliases) for _, _, aliases in _IBUG_GROUPS)
    for first, size, aliases in _IBUG_GROUPS:
        mask = next((masks[a] for a in aliases if a in masks), None)
        if mask is None or len(mask) != size or not all(isinstance(i, int) and 0 <= i < 68 for i in mask):
            if known:  # it names the iBUG groups but they do not add up: the mapping is a guess
                warn(f"{path}: the ljson labels name iBUG-68 groups but their masks are incomplete or out of "
                      "range; the file order is taken as iBUG order (check the fit's landmark residuals)")
            else:
                log.info("%s: ljson labels are not the iBUG-68 groups; taking the file order as iBUG order", path)
            return None
        order[first:first + size] = mask
    if len(set(order.tolist())) != 68:
        warn(f"{path}: the ljson label masks repeat points; the file order is taken as iBUG order "
              "(check the fit's landmark residuals)")
        return None
    return order


def _ljson_points(doc: Mapping, path: Path) -> np.ndarray:
    pts = labels = None
    lm = doc.get("landmarks")
    if isinstance(lm, Mapping) and "points" in lm:
        pts, labels = lm["points"], doc.get("labels")
    elif isinstance(doc.get("groups"), Mapping):
        for g in doc["groups"].values():
            if isinstance(g, Mapping) and isinstance(g.get("landmarks"), Mapping) \
                    and "points" in g["landmarks"]:
                pts, labels = g["landmarks"]["points"], g.get("labels")
                break
    if not isinstance(pts, list):
        raise InputError(f"{path}: no landmarks.points in this menpo .ljson file")
    rows = [np.full(3, np.nan) if p is None or (isinstance(p, list) and p and all(c is None for c in p))
            else _xyz(p, f"{path}: point {i}") for i, p in enumerate(pts)]
    if not rows:
        raise InputError(f"{path}: the .ljson file has no points")
    out = np.vstack(rows)
    if len(out) == 68:
        order = _ibug_order(labels, path)
        if order is not None:
            out = out[order]
    return out


#: coordinate systems of 3D Slicer files, by the names and numbers the files use
_SLICER_SPACES = {"LPS": "LPS", "RAS": "RAS", "0": "RAS", "1": "LPS"}


@dataclass(frozen=True)
class _Markups:
    """Control points of a 3D Slicer markups file, as stored."""

    points: dict[str, np.ndarray]
    space: str          # 'LPS' or 'RAS': the file's coordinate system
    mesh_space: str     # the system Slicer saved meshes in when it wrote the file


def _is_slicer_json(doc: Mapping) -> bool:
    schema = doc.get("@schema")
    return (isinstance(schema, str) and "markups-schema" in schema) or isinstance(doc.get("markups"), list)


def _slicer_json(doc: Mapping, path: Path) -> _Markups:
    """The control points of the point lists in a Slicer ``.mrk.json`` document."""
    lists = [m for m in doc.get("markups") or [] if isinstance(m, Mapping)]
    fiducials = [m for m in lists if str(m.get("type", "Fiducial")) == "Fiducial"]
    if not fiducials:
        kinds = sorted({str(m.get("type")) for m in lists}) or ["none"]
        raise InputError(f"{path}: a 3D Slicer markups file without a point list (markups of type "
                         f"{', '.join(kinds)}); save the landmarks as a point list")
    spaces = {_SLICER_SPACES.get(str(m.get("coordinateSystem", "LPS")).upper()) for m in fiducials}
    if None in spaces or len(spaces) > 1:
        raise InputError(f"{path}: point lists in several or unknown coordinate systems "
                         f"({', '.join(sorted(str(m.get('coordinateSystem')) for m in fiducials))}); "
                         "expected LPS or RAS")
    out: dict[str, np.ndarray] = {}
    for m in fiducials:
        cps = m.get("controlPoints") or []
        if not isinstance(cps, list):
            raise InputError(f"{path}: controlPoints should be a list")
        for i, cp in enumerate(cps):
            if not isinstance(cp, Mapping):
                raise InputError(f"{path}: control point {i + 1} is not an object")
            label = str(cp.get("label") or f"point_{len(out):02d}")
            if label in out:
                raise InputError(f"{path}: landmark {label!r} appears twice")
            status = str(cp.get("positionStatus", "defined")).lower()
            if status in ("missing", "undefined") or cp.get("position") is None:
                out[label] = np.full(3, np.nan)
            else:
                out[label] = _xyz(cp["position"], f"{path}: control point {label!r}")
    return _Markups(out, spaces.pop(), "LPS")  # .mrk.json came with Slicer 4.11, which saves meshes in LPS


def _read_fcsv(path: Path, text: str) -> _Markups:
    """A legacy 3D Slicer ``.fcsv`` point list (``# columns = id,x,y,z,...,label,...``)."""
    space, version = "RAS", None
    columns = ["id", "x", "y", "z", "ow", "ox", "oy", "oz", "vis", "sel", "lock", "label", "desc",
               "associatedNodeID"]
    data = []
    for ln in text.splitlines():
        t = ln.strip()
        if not t:
            continue
        if t.startswith("#"):
            key, _, value = t.lstrip("#").partition("=")
            key, value = key.strip().lower(), value.strip()
            if key == "coordinatesystem":
                if value.upper() not in _SLICER_SPACES:
                    raise InputError(f"{path}: unknown coordinate system {value!r}; expected LPS or RAS")
                space = _SLICER_SPACES[value.upper()]
            elif key == "columns":
                columns = [c.strip() for c in value.split(",")]
            elif key.startswith("markups fiducial file version"):
                version = value
            continue
        data.append(t)
    try:
        rows = list(csv.reader(data))
    except csv.Error as exc:
        raise InputError(f"{path}: not a valid .fcsv file ({exc})") from None
    try:
        ix, iy, iz = (columns.index(c) for c in ("x", "y", "z"))
    except ValueError:
        raise InputError(f"{path}: the columns line names no x, y and z columns") from None
    il = columns.index("label") if "label" in columns else None
    out: dict[str, np.ndarray] = {}
    for i, r in enumerate(rows):
        if len(r) <= max(ix, iy, iz):
            raise InputError(f"{path}: point row {i + 1} has {len(r)} fields; expected {len(columns)}")
        label = (r[il].strip() if il is not None and il < len(r) else "") or f"point_{i:02d}"
        if label in out:
            raise InputError(f"{path}: landmark {label!r} appears twice")
        out[label] = _xyz([r[ix], r[iy], r[iz]], f"{path}: point {label!r}")
    # Slicer before 4.11 saved meshes in RAS (its internal frame), later ones in LPS
    mesh_space = "LPS" if version is None or _version_at_least(version, (4, 11)) else "RAS"
    return _Markups(out, space, mesh_space)


def _version_at_least(text: str, want: tuple[int, ...]) -> bool:
    nums = [int(n) for n in re.findall(r"\d+", text)[:len(want)]]
    return bool(nums) and tuple(nums) >= want


def _read_json(path: Path, text: str, ljson: bool) -> dict[str, np.ndarray] | _Markups:
    doc = loads_json(text, path)  # a repeated name is an error here too, as in every other format
    if not isinstance(doc, Mapping):
        raise InputError(f"{path}: expected a JSON object of name -> [x, y, z]")
    if not ljson and _is_slicer_json(doc):
        return _slicer_json(doc, path)
    if ljson or "groups" in doc or (isinstance(doc.get("landmarks"), Mapping) and "points" in doc["landmarks"]):
        pts = _ljson_points(doc, path)
        names = IBUG68_NAMES if len(pts) == 68 else _point_names(len(pts))
        return dict(zip(names, pts, strict=True))
    if isinstance(doc.get("landmarks"), Mapping) and all(
            isinstance(v, (Mapping, list)) for v in doc["landmarks"].values()):
        doc = doc["landmarks"]
    return {str(k): _xyz(v, f"{path}: landmark {k!r}") for k, v in doc.items()}


def _numeric(cells: Sequence[str]) -> bool:
    try:
        [float(c) for c in cells]
    except ValueError:
        return False
    return True


def _row_kind(r: list[str]) -> str:
    if len(r) == 3 and _numeric(r):
        return "xyz"
    if len(r) >= 4 and _numeric(r[1:4]):
        return "named"
    if len(r) >= 3 and not any(_numeric([c]) for c in r):
        return "header"
    return "bad"


def _csv_rows(path: Path, text: str) -> tuple[list[list[str]], str]:
    """The data rows of a landmark CSV (no blank, comment or header rows) and its delimiter."""
    sample = text[:4096]
    delim = ";" if sample.count(";") > sample.count(",") else ","
    try:
        rows = [[c.strip() for c in r] for r in csv.reader(io.StringIO(text), delimiter=delim)]
    except csv.Error as exc:
        raise InputError(f"{path}: not a valid CSV file ({exc})") from None
    rows = [r for r in rows if any(r) and not r[0].startswith("#")]
    if rows and _row_kind(rows[0]) == "header":
        rows = rows[1:]
    return rows, delim


def names_its_points(path: str | Path) -> bool:
    """Whether a landmark file names its points; False only for a CSV file of ``x,y,z`` rows.

    A file that cannot be read counts as naming its points only when it is not a CSV file
    (reading it reports the problem).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "lm.csv")
    >>> _ = open(p, "w").write("x,y,z\\n0,0,13.1\\n1,2,3\\n")
    >>> names_its_points(p)
    False
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".fcsv", ".json"):  # 3D Slicer markups with generic labels (F-1, F-2, ...) do not
        try:
            text = path.read_bytes().decode("utf-8-sig")
            got = _read_fcsv(path, text) if suffix == ".fcsv" else _read_json(path, text, ljson=False)
        except (OSError, UnicodeDecodeError, InputError, RecursionError):
            return True
        return not (isinstance(got, _Markups) and got.points and all(_UNNAMED.fullmatch(k) for k in got.points))
    if suffix != ".csv":
        return True
    try:
        rows, _ = _csv_rows(path, path.read_bytes().decode("utf-8-sig"))
    except (OSError, UnicodeDecodeError, InputError):
        return False
    return bool(rows) and _row_kind(rows[0]) == "named"


def _read_csv(path: Path, text: str, names: Sequence[str] | None) -> dict[str, np.ndarray]:
    rows, delim = _csv_rows(path, text)
    if not rows:
        raise InputError(f"{path}: no landmark rows")
    kind = _row_kind(rows[0])
    if kind not in ("xyz", "named"):
        raise InputError(f"{path}: row 1 should be name,x,y,z or x,y,z, got {delim.join(rows[0])!r:.60}")
    out: dict[str, np.ndarray] = {}
    for i, r in enumerate(rows):
        if _row_kind(r) != kind:
            want = "name,x,y,z" if kind == "named" else "x,y,z"
            raise InputError(f"{path}: row {i + 1} should be {want} like the first, got {delim.join(r)!r:.60}")
        if kind == "named":
            if r[0] in out:
                raise InputError(f"{path}: landmark {r[0]!r} appears twice")
            out[r[0]] = _xyz(r[1:4], f"{path}: landmark {r[0]!r}")
        else:
            out[str(i)] = _xyz(r, f"{path}: row {i + 1}")
    if kind == "named":
        if names is not None:
            raise InputError(f"landmark names were given (--landmark-names, API names=) but {path} names its "
                              "landmarks already")
        return out
    pts = list(out.values())
    keys = _point_names(len(pts)) if names is None else _given_names(names, len(pts), path, "points")
    return dict(zip(keys, pts, strict=True))


def _read_pp(path: Path, text: str) -> dict[str, np.ndarray]:
    root = parse_xml(text, path, "MeshLab .pp XML")
    out: dict[str, np.ndarray] = {}
    pts = root.iter("point")
    for i, p in enumerate(pts):
        if p.get("active", "1").strip() == "0":
            continue
        name = p.get("name") or f"point_{i:02d}"
        if name in out:
            raise InputError(f"{path}: landmark {name!r} appears twice")
        out[name] = _xyz([p.get("x"), p.get("y"), p.get("z")], f"{path}: point {name!r}")
    return out


def _read_lm3(path: Path, text: str) -> dict[str, np.ndarray]:
    """Bosphorus ``.lm3``: header, optional ``*`` information block, ``N landmarks:``, label / x y z pairs."""
    lines = [ln.strip() for ln in text.splitlines()]
    start = None
    for i, ln in enumerate(lines[1:], start=1):
        if ln == "*":  # an information block, up to the next empty line
            j = next((k for k in range(i + 1, len(lines)) if not lines[k]), len(lines))
            lines[i:j] = [""] * (j - i)
            continue
        m = re.fullmatch(r"(\d+)\s+landmarks?\s*:?", ln, re.IGNORECASE)
        if m:
            start, count = i + 1, int(m.group(1))
            break
    if start is None:
        raise InputError(f"{path}: not a Bosphorus .lm3 file (no 'N landmarks:' line)")
    body = [ln for ln in lines[start:] if ln]
    if len(body) < 2 * count:
        raise InputError(f"{path}: says {count} landmarks but holds {len(body) // 2}")
    out: dict[str, np.ndarray] = {}
    for label, xyz in zip(body[0:2 * count:2], body[1:2 * count:2], strict=True):
        if label in out:
            raise InputError(f"{path}: landmark {label!r} appears twice")
        out[label] = _xyz(xyz.split(), f"{path}: point {label!r}")
    return out


def _read_pts(path: Path, text: str) -> dict[str, np.ndarray]:
    """iBUG ``.pts``: ``version: 1``, ``n_points: N``, ``{``, one ``x y z`` row per point, ``}``.

    68 points are named ``ibug_00`` .. ``ibug_67`` (the iBUG-300W order), other counts ``point_NN``.
    2D files (two columns, image pixels) are refused: a 3D fit needs 3D points.
    """
    m = re.search(r"n_points\s*:\s*(\d+)\s*\{(.*?)\}", text, re.DOTALL)
    if m is None:
        raise InputError(f"{path}: not an iBUG .pts file (no 'n_points: N' followed by a {{ ... }} block)")
    count = int(m.group(1))
    rows = [ln.split() for ln in m.group(2).splitlines() if ln.strip()]
    if len(rows) != count:
        raise InputError(f"{path}: says {count} points but holds {len(rows)}")
    if rows and all(len(r) == 2 for r in rows):
        raise InputError(f"{path}: 2D .pts (image pixels); 3D landmarks (x y z per row, mm) are needed")
    pts = [_xyz(r, f"{path}: point {i}") for i, r in enumerate(rows)]
    names = IBUG68_NAMES if count == 68 else _point_names(count)
    return dict(zip(names, pts, strict=True))


def read_landmarks(path: str | Path, *, units: Units | None = None,
                   names: Sequence[str] | None = None, space: str | None = None) -> dict[str, np.ndarray]:
    """Read named 3D landmarks.

    Parameters
    ----------
    path : str or Path
        ``.json``, ``.csv``, ``.pp`` (MeshLab), ``.ljson`` (menpo), ``.lm3`` (Bosphorus), ``.pts``
        (iBUG, 3D: 68 points are ``ibug_00`` .. ``ibug_67``), or 3D Slicer markups (``.mrk.json``, ``.fcsv``).
    units : {'mm', 'cm', 'm'} or None
        Units of the file; positions are returned in mm. ``None``: mm.
    names : sequence of str, optional
        Names for the rows of a CSV file without names (default ``point_00``, ...), or
        for the control points of a 3D Slicer file (replacing its labels), in file order.
    space : {'LPS', 'RAS'} or None
        Coordinate system of the scan the landmarks belong to (:attr:`Scan.space`). 3D
        Slicer markups in the other system are converted (x and y negated); ``None``: the
        system Slicer saved meshes in when it wrote the file (LPS since 4.11, RAS before).
        Other formats carry no coordinate system and are returned as stored.

    Returns
    -------
    dict of str to (3,) float64
        Position per name, mm, in file order. Missing points (NaN) are kept: use
        :func:`validate_landmarks` to drop them and check the names.

    Raises
    ------
    InputError
        Missing file, unknown extension, malformed content, duplicate names, no points.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "lm.csv")
    >>> _ = open(p, "w").write("name,x,y,z\\npronasale,0,0,13.1\\n")
    >>> read_landmarks(p, units="cm")["pronasale"].tolist()
    [0.0, 0.0, 131.0]
    """
    path = Path(path)
    scale = check_units(units)
    suffix = path.suffix.lower()
    if suffix not in LANDMARK_SUFFIXES:
        raise InputError(f"{path}: unknown landmark format {suffix or '(no extension)'!r}; "
                         f"expected one of {', '.join(LANDMARK_SUFFIXES)}")
    if not path.is_file():
        raise InputError(f"no such file: {path}")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (binary content)") from None
    if not text.strip():
        raise InputError(f"{path}: empty landmark file")
    check_space(space)
    if suffix in (".json", ".ljson"):
        got = _read_json(path, text, ljson=suffix == ".ljson")
    elif suffix == ".csv":
        got = _read_csv(path, text, names)
    elif suffix == ".fcsv":
        got = _read_fcsv(path, text)
    elif suffix == ".lm3":
        got = _read_lm3(path, text)
    elif suffix == ".pts":
        got = _read_pts(path, text)
    else:
        got = _read_pp(path, text)
    if isinstance(got, _Markups):
        lms = _slicer_points(got, path, names, space)
    elif names is not None and suffix != ".csv":
        raise InputError(f"landmark names (--landmark-names, API names=) are only for CSV files without "
                         f"names and for 3D Slicer markups; {path} is a {suffix} file")
    else:
        lms = got
    if not lms:
        raise InputError(f"{path}: no landmarks in file")
    out = {k: v * scale for k, v in lms.items()}
    pts = np.vstack(list(out.values()))
    ok = np.isfinite(pts).all(axis=1)
    if ok.sum() >= 2:
        span = float(np.linalg.norm(pts[ok].max(0) - pts[ok].min(0)))
        if units is None and (0 < span < 15.0 or span > 1500.0):
            warn(f"{path}: landmarks span {span:.4g} mm when read as mm, implausible for a face; "
                 "pass units='mm', 'cm' or 'm' to say which unit the file uses", UnitsWarning)
    log.info("read %d landmarks from %s", len(out), path)
    return out


def _slicer_points(m: _Markups, path: Path, names: Sequence[str] | None,
                   space: str | None) -> dict[str, np.ndarray]:
    """The points of a Slicer file in the scan's coordinate system, renamed by ``names``."""
    target = space or m.mesh_space
    flip = np.array([-1.0, -1.0, 1.0]) if m.space != target else np.ones(3)
    if m.space != target:
        log.info("%s: 3D Slicer markups in %s, converted to the scan's %s", path, m.space, target)
    pts = [v * flip for v in m.points.values()]
    keys = list(m.points) if names is None else _given_names(names, len(pts), path, "control points")
    return dict(zip(keys, pts, strict=True))


def _given_names(names: Sequence[str], count: int, path: Path, what: str) -> list[str]:
    """The names the caller gave for a file's ``count`` unnamed points, checked."""
    keys = [str(n) for n in names]
    if len(keys) != count:
        raise InputError(f"{len(keys)} landmark names given (--landmark-names, API names=) but {path} has "
                         f"{count} {what}")
    if len(set(keys)) != len(keys):
        raise InputError(f"the landmark names given (--landmark-names, API names=) repeat a name: {keys}")
    return keys


def validate_landmarks(lms: Mapping[str, object], *,
                       allowed: Sequence[str] | Literal["prototype"] | None = "prototype",
                       min_count: int = 3) -> dict[str, np.ndarray]:
    """Check landmark names and drop missing points.

    Parameters
    ----------
    lms : dict of str to (3,) float
        Landmark positions, mm.
    allowed : sequence of str, 'prototype' or None
        Accepted names: ``'prototype'`` (default) is
        :data:`anatoface.prototype.landmarks.LANDMARK_NAMES`, the 23 prototype
        landmarks; ``None`` accepts any name.
    min_count : int
        Fewest usable (finite) landmarks.

    Returns
    -------
    dict of str to (3,) float64
        The finite landmarks, in input order.

    Raises
    ------
    InputError
        Unknown names (listing them and the allowed ones), malformed positions,
        or fewer than ``min_count`` usable landmarks.

    Examples
    --------
    >>> lm = {"pronasale": [0, 0, 131], "nasion": [0, 30, 110], "gnathion": [0, -80, 95],
    ...       "glabella": [np.nan, 0, 0]}
    >>> sorted(validate_landmarks(lm))  # doctest: +SKIP
    ['gnathion', 'nasion', 'pronasale']
    """
    if not isinstance(min_count, (int, np.integer)) or min_count < 0:
        raise InputError(f"`min_count` should be a non-negative integer, got {min_count!r}")
    if not isinstance(lms, Mapping):
        raise InputError(f"landmarks should be a dict of name -> (3,) position, got {type(lms).__name__}")
    if isinstance(allowed, str) and allowed == "prototype":
        allowed = LANDMARK_NAMES
    elif isinstance(allowed, str):
        raise InputError(f"`allowed` should be a sequence of names, 'prototype' or None, got {allowed!r}")
    if allowed is not None:
        allowed_set = set(allowed)
        unknown = [str(k) for k in lms if k not in allowed_set]
        if unknown and all(_UNNAMED.fullmatch(k) for k in unknown) and len(unknown) == len(lms):
            raise InputError(f"the landmark file does not name its {len(unknown)} points: put a name before "
                             "each row (name,x,y,z) or label each point (3D Slicer), or pass the names in file "
                             f"order (CLI --landmark-names a,b,..; API names=[...]) from: {', '.join(allowed)}")
        if unknown:
            raise InputError(f"unknown landmark names [{capped(unknown)}]; allowed: {', '.join(allowed)}")
    out: dict[str, np.ndarray] = {}
    dropped = []
    for k, v in lms.items():
        try:
            p = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"landmark {k!r} is not a numeric (3,) position") from None
        if p.shape != (3,):
            raise InputError(f"landmark {k!r} should have shape (3,), shape is {p.shape}")
        if np.isfinite(p).all():
            out[str(k)] = p
        else:
            dropped.append(str(k))
    if dropped:
        warn(f"dropped {len(dropped)} landmark(s) with NaN/inf positions: {', '.join(dropped)}",
             ScanWarning)
    if len(out) < min_count:
        raise InputError(f"{len(out)} usable landmarks ({', '.join(out) or 'none'}); need at least {min_count}")
    return out


def ibug68_to_prototype(points: Mapping[str, object] | np.ndarray) -> dict[str, np.ndarray]:
    """Map iBUG-300W 68-point landmarks to the prototype landmarks whose definitions agree.

    Parameters
    ----------
    points : (68, 3) float, or dict with keys ``ibug_00`` .. ``ibug_67``
        iBUG-68 positions, mm (points 0-16 the jaw from the subject's right to left,
        36-41 the subject's right eye). A dict may hold a subset of the points.

    Returns
    -------
    dict of str to (3,) float64
        ``exocanthion_R/L``, ``endocanthion_R/L``, ``pronasale``, ``subnasale``,
        ``cheilion_R/L``, ``labiale_superius/inferius``, ``nasion``, ``gnathion``
        (those whose source point is NaN or absent are left out).

    Raises
    ------
    InputError
        Not 68 points, or a dict with none of the mapped ``ibug_NN`` keys.

    References
    ----------
    Sagonas et al., "300 Faces in-the-Wild Challenge", ICCV Workshops 2013,
    doi:10.1109/ICCVW.2013.59.
    """
    if isinstance(points, Mapping):
        present = [i for i in IBUG68_TO_PROTOTYPE.values() if f"ibug_{i:02d}" in points]
        if not present:
            need = sorted(f"ibug_{i:02d}" for i in IBUG68_TO_PROTOTYPE.values())
            raise InputError(f"iBUG-68 landmarks lack all of the mapped points {need}")
        get = {i: np.asarray(points[f"ibug_{i:02d}"], dtype=np.float64) for i in present}
    else:
        arr = np.asarray(points, dtype=np.float64)
        if arr.shape != (68, 3):
            raise InputError(f"iBUG-68 points should have shape (68, 3), shape is {arr.shape}")
        get = {i: arr[i] for i in IBUG68_TO_PROTOTYPE.values()}
    out = {}
    for name, i in IBUG68_TO_PROTOTYPE.items():
        if i not in get:
            continue
        p = get[i]
        if p.shape != (3,):
            raise InputError(f"ibug_{i:02d} should have shape (3,), shape is {p.shape}")
        if np.isfinite(p).all():
            out[name] = p.copy()
    return out


def bosphorus_to_prototype(points: Mapping[str, object]) -> dict[str, np.ndarray]:
    """Map Bosphorus landmarks (``.lm3`` labels) to the prototype landmarks whose definitions agree.

    The Bosphorus labels say "left" and "right" without saying whose, so the sides are settled
    from the points: the subject's left is the side for which (left − right) × up points out of
    the face (towards the nose tip), as it does in any right-handed frame. A set without a
    left/right pair of eye or mouth corners, or without the nose tip, keeps the labels' sides.

    Parameters
    ----------
    points : dict of str to (3,) float
        Positions by Bosphorus label (:data:`BOSPHORUS_LABELS`), mm.

    Returns
    -------
    dict of str to (3,) float64
        The mapped points (:data:`BOSPHORUS_TO_PROTOTYPE`) by prototype name; NaN points are left out.

    Raises
    ------
    InputError
        None of the mapped labels is present.

    References
    ----------
    Savran, A. et al. (2008). Bosphorus Database for 3D Face Analysis. BIOID 2008, LNCS 5372,
    47–56. doi:10.1007/978-3-540-89991-4_6
    """
    get = {k: np.asarray(v, dtype=np.float64) for k, v in points.items()
           if k in BOSPHORUS_TO_PROTOTYPE and np.isfinite(np.asarray(v, dtype=np.float64)).all()}
    if not get:
        raise InputError(f"Bosphorus landmarks lack all of the mapped points {sorted(BOSPHORUS_TO_PROTOTYPE)}")
    out = {BOSPHORUS_TO_PROTOTYPE[k]: v.copy() for k, v in get.items()}
    pairs = [(f"{a}_L", f"{a}_R") for a in ("exocanthion", "endocanthion", "cheilion", "alare")]
    have = [(lft, rgt) for lft, rgt in pairs if lft in out and rgt in out]
    eyes = [n for n in ("exocanthion_L", "exocanthion_R", "endocanthion_L", "endocanthion_R") if n in out]
    mouth = [n for n in ("cheilion_L", "cheilion_R", "labiale_superius", "labiale_inferius") if n in out]
    if have and eyes and mouth and "pronasale" in out:
        across = np.mean([out[lft] - out[rgt] for lft, rgt in have], axis=0)
        up = np.mean([out[n] for n in eyes], axis=0) - np.mean([out[n] for n in mouth], axis=0)
        centre = np.mean([out[n] for n in eyes + mouth], axis=0)
        if float(np.dot(np.cross(across, up), out["pronasale"] - centre)) < 0:
            log.info("Bosphorus landmarks: the labels' left is the subject's right here; sides swapped")
            out = {(n[:-2] + ("_R" if n.endswith("_L") else "_L")) if n.endswith(("_L", "_R")) else n: v
                   for n, v in out.items()}
    return out


def load_landmarks_for_fit(path: str | Path, *, units: Units | None = None,
                           names: Sequence[str] | None = None,
                           min_count: int = 3, space: str | None = None) -> dict[str, np.ndarray]:
    """Read landmarks and return validated prototype-named positions (mm).

    iBUG-68 sets (menpo ``.ljson``, or files whose names are all ``ibug_NN``) are converted with
    :func:`ibug68_to_prototype`, Bosphorus sets (``.lm3``, or names that are all Bosphorus labels) with
    :func:`bosphorus_to_prototype`; everything else must use prototype names.

    Parameters
    ----------
    path : str or Path
    units : {'mm', 'cm', 'm'} or None
    names : sequence of str, optional
        Names for a CSV file without names, or for a 3D Slicer file's control points.
    min_count : int
    space : {'LPS', 'RAS'} or None
        The scan's coordinate system, for 3D Slicer markups (:func:`read_landmarks`).

    Returns
    -------
    dict of str to (3,) float64

    Raises
    ------
    InputError
        As :func:`read_landmarks` and :func:`validate_landmarks`.
    """
    lms = read_landmarks(path, units=units, names=names, space=space)
    if lms and set(lms) <= set(IBUG68_NAMES):
        log.info("%s: iBUG-68 landmarks, converted to %d prototype landmarks", path, len(IBUG68_TO_PROTOTYPE))
        lms = ibug68_to_prototype(lms)
    elif lms and set(lms) <= set(BOSPHORUS_LABELS):
        lms = bosphorus_to_prototype(lms)
        log.info("%s: Bosphorus landmarks, %d of them prototype landmarks", path, len(lms))
    return validate_landmarks(lms, min_count=min_count)


def _positions(landmarks: Mapping[str, object]) -> list[tuple[str, np.ndarray]]:
    """``landmarks`` checked: (name, (3,) float64) pairs in order."""
    if not isinstance(landmarks, Mapping):
        raise InputError(f"`landmarks` should be a dict of name -> (3,) position, got {type(landmarks).__name__}")
    out = []
    for k, v in landmarks.items():
        p = np.asarray(v, dtype=np.float64)
        if p.shape != (3,):
            raise InputError(f"landmark {k!r} should have shape (3,), shape is {p.shape}")
        out.append((str(k), p))
    return out


def write_landmarks_json(path: str | Path, landmarks: Mapping[str, object]) -> Path:
    """Write ``{"name": [x, y, z]}`` JSON (mm), atomically.

    Parameters
    ----------
    path : str or Path
    landmarks : dict of str to (3,) float
        NaN coordinates are written as ``null`` (read back as NaN).

    Returns
    -------
    Path
    """
    path = Path(path)
    doc = {k: [float(c) if np.isfinite(c) else None for c in p] for k, p in _positions(landmarks)}
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")
    return path


def write_landmarks_pts(path: str | Path, points: object) -> Path:
    """Write 3D points as an iBUG ``.pts`` file (``version: 1``, ``n_points``, ``{ x y z ... }``), atomically.

    Parameters
    ----------
    path : str or Path
    points : (N, 3) array_like, mm
        In order (for the iBUG-68 set, the iBUG-300W order: :func:`read_landmarks` reads 68 points back
        as ``ibug_00`` .. ``ibug_67``).

    Returns
    -------
    Path
    """
    path = Path(path)
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.isfinite(p).all():
        raise InputError(f"points should be a finite (N, 3) array, shape is {p.shape}")
    rows = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in p.tolist())
    atomic_write_text(path, f"version: 1\nn_points: {len(p)}\n{{\n{rows}}}\n")
    return path


def write_landmarks_csv(path: str | Path, landmarks: Mapping[str, object]) -> Path:
    """Write ``name,x,y,z`` CSV with a header (mm, full float precision), atomically."""
    path = Path(path)
    pts = _positions(landmarks)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["name", "x", "y", "z"])
    for k, p in pts:
        w.writerow([k] + [repr(float(c)) for c in p])
    atomic_write_text(path, buf.getvalue())
    return path


#: the markups JSON schema 3D Slicer's point lists follow
SLICER_MARKUPS_SCHEMA = ("https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/"
                         "Resources/Schema/markups-schema-v1.0.3.json#")


def write_landmarks_slicer(path: str | Path, landmarks: Mapping[str, object], *, space: str | None = None) -> Path:
    """Write a 3D Slicer point list (``.mrk.json``), atomically.

    Parameters
    ----------
    path : str or Path
    landmarks : dict of str to (3,) float
        Positions in the scan's coordinates (as the rest of anatoface uses them); NaN
        points are written as not placed (``positionStatus: "missing"``).
    space : {'LPS', 'RAS'} or None
        The scan's coordinate system (:attr:`anatoface.io.Scan.space`), written as the
        file's ``coordinateSystem`` so that Slicer shows the points on the scan. ``None``:
        LPS, the system Slicer takes a mesh file without a ``SPACE=`` tag to be in.

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "face.mrk.json")
    >>> _ = write_landmarks_slicer(p, {"pronasale": [1.0, 2.0, 3.0]}, space="RAS")
    >>> read_landmarks(p, space="RAS")["pronasale"].tolist()
    [1.0, 2.0, 3.0]
    """
    path = Path(path)
    check_space(space)
    points = []
    for i, (k, p) in enumerate(_positions(landmarks)):
        placed = bool(np.isfinite(p).all())
        points.append({"id": str(i + 1), "label": str(k),
                       "position": [float(c) for c in p] if placed else [0.0, 0.0, 0.0],
                       "positionStatus": "defined" if placed else "missing"})
    doc = {"@schema": SLICER_MARKUPS_SCHEMA,
           "markups": [{"type": "Fiducial", "coordinateSystem": space or "LPS", "coordinateUnits": "mm",
                        "controlPoints": points}]}
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")
    return path


def write_landmarks_pp(path: str | Path, landmarks: Mapping[str, object], *, mesh_name: str = "") -> Path:
    """Write a MeshLab picked-points file (``.pp``), atomically.

    MeshLab's *Edit > PickPoints* loads it onto the mesh named in ``DataFileName``.

    Parameters
    ----------
    path : str or Path
    landmarks : dict of str to (3,) float
        Positions (mm, the mesh's coordinates); NaN points are written inactive (``active="0"``).
    mesh_name : str
        File name of the mesh the points belong to (``DataFileName``).

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "face.pp")
    >>> _ = write_landmarks_pp(p, {"pronasale": [1.0, 2.0, 3.0]}, mesh_name="skin.ply")
    >>> read_landmarks(p)["pronasale"].tolist()
    [1.0, 2.0, 3.0]
    """
    from xml.sax.saxutils import quoteattr  # (LAZY) it imports urllib.request and http

    path = Path(path)
    pts = _positions(landmarks)
    lines = ["<!DOCTYPE PickedPoints>", "<PickedPoints>", " <DocumentData>", '  <User name="anatoface"/>',
             f"  <DataFileName name={quoteattr(str(mesh_name))}/>", '  <templateName name=""/>', " </DocumentData>"]
    for name, p in pts:
        ok = bool(np.isfinite(p).all())
        x, y, z = (repr(float(c)) for c in (p if ok else np.zeros(3)))
        lines.append(f' <point x="{x}" y="{y}" z="{z}" active="{int(ok)}" name={quoteattr(name)}/>')
    lines.append("</PickedPoints>")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def write_landmarks_fcsv(path: str | Path, landmarks: Mapping[str, object], *, space: str | None = None) -> Path:
    """Write a 3D Slicer markups fiducial file (``.fcsv``, version 4.11), atomically.

    The legacy point-list format, which SlicerMorph's tools (GPA, auto-landmarking) and older
    Slicer versions read; ``.mrk.json`` (:func:`write_landmarks_slicer`) is Slicer 5's own.

    Parameters
    ----------
    path : str or Path
    landmarks : dict of str to (3,) float
        Positions in the scan's coordinates (mm); NaN points are written invisible at 0, 0, 0.
    space : {'LPS', 'RAS'} or None
        The coordinate system written in the ``# CoordinateSystem`` line (``None``: LPS).

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "face.fcsv")
    >>> _ = write_landmarks_fcsv(p, {"pronasale": [1.0, 2.0, 3.0]}, space="RAS")
    >>> read_landmarks(p, space="RAS")["pronasale"].tolist()
    [1.0, 2.0, 3.0]
    """
    path = Path(path)
    check_space(space)
    pts = _positions(landmarks)
    buf = io.StringIO()
    buf.write("# Markups fiducial file version = 4.11\n"
              f"# CoordinateSystem = {space or 'LPS'}\n"
              "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n")
    w = csv.writer(buf, lineterminator="\n")
    for i, (name, p) in enumerate(pts):
        ok = bool(np.isfinite(p).all())
        xyz = [repr(float(c)) for c in (p if ok else np.zeros(3))]
        w.writerow([f"vtkMRMLMarkupsFiducialNode_{i}", *xyz, 0, 0, 0, 1, int(ok), 1, 1, name, "", ""])
    atomic_write_text(path, buf.getvalue())
    return path
