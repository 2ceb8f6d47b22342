"""Read 3D face scans: meshes (OBJ, PLY, STL, OFF, GLB, VTK, VTP, VRML, X3D), range images (FRGC .abs, Bosphorus .bnt) and point clouds (PLY, XYZ, PTS, CSV).

Every reader returns a :class:`Scan` in millimetres with unit normals, keeping the
file's vertex order (OBJ is read by :func:`anatoface.io.obj.read_obj`, legacy VTK
by :func:`anatoface.io.vtk.read_vtk`, VTK XML by :func:`anatoface.io.vtkxml.read_vtk_xml`; the others by
``trimesh.load(..., process=False)``, which does not merge or reorder vertices —
except STL, a triangle soup whose exactly coincident corners are merged in order of
first appearance).

Decisions
---------
* **Units.** ``units`` scales the file to mm. Without it, the unit the file states
  (``UNITS=mm|cm|m``, as anatoface's PLY, OBJ and VTK writers put it in the header:
  :func:`declared_units`) is used, and a file that states none is taken as mm. When
  ``units`` is given and the file states another unit, ``units`` wins and a
  :class:`UnitsWarning` says so. When the bounding-box diagonal is implausible for a face or head scan
  (outside 50–1500 mm) a :class:`UnitsWarning` (and a log line) names the unit
  that would make it plausible (a face is about 150–400 mm across, a bust up to
  about 800 mm).
* **Non-finite coordinates.** Points with NaN/inf coordinates are dropped with a
  :class:`ScanWarning`, together with the faces that use them; the remaining
  vertices keep their relative order and :attr:`Scan.source_index` maps them back
  to the file. Fewer than 3 finite points is an :class:`InputError`, and so is a finite coordinate
  beyond :data:`MAX_COORDINATE` (a damaged file, or a no-data value the format does not declare). (Range
  scanners commonly mark missing samples with NaN, so even a majority of NaN points
  is accepted.)
* **Normals.** File normals are used when present for every vertex (OBJ ``vn``
  through the face corners, PLY ``nx ny nz``, XYZ/CSV columns); otherwise meshes get
  area-weighted vertex normals from their faces (the copies of a texture-seam vertex
  share one, :func:`anatoface.mesh.weld_seams`), and point clouds get PCA normals over
  the k nearest neighbours, oriented away from the centroid of the cloud (see
  :func:`estimate_normals`); mesh vertices that no face uses (the isolated returns of a
  range image) get PCA normals turned to agree with the face normals around them.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..mesh import vertex_normals, weld_seams
from ..mesh.cloud import estimate_normals
from ..mesh.cloud import pca_normals as _pca_normals
from ..mesh.threads import query_workers
from ._arrays import as_colors, as_faces
from ._common import (  # noqa: F401
    _GZ_FORMATS,
    _SPACE_TAG,
    _UNITS_TAG,
    MAX_COORDINATE,
    check_coordinates,
    scan_stem,
    scan_suffix,
)
from ._plybinary import read_binary_ply
from ._plycheck import check_ascii_ply
from ._warn import ScanWarning, UnitsWarning  # noqa: F401  (re-exported)
from ._warn import warn as _warn
from .gltf import read_glb
from .limits import current_limits
from .obj import read_obj
from .rangeimage import read_abs, read_bnt
from .vrml import read_vrml, read_x3d
from .vtk import read_vtk
from .vtkxml import read_vtk_xml

log = logging.getLogger(__name__)

Units = Literal["mm", "cm", "m"]
#: factor that turns one file unit into millimetres
UNIT_SCALE: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
#: plausible bounding-box diagonal of a face/head/bust scan, mm
PLAUSIBLE_DIAGONAL_MM: tuple[float, float] = (50.0, 1500.0)
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".vtk", ".vtp", ".vtu", ".wrl", ".wrz", ".x3d", ".x3dz")
#: range images of the face-recognition databases (FRGC, Bosphorus), triangulated on reading
RANGE_SUFFIXES = (".abs", ".bnt")
CLOUD_SUFFIXES = (".xyz", ".pts", ".csv")
SCAN_SUFFIXES = MESH_SUFFIXES + RANGE_SUFFIXES + CLOUD_SUFFIXES
def check_units(units: Units | None) -> float:
    """Scale factor to millimetres for ``units`` (``None`` means mm)."""
    if units is None:
        return 1.0
    if units not in UNIT_SCALE:
        raise InputError(f"`units` should be one of 'mm', 'cm', 'm', got {units!r}")
    return UNIT_SCALE[units]


def _unit_hint(raw_diag: float, units: str | None, what: str) -> None:
    """Warn when the diagonal (in mm after scaling) does not look like a head."""
    lo, hi = PLAUSIBLE_DIAGONAL_MM
    scale = check_units(units)
    diag = raw_diag * scale
    if lo <= diag <= hi or raw_diag == 0:
        return
    guess = [u for u, s in UNIT_SCALE.items() if 100.0 <= raw_diag * s <= 1000.0]
    assumed = units or "mm"
    hint = f"; it looks like {guess[0]}: pass --units {guess[0]} (API units={guess[0]!r})" if guess and guess[0] != assumed else ""
    _warn(f"{what} spans {diag:.4g} mm (bounding-box diagonal) when read as {assumed}, "
          f"which is implausible for a face or head scan{hint}", UnitsWarning)


def _unit_rows(n: np.ndarray) -> np.ndarray:
    """(N, 3) rows scaled to unit length; zero rows stay zero.

    Rows already of unit length (to 1e-12) are kept bit for bit, so that normalising twice changes
    nothing: a :class:`Scan` rebuilt by :func:`dataclasses.replace` (its ``__post_init__`` normalises the
    given normals again) has the same normals, and fits the same, as the one it came from.
    """
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(ln > 0, n, 0.0)
    np.divide(n, ln, out=out, where=(ln > 0) & (np.abs(ln - 1.0) > 1e-12))
    return out


@dataclass(frozen=True, eq=False)
class Scan:
    """A scanned surface in millimetres.

    Attributes
    ----------
    vertices : (N, 3) float64
        Positions, mm, in file order (minus dropped non-finite points).
    faces : (F, 3) int64 or None
        Triangles; ``None`` for a point cloud.
    normals : (N, 3) float64
        Unit normals (from the file, the faces, or PCA; see ``normals_source``).
        Computed when not given.
    colors : (N, 3) float64 in [0, 1] or None
        Per-vertex RGB.
    uv : (N, 2) float64 or None
        One texture coordinate per vertex (OBJ convention, v up; the first face
        corner wins at seams; NaN for vertices without one).
    corner_uv : (F, 3, 2) float64 or None
        Exact texture coordinate of every face corner (seams kept; NaN for a corner
        without one).
    texture : Path or None
        Texture image file (OBJ ``map_Kd``, PLY ``TextureFile``).
    texture_image : (H, W, 3) uint8 or None
        Embedded texture pixels (GLB), when there is no file.
    path : Path or None
        File the scan was read from.
    source_index : (N,) int64 or None
        File vertex index of each vertex when points were dropped or merged, else ``None``.
    normals_source : {'file', 'faces', 'pca', 'given'}
    space : {'LPS', 'RAS'} or None
        Anatomical coordinate system the file declares (3D Slicer writes ``SPACE=LPS`` or
        ``SPACE=RAS`` into the header of the VTK, OBJ, PLY and STL files it saves, and a
        ``SPACE`` field into VTP files); ``None`` when it declares none. :func:`anatoface.io.read_landmarks` uses it to bring 3D Slicer
        markups into the scan's coordinates.
    units : {'mm', 'cm', 'm'} or None
        The unit the file's coordinates were read in (:attr:`vertices` are mm whatever it is):
        ``units`` of :func:`read_scan`, else the unit the file states (:func:`declared_units`);
        ``None`` when neither says (taken as mm).
    """

    vertices: np.ndarray
    faces: np.ndarray | None = None
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    uv: np.ndarray | None = None
    corner_uv: np.ndarray | None = None
    texture: Path | None = None
    texture_image: np.ndarray | None = None
    path: Path | None = None
    source_index: np.ndarray | None = None
    normals_source: str = "given"
    space: str | None = None
    units: str | None = None

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"`vertices` should have shape (N, 3), shape is {v.shape}")
        if len(v) < 3:
            raise InputError(f"empty scan: {len(v)} points (need at least 3)")
        if not np.isfinite(v).all():
            raise InputError("`vertices` contains NaN or infinite values (use Scan.from_arrays to drop them)")
        n = len(v)
        set_ = object.__setattr__
        set_(self, "vertices", v)
        f = self.faces
        if f is not None:
            f = as_faces("faces", f, n)
            f = f if len(f) else None
        set_(self, "faces", f)
        if self.colors is not None:
            c = np.asarray(self.colors, dtype=np.float64)
            if c.shape != (n, 3):
                raise InputError(f"`colors` should have shape ({n}, 3), shape is {c.shape}")
            set_(self, "colors", c)
        if self.uv is not None:
            t = np.asarray(self.uv, dtype=np.float64)
            if t.shape != (n, 2):
                raise InputError(f"`uv` should have shape ({n}, 2), shape is {t.shape}")
            set_(self, "uv", t)
        if self.corner_uv is not None:
            cu = np.asarray(self.corner_uv, dtype=np.float64)
            nf = 0 if f is None else len(f)
            if cu.shape != (nf, 3, 2):
                raise InputError(f"`corner_uv` should have shape ({nf}, 3, 2), shape is {cu.shape}")
            set_(self, "corner_uv", cu)
        if self.texture is not None:
            set_(self, "texture", Path(self.texture))
        if self.path is not None:
            set_(self, "path", Path(self.path))
        if self.source_index is not None:
            si = np.asarray(self.source_index, dtype=np.int64)
            if si.shape != (n,):
                raise InputError(f"`source_index` should have shape ({n},), shape is {si.shape}")
            set_(self, "source_index", si)
        if self.normals is not None:
            nr = np.asarray(self.normals, dtype=np.float64)
            if nr.shape != (n, 3):
                raise InputError(f"`normals` should have shape ({n}, 3), shape is {nr.shape}")
            if not np.isfinite(nr).all():
                raise InputError("`normals` contains NaN or infinite values")
            set_(self, "normals", _unit_rows(nr))
        else:
            nr, source = self._compute_normals(v, f)
            set_(self, "normals", nr)
            set_(self, "normals_source", source)

    @staticmethod
    def _compute_normals(v: np.ndarray, f: np.ndarray | None) -> tuple[np.ndarray, str]:
        if f is None:
            return estimate_normals(v), "pca"

        nr = vertex_normals(v, f, merge=weld_seams(v, f)[0])  # seam copies share one normal
        bad = np.linalg.norm(nr, axis=1) == 0
        if bad.all():
            return estimate_normals(v), "faces"
        if bad.any():
            # isolated or fully degenerate vertices: PCA over their neighbourhood, turned to agree with
            # the face normals of the vertices around them (away from the centroid where none has one)
            q = v[bad]
            _, idx = cKDTree(v).query(q, k=min(16, len(v)), workers=query_workers(len(q)))
            pca = _pca_normals(v, idx)
            ref = nr[idx].sum(axis=1)  # the neighbours' face normals
            lone = np.linalg.norm(ref, axis=1) < 1e-9
            ref[lone] = q[lone] - v.mean(axis=0)
            pca[np.einsum("ij,ij->i", pca, ref) < 0] *= -1.0
            nr[bad] = _unit_rows(pca)
        return nr, "faces"

    @classmethod
    def from_arrays(cls, vertices, faces=None, *, normals=None, colors=None, uv=None,
                    corner_uv=None, texture=None, units: Units | None = "mm") -> Scan:
        """Build a scan from arrays (the API path).

        Parameters
        ----------
        vertices : (N, 3) float
            Positions in ``units``. Non-finite rows are dropped with a
            :class:`ScanWarning` (with the faces that use them).
        faces : (F, 3) int, optional
        normals : (N, 3) float, optional
            Computed when absent.
        colors : (N, 3) float in [0, 1] or uint8, optional
        uv : (N, 2) float, optional
        corner_uv : (F, 3, 2) float, optional
        texture : str or Path, optional
        units : {'mm', 'cm', 'm'} or None
            Units of ``vertices`` (default mm). ``None``: assume mm and warn when
            the size suggests another unit.

        Returns
        -------
        Scan

        Examples
        --------
        >>> s = Scan.from_arrays(np.eye(3) * 0.1, [[0, 1, 2]], units="m")
        >>> float(s.vertices.max()), s.normals_source
        (100.0, 'faces')
        """
        v = np.asarray(vertices, dtype=np.float64) if not isinstance(vertices, np.ndarray) else vertices
        raw = {"vertices": v, "faces": None if faces is None else np.asarray(faces),
               "normals": normals, "colors": colors, "uv": uv, "corner_uv": corner_uv,
               "texture": texture}
        return _finish(raw, units=units, path=None, warn_units=units is None)

    def __repr__(self) -> str:
        parts = [f"{len(self.vertices)} vertices",
                 "point cloud" if self.faces is None else f"{len(self.faces)} faces",
                 f"normals from {self.normals_source}"]
        if self.colors is not None:
            parts.append("colours")
        if self.uv is not None:
            parts.append("uv")
        if self.texture is not None:
            parts.append(f"texture={self.texture.name}")
        elif self.texture_image is not None:
            parts.append("embedded texture")
        if self.path is not None:
            parts.append(f"path={str(self.path)!r}")
        return f"Scan({', '.join(parts)})"

    # -- conveniences ---------------------------------------------------------------
    @property
    def is_point_cloud(self) -> bool:
        """True when the scan has no faces."""
        return self.faces is None

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner, mm."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal, mm."""
        b = self.bounds
        return float(np.linalg.norm(b[1] - b[0]))

    def texture_array(self) -> np.ndarray | None:
        """The texture as (H, W, 3) uint8 pixels (loaded from ``texture``), or ``None``."""
        if self.texture_image is not None:
            return self.texture_image
        if self.texture is None:
            return None
        from PIL import Image

        try:
            with Image.open(self.texture) as im:  # (an RGB image as decoded: convert would copy it)
                return np.asarray(im if im.mode == "RGB" else im.convert("RGB"))
        except Exception as exc:  # PIL raises many types for bad images
            raise InputError(f"cannot read texture {self.texture} ({type(exc).__name__})") from None


