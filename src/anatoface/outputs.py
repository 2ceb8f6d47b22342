"""The output folder of one reconstruction (shared by ``reconstruct``, ``demo`` and ``batch``).

A model folder holds ``skin.ply`` (fitted skin, prototype vertex order), ``model.npz``
(the :class:`~anatoface.model.ModelBundle` with every layer), ``report.json`` (fit
figures), ``preview.png`` (front and side, error-coloured) and, when the muscle layer
is present, ``anatomy.png`` (skin, adapted skull and muscles, landmarks), and
``view.html``, the self-contained interactive viewer page. The folder
is assembled in a temporary sibling and renamed into place, so an existing folder is
never half-overwritten. :func:`export_layers` writes a model's layers as files other
tools read (meshes, muscles JSON, landmarks JSON and a 3D Slicer point list).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .fsutil import atomic_dir, check_output_dir
from .io import read_scan
from .io.landmarks import load_landmarks_for_fit, write_landmarks_slicer
from .io.scans import declared_space, scan_stem
from .io.writers import write_obj, write_ply, write_vtk
from .model import ModelBundle, is_bundle, json_default
from .params import FitParams
from .prototype import load_prototype
from .reconstruct import reconstruct

log = logging.getLogger(__name__)


def write_model_dir(rec: Any, output: str | Path, *, scan: Any | None = None,
                    meta: dict | None = None, pictures: bool = True,
                    inputs: Sequence[str | Path] = ()) -> Path:
    """Write a reconstruction's files into ``output`` (atomically, as a whole).

    Parameters
    ----------
    rec : anatoface.reconstruct.Reconstruction
    output : str or Path
        Folder to create or replace.
    scan : Scan, optional
        The scan, for the preview's distance colours.
    meta : dict, optional
        Extra provenance stored in the bundle (``scan_path``, ``landmarks_path``...).
    pictures : bool
        Write ``preview.png`` / ``anatomy.png``.
    inputs : sequence of paths
        Input files; ``output`` may not hold them (:func:`anatoface.fsutil.check_output_dir`).

    Returns
    -------
    Path
        The output folder.
    """
    bundle = rec.to_bundle(meta=meta)
    shown = None  # the scan as the pictures draw it, built once for all of them
    if pictures and scan is not None:
        # measured once, stored in the bundle, reused by preview.png, view.html and later views
        from .viewer.scene import as_scan_mesh, skin_distance

        shown = as_scan_mesh(scan)
        dist = skin_distance(bundle, shown)
        bundle = bundle.replace(extra={**bundle.extra, "skin_distance": dist})
    output = Path(output)
    with atomic_dir(output, kind="model", inputs=inputs) as tmp:
        # in the scan's coordinates, so its declared system too (3D Slicer places the skin on the scan)
        write_ply(tmp / "skin.ply", bundle.skin_vertices, bundle.skin_faces,
                  space=None if scan is None else scan.space)
        bundle.save(tmp / "model.npz")
        report = dict(bundle.report)
        if meta:
            report["meta"] = meta
        (tmp / "report.json").write_text(json.dumps(report, indent=2, default=json_default) + "\n")
        if pictures:
            from .viewer import render_preview, write_page

            render_preview(bundle, tmp / "preview.png", scan=shown)
            write_page(tmp, tmp / "view.html", scan=shown)
            if bundle.muscles:
                from .viewer.anatomy_figure import render_anatomy

                lms = None
                if bundle.landmarks_model is not None:
                    lms = dict(zip(bundle.landmark_names, np.asarray(bundle.landmarks_model), strict=False))
                render_anatomy(tmp / "anatomy.png", bundle.skin_vertices, bundle.skin_faces,
                               skull_vertices=bundle.skull_vertices, skull_faces=bundle.skull_faces,
                               muscles=bundle.muscles, landmarks=lms,
                               title="reconstruction: skin, adapted skull and muscles")
    return output


def read_template(path: str | Path) -> np.ndarray:
    """A fit template's skin vertices (mm) from a file (see :func:`anatoface.reconstruct`).

    Parameters
    ----------
    path : str or Path
        A model folder or its ``model.npz`` (the fitted skin), a shape model ``.npz`` of
        ``anatoface stats`` (its ``mean``), or a mesh file in the prototype's vertex order
        (e.g. a model folder's ``skin.ply``).

    Returns
    -------
    (V, 3) float64, mm
        Checked against the prototype by :func:`anatoface.reconstruct`.

    Raises
    ------
    InputError
        Missing or unreadable file, an ``.npz`` that is neither a model nor a shape model.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"template {p}: no such file or folder")
    if p.is_dir() or is_bundle(p):
        return np.asarray(ModelBundle.load(p).skin_vertices, dtype=np.float64)
    if p.suffix.lower() == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                if "mean" not in z.files:
                    raise InputError(f"template {p}: an .npz without 'mean' (neither an `anatoface stats` shape "
                                     "model nor a model bundle)")
                return np.asarray(z["mean"], dtype=np.float64)
        except (OSError, ValueError) as exc:
            raise InputError(f"template {p}: not a readable .npz archive ({exc})") from None
    try:
        return np.asarray(read_scan(p).vertices, dtype=np.float64)
    except InputError as exc:  # say which input it is: the scan's own errors read the same
        raise InputError(f"template: {exc}") from None


