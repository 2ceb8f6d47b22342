"""The output folder of one reconstruction (shared by ``reconstruct``, ``demo`` and ``batch``).

A model folder holds ``skin.ply`` (fitted skin, prototype vertex order), ``model.npz``
(the :class:`~anatoface.model.ModelBundle` with every layer), ``report.json`` (fit
figures), ``preview.png`` (front and side, error-coloured) and, when the muscle layer
is present, ``anatomy.png`` (skin, adapted skull and muscles, landmarks), and
``view.html``, the self-contained interactive viewer page. The folder
is assembled in a temporary sibling and renamed into place, so an existing folder is
never half-overwritten.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


def write_model_dir(rec: Any, output: str | Path, *, scan: Any | None = None,
                    meta: dict | None = None, pictures: bool = True,
                    inputs: Sequence[str | Path] = ()) -> Path:
    """Write a reconstruction's files into ``output`` (atomically, as a whole).

    Parameters
    ----------
    rec : anatoface.pipeline.Reconstruction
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
    from .fsutil import atomic_dir
    from .io.writers import write_ply
    from .model import json_default

    bundle = rec.to_bundle(meta=meta)
    if pictures and scan is not None:
        # measured once, stored in the bundle, reused by preview.png, view.html and later views
        from .viewer.scene import as_scan_mesh, skin_distance

        dist = skin_distance(bundle, as_scan_mesh(scan))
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

            render_preview(bundle, tmp / "preview.png", scan=scan)
            write_page(tmp, tmp / "view.html", scan=scan)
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


def reconstruct_file(scan_path: str | Path, landmarks_path: str | Path | None, output: str | Path, *,
                     units: str | None = None, config: dict | None = None, params: Any | None = None,
                     progress: Any | None = None, pictures: bool = True, layers: bool = True,
                     meta: dict | None = None, on_written: Any | None = None,
                     landmark_names: Sequence[str] | None = None):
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
        Passed to :func:`anatoface.pipeline.reconstruct`.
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

    Returns
    -------
    Reconstruction

    Raises
    ------
    InputError
        Unreadable inputs, bad parameters, an output path that is a file, a folder holding an
        input or the current folder, or a non-empty folder that is not an earlier model folder.
    """
    from .fsutil import check_output_dir
    from .io import read_scan
    from .io.landmarks import load_landmarks_for_fit
    from .pipeline import reconstruct
    from .skin.fit import FitParams

    output = Path(output)
    inputs = [scan_path] if landmarks_path is None else [scan_path, landmarks_path]
    check_output_dir(output, kind="model", inputs=inputs)  # before the work, not after it
    scan = read_scan(scan_path, units=units)
    lms = None if landmarks_path is None else load_landmarks_for_fit(
        landmarks_path, units=units, names=landmark_names, space=scan.space)
    if params is None:
        params = FitParams.from_dict(config) if config else FitParams()
    rec = reconstruct(scan, lms, params=params, progress=progress, adapt_layers=layers)
    info = {"name": Path(scan_path).stem, "scan": str(scan_path), "scan_path": str(Path(scan_path).resolve()),
            "landmarks": None if landmarks_path is None else str(landmarks_path),
            "landmarks_path": None if landmarks_path is None else str(Path(landmarks_path).resolve()),
            "units": units or "mm"}
    info.update(meta or {})
    if on_written is not None:
        on_written("fitted")
    write_model_dir(rec, output, scan=scan, meta=info, pictures=pictures, inputs=inputs)
    return rec