# --------------------------------------------------------------------------------------
# format readers: each returns a dict of raw fields in file units


def _mtl_texture(obj_path: Path, mtllib: str | None, face_material: np.ndarray,
                 materials: list[str]) -> Path | None:
    """Texture file (``map_Kd``) of the material used by most faces, from the OBJ's MTL."""
    if not mtllib:
        return None
    base = obj_path.parent
    cands = [mtllib, *mtllib.split()]
    mtl = next((base / c.replace("\\", "/") for c in cands if (base / c.replace("\\", "/")).is_file()), None)
    if mtl is None:
        _warn(f"{obj_path}: material library {mtllib!r} not found; texture ignored")
        return None
    maps: dict[str, str] = {}
    current = None
    try:
        text = mtl.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        _warn(f"{mtl}: cannot read material library ({exc.strerror}); texture ignored")
        return None
    for line in text.splitlines():
        parts = line.strip().split()
        if not parts:
            continue
        if parts[0] == "newmtl":
            current = " ".join(parts[1:])
        elif parts[0].lower() == "map_kd" and current is not None and len(parts) > 1:
            maps[current] = _map_filename(parts[1:])
    if not maps:
        return None
    counts = np.bincount(face_material[face_material >= 0], minlength=len(materials)) \
        if len(materials) else np.zeros(0, int)
    order = [materials[i] for i in np.argsort(-counts, kind="stable")] + list(maps)
    name = next(maps[m] for m in order if m in maps)
    rel = name.replace("\\", "/")
    for cand in (mtl.parent / rel, base / rel, base / Path(rel).name):
        if cand.is_file():
            return cand
    _warn(f"{obj_path}: texture {name!r} named by {mtl.name} not found; texture ignored")
    return None


