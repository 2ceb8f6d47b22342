"""The model bundle: every layer of a reconstructed head in one ``.npz`` file.

A bundle is what ``anatoface reconstruct`` writes as ``model.npz`` and what
``anatoface animate`` and ``anatoface view`` read. Arrays are stored as they are;
dictionaries (muscles, report, metadata) as JSON strings. Unknown keys written by
newer versions are kept in ``extra`` and written back unchanged.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

BUNDLE_FORMAT = "anatoface-model"
BUNDLE_VERSION = 1

_ARRAYS = ("skin_vertices", "skin_faces", "ict_index", "skin_uv", "status", "transform",
           "landmarks_scan", "landmarks_model", "skull_vertices", "skull_faces",
           "prototype_vertices")
_JSON = ("landmark_names", "muscles", "report", "meta")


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
        from .fsutil import atomic_path

        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **out)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ModelBundle:
        """Read a bundle written by :meth:`save`.

        Raises
        ------
        InputError
            Missing file, not an npz, or not an anatoface bundle.
        """
        path = Path(path)
        if path.is_dir():
            path = path / "model.npz"
        if not path.is_file():
            raise InputError(f"no model bundle at {path}")
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise InputError(f"{path} is not a readable .npz file ({exc})") from None
        with z:
            if "format" not in z.files or str(z["format"]) != BUNDLE_FORMAT:
                raise InputError(f"{path} is not an anatoface model bundle")
            if int(z["version"]) > BUNDLE_VERSION:
                raise InputError(f"{path} was written by a newer anatoface (bundle version {int(z['version'])})")
            kw: dict[str, Any] = {}
            known = {f.name for f in fields(cls)}
            extra = {}
            for k in z.files:
                if k in ("format", "version"):
                    continue
                if k in _JSON:
                    kw[k] = json.loads(str(z[k]))
                elif k in known:
                    kw[k] = z[k]
                else:
                    extra[k] = z[k]
            for req in ("skin_vertices", "skin_faces", "ict_index", "status"):
                if req not in kw:
                    raise InputError(f"{path} lacks the {req!r} layer")
            kw["extra"] = extra
            if kw.get("landmark_names") is None:
                kw["landmark_names"] = []
            if kw.get("report") is None:
                kw["report"] = {}
            if kw.get("meta") is None:
                kw["meta"] = {}
            return cls(**kw)


def json_default(obj: Any) -> Any:
    """``json.dumps`` hook for numpy arrays and scalars and paths (used for bundles and reports)."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot store {type(obj).__name__} in a bundle")
