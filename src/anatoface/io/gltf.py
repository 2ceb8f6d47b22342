"""Binary glTF 2.0 (``.glb``): a small writer and reader with numpy and struct.

The writer emits one mesh in one node, with optional normals, UVs, a base-colour
texture (embedded), per-vertex colours, morph targets (``POSITION`` and optional
``NORMAL`` displacements, their names in ``mesh.extras.targetNames``) and keyframe
animations of the morph weights. Vertex order is kept exactly, so a model written here
stays in dense correspondence with the prototype. Optional further layers (the skull,
the muscles as lines) become sibling nodes under one root node, which may carry a
uniform scale: ``node_scale=0.001`` keeps the numbers in millimetres and tells Blender,
three.js and every other glTF reader that the head is 0.2 m tall, not 200 m
(:data:`MM_TO_M`).

UV convention: arguments and results use the OBJ convention (origin at the
bottom-left of the image, v up); the file stores glTF's (origin top-left), i.e.
``v_gltf = 1 - v``. trimesh applies the same flip when it loads a GLB.

References
----------
Khronos Group, glTF 2.0 specification, https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html
"""

from __future__ import annotations

import json
import logging
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_write_bytes
from ..mesh.geometry import vertex_normals
from ._arrays import as_colors, as_faces, as_points
from ._image import texture_bytes
from .structured import loads_json

log = logging.getLogger(__name__)

_MAGIC = 0x46546C67  # b"glTF"
_JSON = 0x4E4F534A
_BIN = 0x004E4942
_FLOAT, _UINT, _USHORT, _UBYTE, _SHORT, _BYTE = 5126, 5125, 5123, 5121, 5122, 5120
_COMPONENT = {
    _FLOAT: np.dtype("<f4"), _UINT: np.dtype("<u4"), _USHORT: np.dtype("<u2"),
    _UBYTE: np.dtype("u1"), _SHORT: np.dtype("<i2"), _BYTE: np.dtype("i1"),
}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963

#: ``node_scale`` that turns anatoface's millimetres into glTF's metres
MM_TO_M = 0.001


@dataclass(frozen=True, eq=False)
class GlbLayer:
    """A further mesh of a GLB file: its own node beside the main mesh (skull, muscles).

    Attributes
    ----------
    vertices : (N, 3) float
        Positions, mm (scaled by ``write_glb``'s ``scale`` like the main mesh).
    indices : (F, 3) or (S, 2) int
        Triangles, or line segments (``LINES`` primitive: muscle fibres).
    color : (4,) float in [0, 1]
        RGBA base colour of the layer's material.
    """

    vertices: Any
    indices: Any
    color: tuple[float, float, float, float] = (0.85, 0.82, 0.75, 1.0)


class _Builder:
    """Accumulates the BIN chunk and the accessor / bufferView tables."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        v: dict[str, Any] = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            v["target"] = target
        self.chunks.append(data)
        self.size += len(data)
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, arr: np.ndarray, kind: str, *, component: int = _FLOAT,
                 target: int | None = _ARRAY_BUFFER, bounds: bool = False) -> int:
        arr = np.ascontiguousarray(arr, dtype=_COMPONENT[component])
        acc: dict[str, Any] = {
            "bufferView": self.view(arr.tobytes(), target),
            "componentType": component,
            "count": int(arr.shape[0]),
            "type": kind,
        }
        if bounds:
            flat = arr.reshape(len(arr), -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def blob(self) -> bytes:
        data = b"".join(self.chunks)
        return data + b"\0" * ((-len(data)) % 4)


def _animations(animation, names: list[str]) -> list[dict]:
    """Normalise the ``animation`` argument to a list of validated dicts."""
    items = [animation] if isinstance(animation, Mapping) else list(animation)
    out = []
    for k, a in enumerate(items):
        if not isinstance(a, Mapping) or "times" not in a or "weights" not in a:
            raise InputError("`animation` should be a dict with 'times' (T,) and 'weights' (T, n_targets)")
        if not names:
            raise InputError("`animation` animates morph weights, but no `morph_targets` were given")
        times = np.asarray(a["times"], dtype=np.float64).ravel()
        if len(times) == 0 or not np.isfinite(times).all():
            raise InputError("`animation['times']` should be a non-empty array of finite seconds")
        if np.any(np.diff(times) <= 0) or times[0] < 0:
            raise InputError("`animation['times']` should be non-negative and strictly increasing")
        w = a["weights"]
        if isinstance(w, Mapping):
            unknown = sorted(set(w) - set(names))
            if unknown:
                raise InputError(f"`animation['weights']` names unknown targets {unknown}; targets: {names}")
            full = np.zeros((len(times), len(names)))
            for j, n in enumerate(names):
                if n in w:
                    full[:, j] = np.asarray(w[n], dtype=np.float64).reshape(len(times))
            w = full
        w = np.asarray(w, dtype=np.float64)
        if w.shape != (len(times), len(names)):
            raise InputError(
                f"`animation['weights']` should have shape ({len(times)}, {len(names)}), shape is {w.shape}"
            )
        if not np.isfinite(w).all():
            raise InputError("`animation['weights']` contains NaN or infinite values")
        interp = str(a.get("interpolation", "LINEAR")).upper()
        if interp not in ("LINEAR", "STEP"):
            raise InputError(f"`animation['interpolation']` should be 'LINEAR' or 'STEP', got {interp!r}")
        out.append({"name": str(a.get("name", f"animation_{k}")), "times": times, "weights": w,
                    "interpolation": interp})
    return out


def _unit(nr: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; zero rows become +z (glTF requires unit normals)."""
    length = np.linalg.norm(nr, axis=1, keepdims=True)
    return np.where(length > 0, nr / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])