#: number of arguments of each MTL texture-map option (-o/-s/-t take 1 to 3 numbers)
_MAP_OPTIONS = {"-blendu": 1, "-blendv": 1, "-bm": 1, "-boost": 1, "-cc": 1, "-clamp": 1,
                "-imfchan": 1, "-mm": 2, "-texres": 1, "-type": 1, "-o": 3, "-s": 3, "-t": 3}


def _map_filename(toks: list[str]) -> str:
    """The file name of a ``map_Kd [options] file name`` statement (names may contain spaces)."""
    i = 0
    while i < len(toks) - 1 and toks[i].lower() in _MAP_OPTIONS:
        n = _MAP_OPTIONS[toks[i].lower()]
        i += 1
        if toks[i - 1].lower() in ("-o", "-s", "-t"):
            k = 0
            while k < n and i < len(toks) - 1 and _is_float(toks[i]):
                i, k = i + 1, k + 1
        else:
            i += n
    return " ".join(toks[i:])


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _read_obj_scan(path: Path) -> dict:
    o = read_obj(path)
    v = o.vertices
    faces = o.faces if len(o.faces) else None
    out: dict = {"vertices": v, "faces": faces, "colors": o.colors}
    if faces is not None and len(o.uv) and (o.face_uv >= 0).any():
        cu = np.full((len(faces), 3, 2), np.nan)
        ok = o.face_uv >= 0
        cu[ok] = o.uv[o.face_uv[ok]]
        out["corner_uv"] = cu
        out["uv"] = o.per_vertex_uv()
    if len(o.normals):
        if faces is not None and o.face_normal is not None and (o.face_normal >= 0).all():
            acc = np.zeros_like(v)
            np.add.at(acc, faces.ravel(), o.normals[o.face_normal.ravel()])
            if (np.linalg.norm(acc, axis=1) > 0).all():
                out["normals"] = acc
        elif faces is None and len(o.normals) == len(v):
            out["normals"] = o.normals
    tex = _mtl_texture(path, o.mtllib, o.face_material, o.materials)
    if tex is not None and "uv" not in out:
        _warn(f"{path}: texture {tex.name} given but the faces have no UVs; texture ignored")
        tex = None
    out["texture"] = tex
    return out


