"""The model bundle: every layer of a reconstructed head in one ``.npz`` file.

A bundle is what ``anatoface reconstruct`` writes as ``model.npz`` and what
``anatoface animate`` and ``anatoface view`` read. Arrays are stored as they are;
dictionaries (muscles, report, metadata) as JSON strings. Unknown keys written by
newer versions are kept in ``extra`` and written back unchanged.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .errors import InputError
from .fsutil import BUNDLE_MARKER, atomic_path, zip_has_member
from .io.structured import loads_json
from .muscles import LinearMuscle, MuscleSet, SheetMuscle
from .prototype import load_prototype

BUNDLE_FORMAT = "anatoface-model"
BUNDLE_VERSION = 1

_ARRAYS = ("skin_vertices", "skin_faces", "ict_index", "skin_uv", "status", "transform",
           "landmarks_scan", "landmarks_model", "skull_vertices", "skull_faces",
           "prototype_vertices")
_JSON = ("landmark_names", "muscles", "report", "meta")


#: deflate level of model.npz: 1 writes james's bundle in half the CPU of numpy's default (6), 2 % larger
NPZ_COMPRESSLEVEL = 1


def _savez(fh, arrays: Mapping[str, np.ndarray]) -> None:
    """``np.savez_compressed(fh, **arrays)`` at deflate level :data:`NPZ_COMPRESSLEVEL` (``np.load`` reads it)."""
    with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=NPZ_COMPRESSLEVEL,
                         allowZip64=True) as zf:
        for key, val in arrays.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(val), allow_pickle=True)  # as np.savez_compressed


@dataclass(frozen=True, eq=False)
class ModelBundle:
    """A reconstructed (or prototype) layered head.

    Attributes
    ----------
    skin_vertices : (V, 3) float64, mm
        Fitted skin in the scan's frame, prototype vertex order.
    skin_faces : (F, 3) int64
        Prototype skin triangles.
    ict_index : (V,) int64
        ICT-FaceKit vertex id of each skin vertex.
    status : (V,) int8
        1 where the vertex was attached to scan data at the end of the fit,
        0 where it followed the elastic skin only (holes, missing regions).
    transform : (4, 4) float64
        Similarity that maps the prototype frame into the scan frame
        (``x_scan = s R x + t`` as a homogeneous matrix).
    prototype_vertices : (V, 3) float64, mm or None
        Prototype skin in the scan frame (after alignment, before fitting).
    skin_uv : (V, 2) float64 or None
    landmark_names : list of str
    landmarks_scan, landmarks_model : (K, 3) float64, mm or None
        The scan's landmarks and the fitted skin's landmark vertices.
    skull_vertices : (S, 3) float64, mm or None
    skull_faces : (G, 3) int64 or None
    muscles : dict or None
        Adapted muscle layer in JSON form (:meth:`anatoface.muscles.MuscleSet.to_dict`).
    report : dict
        Fit figures (distances in mm, seconds, coverage).
    meta : dict
        Provenance: version, scan path, parameters.
    """

    skin_vertices: np.ndarray
    skin_faces: np.ndarray
    ict_index: np.ndarray
    status: np.ndarray
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    prototype_vertices: np.ndarray | None = None
    skin_uv: np.ndarray | None = None
    landmark_names: list[str] = field(default_factory=list)
    landmarks_scan: np.ndarray | None = None
    landmarks_model: np.ndarray | None = None
    skull_vertices: np.ndarray | None = None
    skull_faces: np.ndarray | None = None
    muscles: dict | None = None
    report: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_reconstruction(cls, rec: Any, *, meta: Mapping[str, Any] | None = None) -> ModelBundle:
        """The bundle of a :class:`anatoface.reconstruct.Reconstruction` (skin, layers, report, provenance)."""
        skin = (rec.prototype if rec.prototype is not None else load_prototype()).skin
        m = {"anatoface_version": __version__, "params": rec.params.to_dict()}
        if meta:
            m.update(meta)
        kw: dict[str, Any] = {}
        if "skull_vertices" in rec.layers:
            kw["skull_vertices"] = rec.layers["skull_vertices"]
            kw["skull_faces"] = rec.layers.get("skull_faces")
        if "muscles" in rec.layers:
            kw["muscles"] = rec.layers["muscles"]
            m["muscles_frame"] = "scan"
        return cls(
            skin_vertices=rec.vertices, skin_faces=rec.faces, ict_index=skin.ict_index,
            status=rec.status.astype(np.int8), transform=rec.transform,
            prototype_vertices=rec.prototype_vertices, skin_uv=skin.uv,
            landmark_names=list(rec.landmark_names), landmarks_scan=rec.landmarks_scan,
            landmarks_model=rec.landmarks_model, report=rec.report, meta=m, **kw)

    def replace(self, **changes: Any) -> ModelBundle:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def save(self, path: str | Path) -> Path:
        """Write the bundle atomically (temporary file, then rename).

        Parameters
        ----------
        path : str or Path
            Target ``.npz`` path.

        Returns
        -------
        Path
        """
        path = Path(path)
        out: dict[str, np.ndarray] = {
            "format": np.array(BUNDLE_FORMAT), "version": np.array(BUNDLE_VERSION)}
        for name in _ARRAYS:
            val = getattr(self, name)
            if val is not None:
                out[name] = np.asarray(val)
        for name in _JSON:
            out[name] = np.array(json.dumps(getattr(self, name), default=json_default))
        for k, v in self.extra.items():
            out[k] = np.asarray(v)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            _savez(fh, out)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ModelBundle:
        """Read and check a bundle written by :meth:`save`.

        Every read is guarded and every layer checked, so a damaged or foreign file
        gives one :class:`~anatoface.errors.InputError` line naming the file and the
        problem instead of a failure deep inside a command.

        Parameters
        ----------
        path : str or Path
            A model folder written by ``anatoface reconstruct`` (holding ``model.npz``)
            or the ``.npz`` file itself.

        Returns
        -------
        ModelBundle
            With ``skin_vertices``, ``prototype_vertices``, ``skull_vertices`` and the
            landmark arrays as float64 (mm), faces as int64.

        Raises
        ------
        InputError
            Missing file; not an anatoface model (another kind of file, an npz
            without the bundle marker); a damaged archive (bad CRC, truncated
            member, invalid JSON); a newer bundle version; or inconsistent layers:
            vertices not (V, 3) finite numbers, faces not (F, 3) integers in
            ``[0, V)``, per-vertex arrays (``ict_index``, ``status``, ``skin_uv``,
            ``prototype_vertices``) not of length V, skull faces outside the skull,
            landmark arrays not (K, 3), or a muscle layer that cannot be read or
            whose skin anchors lie outside the skin.
        """
        src = _bundle_file(Path(path))
        raw = _read_members(src)
        kw = _decode(raw, src, {f.name for f in fields(cls)})
        _validate(kw, src)
        return cls(**kw)


# --------------------------------------------------------------------------- loading and checks

#: largest coordinate (mm) a model layer may hold (a head is a few hundred mm across)
MAX_COORDINATE_MM = 1e6
_HINT = "pass a model folder written by `anatoface reconstruct` (with model.npz) or its model.npz"
_REQUIRED = ("skin_vertices", "skin_faces", "ict_index", "status")


def _why(exc: BaseException) -> str:
    """An exception as a short single line (for messages that embed it)."""
    if isinstance(exc, KeyError) and exc.args:
        return f"missing key {exc.args[0]!r}"
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def _bundle_file(path: Path) -> Path:
    """The ``model.npz`` that ``path`` (a model folder or the file) names; checks it is a zip archive."""
    npz = path / "model.npz" if path.is_dir() else path
    if not npz.is_file():
        if path.is_dir():
            raise InputError(f"no model bundle in {path} (no model.npz): {_HINT}")
        raise InputError(f"no model bundle at {path}: {_HINT}")
    try:
        is_zip = zipfile.is_zipfile(npz)
    except OSError as exc:
        raise InputError(f"cannot read {npz}: {exc.strerror or _why(exc)}") from None
    if not is_zip:
        if npz.suffix.lower() == ".npz":
            raise InputError(f"{npz} is not a readable .npz archive (truncated or damaged?); "
                             "write it again with `anatoface reconstruct`")
        raise InputError(f"{npz} is not an anatoface model: {_HINT}")
    return npz


def is_bundle(path: str | Path) -> bool:
    """Whether ``path`` is a file holding an anatoface model bundle (its format marker), without loading it."""
    return zip_has_member(path, BUNDLE_MARKER)


def _read_members(npz: Path) -> dict[str, np.ndarray]:
    """Every member of the archive, read eagerly (so CRC and decompression errors surface here)."""
    try:
        z = np.load(npz, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - any failure to open is a bad file
        raise InputError(f"{npz} is not a readable .npz archive ({_why(exc)}): {_HINT}") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise InputError(f"{npz} is not an anatoface model: {_HINT}")
    out: dict[str, np.ndarray] = {}
    with z:
        if "format" not in z.files:
            raise InputError(f"{npz} is not an anatoface model (no bundle marker): {_HINT}")
        for k in z.files:
            try:
                out[k] = z[k]
            except Exception as exc:  # noqa: BLE001 - bad CRC, truncated or object member
                raise InputError(f"{npz} is damaged: cannot read its {k!r} layer ({_why(exc)}); "
                                 "reconstruct the model again") from None
            if not isinstance(out[k], np.ndarray):  # a member that is not .npy data comes back as bytes
                raise InputError(f"{npz} is damaged: its {k!r} layer is not array data; "
                                 "reconstruct the model again")
        if len(set(z.zip.namelist())) != len(z.zip.namelist()):
            raise InputError(f"{npz} is damaged: it holds a layer twice; reconstruct the model again")
    return out


def _decode(raw: dict[str, np.ndarray], npz: Path, known: set[str]) -> dict[str, Any]:
    """Check the marker and version, decode the JSON members, split off unknown keys into ``extra``."""
    fmt = raw["format"]
    if fmt.shape != () or fmt.dtype.kind != "U" or str(fmt) != BUNDLE_FORMAT:
        raise InputError(f"{npz} is not an anatoface model (bundle marker {_short(fmt)}): {_HINT}")
    ver = raw.get("version")
    if ver is None or ver.shape != () or ver.dtype.kind not in "iu":
        raise InputError(f"{npz} is damaged: its bundle version is missing or not an integer")
    if int(ver) > BUNDLE_VERSION:
        raise InputError(f"{npz} was written by a newer anatoface (bundle version {int(ver)}, "
                         f"this one reads up to {BUNDLE_VERSION}); upgrade anatoface")
    kw: dict[str, Any] = {}
    extra: dict[str, np.ndarray] = {}
    for k, a in raw.items():
        if k in ("format", "version"):
            continue
        if k in _JSON:
            kw[k] = _json_member(k, a, npz)
        elif k in known and k != "extra":
            kw[k] = a
        else:
            extra[k] = a
    for req in _REQUIRED:
        if req not in kw:
            raise InputError(f"{npz} lacks the {req!r} layer; reconstruct the model again")
    names = kw.get("landmark_names")
    if names is None:
        names = []
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputError(f"{npz} is damaged: 'landmark_names' should be a list of strings")
    kw["landmark_names"] = names
    for k in ("report", "meta"):
        v = kw.get(k)
        if v is None:
            v = {}
        if not isinstance(v, dict):
            raise InputError(f"{npz} is damaged: {k!r} should be a JSON object, got {type(v).__name__}")
        kw[k] = v
    m = kw.get("muscles")
    if m is not None and not isinstance(m, dict):
        raise InputError(f"{npz} is damaged: the muscle layer should be a JSON object, got {type(m).__name__}")
    kw["muscles"] = m or None  # {} is no muscle layer
    kw["extra"] = extra
    return kw


def _short(a: np.ndarray) -> str:
    text = repr(a.item()) if a.shape == () else f"of shape {a.shape}"
    return text if len(text) <= 40 else text[:37] + "..."


def _json_member(k: str, a: np.ndarray, npz: Path) -> Any:
    if a.shape != () or a.dtype.kind != "U":
        raise InputError(f"{npz} is damaged: its {k!r} layer should be a JSON string, "
                         f"got a {a.dtype} array of shape {a.shape}")

    try:
        return loads_json(str(a), "layer", allow_duplicates=True)
    except InputError as exc:
        why = str(exc).removeprefix("layer: ")
        if why.startswith("not valid JSON ("):
            why = why.removeprefix("not valid JSON (").removesuffix(")")
        raise InputError(f"{npz} is damaged: its {k!r} layer is not valid JSON ({_why(Exception(why))}); "
                         "reconstruct the model again") from None


def _points(kw: dict[str, Any], k: str, npz: Path, dim: int = 3, rows: int | None = None,
            what: str = "") -> np.ndarray | None:
    """``kw[k]`` as finite float64 (N, dim) (N == rows when given), or None when absent."""
    a = kw.get(k)
    if a is None:
        return None
    want = f"({'V' if rows is not None else 'N'}, {dim})"
    if a.dtype.kind not in "fiu" or a.ndim != 2 or a.shape[1] != dim:
        raise InputError(f"{npz}: {k} should be a {want} array of numbers, got a {a.dtype} array of shape {a.shape}")
    if rows is not None and len(a) != rows:
        raise InputError(f"{npz}: {k} has {len(a)} rows but skin_vertices has {rows}{what}; "
                         "the model is damaged")
    a = a.astype(np.float64, copy=False)
    bad = int(np.count_nonzero(~np.isfinite(a)))
    if bad:
        raise InputError(f"{npz}: {k} holds {bad} non-finite value{'s' if bad > 1 else ''} (NaN or inf); "
                         "the model is damaged")
    if dim == 3 and a.size and float(np.abs(a).max()) > MAX_COORDINATE_MM:
        raise InputError(f"{npz}: {k} has coordinates beyond {MAX_COORDINATE_MM:g} mm; the model is damaged")
    kw[k] = a
    return a


def _faces(kw: dict[str, Any], k: str, n_vertices: int, of: str, npz: Path) -> np.ndarray | None:
    """``kw[k]`` as int64 (F, 3) with indices in ``[0, n_vertices)``, or None when absent."""
    f = kw.get(k)
    if f is None:
        return None
    if f.dtype.kind not in "iu" or f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"{npz}: {k} should be an (F, 3) array of integer vertex indices, "
                         f"got a {f.dtype} array of shape {f.shape}")
    if len(f) == 0:
        raise InputError(f"{npz}: {k} has no triangles; the model is damaged")
    lo, hi = int(f.min()), int(f.max())
    if lo < 0 or hi >= n_vertices:
        bad = lo if lo < 0 else hi
        raise InputError(f"{npz}: {k} refers to vertex {bad} but the {of} has {n_vertices} vertices "
                         f"(valid 0..{n_vertices - 1}); the model is damaged")
    f = f.astype(np.int64, copy=False)
    kw[k] = f
    return f


def _per_vertex(kw: dict[str, Any], k: str, n_vertices: int, npz: Path, kinds: str) -> None:
    a = kw.get(k)
    if a is None:
        return
    if a.dtype.kind not in kinds or a.ndim != 1:
        raise InputError(f"{npz}: {k} should be a (V,) integer array, got a {a.dtype} array of shape {a.shape}")
    if len(a) != n_vertices:
        raise InputError(f"{npz}: {k} has {len(a)} entries but skin_vertices has {n_vertices} rows; "
                         "the model is damaged")


def _validate(kw: dict[str, Any], npz: Path) -> None:
    """Check shapes, dtypes, finiteness and cross-references of the layers (in place: converts dtypes)."""
    v = _points(kw, "skin_vertices", npz)
    assert v is not None
    n = len(v)
    if n == 0:
        raise InputError(f"{npz}: the skin has no vertices; the model is damaged")
    # per-vertex layers first: a truncated skin shows up as a count mismatch, the clearest message
    _per_vertex(kw, "ict_index", n, npz, "iu")
    _per_vertex(kw, "status", n, npz, "iub")
    _points(kw, "prototype_vertices", npz, rows=n, what=" (prototype and fitted skin must match)")
    _points(kw, "skin_uv", npz, dim=2, rows=n)
    faces = _faces(kw, "skin_faces", n, "skin", npz)
    assert faces is not None
    t = kw.get("transform")
    if t is not None:
        if t.dtype.kind not in "fiu" or t.shape != (4, 4) or not np.isfinite(t).all():
            raise InputError(f"{npz}: transform should be a finite (4, 4) matrix, got a {t.dtype} array "
                             f"of shape {t.shape}; the model is damaged")
        kw["transform"] = t.astype(np.float64, copy=False)
    k_names = len(kw["landmark_names"])
    sizes = {}
    for k in ("landmarks_scan", "landmarks_model"):
        a = _points(kw, k, npz)
        if a is not None:
            sizes[k] = len(a)
    if len(set(sizes.values())) > 1:
        raise InputError(f"{npz}: landmarks_scan and landmarks_model have {sizes['landmarks_scan']} and "
                         f"{sizes['landmarks_model']} rows; the model is damaged")
    if k_names and sizes and k_names != next(iter(sizes.values())):
        raise InputError(f"{npz}: {k_names} landmark names for {next(iter(sizes.values()))} landmark "
                         "positions; the model is damaged")
    sv = _points(kw, "skull_vertices", npz)
    if kw.get("skull_faces") is not None:
        if sv is None:
            raise InputError(f"{npz}: skull_faces without skull_vertices; the model is damaged")
        _faces(kw, "skull_faces", len(sv), "skull", npz)
    if kw.get("muscles") is not None:
        _check_muscles(kw["muscles"], len(faces), npz)


def _check_muscles(d: dict, n_faces: int, npz: Path) -> None:
    """Parse the muscle layer as :meth:`MuscleSet.from_dict` does; check anchors and geometry."""
    try:
        ms = MuscleSet.from_dict(d)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise InputError(f"{npz}: the muscle layer is unreadable ({_why(exc)}); the model is damaged") from None
    for mu in ms:
        if isinstance(mu, (LinearMuscle, SheetMuscle)):
            fibres = (mu.fibre,) if isinstance(mu, LinearMuscle) else mu.fibres
            anchors = [a for f in fibres for a in (f.insertion, f.attachment_skin)]
            points = [p for f in fibres for p in (f.attachment, f.tissue_depth)]
        else:  # sphincter
            anchors = [mu.ref_u, mu.ref_v]
            points = [mu.centre, mu.axis_u, mu.axis_v, np.array([mu.semi_u_mm, mu.semi_v_mm])]
        for a in anchors:
            if not 0 <= a.face < n_faces:
                raise InputError(f"{npz}: muscle {mu.name!r} is anchored to skin triangle {a.face} but the "
                                 f"skin has {n_faces} triangles; the model is damaged")
            points.append(a.bary)
        if not all(np.isfinite(p).all() for p in points):
            raise InputError(f"{npz}: muscle {mu.name!r} has non-finite geometry (NaN or inf); "
                             "the model is damaged")


def check_topology(bundles: list[tuple[str, ModelBundle]], faces: np.ndarray, n_vertices: int, *, reference: str,
                   why: str) -> None:
    """Refuse models whose skin is not in the given topology.

    Parameters
    ----------
    bundles : list of (str, ModelBundle)
        Each model with the name a message gives it (its path).
    faces : (F, 3) int64
        The topology they must share (the prototype's skin triangles, or the first model's).
    n_vertices : int
        The vertex count that goes with ``faces``.
    reference : str
        What ``faces`` belong to, for the message (``"the prototype"``).
    why : str
        What needs the shared topology, for the message.

    Raises
    ------
    InputError
        A model whose skin triangles differ from ``faces`` (count or vertex indices).

    Examples
    --------
    >>> f = np.array([[0, 1, 2]])
    >>> b = ModelBundle(np.zeros((3, 3)), f, np.arange(3), np.ones(3, np.int8))
    >>> check_topology([("a", b)], f, 3, reference="the prototype", why="texture transfer")
    >>> check_topology([("a", b)], f[:, ::-1], 3, reference="the prototype", why="texture transfer")
    Traceback (most recent call last):
    ...
    anatoface.errors.InputError: a: its skin has the vertex and triangle counts of the prototype (3 and 1) but other triangles: texture transfer needs models of one prototype (reconstruct them with the same anatoface version)
    """
    faces = np.asarray(faces)
    n_ref = int(n_vertices)
    for name, b in bundles:
        if b.skin_faces.shape == faces.shape and len(b.skin_vertices) == n_ref and np.array_equal(b.skin_faces, faces):
            continue
        if len(b.skin_vertices) == n_ref and len(b.skin_faces) == len(faces):
            what = (f"its skin has the vertex and triangle counts of {reference} ({n_ref:,} and {len(faces):,}) "
                    "but other triangles")
        else:
            what = (f"its skin ({len(b.skin_vertices):,} vertices, {len(b.skin_faces):,} triangles) is not in the "
                    f"topology of {reference} ({n_ref:,} vertices, {len(faces):,} triangles)")
        raise InputError(f"{name}: {what}: {why} needs models of one prototype (reconstruct them with the same "
                         "anatoface version)")


def model_file(model_dir: str | Path, stored: str | Path | None) -> Path | None:
    """The file a model names (``meta['scan_path']``...), only if it lies inside the model folder.

    A model folder may come from anyone: the paths it stores are shown, but a command opens one
    only when it is relative and resolves (symbolic links followed) to a regular file inside
    ``model_dir``. Anything else is a file the user must name on the command line.

    Parameters
    ----------
    model_dir : path
        The model folder (or its ``model.npz``).
    stored : str or Path or None
        The path as the model stores it.

    Returns
    -------
    Path or None
        The file, or None when it is absolute, outside the folder, or missing.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / "scan.obj").write_text("v 0 0 0")
    >>> model_file(d, "scan.obj") == (d / "scan.obj").resolve(), model_file(d, "/etc/passwd"), model_file(d, "../x")
    (True, None, None)
    """
    if not stored:
        return None
    folder = Path(model_dir)
    folder = (folder if folder.is_dir() else folder.parent).resolve()
    p = Path(str(stored))
    if p.is_absolute() or p.drive:
        return None
    try:
        full = (folder / p).resolve()
    except (OSError, RuntimeError):  # a symlink loop
        return None
    if not full.is_relative_to(folder) or not full.is_file():
        return None
    return full


def stored_path(path: str | Path, output: str | Path, *, absolute: bool = False) -> str:
    """How a model or report stores an input's path: relative to the output folder (POSIX), or absolute.

    Examples
    --------
    >>> stored_path("/data/scans/a.obj", "/data/models/a")
    '../../scans/a.obj'
    >>> stored_path("/data/scans/a.obj", "/data/models/a", absolute=True)
    '/data/scans/a.obj'
    """
    full = Path(os.path.abspath(path))
    if absolute:
        return str(full)
    try:
        return Path(os.path.relpath(full, os.path.abspath(output))).as_posix()
    except ValueError:  # another drive (Windows)
        return full.name


def json_default(obj: Any) -> Any:
    """``json.dumps`` hook for numpy arrays and scalars and paths (used for bundles and reports)."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot store {type(obj).__name__} in a bundle")
