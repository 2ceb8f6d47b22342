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
import warnings
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .fsutil import atomic_dir, check_output_dir
from .io import UNIT_SCALE, read_scan
from .io.gltf import MM_TO_M, GlbLayer, write_glb
from .io.landmarks import (
    IBUG68_NAMES,
    load_landmarks_for_fit,
    read_landmarks,
    write_landmarks_fcsv,
    write_landmarks_pp,
    write_landmarks_pts,
    write_landmarks_slicer,
)
from .io.scans import declared_space, scan_stem
from .io.writers import write_obj, write_ply, write_vtk
from .mesh import vertex_normals
from .model import ModelBundle, is_bundle, json_default, model_file, stored_path
from .params import ReconstructParams
from .prototype import load_prototype
from .prototype.ibug68 import FIT_CONTOURS_LEFT_OUT, ibug68_contour_points, ibug68_indices
from .reconstruct import reconstruct

log = logging.getLogger(__name__)


def write_model_dir(rec: Any, output: str | Path, *, scan: Any | None = None,
                    meta: dict | None = None, pictures: bool = True,
                    inputs: Sequence[str | Path] = (), theme: str = "dark", vmax: float | None = None,
                    output_units: str = "mm") -> Path:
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
    theme : {'dark', 'print'}
        Colours of ``preview.png``.
    vmax : float, optional
        Top of ``preview.png``'s distance scale, mm (the same for a cohort makes its pictures
        comparable); default: chosen per model.
    output_units : {'mm', 'cm', 'm', 'scan'}
        Unit of the coordinates in ``skin.ply`` (converted from mm, and named in its header;
        ``scan``: the unit the scan was read in, ``meta['units']``). ``model.npz`` and
        ``report.json`` stay in mm; ``report.json`` names the unit of the mesh files.

    Returns
    -------
    Path
        The output folder.

    Raises
    ------
    InputError
        An unknown theme or unit, a ``vmax`` that is not a positive number.
    """
    from .viewer.theme import check_theme, check_vmax

    check_theme(theme)
    check_vmax(vmax)
    mesh_units = check_output_units(output_units, scan_units=(meta or {}).get("units"))
    bundle = rec.to_bundle(meta=meta)
    output = Path(output)
    with atomic_dir(output, kind="model", inputs=inputs) as tmp, \
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="anatoface-pictures") as pool:
        shown = dist = None  # the scan as the pictures draw it, built once for all of them
        if pictures and scan is not None:
            # measured once, stored in the bundle, reused by preview.png, view.html and later views; in the
            # second thread while skin.ply and anatomy.png (which do not show it) are written, as view.html is next
            from .viewer.scene import as_scan_mesh, skin_distance

            shown = as_scan_mesh(scan)
            dist = pool.submit(skin_distance, bundle, shown)
        # in the scan's coordinates, so its declared system too (3D Slicer places the skin on the scan)
        write_ply(tmp / "skin.ply", bundle.skin_vertices / UNIT_SCALE[mesh_units], bundle.skin_faces,
                  space=None if scan is None else scan.space, units=mesh_units)
        if pictures and bundle.muscles:
            _write_anatomy(tmp / "anatomy.png", bundle)
        if dist is not None:
            bundle = bundle.replace(extra={**bundle.extra, "skin_distance": dist.result()})
        page = _start_page(tmp, bundle, shown, pool) if pictures else None
        bundle.save(tmp / "model.npz")
        report = dict(bundle.report)
        # every length in model.npz and report.json is in mm (the scan was converted on reading, --units);
        # the mesh files (skin.ply) are in mesh_files (--output-units)
        report["units"] = {"coordinates": "mm", "distances": "mm", "scan_units": (meta or {}).get("units") or "mm",
                           "mesh_files": mesh_units}
        dist = (bundle.extra or {}).get("skin_distance")
        if dist is not None:
            d = np.asarray(dist, dtype=np.float64)
            status = np.asarray(bundle.status).reshape(-1)
            d = d[(status > 0) & np.isfinite(d)] if len(status) == len(d) and np.any(status > 0) else d[np.isfinite(d)]
            if len(d):  # the figure preview.png shows: from the observed skin vertices to the scan
                report["skin_to_scan_mm"] = {"median": float(np.median(d)), "p95": float(np.percentile(d, 95)),
                                             "n": int(len(d))}
        if meta:
            report["meta"] = meta
        (tmp / "report.json").write_text(json.dumps(report, indent=2, default=json_default) + "\n")
        if pictures:
            from .viewer import render_preview

            render_preview(bundle, tmp / "preview.png", scan=shown, theme=theme, vmax=vmax)
            page.result()
    return output


def _write_anatomy(path: Path, bundle: Any) -> None:
    """``anatomy.png`` of a model folder being written: skin, adapted skull, muscles and landmarks."""
    from .viewer.anatomy_figure import render_anatomy

    lms = None
    if bundle.landmarks_model is not None:
        lms = dict(zip(bundle.landmark_names, np.asarray(bundle.landmarks_model), strict=False))
    render_anatomy(path, bundle.skin_vertices, bundle.skin_faces,
                   skull_vertices=bundle.skull_vertices, skull_faces=bundle.skull_faces,
                   muscles=bundle.muscles, landmarks=lms, title="reconstruction: skin, adapted skull and muscles")


def _as_saved(bundle: Any) -> Any:
    """``bundle`` as :meth:`ModelBundle.load` reads it back from its ``model.npz``: its JSON layers through JSON."""
    return bundle.replace(**{name: json.loads(json.dumps(getattr(bundle, name), default=json_default))
                             for name in ("landmark_names", "muscles", "report", "meta")})


def _start_page(folder: Path, bundle: Any, shown: Any, pool: ThreadPoolExecutor) -> Future:
    """``view.html`` of a model folder being written, started in the second thread.

    It runs while ``model.npz``, ``report.json`` and ``preview.png`` are written: independent files,
    and numpy, zlib and PIL release the GIL for most of their work, so on two cores they overlap.
    The page takes the bundle from memory, as :meth:`ModelBundle.load` would read it back from
    its ``model.npz``.
    """
    from .viewer import write_page

    return pool.submit(write_page, folder, folder / "view.html", scan=shown, bundle=_as_saved(bundle))


def check_output_units(units: str, *, scan_units: str | None = None, name: str = "`output_units`") -> str:
    """The length unit to write mesh files in: ``mm``, ``cm``, ``m``, or ``scan`` (the scan's own unit).

    Parameters
    ----------
    units : str
        The unit asked for.
    scan_units : {'mm', 'cm', 'm'} or None
        The unit the scan was read in (``None``: mm), for ``'scan'``.
    name : str
        How the error names the setting (``--output-units`` on the command line).

    Returns
    -------
    {'mm', 'cm', 'm'}

    Raises
    ------
    InputError
        Any other value.

    Examples
    --------
    >>> check_output_units("scan", scan_units="m")
    'm'
    """
    if units == "scan":
        units = scan_units or "mm"
    if units not in UNIT_SCALE:
        raise InputError(f"{name} should be one of {', '.join(UNIT_SCALE)} or scan, got {units!r}")
    return units


def closing_line(folder: str | Path, wall_s: float) -> str:
    """The line a reconstruction ends with: wall time, both distances with their direction, what was written.

    Parameters
    ----------
    folder : str or Path
        The model folder just written (its ``report.json`` gives the figures).
    wall_s : float
        Seconds from the start of the command's work to the end of the writing.

    Returns
    -------
    str
        E.g. ``"in 24.1 s: scan→skin median 0.214 mm, skin→scan median 0.140 mm (observed skin),
        coverage 91% of the face; wrote out/ (anatomy.png, ...)"``.
    """
    folder = Path(folder)
    try:
        r = json.loads((folder / "report.json").read_text())
    except (OSError, ValueError):
        r = {}

    def median(key: str) -> str:
        m = (r.get(key) or {}).get("median")
        return "n/a" if m is None else f"{m:.3f}"

    parts = [f"in {wall_s:.1f} s: scan→skin median {median('scan_to_model_mm')} mm"]
    if "skin_to_scan_mm" in r:
        parts.append(f"skin→scan median {median('skin_to_scan_mm')} mm (preview.png)")
    cov = (r.get("coverage") or {}).get("face")
    if cov is not None:
        parts.append(f"coverage {cov:.0%} of the face")
    names = ", ".join(sorted(p.name for p in folder.iterdir())) if folder.is_dir() else ""
    return ", ".join(parts) + f"; wrote {folder}/ ({names})"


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
                     detect: str = "off", absolute_paths: bool = False, theme: str = "dark",
                     vmax: float | None = None, output_units: str = "mm"):
    """Read a scan (and landmarks), reconstruct it and write its model folder.

    The one path from files to a model folder: ``anatoface reconstruct``, ``anatoface demo``
    and ``anatoface batch`` all go through it.

    Parameters
    ----------
    scan_path : path
    landmarks_path : path or None
        Landmarks (JSON, CSV, MeshLab .pp, menpo .ljson or iBUG .pts with iBUG-68 points); ``None`` fits
        without landmarks (the pose is then searched: ``AlignParams.pose_search``). The lid, lip,
        nose-base and brow points of an iBUG-68 file also act as contour constraints
        (:func:`ibug68_file_contours`).
    output : path
        Model folder (created or replaced whole).
    units : {'mm', 'cm', 'm'}, optional
        Unit of the scan and landmark files. Default: the unit the scan file states
        (``UNITS=`` in its header, as anatoface's own ``skin.ply`` has it:
        :func:`anatoface.io.read_scan`), else mm.
    config : dict, optional
        Fit parameters by their flat names (the command line's; ignored when ``params`` is given).
    params : ReconstructParams, optional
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
    absolute_paths : bool
        Store the input paths in the model and report.json as absolute paths; by default they
        are relative to the model folder (and the file name alone under ``scan``/``landmarks``),
        so a folder can be shared without revealing where its inputs lay.
    detect : {'off', 'auto', 'on'}
        The detect stage of :func:`anatoface.reconstruct`: without ``landmarks_path`` the fit's
        landmarks (``'auto'`` falls back to the landmark-free fit when no face is found or the extra is
        missing, ``'on'`` raises); with a file of fewer than the 23 prototype landmarks, their complement
        (ADR 027; ``'auto'`` keeps the given ones alone where detection fails). ``report.json`` then has
        ``detection``, and ``landmark_sources`` whenever landmarks were given or detection was tried.
    theme : {'dark', 'print'}
        Colours of ``preview.png`` (:func:`write_model_dir`).
    vmax : float, optional
        Top of ``preview.png``'s distance scale, mm; default: chosen per model.
    output_units : {'mm', 'cm', 'm', 'scan'}
        Unit of ``skin.ply`` (:func:`write_model_dir`; ``scan``: the unit the scan was read in).

    Returns
    -------
    Reconstruction

    Raises
    ------
    InputError
        Unreadable inputs, bad parameters (theme, vmax and units included, checked before the
        fit), an output path that is a file, a folder holding an input or the current folder,
        or a non-empty folder that is not an earlier model folder.
    """
    from .viewer.theme import check_theme, check_vmax

    check_theme(theme)  # before the work, not after it
    check_vmax(vmax)
    check_output_units(output_units, scan_units=units)
    output = Path(output)
    inputs = [scan_path] if landmarks_path is None else [scan_path, landmarks_path]
    if template is not None:
        inputs.append(template)
    check_output_dir(output, kind="model", inputs=inputs)  # before the work, not after it
    tmpl = None if template is None else read_template(template)
    scan = read_scan(scan_path, units=units)
    units = scan.units  # --units, else the unit the scan file states (a skin.ply written in m): landmarks too
    lms = None if landmarks_path is None else load_landmarks_for_fit(
        landmarks_path, units=units, names=landmark_names, space=scan.space)
    contours = None if landmarks_path is None else ibug68_file_contours(
        landmarks_path, units=units, names=landmark_names, space=scan.space)
    if params is None:
        params = ReconstructParams.from_flat(config) if config else ReconstructParams()
    rec = reconstruct(scan, lms, params=params, progress=progress, adapt_layers=layers, template=tmpl,
                      detect=detect, contours=contours)

    def keep(p):  # relative to the model folder, or absolute on request (absolute_paths)
        return stored_path(p, output, absolute=absolute_paths)

    info = {"name": scan_stem(scan_path), "scan": Path(scan_path).name, "scan_path": keep(scan_path),
            "landmarks": None if landmarks_path is None else Path(landmarks_path).name,
            "landmarks_path": None if landmarks_path is None else keep(landmarks_path),
            "units": units or "mm", "scan_space": scan.space}
    if template is not None:
        info.update(template=Path(template).name, template_path=keep(template))
    info.update(meta or {})
    if on_written is not None:
        on_written("fitted")
    write_model_dir(rec, output, scan=scan, meta=info, pictures=pictures, inputs=inputs, theme=theme, vmax=vmax,
                    output_units=output_units)
    return rec


#: iBUG-68 contours a landmark file's points do not constrain (:data:`anatoface.prototype.ibug68.FIT_CONTOURS_LEFT_OUT`)
FILE_CONTOURS_LEFT_OUT = FIT_CONTOURS_LEFT_OUT


def ibug68_file_contours(path: str | Path, *, units: str | None = None, names: Sequence[str] | None = None,
                         space: str | None = None) -> dict[str, np.ndarray] | None:
    """Contour points (lids, lips, nose base, brows) of a landmark file that holds the iBUG-68 set, else None.

    Each fit from an iBUG-68 file takes its 12 points with a prototype counterpart as landmarks
    (:func:`anatoface.io.landmarks.load_landmarks_for_fit`) and these as contour constraints
    (:mod:`anatoface.skin.contours`): the skin is held across each feature line and slides along it.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # load_landmarks_for_fit has said what there is to say about the file
        raw = read_landmarks(path, units=units, names=names, space=space)
    if not raw or not set(raw) <= set(IBUG68_NAMES):
        return None
    return ibug68_contour_points(raw, skip=FILE_CONTOURS_LEFT_OUT) or None


#: mesh formats of :func:`export_layers`
LAYER_FORMATS = ("ply", "obj", "vtk", "glb")

#: base colours (RGBA) of the optional GLB layers
SKULL_RGBA = (0.91, 0.87, 0.78, 1.0)
MUSCLE_RGBA = (0.75, 0.16, 0.14, 1.0)


def write_head_glb(path: str | Path, skin_vertices: np.ndarray, skin_faces: np.ndarray, *,
                   uv: np.ndarray | None = None, texture: Any = None,
                   expressions: dict[str, np.ndarray] | None = None, animations: Sequence[dict] = (),
                   skull_vertices: np.ndarray | None = None, skull_faces: np.ndarray | None = None,
                   muscles: dict | None = None, name: str = "skin") -> Path:
    """A head as a GLB for Blender, three.js and other glTF tools.

    The scene is in metres (a 0.001 root-node scale over the millimetre accessors,
    :data:`anatoface.io.gltf.MM_TO_M`), the skin has smooth vertex normals, a material with
    the texture atlas when one is given, one named morph target per expression (with its
    normal displacement, so the posed skin shades correctly) and the animations given; the
    skull and the muscle fibres (as lines) are optional nodes beside the skin. Vertex order
    is the skin's, so the file stays in correspondence with the prototype.

    Parameters
    ----------
    path : str or Path
        Output ``.glb`` (written atomically).
    skin_vertices : (V, 3) float64, mm
        The neutral skin.
    skin_faces : (F, 3) int64
    uv : (V, 2) float64, optional
        One texture coordinate per vertex (OBJ convention; the prototype's layout, u in [0, 2]).
    texture : path or (H, W, 3|4) uint8, optional
        The texture atlas of ``anatoface texture`` (needs ``uv``, which is then divided into
        the image's [0, 1]: :func:`anatoface.apps.texture.atlas_uv`).
    expressions : dict of str to (V, 3) float64, mm, optional
        Displacement of each expression from the neutral skin (the morph targets, in order).
    animations : sequence of dict
        As :func:`anatoface.io.write_glb`'s ``animation`` (weights may name the targets).
    skull_vertices, skull_faces : arrays, optional
        The skull mesh (mm), a node named ``skull``.
    muscles : dict, optional
        The muscle layer (:meth:`anatoface.muscles.MuscleSet.to_dict`), a node named
        ``muscles`` of line segments (fibres from skull to skin, sphincter ellipses).
    name : str
        Name of the skin's mesh and node.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        As :func:`anatoface.io.write_glb`.
    """
    if texture is not None and uv is not None:
        from .apps.texture import atlas_uv  # (LAZY) for exports only

        uv = atlas_uv(uv)
    v = np.asarray(skin_vertices, dtype=np.float64)
    f = np.asarray(skin_faces, dtype=np.int64)
    n0 = vertex_normals(v, f)
    targets = {k: np.asarray(d, dtype=np.float64) for k, d in (expressions or {}).items()}
    tnormals = {k: vertex_normals(v + d, f) - n0 for k, d in targets.items()}
    layers: dict[str, GlbLayer] = {}
    if skull_vertices is not None and skull_faces is not None:
        layers["skull"] = GlbLayer(skull_vertices, skull_faces, SKULL_RGBA)
    if muscles:
        from .viewer.scene import muscle_lines

        segs = [d["segments"] for d in muscle_lines(muscles, v, f).values()]
        if segs:
            seg = np.concatenate(segs)
            layers["muscles"] = GlbLayer(seg.reshape(-1, 3), np.arange(2 * len(seg)).reshape(-1, 2), MUSCLE_RGBA)
    return write_glb(path, v, f, normals=n0, uv=uv, texture=texture, morph_targets=targets or None,
                     morph_normals=tnormals or None, animation=list(animations) or None, name=name,
                     node_scale=MM_TO_M, layers=layers or None)


#: landmark files :func:`write_layers` can add beside ``landmarks.json`` (3D Slicer, SlicerMorph, MeshLab)
LANDMARK_FORMATS = ("mrk.json", "fcsv", "pp")


def write_layers(folder: str | Path, *, skin_vertices: np.ndarray, skin_faces: np.ndarray,
                 skull_vertices: np.ndarray | None = None, skull_faces: np.ndarray | None = None,
                 muscles: dict | None = None, landmarks: dict[str, int] | None = None,
                 corner_uv: np.ndarray | None = None, fmt: str = "ply", space: str | None = None,
                 uv: np.ndarray | None = None, texture: Any = None, point_data: dict | None = None,
                 stem: str = "landmarks", landmark_formats: Sequence[str] = ("mrk.json",),
                 units: str = "mm", expressions: dict[str, np.ndarray] | None = None,
                 ibug68: np.ndarray | None = None) -> list[str]:
    """Write a head's layers into an existing folder, each a file other tools read.

    Parameters
    ----------
    folder : str or Path
        Existing folder (a temporary one of :func:`anatoface.fsutil.atomic_dir`).
    skin_vertices : (V, 3) float64, in ``units``
    skin_faces : (F, 3) int64
    skull_vertices, skull_faces : arrays, optional
        The skull mesh (in ``units``).
    muscles : dict, optional
        Muscle layer in JSON form (:meth:`anatoface.muscles.MuscleSet.to_dict`).
    landmarks : dict of str to int, optional
        Landmark name -> skin vertex index; written with their positions on this skin.
    corner_uv : (F, 3, 2) float64, optional
        Per-corner UVs of the skin (OBJ only; a layout with seams loses the vertex order in
        common readers, see :func:`anatoface.io.write_obj`).
    fmt : {'ply', 'obj', 'vtk', 'glb'}
        Mesh format of ``skin`` and ``skull``; ``glb`` writes one ``head.glb`` (skin, skull
        and muscles as nodes, :func:`write_head_glb`).
    space : {'LPS', 'RAS'} or None
        Anatomical coordinate system of the coordinates, written into the mesh headers and
        the Slicer point lists (3D Slicer then places them on the scan).
    uv : (V, 2) float64, optional
        One UV per skin vertex (OBJ and GLB; preferred over ``corner_uv``: the order stays);
        with ``texture``, divided into the atlas image's [0, 1].
    texture : path or (H, W, 3|4) uint8, optional
        Texture atlas of the skin (OBJ: an MTL and the image beside the mesh; GLB: embedded).
    point_data : dict of str to (V,) numbers, optional
        Per-vertex values of the skin (PLY and VTK), e.g. ``observed`` and ``distance_mm``.
    stem : str
        Name of the point-list files (``<stem>.mrk.json`` ...): the model's, so that point
        lists of many subjects can share a folder.
    landmark_formats : sequence of {'mrk.json', 'fcsv', 'pp'}
        Point lists to write beside ``landmarks.json``.
    units : {'mm', 'cm', 'm'}
        Unit of the coordinates, written into the mesh and point-list headers.
    expressions : dict of str to (V, 3) float64, mm, optional
        Expression displacements of the skin (``animate``'s ``expressions.npz``): morph targets
        of ``head.glb``, each with a one-second animation from neutral (GLB only).
    ibug68 : (68,) int64, optional
        Skin vertex of each iBUG-68 point (:func:`anatoface.prototype.ibug68.ibug68_indices`); their
        positions on this skin are written as ``ibug68.pts`` (iBUG order) and ``ibug68.json``.

    Returns
    -------
    list of str
        The names of the files written.

    Raises
    ------
    InputError
        An unknown format, or a texture for a format that cannot hold one (PLY, VTK).
    """

    if fmt not in LAYER_FORMATS:
        raise InputError(f"unknown mesh format {fmt!r}; choose one of {', '.join(LAYER_FORMATS)}")
    if texture is not None and fmt not in ("obj", "glb"):
        raise InputError(f"{fmt} files cannot hold a texture; use the obj or glb format for --texture")
    bad = sorted(set(landmark_formats) - set(LANDMARK_FORMATS))
    if bad:
        raise InputError(f"unknown landmark format(s) {', '.join(bad)}; choose from {', '.join(LANDMARK_FORMATS)}")
    folder = Path(folder)
    if texture is not None and fmt == "obj":  # the atlas image spans the layout's tiles (u in [0, 2])
        from .apps.texture import atlas_uv  # (LAZY) for exports only

        uv = None if uv is None else atlas_uv(uv)
        corner_uv = None if corner_uv is None else atlas_uv(corner_uv)

    def mesh(name: str, v: np.ndarray, f: np.ndarray, skin: bool) -> str:
        path = folder / f"{name}.{fmt}"
        data = point_data if skin else None
        if fmt == "ply":
            write_ply(path, v, f, space=space, units=units, point_data=data)
        elif fmt == "vtk":
            write_vtk(path, v, f, space=space, units=units, point_data=data)
        else:
            write_obj(path, v, f, uv=uv if skin else None, corner_uv=corner_uv if skin and uv is None else None,
                      texture=texture if skin else None, space=space, units=units)
        return path.name

    if fmt == "glb":
        if units != "mm":
            raise InputError("glb files are written in metres (their unit); leave out the output units")
        clips = [{"name": f"neutral-to-{n}", "times": np.linspace(0.0, 1.0, 2), "weights": {n: np.array([0.0, 1.0])}}
                 for n in expressions or {}]
        write_head_glb(folder / "head.glb", skin_vertices, skin_faces, uv=uv, texture=texture,
                       skull_vertices=skull_vertices, skull_faces=skull_faces, muscles=muscles,
                       expressions=expressions, animations=clips)
        written = ["head.glb"]
    else:
        written = [mesh("skin", skin_vertices, skin_faces, True)]
        if texture is not None:
            written += [p.name for p in sorted(folder.iterdir()) if p.stem == "skin" and p.name not in written]
        if skull_vertices is not None and skull_faces is not None:
            written.append(mesh("skull", skull_vertices, skull_faces, False))
    if muscles:
        (folder / "muscles.json").write_text(json.dumps(muscles, indent=1))
        written.append("muscles.json")
    if landmarks:
        pos = {n: np.asarray(skin_vertices[i], dtype=np.float64) for n, i in landmarks.items()}
        doc = {n: {"vertex": int(i), "xyz": pos[n].tolist()} for n, i in landmarks.items()}
        (folder / "landmarks.json").write_text(json.dumps(doc, indent=2) + "\n")
        written.append("landmarks.json")
        for lf in landmark_formats:
            target = folder / f"{stem}.{lf}"
            if lf == "mrk.json":
                write_landmarks_slicer(target, pos, space=space)
            elif lf == "fcsv":
                write_landmarks_fcsv(target, pos, space=space)
            else:
                write_landmarks_pp(target, pos, mesh_name=written[0])
            written.append(target.name)
    if ibug68 is not None:  # the iBUG-68 points on the fitted skin; its brow points mark where eyebrow hair would be
        ids = np.asarray(ibug68, dtype=np.int64)
        write_landmarks_pts(folder / "ibug68.pts", skin_vertices[ids])
        doc = {n: {"vertex": int(i), "xyz": np.asarray(skin_vertices[i], dtype=np.float64).tolist()}
               for n, i in zip(IBUG68_NAMES, ids, strict=True)}
        (folder / "ibug68.json").write_text(json.dumps(doc, indent=2) + "\n")
        written += ["ibug68.pts", "ibug68.json"]
    return written


#: a model name usable as a file stem (the landmark files of :func:`export_layers`)
_STEM = __import__("re").compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}$")


def model_stem(model: str | Path, meta: dict) -> str:
    """The name an export gives a model's files: its scan's stem, else its folder's name."""
    model = Path(model)
    for cand in (meta.get("name"), (model if model.is_dir() else model.parent).resolve().name):
        if isinstance(cand, str) and _STEM.match(cand) and cand not in ("landmarks",):
            return cand
    return "landmarks"


def _stored_expressions(model: Path, n: int) -> dict[str, np.ndarray] | None:
    """The expressions ``animate`` stored beside a model (``expressions.npz``), when they fit its skin."""
    path = (model if model.is_dir() else model.parent) / "expressions.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            names, disp = [str(x) for x in z["names"]], np.asarray(z["displacements"], dtype=np.float64)
    except Exception as exc:  # noqa: BLE001 - a broken file is the user's to fix, the export goes on
        log.warning("%s: not a readable expressions file (%s); head.glb has no morph targets", path,
                    " ".join(str(exc).split()) or type(exc).__name__)
        return None
    if disp.shape != (len(names), n, 3):
        log.warning("%s holds expressions of another skin; head.glb has no morph targets", path)
        return None
    return dict(zip(names, disp, strict=True)) or None


def export_layers(model: str | Path, output: str | Path, *, fmt: str = "ply", texture: Any = None,
                  units: str = "mm") -> list[str]:
    """Export a reconstruction's layers (skin, skull, muscles, landmarks) to a folder.

    The meshes and landmarks are in the scan's frame and carry the coordinate system the
    scan declared (3D Slicer's ``SPACE=``), so they overlay the scan in other tools. The
    landmarks are the 23 prototype landmark vertices of the fitted skin, as ``landmarks.json``
    and as point lists named after the model (``<name>.mrk.json``, ``<name>.fcsv`` for 3D
    Slicer and SlicerMorph, ``<name>.pp`` for MeshLab). The skin keeps the prototype's
    vertex order in every format (OBJ: one UV per vertex); PLY and VTK skins carry the
    per-vertex ``observed`` flag (1 where the fit found scan data) and ``distance_mm``
    (skin to scan, NaN where unknown) when the model has them. A GLB export carries the
    expressions ``anatoface animate`` stored in the model folder as named morph targets.

    Parameters
    ----------
    model : str or Path
        Model folder or its ``model.npz``.
    output : str or Path
        Folder to write (replaced as a whole when it is an earlier export; refused when it holds
        other files).
    fmt : {'ply', 'obj', 'vtk', 'glb'}
        Mesh format.
    texture : path, optional
        Texture atlas of the skin (``anatoface texture``), for ``obj`` and ``glb``.
    units : {'mm', 'cm', 'm', 'scan'}
        Unit to write the coordinates in (converted from mm; ``scan``: the unit the scan was
        read in). GLB is always metres.

    Returns
    -------
    list of str
        The names of the files written.

    Raises
    ------
    InputError
        Not a model, an unknown format or unit, a texture for PLY or VTK, or an output folder
        that may not be replaced.
    """

    model = Path(model)
    source = model / "model.npz" if model.is_dir() else model
    b = ModelBundle.load(model)
    proto = load_prototype()
    if b.skin_vertices.shape != proto.skin.vertices.shape or not np.array_equal(b.skin_faces, proto.skin.faces):
        raise InputError(f"{model} is not in the prototype's topology ({len(b.skin_vertices):,} vertices); "
                         "only reconstructions can be exported")
    space = b.meta.get("scan_space")
    scan_path = model_file(model, b.meta.get("scan_path"))  # only a file inside the model folder is opened
    if space is None and scan_path is not None:  # models written before scan_space was kept
        space = declared_space(scan_path)

    # 'scan': the units the scan was read in (reconstruct --units)
    units = check_output_units(units, scan_units=b.meta.get("units"), name="`units`")
    k = 1.0 / UNIT_SCALE[units]
    data = {"observed": (np.asarray(b.status).reshape(-1) > 0).astype(np.int32)}
    dist = (b.extra or {}).get("skin_distance")
    if dist is not None and np.shape(dist) == (len(b.skin_vertices),):
        data["distance_mm"] = np.asarray(dist, dtype=np.float64)
    skull = None if b.skull_vertices is None else b.skull_vertices * k
    expressions = _stored_expressions(model, len(b.skin_vertices)) if fmt == "glb" else None
    with atomic_dir(output, kind="layers", inputs=[source]) as tmp:
        return write_layers(tmp, skin_vertices=b.skin_vertices * k, skin_faces=b.skin_faces,
                            skull_vertices=skull, skull_faces=b.skull_faces, muscles=b.muscles,
                            landmarks=dict(proto.landmarks), uv=proto.skin.uv, fmt=fmt, space=space,
                            texture=texture, point_data=data, stem=model_stem(model, b.meta),
                            landmark_formats=LANDMARK_FORMATS, units=units, expressions=expressions,
                            ibug68=ibug68_indices())


def subject_ids(models: Sequence[str | Path]) -> list[str]:
    """Subject IDs of model paths: each model folder's name (a ``model.npz``: its folder's).

    Names that repeat (``cohortA/s01``, ``cohortB/s01``) get their parent folder's name in front
    (``cohortA/s01``), and a number after it if that still repeats.

    Examples
    --------
    >>> subject_ids(["data/s01", "data/s02/model.npz", "other/s01"])
    ['data/s01', 's02', 'other/s01']
    """
    paths = [Path(m) for m in models]
    folders = [p.parent if p.suffix.lower() == ".npz" else p for p in paths]
    names = [f.resolve().name or str(f) for f in folders]
    out = list(names)
    for i, name in enumerate(names):
        if names.count(name) > 1:
            out[i] = f"{folders[i].resolve().parent.name}/{name}"
    seen: dict[str, int] = {}
    for i, name in enumerate(out):
        if out.count(name) > 1:
            seen[name] = seen.get(name, 0) + 1
            out[i] = f"{name}_{seen[name]}"
    return out


#: the files ``anatoface stats -o NAME.npz`` writes beside the shape model, by role
STATS_FILES = {"scores": "_scores.csv", "variance": "_variance.csv", "aligned_csv": "_aligned.csv",
               "aligned_npz": "_aligned.npz", "scree": "_scree.png", "modes": "_modes.png"}


def stats_paths(output: str | Path) -> dict[str, Path]:
    """Where :func:`write_stats_files` puts each file for a shape model written to ``output``."""
    output = Path(output)
    return {k: output.with_name(output.stem + suffix) for k, suffix in STATS_FILES.items()}


def write_stats_files(paths: dict[str, Path], model: Any, subjects: Sequence[str], *,
                      reference: np.ndarray, theme: str = "print", n_modes: int = 3) -> None:
    """The tables and pictures a morphometrician takes from a shape model to R or SlicerMorph.

    Parameters
    ----------
    paths : dict of str to Path
        Where to write each file (keys of :data:`STATS_FILES`; temporary paths of
        :func:`anatoface.fsutil.atomic_files`).
    model : anatoface.apps.stats.ShapeModel
        With ``scores``, ``variances`` and ``aligned`` (as :func:`~anatoface.apps.stats.fit_shape_model` fits it).
    subjects : sequence of str
        One ID per training shape, in order.
    reference : (V, 3) float64, mm
        The prototype skin (the frame of the modes picture).
    theme : {'print', 'dark'}
    n_modes : int
        Modes in the picture.

    Notes
    -----
    - ``scores``: ``subject,PC1,...,PCk`` (mm: each aligned face's deviation from the mean
      projected on the mode).
    - ``variance``: ``component,variance_mm2,share,cumulative,kept`` for every component.
    - ``aligned_csv``: one row per subject, ``subject`` then ``x,y,z`` of each analysed vertex
      in order (columns ``v<index>_x``...), the layout geomorph's ``arrayspecs(A, p, 3)`` turns
      into a p × 3 × n array.
    - ``aligned_npz``: ``coords`` (p, 3, n) float64 (geomorph's order), ``subjects`` (n,),
      ``vertices`` (p,) (prototype vertex indices) and ``faces`` of the analysed region.
    """
    from .viewer.stats_figure import render_modes, render_scree

    n = len(subjects)
    if model.scores is None or model.aligned is None or model.variances is None or len(model.scores) != n:
        raise InputError(f"the shape model should carry scores, variances and aligned shapes for the {n} subjects")
    ids = np.array([str(s) for s in subjects])
    if any("," in s or '"' in s or "\n" in s for s in ids):
        ids = np.array([s.replace(",", "_").replace('"', "_").replace("\n", "_") for s in ids])
    k = model.scores.shape[1]
    body = "\n".join(f"{sid}," + ",".join(f"{x:.6f}" for x in row) for sid, row in zip(ids, model.scores, strict=True))
    Path(paths["scores"]).write_text("subject," + ",".join(f"PC{i + 1}" for i in range(k)) + "\n" + body + "\n")
    var = np.asarray(model.variances, dtype=np.float64)
    share = var / var.sum() if var.sum() > 0 else np.zeros_like(var)
    rows = [f"{i + 1},{v:.9g},{s:.6f},{c:.6f},{int(i < k)}" for i, (v, s, c) in
            enumerate(zip(var, share, np.cumsum(share), strict=True))]
    Path(paths["variance"]).write_text("component,variance_mm2,share,cumulative,kept\n" + "\n".join(rows) + "\n")
    region = np.ones(model.aligned.shape[1], bool) if model.region is None else np.asarray(model.region, bool)
    verts = np.flatnonzero(region)
    coords = model.aligned[:, verts]  # (n, p, 3)
    with open(paths["aligned_csv"], "w", encoding="utf-8", newline="\n") as fh:
        fh.write("subject," + ",".join(f"v{j}_{c}" for j in verts for c in "xyz") + "\n")
        for sid, c in zip(ids, coords, strict=True):
            fh.write(sid + "," + ",".join(f"{x:.6f}" for x in c.ravel()) + "\n")
    faces = None if model.faces is None else np.asarray(model.faces)[region[np.asarray(model.faces)].all(axis=1)]
    remap = np.full(len(region), -1, dtype=np.int64)
    remap[verts] = np.arange(len(verts))
    with open(paths["aligned_npz"], "wb") as fh:
        np.savez_compressed(fh, coords=np.transpose(coords, (1, 2, 0)), subjects=ids, vertices=verts,
                            faces=np.zeros((0, 3), np.int64) if faces is None else remap[faces])
    render_scree(paths["scree"], var, n_kept=k, theme=theme)
    render_modes(paths["modes"], model, reference=reference, n_modes=n_modes, theme=theme)