def _ply_fields(obj) -> dict:
    """Extra per-vertex PLY properties (normals, colours) from trimesh's raw PLY data."""
    raw = (getattr(obj, "metadata", None) or {}).get("_ply_raw") or {}
    data = (raw.get("vertex") or {}).get("data")
    out: dict = {}
    if isinstance(data, Mapping):  # ASCII PLY: dict of (N, 1) columns
        cols = {k: np.asarray(c).reshape(-1) for k, c in data.items()}
    elif data is not None and hasattr(data, "dtype") and data.dtype.names is not None:
        cols = {k: data[k] for k in data.dtype.names}
    else:
        return out
    data, names = cols, tuple(cols)
    if all(n in names for n in ("nx", "ny", "nz")):
        out["normals"] = np.column_stack([data[n] for n in ("nx", "ny", "nz")]).astype(np.float64)
    for keys in (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue")):
        if all(n in names for n in keys):
            c = np.column_stack([data[n] for n in keys]).astype(np.float64)
            out["colors"] = c / 255.0 if data[keys[0]].dtype.kind in "iu" or c.max() > 1 else c
            break
    return out


def _ply_texture_name(head: list[bytes]) -> str | None:
    """The ``comment TextureFile NAME`` among a PLY header's comment lines ``head``
    (:func:`_header_lines`), if any."""
    for line in head:
        parts = line.decode("latin-1").strip().split(None, 2)
        if len(parts) == 3 and parts[0] == "comment" and parts[1].lower() == "texturefile":
            return parts[2].strip()
    return None


def _read_trimesh(path: Path, suffix: str, head: list[bytes]) -> dict:
    if suffix == ".ply":
        fast = read_binary_ply(path)  # the common binary triangle layout, as trimesh reads it
        if fast is not None:
            return fast
        check_ascii_ply(path)  # trimesh's ASCII reader accepts counts that the data does not hold
    import trimesh  # heavy (shapely, networkx, ...): loaded when a file needs it, not by `import anatoface.io`

    try:
        kw = {"force": "mesh"} if suffix == ".glb" else {}
        obj = trimesh.load(str(path), file_type=suffix[1:], process=False, **kw)
        if suffix == ".glb" and len(getattr(obj, "vertices", ())) == 0:
            g = read_glb(path)  # a point primitive, which trimesh's force="mesh" drops
            return {"vertices": g.vertices, "faces": g.faces, "normals": g.normals,
                    "colors": None if g.colors is None else g.colors[:, :3]}
    except InputError:
        raise
    except Exception as exc:  # trimesh raises many types on bad files
        raise InputError(f"{path}: cannot read {suffix[1:].upper()} file "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    if isinstance(obj, trimesh.Scene):
        geoms = [g for g in obj.dump() if hasattr(g, "vertices")] if obj.geometry else []
        if not geoms:
            raise InputError(f"empty scan: {path} has no vertices")
        obj = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    out: dict = {"vertices": np.asarray(obj.vertices, dtype=np.float64)}
    faces = getattr(obj, "faces", None)
    out["faces"] = np.asarray(faces, dtype=np.int64) if faces is not None and len(faces) else None
    out.update(_ply_fields(obj) if suffix == ".ply" else {})
    visual = getattr(obj, "visual", None)
    kind = getattr(visual, "kind", None)
    if kind == "vertex" and "colors" not in out:
        vc = np.asarray(visual.vertex_colors)
        if vc.ndim == 2 and vc.shape[0] == len(out["vertices"]) and vc.shape[1] >= 3:
            out["colors"] = vc[:, :3].astype(np.float64) / 255.0
    elif kind == "texture" and getattr(visual, "uv", None) is not None and len(visual.uv) == len(out["vertices"]):
        uv = np.asarray(visual.uv, dtype=np.float64)
        out["uv"] = uv
        if out["faces"] is not None:
            out["corner_uv"] = uv[out["faces"]]
        mat = getattr(visual, "material", None)
        img = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
        tex_name = _ply_texture_name(head) if suffix == ".ply" else None
        if tex_name and (path.parent / tex_name).is_file():
            out["texture"] = path.parent / tex_name
        elif img is not None:
            try:
                out["texture_image"] = np.asarray(img.convert("RGB"))
            except Exception:  # PIL may fail on odd embedded images; keep the geometry
                _warn(f"{path}: embedded texture could not be decoded; texture ignored")
    if suffix == ".stl" and out["faces"] is not None:
        v = out["vertices"]
        finite = np.isfinite(v).all(axis=1)
        if finite.all():
            _, first, inv = np.unique(v, axis=0, return_index=True, return_inverse=True)
            order = np.argsort(first, kind="stable")
            rank = np.empty_like(order)
            rank[order] = np.arange(len(order))
            out["vertices"] = v[first[order]]
            out["faces"] = rank[inv.ravel()][out["faces"]]
            out["source_index"] = first[order]
    return out


_COLUMN_ALIASES = {
    "x": "x", "y": "y", "z": "z",
    "nx": "nx", "ny": "ny", "nz": "nz", "normal_x": "nx", "normal_y": "ny", "normal_z": "nz",
    "r": "r", "g": "g", "b": "b", "red": "r", "green": "g", "blue": "b",
}


def _read_text_cloud(path: Path) -> dict:
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text point cloud (binary content)") from None
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(("#", "//"))]
    if not lines:
        raise InputError(f"empty scan: {path} has no points")
    first = lines[0]
    delim = "," if "," in first else (";" if ";" in first else None)

    def split(ln: str) -> list[str]:
        return [t.strip() for t in (ln.split(delim) if delim else ln.split())]

    header = None
    toks = split(first)
    if not all(_is_float(t) for t in toks if t):
        header = [t.lower().strip("\"' ") for t in toks]
        lines = lines[1:]
    elif len(toks) == 1 and len(lines) > 1 and len(split(lines[1])) >= 3:
        lines = lines[1:]  # PTS point-count line
    if not lines:
        raise InputError(f"empty scan: {path} has no points")
    try:
        data = np.loadtxt(lines, delimiter=delim, ndmin=2, dtype=np.float64)
    except (ValueError, IndexError, TypeError) as exc:
        raise InputError(f"{path}: cannot parse point rows ({str(exc).splitlines()[0]})") from None
    ncol = data.shape[1]
    cols: dict[str, int] = {}
    if header is not None:
        if len(header) != ncol:
            raise InputError(f"{path}: header has {len(header)} columns, rows have {ncol}")
        for i, h in enumerate(header):
            if h in _COLUMN_ALIASES:
                cols.setdefault(_COLUMN_ALIASES[h], i)
        if not all(c in cols for c in "xyz"):
            raise InputError(f"{path}: header {header} has no x, y, z columns")
    else:
        if ncol < 3:
            raise InputError(f"{path}: point rows need at least 3 columns (x y z), found {ncol}")
        cols.update(x=0, y=1, z=2)
        if ncol in (6, 9):
            c36 = data[:, 3:6]
            # integer values above 1 in columns 4-6 are colours (0-255), otherwise normals
            looks_rgb = np.isfinite(c36).all() and np.all(c36 == np.round(c36)) and np.nanmax(c36) > 1
            if ncol == 6 and looks_rgb:
                cols.update(r=3, g=4, b=5)
            else:
                cols.update(nx=3, ny=4, nz=5)
                if ncol == 9:
                    cols.update(r=6, g=7, b=8)
        elif ncol == 7:  # Leica PTS: x y z intensity r g b
            cols.update(r=4, g=5, b=6)
        elif ncol != 3 and ncol != 4:
            log.info("%s: %d columns; using the first three as x y z", path, ncol)
    out: dict = {"vertices": data[:, [cols["x"], cols["y"], cols["z"]]], "faces": None}
    if all(c in cols for c in ("nx", "ny", "nz")):
        out["normals"] = data[:, [cols["nx"], cols["ny"], cols["nz"]]]
    if all(c in cols for c in "rgb"):
        c = data[:, [cols["r"], cols["g"], cols["b"]]]
        if np.isfinite(c).all():
            out["colors"] = c / 255.0 if c.max() > 1 else c
    return out


# --------------------------------------------------------------------------------------


def _finish(raw: dict, *, units: Units | None, path: Path | None, warn_units: bool) -> Scan:
    """Drop non-finite points, scale to mm, check size, build the Scan."""
    what = str(path) if path is not None else "scan"
    scale = check_units(units)
    v = np.asarray(raw["vertices"], dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"`vertices` should have shape (N, 3), shape is {v.shape}")
    if len(v) == 0:
        raise InputError(f"empty scan: {what} has no points")
    faces = raw.get("faces")
    if faces is not None:
        faces = as_faces("faces", faces, len(v))
        if len(faces) == 0:
            faces = None
    normals = raw.get("normals")
    colors = raw.get("colors")
    uv = raw.get("uv")
    corner_uv = raw.get("corner_uv")
    source_index = raw.get("source_index")
    n = len(v)
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != (n, 3) or not np.isfinite(normals).all() or \
                (np.linalg.norm(normals, axis=1) == 0).any():
            log.info("%s: file normals unusable; recomputing", what)
            normals = None
    if colors is not None:
        try:
            colors = as_colors("colors", colors, n)[:, :3]
        except InputError as exc:
            if path is None:
                raise
            _warn(f"{what}: vertex colours unusable ({exc}); ignored")
            colors = None
    good = np.isfinite(v).all(axis=1)
    if not good.all():
        kept = int(good.sum())
        if kept < 3:
            raise InputError(f"{what}: {n - kept} of {n} points have NaN/inf coordinates; "
                             "fewer than 3 usable points remain")
        _warn(f"{what}: dropped {n - kept} of {n} points with NaN/inf coordinates")
        new = np.cumsum(good) - 1
        if faces is not None:
            keep_f = good[faces].all(axis=1)
            faces = new[faces[keep_f]]
            if corner_uv is not None:
                corner_uv = np.asarray(corner_uv)[keep_f]
            if len(faces) == 0:
                faces, corner_uv = None, None
        v = v[good]
        normals = None if normals is None else normals[good]
        colors = None if colors is None else colors[good]
        uv = None if uv is None else np.asarray(uv)[good]
        base = np.arange(n) if source_index is None else np.asarray(source_index)
        source_index = base[good]
    if len(v) < 3:
        raise InputError(f"empty scan: {what} has {len(v)} points (need at least 3)")
    check_coordinates(v, what)
    raw_diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if warn_units or path is not None:
        _unit_hint(raw_diag, units, what)
    v = v * scale
    if faces is None:
        corner_uv = None
    scan = Scan(
        vertices=v, faces=faces, normals=normals, colors=colors,
        uv=None if uv is None else np.asarray(uv, dtype=np.float64),
        corner_uv=corner_uv, texture=raw.get("texture"), texture_image=raw.get("texture_image"),
        path=path, source_index=source_index, space=raw.get("space"), units=units,
    )
    if normals is not None:
        object.__setattr__(scan, "normals_source", "file" if path is not None else "given")
    return scan


def check_space(space: str | None) -> str | None:
    """``space`` if it is ``'LPS'``, ``'RAS'`` or ``None`` (an anatomical coordinate system), else InputError."""
    if space is not None and space not in ("LPS", "RAS"):
        raise InputError(f"`space` should be 'LPS', 'RAS' or None, got {space!r}")
    return space


def declared_space(path: str | Path) -> str | None:
    """The coordinate system (``'LPS'`` or ``'RAS'``) a mesh file's header declares, if any.

    3D Slicer (since 4.11) writes ``SPACE=LPS`` (its default) or ``SPACE=RAS`` into the
    header of the VTK, OBJ, PLY and STL files it saves: the VTK title line, OBJ ``#`` lines
    before the first vertex, PLY ``comment`` lines, the STL header (the 80-byte binary header
    or the ``solid`` line).

    Parameters
    ----------
    path : str or Path
        VTK, OBJ, PLY or STL file.

    Returns
    -------
    {'LPS', 'RAS'} or None

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "m.obj")
    >>> _ = open(p, "w").write("# 3D Slicer output. SPACE=LPS\\nv 0 0 0\\n")
    >>> declared_space(p)
    'LPS'
    """
    return _header_tag(_header_lines(path), _SPACE_TAG)


def declared_units(path: str | Path) -> str | None:
    """The length unit (``'mm'``, ``'cm'`` or ``'m'``) a mesh file's header states, if any.

    anatoface's writers state it as ``UNITS=...``: a PLY ``comment`` line, an OBJ ``#`` line
    before the first vertex, the legacy VTK title line (the header lines :func:`declared_space`
    reads). :func:`read_scan` reads a file in this unit unless ``units`` is given.

    Parameters
    ----------
    path : str or Path
        VTK, OBJ, PLY or STL file.

    Returns
    -------
    {'mm', 'cm', 'm'} or None
        ``None`` when the header states no unit, or the file cannot be read.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "m.ply")
    >>> _ = open(p, "w").write("ply\\nformat ascii 1.0\\ncomment UNITS=m\\nelement vertex 0\\nend_header\\n")
    >>> declared_units(p)
    'm'
    """
    return _header_tag(_header_lines(path), _UNITS_TAG)


def _header_tag(lines: list[bytes], tag) -> str | None:
    """The value of the first match of ``tag`` (a bytes regex with one group) in header ``lines``
    (:func:`_header_lines`)."""
    for ln in lines:
        m = tag.search(ln)
        if m:
            return m.group(1).decode()
    return None


def _header_lines(path: str | Path) -> list[bytes]:
    """The header lines of a VTK, OBJ, PLY or STL file that may carry tags (empty when unreadable)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(65536)
    except OSError:
        return []
    suffix = path.suffix.lower()
    if suffix == ".vtk":  # the title line
        return head.split(b"\n", 2)[1:2]
    if suffix == ".stl":
        return [head[:80]] if not head.lstrip().lower().startswith(b"solid") else head.splitlines()[:1]
    if suffix == ".ply":
        end = head.find(b"end_header")
        return [ln for ln in head[:end if end >= 0 else len(head)].splitlines()
                if ln.strip().startswith((b"comment", b"obj_info"))]
    lines = []  # OBJ: the comment block before the data
    for ln in head.splitlines():
        t = ln.strip()
        if t and not t.startswith(b"#") and not t.startswith((b"mtllib",)):
            break
        lines.append(t)
    return lines


def read_scan(path: str | Path, *, units: Units | None = None) -> Scan:
    """Read a face scan (mesh or point cloud) in millimetres.

    Parameters
    ----------
    path : str or Path
        ``.obj``, ``.ply``, ``.stl``, ``.off``, ``.glb``, ``.vtk``, ``.vtp``, ``.vtu``, ``.wrl`` (VRML97, also
        gzip-compressed as ``.wrl.gz`` or ``.wrz``), ``.x3d``/``.x3dz`` (X3D's XML encoding; :mod:`anatoface.io.vrml`) (meshes; PLY and VRML may also be
        point clouds), ``.abs`` (or ``.abs.gz``) and ``.bnt`` (FRGC and Bosphorus range images, triangulated
        with their colour image as texture: :mod:`anatoface.io.rangeimage`) or ``.xyz``, ``.pts``, ``.csv`` (point clouds: rows
        ``x y z [nx ny nz]``, comma-, semicolon- or space-separated, ``#`` comments;
        an optional header names the columns ``x,y,z,nx,ny,nz,r,g,b`` (or
        ``red,green,blue``). Without a header: 3 columns xyz, 4 xyz + intensity
        (ignored), 6 xyz + normals (xyz + RGB when columns 4-6 are integers above 1),
        7 Leica PTS xyz + intensity + RGB, 9 xyz + normals + RGB; a PTS point-count
        line is skipped. The GLB morph targets and animations are not part of a scan.
    units : {'mm', 'cm', 'm'} or None
        Units of the file. ``None``: the unit the file states (``UNITS=``, as anatoface's own
        PLY, OBJ and VTK files do: :func:`declared_units`), else millimetres, with a
        :class:`UnitsWarning` when the scan's size suggests another unit. Given, it wins over a
        unit the file states; a different stated unit gives a :class:`UnitsWarning`.

    Returns
    -------
    Scan

    Raises
    ------
    InputError
        Missing file, unknown extension, unreadable or corrupt file, empty scan,
        or fewer than 3 finite points.
    InputTooLargeError
        A file past :mod:`anatoface.io.limits` (size, decompressed size, scene expansion).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "tri.xyz")
    >>> _ = open(p, "w").write("0 0 0\\n10 0 0\\n0 10 0\\n")
    >>> read_scan(p, units="cm").vertices[1].tolist()
    [100.0, 0.0, 0.0]
    """
    path = Path(path)
    check_units(units)
    suffix = scan_suffix(path)
    if suffix not in SCAN_SUFFIXES:
        raise InputError(f"{path}: unknown scan format {suffix or '(no extension)'!r}; "
                         f"expected one of {', '.join(SCAN_SUFFIXES)}")
    if not path.is_file():
        raise InputError(f"no such file: {path}")
    size = path.stat().st_size
    if size == 0:
        raise InputError(f"empty scan: {path} is an empty file")

    lim = current_limits()
    if size > lim.max_input_bytes:  # every format: before any reader takes it into memory
        raise lim.too_large(f"{path}: a file of {size / 2**20:,.0f} MiB", "max_input_mib")
    # the header lines that may carry tags (declared_space, declared_units; a PLY's TextureFile), read once
    head = _header_lines(path) if suffix in (".obj", ".ply", ".stl", ".vtk") else []
    if suffix == ".obj":
        raw = _read_obj_scan(path)
    elif suffix == ".vtk":
        raw = read_vtk(path)
    elif suffix in (".vtp", ".vtu"):
        raw = read_vtk_xml(path)
    elif suffix in (".wrl", ".wrz"):
        raw = read_vrml(path)
    elif suffix in (".x3d", ".x3dz"):
        raw = read_x3d(path)
    elif suffix in RANGE_SUFFIXES:
        raw = (read_abs if suffix == ".abs" else read_bnt)(path)
    elif suffix in CLOUD_SUFFIXES:
        raw = _read_text_cloud(path)
    else:
        raw = _read_trimesh(path, suffix, head)
    if suffix in (".obj", ".ply", ".stl"):  # the VTK readers take the space from the file they parse
        raw["space"] = _header_tag(head, _SPACE_TAG)
    stated = _header_tag(head, _UNITS_TAG)
    if units is not None and stated is not None and stated != units:
        _warn(f"{path} states its coordinates are in {stated} (UNITS={stated} in its header); read in "
              f"{units}, as --units (API units=) asks", UnitsWarning)
    scan = _finish(raw, units=units or stated, path=path, warn_units=units is None and stated is None)
    log.info("read %s: %d vertices, %s faces, normals from %s", path, len(scan.vertices),
             "no" if scan.faces is None else len(scan.faces), scan.normals_source)
    return scan