def reconstruct_file(scan_path: str | Path, landmarks_path: str | Path | None, output: str | Path, *,
                     units: str | None = None, config: dict | None = None, params: Any | None = None,
                     progress: Any | None = None, pictures: bool = True, layers: bool = True,
                     meta: dict | None = None, on_written: Any | None = None,
                     landmark_names: Sequence[str] | None = None, template: str | Path | None = None,
                     detect: str = "off"):
    """Read a scan (and landmarks), reconstruct it and write its model folder.

    The one path from files to a model folder: ``anatoface reconstruct``, ``anatoface demo``
    and ``anatoface batch`` all go through it.

    Parameters
    ----------
    scan_path : path
    landmarks_path : path or None
        Landmarks (JSON, CSV, MeshLab .pp, menpo .ljson with iBUG-68 points); ``None`` fits
        without landmarks (the pose is then searched: ``FitParams.pose_search``).
    output : path
        Model folder (created or replaced whole).
    units : {'mm', 'cm', 'm'}, optional
    config : dict, optional
        FitParams fields (ignored when ``params`` is given).
    params : FitParams, optional
    progress : callable, optional
        Passed to :func:`anatoface.reconstruct`.
    pictures : bool
        Also write preview.png, anatomy.png and view.html.
    layers : bool
        Adapt the muscle and skull layers.
    meta : dict, optional
        Extra provenance for the bundle and report.json (added to the scan and landmark paths).
    on_written : callable, optional
        Called as ``on_written(stage)`` with ``'fitted'`` before the folder is written (a
        progress display can switch to a "writing" message).
    landmark_names : sequence of str, optional
        Prototype names for the rows of a landmark CSV file that does not name them (in file
        order; MeshMonk's five-point files, for instance).
    template : path, optional
        A skin to fit instead of the prototype's (:func:`read_template`; e.g. a population's
        mean from ``anatoface stats``).
    detect : {'off', 'auto', 'on'}
        Without ``landmarks_path``: the detect stage of :func:`anatoface.reconstruct` (``'auto'``
        falls back to the landmark-free fit when no face is found or the extra is missing, ``'on'``
        raises). ``report.json`` then has ``detection``, and ``landmark_sources`` whenever
        landmarks were given or detection was tried.

    Returns
    -------
    Reconstruction

    Raises
    ------
    InputError
        Unreadable inputs, bad parameters, an output path that is a file, a folder holding an
        input or the current folder, or a non-empty folder that is not an earlier model folder.
    """
    output = Path(output)
    inputs = [scan_path] if landmarks_path is None else [scan_path, landmarks_path]
    if template is not None:
        inputs.append(template)
    check_output_dir(output, kind="model", inputs=inputs)  # before the work, not after it
    tmpl = None if template is None else read_template(template)
    scan = read_scan(scan_path, units=units)
    lms = None if landmarks_path is None else load_landmarks_for_fit(
        landmarks_path, units=units, names=landmark_names, space=scan.space)
    if params is None:
        params = FitParams.from_dict(config) if config else FitParams()
    rec = reconstruct(scan, lms, params=params, progress=progress, adapt_layers=layers, template=tmpl,
                      detect=detect)

    info = {"name": scan_stem(scan_path), "scan": str(scan_path), "scan_path": str(Path(scan_path).resolve()),
            "landmarks": None if landmarks_path is None else str(landmarks_path),
            "landmarks_path": None if landmarks_path is None else str(Path(landmarks_path).resolve()),
            "units": units or "mm", "scan_space": scan.space}
    if template is not None:
        info.update(template=str(template), template_path=str(Path(template).resolve()))
    info.update(meta or {})
    if on_written is not None:
        on_written("fitted")
    write_model_dir(rec, output, scan=scan, meta=info, pictures=pictures, inputs=inputs)
    return rec


#: mesh formats of :func:`export_layers`
LAYER_FORMATS = ("ply", "obj", "vtk")