def _layers(layers: Mapping[str, GlbLayer] | None, scale: float) -> dict[str, tuple]:
    """``layers`` checked: name -> (positions (N, 3) scaled, indices (K, 2|3) int64, RGBA)."""
    out: dict[str, tuple] = {}
    for key, layer in (layers or {}).items():
        if not isinstance(layer, GlbLayer):
            raise InputError(f"`layers[{key!r}]` should be a GlbLayer, got {type(layer).__name__}")
        lv = as_points(f"layers[{key!r}].vertices", layer.vertices)
        li = np.asarray(layer.indices)
        if li.ndim != 2 or li.shape[1] not in (2, 3) or len(li) == 0 or li.dtype.kind not in "iu":
            raise InputError(f"`layers[{key!r}].indices` should be (F, 3) triangles or (S, 2) segments of "
                             f"integers, shape is {li.shape}")
        if li.min() < 0 or li.max() >= len(lv):
            raise InputError(f"`layers[{key!r}].indices` point outside its {len(lv)} vertices")
        color = np.asarray(layer.color, dtype=np.float64)
        if color.shape != (4,) or not np.all((color >= 0) & (color <= 1)):
            raise InputError(f"`layers[{key!r}].color` should be 4 numbers in [0, 1], got {layer.color!r}")
        out[str(key)] = (lv * scale, li.astype(np.int64), [float(c) for c in color])
    return out


