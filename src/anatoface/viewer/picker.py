"""Landmark picking page: place the prototype's 23 landmarks on a scan by clicking (three.js, offline).

``reconstruct`` wants landmarks; most scans come without them. The page written here shows
the scan (textured where it has a texture), lists the 23 prototype landmarks with their
anthropometric definitions, and places the selected landmark where the user clicks on the
surface. It can start from a file of landmarks (to correct them) or from a landmark-free fit
(:func:`guess_landmarks`: the pose search and the skin fit without landmarks, whose landmark
vertices are good first guesses). A button downloads the placed landmarks as
``landmarks.json`` in the scan file's units, ready for ``anatoface reconstruct SCAN -l``.

For tests and scripting the page defines ``window.__anatoface_picker`` with ``ready``,
``select(name)``, ``pickAt(x, y)`` (canvas coordinates in [0, 1], origin top left; returns the
placed point or null), ``remove(name)``, ``landmarks()`` (scan-file units), ``json()``,
``view(name)`` and ``errors``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from ..detect import detect_scan
from ..errors import InputError
from ..fsutil import atomic_write_text
from ..io import read_scan
from ..io.landmarks import SLICER_MARKUPS_SCHEMA, load_landmarks_for_fit
from ..io.scans import check_space, check_units
from ..prototype import load_prototype
from ..prototype.landmarks import LANDMARK_NAMES
from ..reconstruct import reconstruct
from .html import _f32, _indices, _scan_payload, html_page
from .scene import ScanMesh

log = logging.getLogger(__name__)

#: scan meshes up to this many vertices are shown as meshes (shaded, so that features can be seen and
#: clicked); larger ones as a point subset like the viewer's
MAX_MESH_VERTICES = 2_000_000

#: one-line anthropometric definitions (after Farkas 1994) of the prototype landmarks, as shown on the page;
#: ``_R``/``_L`` are the subject's right/left
LANDMARK_DEFINITIONS: dict[str, str] = {
    "glabella": "most prominent midline point between the eyebrows",
    "nasion": "deepest midline point of the nasal root, between the eyes",
    "pronasale": "most anterior point of the nose tip",
    "subnasale": "midline point where the columella meets the upper lip",
    "alare_R": "most lateral point of the subject's right nasal ala (wing)",
    "alare_L": "most lateral point of the subject's left nasal ala (wing)",
    "endocanthion_R": "inner corner of the subject's right eye",
    "endocanthion_L": "inner corner of the subject's left eye",
    "exocanthion_R": "outer corner of the subject's right eye",
    "exocanthion_L": "outer corner of the subject's left eye",
    "orbitale_R": "lowest point of the lower orbital margin, below the subject's right eye",
    "orbitale_L": "lowest point of the lower orbital margin, below the subject's left eye",
    "labiale_superius": "midpoint of the upper lip's vermilion border",
    "labiale_inferius": "midpoint of the lower lip's vermilion border",
    "cheilion_R": "corner of the mouth, subject's right",
    "cheilion_L": "corner of the mouth, subject's left",
    "sublabiale": "deepest midline point of the fold between lower lip and chin",
    "pogonion": "most anterior midline point of the chin",
    "gnathion": "lowest anterior midline point of the chin, between pogonion and menton",
    "zygion_R": "most lateral point of the subject's right cheekbone (zygomatic arch), in front of the ear",
    "zygion_L": "most lateral point of the subject's left cheekbone (zygomatic arch), in front of the ear",
    "gonion_R": "most lateral point of the subject's right jaw angle",
    "gonion_L": "most lateral point of the subject's left jaw angle",
}


def scan_frame(vertices: np.ndarray, rotation: np.ndarray | None = None) -> dict[str, Any]:
    """Camera frame of a scan: centre and radius of its bounding box, facing and up directions.

    Parameters
    ----------
    vertices : (N, 3) float64, mm
    rotation : (3, 3) float64, optional
        Rotation from the prototype's frame (y up, facing +z) to the scan's, e.g. from a
        landmark-free fit; default identity (the scan is assumed in the prototype's frame).

    Returns
    -------
    dict
        ``centre`` (3,), ``forward`` (3,), ``up`` (3,) and ``radius`` (mm), as lists.
    """
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    return {"centre": ((lo + hi) / 2).tolist(), "forward": (r @ [0.0, 0.0, 1.0]).tolist(),
            "up": (r @ [0.0, 1.0, 0.0]).tolist(), "radius": max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)}


def _checked_landmarks(landmarks: dict[str, Any] | None) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for name, p in (landmarks or {}).items():
        if name not in LANDMARK_NAMES:
            raise InputError(f"unknown landmark name {name!r}; the prototype's are {', '.join(LANDMARK_NAMES)}")
        a = np.asarray(p, dtype=np.float64).reshape(-1)
        if a.shape != (3,):
            raise InputError(f"landmark {name}: expected 3 coordinates, got {a.size}")
        if np.isfinite(a).all():
            out[name] = a.tolist()
    return out


def reference_payload() -> dict[str, Any]:
    """The prototype's coarse skin and its 23 landmarks, for the page's "where is it" inset.

    Returns
    -------
    dict
        ``positions`` / ``indices`` (base64 typed arrays of the coarse level, mm, prototype
        frame: y up, facing +z), ``n``, ``landmarks`` (name → [x, y, z], mm).
    """
    proto = load_prototype()
    coarse = proto.coarse
    lm = proto.landmark_positions(list(LANDMARK_NAMES))
    out: dict[str, Any] = {"positions": _f32(coarse.vertices), "n": int(len(coarse.vertices))}
    out.update(_indices(coarse.faces, len(coarse.vertices)))
    out["landmarks"] = {name: p.tolist() for name, p in zip(LANDMARK_NAMES, lm, strict=True)}
    return out


def picker_data(scan: ScanMesh, *, start: dict[str, Any] | None = None, guesses: dict[str, Any] | None = None,
                detected: dict[str, Any] | None = None, rotation: np.ndarray | None = None, file_scale: float = 1.0, title: str = "scan",
                reference: bool = True, select: str | None = None, space: str | None = None) -> dict[str, Any]:
    """The data block of the picking page.

    Parameters
    ----------
    scan : ScanMesh
        In mm.
    start : dict of str to (3,) array_like, mm, optional
        Landmarks given by the user (shown as placed).
    guesses : dict of str to (3,) array_like, mm, optional
        First guesses (shown as guesses until the user places them); ``start`` wins.
    detected : dict of str to (3,) array_like, mm, optional
        Landmarks detected on the scan's image (:mod:`anatoface.detect`), shown in their own
        colour until the user places them; ``start`` wins, and they win over ``guesses``.
    rotation : (3, 3) float64, optional
        Prototype-to-scan rotation for the initial view (see :func:`scan_frame`).
    file_scale : float
        Millimetres per unit of the scan file; the page exports landmarks divided by it.
    title : str
    reference : bool
        Include the prototype inset that shows where the selected landmark is
        (:func:`reference_payload`).
    select : str, optional
        Landmark selected when the page opens (default: the first one not placed).
    space : {'LPS', 'RAS'} or None
        The scan file's coordinate system (:attr:`anatoface.io.Scan.space`), written into
        the page's 3D Slicer export (``None``: LPS, as Slicer reads an untagged mesh).

    Returns
    -------
    dict
    """
    check_space(space)
    if select is not None and select not in LANDMARK_NAMES:
        raise InputError(f"unknown landmark name {select!r}; the prototype's are {', '.join(LANDMARK_NAMES)}")
    start_mm = _checked_landmarks(start)
    detected_mm = {k: v for k, v in _checked_landmarks(detected).items() if k not in start_mm}
    guess_mm = {k: v for k, v in _checked_landmarks(guesses).items() if k not in start_mm and k not in detected_mm}
    return {
        "title": title,
        "scan": _scan_payload(scan, np.random.default_rng(0), max_mesh_vertices=MAX_MESH_VERTICES,
                              light=(np.eye(3) if rotation is None else np.asarray(rotation)) @ [0.0, 0.45, 1.0]),
        "frame": scan_frame(scan.vertices, rotation),
        "names": list(LANDMARK_NAMES),
        "definitions": LANDMARK_DEFINITIONS,
        "placed": start_mm,
        "guesses": guess_mm,
        "detected": detected_mm,
        "file_scale": float(file_scale),
        "space": space or "LPS",
        "slicer_schema": SLICER_MARKUPS_SCHEMA,
        "reference": reference_payload() if reference else None,
        "select": select,
    }


def build_picker_page(scan: ScanMesh, **kwargs: Any) -> str:
    """The landmark picking page as one HTML string (no external resources).

    Parameters
    ----------
    scan : ScanMesh
        In mm.
    **kwargs
        As :func:`picker_data`.

    Returns
    -------
    str
    """
    data = picker_data(scan, **kwargs)
    return html_page(data, title=f"landmarks: {data['title']}", script="picker.js",
                     hint="click: place the selected landmark · drag: rotate · right-drag: pan · wheel: zoom")


def guess_landmarks(scan: Any, *, progress: Any = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """First guesses of the 23 landmarks from a landmark-free fit of the prototype.

    Parameters
    ----------
    scan : Scan
        In mm, in any pose (the fit searches it).
    progress : callable, optional
        ``progress(stage, iteration, cap, info)``, as for :func:`anatoface.reconstruct`.

    Returns
    -------
    landmarks : dict of str to (3,) float64, mm
        The fitted skin's landmark vertices.
    rotation : (3, 3) float64
        Rotation of the fit's similarity (prototype frame to scan frame).

    Raises
    ------
    InputError, FitError
        As :func:`anatoface.reconstruct` without landmarks.
    """
    rec = reconstruct(scan, None, adapt_layers=False, progress=progress)
    proto = load_prototype()
    lm = {name: np.asarray(rec.vertices[i], dtype=np.float64) for name, i in proto.landmarks.items()}
    a = np.asarray(rec.transform, dtype=np.float64)[:3, :3]
    u, _, vt = np.linalg.svd(a)
    return lm, u @ vt


def write_picker_page(scan_path: str | Path, out: str | Path, *, units: str | None = None,
                      start: str | Path | None = None, landmark_names: list[str] | None = None,
                      guess: bool = False, select: str | None = None, progress: Any = None,
                      detect: bool = False) -> tuple[Path, int, int]:
    """Write the landmark picking page for a scan file (atomically).

    Parameters
    ----------
    scan_path : path
        The scan (any format :func:`anatoface.io.read_scan` reads).
    out : path
        The ``.html`` page to write.
    units : {'mm', 'cm', 'm'}, optional
        Units of the scan file (and of ``start``); the page exports landmarks in them.
    start : path, optional
        A landmark file to start from (any format :func:`anatoface.io.read_landmarks` reads,
        prototype names or iBUG-68).
    landmark_names : list of str, optional
        Names of the rows of a ``start`` CSV without names, in file order.
    guess : bool
        Fill the landmarks ``start`` lacks with the guesses of :func:`guess_landmarks`.
    select : str, optional
        Landmark selected when the page opens.
    progress : callable, optional
        Progress of the landmark-free fit (see :func:`guess_landmarks`).
    detect : bool
        Fill the landmarks ``start`` lacks with ones detected on the scan's image
        (:func:`anatoface.detect.detect_scan`; then ``guess`` fills the rest).

    Returns
    -------
    page : Path
    n_start, n_guessed : int
        Landmarks taken from ``start``, and detected or guessed.

    Raises
    ------
    InputError
        Unreadable scan or landmark file, unknown landmark names, wrong units.
    DetectionError
        With ``detect``: no face found on the scan, or the ``anatoface[detect]`` extra missing.
    """
    from .scene import as_scan_mesh

    scan_path, out = Path(scan_path), Path(out)
    check_units(units)
    scan = read_scan(scan_path, units=units)
    units = scan.units  # --units, else the unit the scan file states
    scale = check_units(units)
    mesh = as_scan_mesh(scan)
    first = load_landmarks_for_fit(start, units=units, names=landmark_names, min_count=0,
                                   space=scan.space) if start is not None else {}
    guesses: dict[str, np.ndarray] = {}
    detected: dict[str, np.ndarray] = {}
    rotation = None
    if detect and len(first) < len(LANDMARK_NAMES):
        det = detect_scan(scan)
        detected, rotation = det.landmarks(), det.rotation
    if guess and len(first) + len(set(detected) - set(first)) < len(LANDMARK_NAMES):
        guesses, rot = guess_landmarks(scan, progress=progress)
        rotation = rot if rotation is None else rotation
    text = build_picker_page(mesh, start=first, guesses=guesses, detected=detected, rotation=rotation,
                             file_scale=scale, title=scan_path.name, select=select, space=scan.space)
    atomic_write_text(out, text)
    log.info("wrote %s (%.1f MB)", out, out.stat().st_size / 1e6)
    return out, len(first), len({*guesses, *detected} - set(first))


__all__ = ["LANDMARK_DEFINITIONS", "build_picker_page", "guess_landmarks", "picker_data", "reference_payload",
           "scan_frame",
           "write_picker_page"]