def write_layers(folder: str | Path, *, skin_vertices: np.ndarray, skin_faces: np.ndarray,
                 skull_vertices: np.ndarray | None = None, skull_faces: np.ndarray | None = None,
                 muscles: dict | None = None, landmarks: dict[str, int] | None = None,
                 corner_uv: np.ndarray | None = None, fmt: str = "ply", space: str | None = None) -> list[str]:
    """Write a head's layers into an existing folder, each a file other tools read.

    Parameters
    ----------
    folder : str or Path
        Existing folder (a temporary one of :func:`anatoface.fsutil.atomic_dir`).
    skin_vertices : (V, 3) float64, mm
    skin_faces : (F, 3) int64
    skull_vertices, skull_faces : arrays, optional
        The skull mesh (mm).
    muscles : dict, optional
        Muscle layer in JSON form (:meth:`anatoface.muscles.MuscleSet.to_dict`).
    landmarks : dict of str to int, optional
        Landmark name -> skin vertex index; written with their positions on this skin.
    corner_uv : (F, 3, 2) float64, optional
        Per-corner UVs of the skin (OBJ only).
    fmt : {'ply', 'obj', 'vtk'}
        Mesh format of ``skin`` and ``skull``.
    space : {'LPS', 'RAS'} or None
        Anatomical coordinate system of the coordinates, written into the mesh headers and
        ``landmarks.mrk.json`` (3D Slicer then places them on the scan).

    Returns
    -------
    list of str
        The names of the files written.
    """
    if fmt not in LAYER_FORMATS:
        raise InputError(f"unknown mesh format {fmt!r}; choose one of {', '.join(LAYER_FORMATS)}")
    folder = Path(folder)

    def mesh(name: str, v: np.ndarray, f: np.ndarray, uv: np.ndarray | None = None) -> str:
        path = folder / f"{name}.{fmt}"
        if fmt == "ply":
            write_ply(path, v, f, space=space)
        elif fmt == "vtk":
            write_vtk(path, v, f, space=space)
        else:
            write_obj(path, v, f, corner_uv=uv, space=space)
        return path.name

    written = [mesh("skin", skin_vertices, skin_faces, corner_uv)]
    if skull_vertices is not None and skull_faces is not None:
        written.append(mesh("skull", skull_vertices, skull_faces))
    if muscles:
        (folder / "muscles.json").write_text(json.dumps(muscles, indent=1))
        written.append("muscles.json")
    if landmarks:
        pos = {n: np.asarray(skin_vertices[i], dtype=np.float64) for n, i in landmarks.items()}
        doc = {n: {"vertex": int(i), "xyz": pos[n].tolist()} for n, i in landmarks.items()}
        (folder / "landmarks.json").write_text(json.dumps(doc, indent=2) + "\n")
        write_landmarks_slicer(folder / "landmarks.mrk.json", pos, space=space)
        written += ["landmarks.json", "landmarks.mrk.json"]
    return written


def export_layers(model: str | Path, output: str | Path, *, fmt: str = "ply") -> list[str]:
    """Export a reconstruction's layers (skin, skull, muscles, landmarks) to a folder.

    The meshes and landmarks are in the scan's frame (mm) and carry the coordinate system the
    scan declared (3D Slicer's ``SPACE=``), so they overlay the scan in other tools. The
    landmarks are the 23 prototype landmark vertices of the fitted skin.

    Parameters
    ----------
    model : str or Path
        Model folder or its ``model.npz``.
    output : str or Path
        Folder to write (replaced as a whole when it is an earlier export; refused when it holds
        other files).
    fmt : {'ply', 'obj', 'vtk'}
        Mesh format.

    Returns
    -------
    list of str
        The names of the files written.

    Raises
    ------
    InputError
        Not a model, an unknown format, or an output folder that may not be replaced.
    """
    model = Path(model)
    source = model / "model.npz" if model.is_dir() else model
    b = ModelBundle.load(model)
    proto = load_prototype()
    if b.skin_vertices.shape != proto.skin.vertices.shape or not np.array_equal(b.skin_faces, proto.skin.faces):
        raise InputError(f"{model} is not in the prototype's topology ({len(b.skin_vertices):,} vertices); "
                         "only reconstructions can be exported")
    space = b.meta.get("scan_space")
    scan_path = b.meta.get("scan_path")
    if space is None and scan_path and Path(scan_path).is_file():  # models written before scan_space was kept
        space = declared_space(scan_path)
    with atomic_dir(output, kind="layers", inputs=[source]) as tmp:
        return write_layers(tmp, skin_vertices=b.skin_vertices, skin_faces=b.skin_faces,
                            skull_vertices=b.skull_vertices, skull_faces=b.skull_faces, muscles=b.muscles,
                            landmarks=dict(proto.landmarks), corner_uv=proto.skin.corner_uv, fmt=fmt,
                            space=space)