def write_glb(
    path: str | Path,
    vertices,
    faces,
    *,
    normals=None,
    uv=None,
    texture=None,
    vertex_colors=None,
    morph_targets: Mapping[str, Any] | None = None,
    morph_normals: Mapping[str, Any] | None = None,
    animation: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
    name: str = "anatoface",
    scale: float = 1.0,
    node_scale: float | None = None,
    layers: Mapping[str, GlbLayer] | None = None,
) -> Path:
    """Write one mesh as binary glTF 2.0, atomically.

    Parameters
    ----------
    path : str or Path
        Output ``.glb`` file.
    vertices : (V, 3) float
        Positions, mm (glTF nominally uses metres; anatoface keeps mm, scale on import if needed).
    faces : (F, 3) int or None
        Triangles; ``None`` or empty writes a point primitive.
    normals : (V, 3) float, optional
        Per-vertex normals (normalised on write).
    uv : (V, 2) float, optional
        Texture coordinates, OBJ convention (v up); stored flipped as glTF requires.
    texture : str, Path or (H, W, 3|4) uint8 array, optional
        Base-colour image, embedded (PNG/JPEG bytes kept as they are). Needs ``uv``.
    vertex_colors : (V, 3|4) float in [0, 1] or uint8, optional
        ``COLOR_0``.
    morph_targets : dict of str to (V, 3) float, optional
        Named ``POSITION`` displacements (mm) from ``vertices``; order kept.
    morph_normals : dict of str to (V, 3) float, optional
        ``NORMAL`` displacements of some or all of the targets (the posed normals minus
        ``normals``), so that a reader shades the posed skin; needs ``normals``.
    animation : dict or list of dict, optional
        Keyframes of the morph weights: ``{"times": (T,) s, "weights": (T, n_targets)
        or {target name: (T,)}, "name": str, "interpolation": 'LINEAR'|'STEP'}``.
    name : str
        Mesh and node name.
    scale : float
        Factor applied to positions and morph displacements on write; the default
        keeps millimetres, ``0.001`` stores metres (glTF's nominal unit, which
        some viewers assume). Recorded in ``asset.extras.anatoface_scale``.
    node_scale : float, optional
        Uniform scale of a root node above the mesh and its layers, recorded in
        ``asset.extras.anatoface_node_scale``: :data:`MM_TO_M` keeps millimetres in the
        accessors and makes the scene metres, as glTF means and Blender imports it.
    layers : dict of str to GlbLayer, optional
        Further meshes, each in a node of its own named after its key (under the root node).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        Wrong shapes, non-finite values, a texture without UVs, an animation
        without targets or with non-increasing times, normal targets without normals
        or for unknown targets, a bad layer.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); f = np.array([[0, 1, 2]])
    >>> out = os.path.join(tempfile.mkdtemp(), "tri.glb")
    >>> _ = write_glb(out, v, f, morph_targets={"up": np.tile([0., 0, 1], (3, 1))},
    ...               animation={"times": [0, 1], "weights": [[0], [1]]})
    >>> g = read_glb(out)
    >>> g.vertices.shape, g.target_names, g.animations[0]["weights"].shape
    ((3, 3), ['up'], (2, 1))
    """
    path = Path(path)
    if not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
        raise InputError(f"`scale` should be a positive number, got {scale!r}")
    v = as_points("vertices", vertices) * float(scale)
    n = len(v)
    f = None if faces is None else as_faces("faces", faces, n)
    if f is not None and len(f) == 0:
        f = None
    if n >= 2**32 - 1:
        raise InputError(f"`vertices`: {n} vertices do not fit 32-bit glTF indices")
    targets: dict[str, np.ndarray] = {}
    for key, d in (morph_targets or {}).items():
        arr = as_points(f"morph_targets[{key!r}]", d)
        if arr.shape != (n, 3):
            raise InputError(f"`morph_targets[{key!r}]` should have shape ({n}, 3), shape is {arr.shape}")
        targets[str(key)] = arr * float(scale)
    names = list(targets)
    tnormals: dict[str, np.ndarray] = {}
    for key, d in (morph_normals or {}).items():
        if normals is None:
            raise InputError("`morph_normals` needs `normals`")
        if str(key) not in targets:
            raise InputError(f"`morph_normals[{key!r}]` names no morph target; targets: {names}")
        arr = as_points(f"morph_normals[{key!r}]", d)
        if arr.shape != (n, 3):
            raise InputError(f"`morph_normals[{key!r}]` should have shape ({n}, 3), shape is {arr.shape}")
        tnormals[str(key)] = arr
    if node_scale is not None and (isinstance(node_scale, bool) or not isinstance(node_scale, (int, float))
                                   or not np.isfinite(node_scale) or node_scale <= 0):
        raise InputError(f"`node_scale` should be a positive number, got {node_scale!r}")
    extra = _layers(layers, float(scale))
    anims = [] if animation is None else _animations(animation, names)
    if texture is not None and uv is None:
        raise InputError("`texture` needs `uv` coordinates")

    b = _Builder()
    attrs: dict[str, int] = {"POSITION": b.accessor(v, "VEC3", bounds=True)}
    if normals is not None:
        nr = as_points("normals", normals)
        if nr.shape != (n, 3):
            raise InputError(f"`normals` should have shape ({n}, 3), shape is {nr.shape}")
        attrs["NORMAL"] = b.accessor(_unit(nr), "VEC3")
    if uv is not None:
        t = as_points("uv", uv, width=2)
        if t.shape != (n, 2):
            raise InputError(f"`uv` should have shape ({n}, 2), shape is {t.shape}")
        attrs["TEXCOORD_0"] = b.accessor(np.column_stack([t[:, 0], 1.0 - t[:, 1]]), "VEC2")
    if vertex_colors is not None:
        c = as_colors("vertex_colors", vertex_colors, n)
        attrs["COLOR_0"] = b.accessor(c, "VEC3" if c.shape[1] == 3 else "VEC4")

    prim: dict[str, Any] = {"attributes": attrs, "mode": 4 if f is not None else 0}
    if f is not None:
        prim["indices"] = b.accessor(f.reshape(-1), "SCALAR", component=_UINT,
                                     target=_ELEMENT_ARRAY_BUFFER)
    if targets:
        prim["targets"] = []
        for key, d in targets.items():
            tgt = {"POSITION": b.accessor(d, "VEC3", bounds=True)}
            if key in tnormals:
                tgt["NORMAL"] = b.accessor(tnormals[key], "VEC3")
            prim["targets"].append(tgt)

    asset_extras: dict[str, Any] = {"anatoface_scale": float(scale), "anatoface_units": "mm"}
    doc: dict[str, Any] = {"asset": {"version": "2.0", "generator": "anatoface", "extras": asset_extras},
                           "scene": 0}
    if node_scale is None and not extra:
        doc["scenes"], doc["nodes"], mesh_node = [{"nodes": [0]}], [{"mesh": 0, "name": name}], 0
    else:
        root: dict[str, Any] = {"name": f"{name}_root", "children": list(range(1, 2 + len(extra)))}
        if node_scale is not None:
            root["scale"] = [float(node_scale)] * 3
            asset_extras["anatoface_node_scale"] = float(node_scale)
            if float(node_scale) * float(scale) == MM_TO_M:
                asset_extras["anatoface_scene_units"] = "m"
        doc["scenes"], mesh_node = [{"nodes": [0]}], 1
        doc["nodes"] = [root, {"mesh": 0, "name": name},
                        *({"mesh": 1 + k, "name": key} for k, key in enumerate(extra))]
    mesh: dict[str, Any] = {"name": name, "primitives": [prim]}
    if targets:
        mesh["weights"] = [0.0] * len(names)
        mesh["extras"] = {"targetNames": names}
    if texture is not None:
        data, mime, _ = texture_bytes(texture)
        doc["images"] = [{"bufferView": b.view(data), "mimeType": mime}]
        doc["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}]
        doc["textures"] = [{"sampler": 0, "source": 0}]
    if texture is not None or vertex_colors is not None:
        pbr: dict[str, Any] = {"metallicFactor": 0.0, "roughnessFactor": 0.9}
        if texture is not None:
            pbr["baseColorTexture"] = {"index": 0, "texCoord": 0}
        doc["materials"] = [{"name": f"{name}_material", "pbrMetallicRoughness": pbr,
                             "doubleSided": True}]
        prim["material"] = 0
    doc["meshes"] = [mesh]
    for key, (lv, li, color) in extra.items():
        lprim: dict[str, Any] = {
            "attributes": {"POSITION": b.accessor(lv, "VEC3", bounds=True)},
            "indices": b.accessor(li.reshape(-1), "SCALAR", component=_UINT, target=_ELEMENT_ARRAY_BUFFER),
            "mode": 4 if li.shape[1] == 3 else 1,
        }
        if li.shape[1] == 3:  # a shaded surface: normals, as for the main mesh
            lprim["attributes"]["NORMAL"] = b.accessor(_unit(vertex_normals(lv, li)), "VEC3")
        doc.setdefault("materials", []).append({
            "name": f"{key}_material", "doubleSided": True,
            "pbrMetallicRoughness": {"baseColorFactor": list(color), "metallicFactor": 0.0,
                                     "roughnessFactor": 0.8}})
        lprim["material"] = len(doc["materials"]) - 1
        doc["meshes"].append({"name": key, "primitives": [lprim]})
    if anims:
        doc["animations"] = []
        for a in anims:
            ti = b.accessor(a["times"], "SCALAR", target=None, bounds=True)
            wi = b.accessor(a["weights"].reshape(-1), "SCALAR", target=None)
            doc["animations"].append({
                "name": a["name"],
                "samplers": [{"input": ti, "output": wi, "interpolation": a["interpolation"]}],
                "channels": [{"sampler": 0, "target": {"node": mesh_node, "path": "weights"}}],
            })
    blob = b.blob()
    doc["buffers"] = [{"byteLength": len(blob)}]
    doc["bufferViews"] = b.views
    doc["accessors"] = b.accessors
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    out = b"".join([
        struct.pack("<III", _MAGIC, 2, total),
        struct.pack("<II", len(js), _JSON), js,
        struct.pack("<II", len(blob), _BIN), blob,
    ])
    atomic_write_bytes(path, out)
    log.info("wrote %s (%d vertices, %d faces, %d morph targets, %d animations)",
             path, n, 0 if f is None else len(f), len(names), len(anims))
    return path


@dataclass(frozen=True)
class GlbData:
    """Content of the first mesh of a GLB file (all its primitives, concatenated).

    Attributes
    ----------
    vertices : (V, 3) float64
        Positions as stored (node transforms are *not* applied).
    faces : (F, 3) int64 or None
        Triangles (``None`` for point primitives).
    normals, uv, colors : arrays or None
        ``NORMAL`` (V, 3); ``TEXCOORD_0`` (V, 2), OBJ convention (v up); ``COLOR_0`` (V, 3|4).
    morph_targets : dict of str to (V, 3) float64
        ``POSITION`` displacement per target, named from ``mesh.extras.targetNames``
        (``target_<k>`` when unnamed).
    target_names : list of str
    weights : (n_targets,) float64
        Default morph weights.
    animations : list of dict
        ``{"name", "times" (T,), "weights" (T, n_targets), "interpolation"}`` for each
        animation channel that drives the mesh node's weights.
    texture : bytes or None
        Embedded base-colour image bytes; ``texture_mime`` its MIME type.
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    normals: np.ndarray | None = None
    uv: np.ndarray | None = None
    colors: np.ndarray | None = None
    morph_targets: dict[str, np.ndarray] = field(default_factory=dict)
    target_names: list[str] = field(default_factory=list)
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    animations: list[dict] = field(default_factory=list)
    texture: bytes | None = None
    texture_mime: str | None = None


def _parse(path: Path) -> tuple[dict, bytes]:
    if not path.is_file():
        raise InputError(f"no such file: {path}")
    raw = path.read_bytes()
    if len(raw) < 20:
        raise InputError(f"{path}: not a binary glTF file (too short)")
    magic, version, total = struct.unpack_from("<III", raw, 0)
    if magic != _MAGIC:
        raise InputError(f"{path}: not a binary glTF file (bad magic)")
    if version != 2:
        raise InputError(f"{path}: glTF version {version} is not supported (need 2)")
    if total > len(raw):
        raise InputError(f"{path}: truncated GLB file ({len(raw)} of {total} bytes)")
    off, doc, blob = 12, None, b""
    while off + 8 <= total:
        length, kind = struct.unpack_from("<II", raw, off)
        chunk = raw[off + 8: off + 8 + length]
        if len(chunk) != length:
            raise InputError(f"{path}: truncated GLB chunk")
        if kind == _JSON and doc is None:

            try:
                doc = loads_json(chunk, path)
            except InputError as exc:
                raise type(exc)(f"{path}: GLB JSON chunk is unusable ({str(exc).removeprefix(f'{path}: ')})") from None
        elif kind == _BIN and not blob:
            blob = chunk
        off += 8 + length + ((-length) % 4)
    if not isinstance(doc, dict):
        raise InputError(f"{path}: GLB file has no JSON chunk")
    return doc, blob


def _accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    if "sparse" in acc:
        raise InputError("sparse glTF accessors are not supported")
    dt = _COMPONENT[acc["componentType"]]
    width = _WIDTH[acc["type"]]
    count = int(acc["count"])
    if "bufferView" not in acc:
        return np.zeros((count, width))
    view = doc["bufferViews"][acc["bufferView"]]
    if view.get("buffer", 0) != 0:
        raise InputError("GLB files with external buffers are not supported")
    start = int(view.get("byteOffset", 0)) + int(acc.get("byteOffset", 0))
    stride = int(view.get("byteStride", 0)) or dt.itemsize * width
    need = start + stride * (count - 1) + dt.itemsize * width if count else start
    if need > len(blob):
        raise InputError("GLB accessor reads past the end of the binary chunk")
    arr = np.ndarray((count, width), dtype=dt, buffer=blob, offset=start,
                     strides=(stride, dt.itemsize)).astype(np.float64 if dt.kind == "f" else np.int64)
    if acc.get("normalized"):
        arr = arr / float(np.iinfo(dt).max)
    return arr


def read_glb(path: str | Path) -> GlbData:
    """Read the first mesh of a binary glTF 2.0 file.

    Enough for files written by :func:`write_glb` and for simple GLB exports;
    scenes with many meshes or node transforms are better read with
    :func:`anatoface.io.read_scan` (trimesh applies the transforms).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    GlbData

    Raises
    ------
    InputError
        Missing, truncated or invalid file, no mesh, unsupported features
        (sparse accessors, external buffers).
    """
    path = Path(path)
    doc, blob = _parse(path)
    try:
        return _read(doc, blob)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"{path}: invalid glTF content ({type(exc).__name__}: {exc})") from None


def _read(doc: dict, blob: bytes) -> GlbData:
    meshes = doc.get("meshes") or []
    if not meshes:
        raise InputError("GLB file has no mesh")
    mesh = meshes[0]
    verts, faces, normals, uvs, colors = [], [], [], [], []
    targets: list[list[np.ndarray]] = []
    base = 0
    for prim in mesh["primitives"]:
        attrs = prim["attributes"]
        v = _accessor(doc, blob, attrs["POSITION"])[:, :3]
        verts.append(v)
        mode = prim.get("mode", 4)
        if mode == 4:
            idx = (_accessor(doc, blob, prim["indices"]).ravel() if "indices" in prim
                   else np.arange(len(v)))
            faces.append(idx.reshape(-1, 3).astype(np.int64) + base)
        elif mode != 0:
            raise InputError(f"primitive mode {mode} is not supported (triangles or points)")
        for key, store, w in (("NORMAL", normals, 3), ("TEXCOORD_0", uvs, 2), ("COLOR_0", colors, 4)):
            store.append(_accessor(doc, blob, attrs[key])[:, :w] if key in attrs else None)
        for k, t in enumerate(prim.get("targets", [])):
            if len(targets) <= k:
                targets.append([])
            targets[k].append(_accessor(doc, blob, t["POSITION"]) if "POSITION" in t
                              else np.zeros_like(v))
        base += len(v)

    def cat(parts):
        return None if any(p is None for p in parts) or not parts else np.concatenate(parts)

    uv = cat(uvs)
    if uv is not None:
        uv = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]])
    n_t = len(targets)
    names = list((mesh.get("extras") or {}).get("targetNames") or [])
    if len(names) != n_t:
        names = [f"target_{k}" for k in range(n_t)]
    morphs = {nm: np.concatenate(t) for nm, t in zip(names, targets, strict=True)}
    weights = np.asarray(mesh.get("weights", [0.0] * n_t), dtype=np.float64)

    node_ids = {i for i, nd in enumerate(doc.get("nodes", [])) if nd.get("mesh") == 0}
    anims = []
    for k, a in enumerate(doc.get("animations", [])):
        for ch in a.get("channels", []):
            tgt = ch.get("target", {})
            if tgt.get("path") != "weights" or tgt.get("node") not in node_ids or n_t == 0:
                continue
            s = a["samplers"][ch["sampler"]]
            times = _accessor(doc, blob, s["input"]).ravel()
            w = _accessor(doc, blob, s["output"]).ravel()
            interp = s.get("interpolation", "LINEAR")
            per = 3 if interp == "CUBICSPLINE" else 1
            w = w.reshape(len(times), per, n_t)[:, per // 2]
            anims.append({"name": a.get("name", f"animation_{k}"), "times": times,
                          "weights": w, "interpolation": interp})
    tex = mime = None
    try:
        mat = doc["materials"][mesh["primitives"][0]["material"]]
        tinfo = mat["pbrMetallicRoughness"]["baseColorTexture"]
        img = doc["images"][doc["textures"][tinfo["index"]]["source"]]
        view = doc["bufferViews"][img["bufferView"]]
        o = int(view.get("byteOffset", 0))
        tex = bytes(blob[o: o + int(view["byteLength"])])
        mime = img.get("mimeType")
    except (KeyError, IndexError, TypeError):
        pass
    f = np.concatenate(faces) if faces else None
    v = np.concatenate(verts)
    if f is not None and len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise InputError("GLB face indices point past the vertex array")
    return GlbData(vertices=v, faces=f, normals=cat(normals), uv=uv, colors=cat(colors),
                   morph_targets=morphs, target_names=names, weights=weights,
                   animations=anims, texture=tex, texture_mime=mime)
