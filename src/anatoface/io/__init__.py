"""File formats of anatoface: scans, landmarks, meshes (OBJ, PLY, GLB) and their writers.

Only this subpackage and the CLI touch the disk. Every writer is atomic (a temporary
file in the target folder, then :func:`os.replace`); every reader raises
:class:`anatoface.errors.InputError` with one clear line on a bad file, and keeps the
file's vertex order.

Readers
    :func:`read_scan` (OBJ, PLY, STL, OFF, GLB, VTK, VTP/VTU, VRML97 ``.wrl``, X3D ``.x3d``, FRGC ``.abs``, Bosphorus ``.bnt``, XYZ, PTS, CSV
    → :class:`Scan`, mm),
    :func:`read_landmarks` (JSON, CSV, MeshLab ``.pp``, menpo ``.ljson``, 3D Slicer
    ``.mrk.json``/``.fcsv``), :func:`load_landmarks_for_fit`, :func:`read_obj`,
    :func:`read_glb`, :func:`read_vtk`, :func:`read_vtk_xml`, :func:`read_vrml`, :func:`read_x3d`, :func:`read_abs`, :func:`read_bnt`,
    :func:`declared_space`, :func:`declared_units`.
Checks and conversions
    :func:`validate_landmarks`, :func:`ibug68_to_prototype`, :func:`bosphorus_to_prototype`,
    :func:`estimate_normals`.
Writers
    :func:`write_mesh` (dispatch on extension), :func:`write_ply`, :func:`write_obj`, :func:`write_vtk`,
    :func:`write_glb` (morph targets and weight animations), :func:`write_landmarks_json`,
    :func:`write_landmarks_csv`, :func:`write_landmarks_slicer` (3D Slicer ``.mrk.json``),
    :func:`write_landmarks_fcsv` (3D Slicer / SlicerMorph ``.fcsv``), :func:`write_landmarks_pp` (MeshLab).
"""

from ._warn import ScanWarning, UnitsWarning
from .gltf import GlbData, read_glb, write_glb
from .landmarks import (
    BOSPHORUS_LABELS,
    BOSPHORUS_TO_PROTOTYPE,
    IBUG68_NAMES,
    IBUG68_TO_PROTOTYPE,
    LANDMARK_SUFFIXES,
    bosphorus_to_prototype,
    ibug68_to_prototype,
    load_landmarks_for_fit,
    read_landmarks,
    validate_landmarks,
    write_landmarks_csv,
    write_landmarks_fcsv,
    write_landmarks_json,
    write_landmarks_pp,
    write_landmarks_pts,
    write_landmarks_slicer,
)
from .obj import ObjData, read_obj
from .rangeimage import read_abs, read_bnt
from .scans import (
    SCAN_SUFFIXES,
    UNIT_SCALE,
    Scan,
    Units,
    declared_space,
    declared_units,
    estimate_normals,
    read_scan,
)
from .vrml import read_vrml, read_x3d
from .vtk import read_vtk
from .vtkxml import read_vtk_xml
from .writers import MESH_WRITE_SUFFIXES, write_mesh, write_obj, write_ply, write_vtk

__all__ = [
    "BOSPHORUS_LABELS", "BOSPHORUS_TO_PROTOTYPE", "IBUG68_NAMES", "IBUG68_TO_PROTOTYPE", "LANDMARK_SUFFIXES", "MESH_WRITE_SUFFIXES",
    "SCAN_SUFFIXES", "UNIT_SCALE", "GlbData", "ObjData", "Scan",
    "ScanWarning", "Units", "UnitsWarning", "bosphorus_to_prototype", "declared_space", "declared_units",
    "estimate_normals", "ibug68_to_prototype",
    "load_landmarks_for_fit", "read_abs", "read_bnt", "read_glb", "read_landmarks", "read_obj", "read_scan", "read_vrml", "read_vtk", "read_vtk_xml", "read_x3d",
    "validate_landmarks", "write_glb", "write_landmarks_csv", "write_landmarks_fcsv", "write_landmarks_json",
    "write_landmarks_pp", "write_landmarks_pts", "write_landmarks_slicer",
    "write_mesh", "write_obj", "write_ply", "write_vtk",
]
