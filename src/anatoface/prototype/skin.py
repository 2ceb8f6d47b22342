"""The prototype skin: the ICT-FaceKit face and head/neck region, in millimetres.

The skin is ICT vertices 0–11247 (face 0–9408, head and neck 9409–11247), with every
quad of that region split into two triangles. Eye and mouth openings stay open
(they are boundaries of the skin). Vertex ``i`` of the skin is ICT vertex
``ict_index[i]`` (the identity here, kept explicit so that results can always be
compared with ICT-based ground truth).

A coarse level (about 3k vertices, by quadric decimation with fixed borders) with
a barycentric mapping to the full level serves coarse-to-fine fitting.

References
----------
Li, T. et al. (2020). Learning formation of physically-based face attributes. CVPR.
(ICT-FaceKit, https://github.com/ICT-VGL/ICT-FaceKit, MIT licence.)
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass

import numpy as np
import pyfqmr

from .. import assets
from ..fsutil import atomic_path
from ..io.obj import read_obj
from ..mesh import adjacency, boundary_vertices, closest_points, edges, lumped_areas
from ..mesh.frames import triangle_frames
from ._cache import cached_arrays, code_bytes

#: number of ICT vertices in the skin (face + head and neck)
N_SKIN = 11248
#: last ICT vertex index of the face region (inclusive)
FACE_LAST = 9408
CM_TO_MM = 10.0
#: number of identity modes in ICT-FaceKit's morphable model (``ict/ict_identity_modes.npz``)
N_IDENTITY_MODES = 100


@dataclass(frozen=True, eq=False)
class Skin:
    """A skin surface with fixed topology.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    uv : (V, 2) float64 or None
        Texture coordinates per vertex (NaN where none).
    ict_index : (V,) int64
        ICT-FaceKit vertex id of each vertex.
    face_region : (V,) bool
        True for the face region (ICT 0–9408), False for head and neck.
    corner_uv : (F, 3, 2) float64 or None
        Texture coordinates per triangle corner (exact across UV seams).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    ict_index: np.ndarray
    face_region: np.ndarray
    corner_uv: np.ndarray | None = None

    @functools.cached_property
    def edges(self) -> np.ndarray:
        """Unique edges, (E, 2) int64."""
        return edges(self.faces)

    @functools.cached_property
    def adjacency(self):
        """Vertex adjacency, (V, V) CSR."""
        return adjacency(self.faces, len(self.vertices))

    @functools.cached_property
    def boundary(self) -> np.ndarray:
        """Boundary-vertex mask, (V,) bool (eye and mouth openings, neck cut)."""
        return boundary_vertices(self.faces, len(self.vertices))

    @functools.cached_property
    def areas(self) -> np.ndarray:
        """Lumped vertex areas, (V,) mm²."""
        return lumped_areas(self.vertices, self.faces)

    def with_vertices(self, vertices: np.ndarray) -> Skin:
        """The same skin (topology, UVs, ids) with new vertex positions."""
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != self.vertices.shape:
            raise ValueError(f"vertices should have shape {self.vertices.shape}, shape is {v.shape}")
        return Skin(v, self.faces, self.uv, self.ict_index, self.face_region, self.corner_uv)


@dataclass(frozen=True, eq=False)
class CoarseLevel:
    """A coarse version of the skin and its mapping to the full level.

    Attributes
    ----------
    vertices : (Vc, 3) float64, mm
    faces : (Fc, 3) int64
    fine_face : (V,) int64
        For each full-level vertex, the coarse triangle it is attached to.
    fine_bary : (V, 3) float64
        Barycentric coordinates in that triangle.
    fine_offset : (V, 3) float64, mm
        Offset of the full vertex from its barycentric point (rest geometry);
        it is carried along with the coarse triangle's frame when upsampling.
    """

    vertices: np.ndarray
    faces: np.ndarray
    fine_face: np.ndarray
    fine_bary: np.ndarray
    fine_offset: np.ndarray

    def upsample(self, coarse_vertices: np.ndarray) -> np.ndarray:
        """Full-level vertex positions from deformed coarse vertices.

        Parameters
        ----------
        coarse_vertices : (Vc, 3) float64, mm

        Returns
        -------
        (V, 3) float64, mm
            Barycentric interpolation plus the rest offset rotated by each coarse
            triangle's rotation (approximated by its normal frame).
        """
        tri = self.faces[self.fine_face]
        p = np.einsum("nk,nkj->nj", self.fine_bary, coarse_vertices[tri])
        r0 = triangle_frames(self.vertices, self.faces)[self.fine_face]
        r1 = triangle_frames(coarse_vertices, self.faces)[self.fine_face]
        local = np.einsum("nji,nj->ni", r0, self.fine_offset)
        return p + np.einsum("nij,nj->ni", r1, local)


def _skin_from_ict() -> Skin:
    """The skin read from the ICT-FaceKit OBJ (through the prototype disk cache: parsing takes 0.3 s)."""
    path = assets.fetch("ict/generic_neutral_mesh.obj")  # present and hash-verified, as without the cache
    pinned = assets.ASSETS["ict/generic_neutral_mesh.obj"].sha256
    key = (code_bytes("anatoface.prototype", "skin.py"), code_bytes("anatoface.io", "obj.py"),
           pinned.encode() if pinned else path.read_bytes())
    z = cached_arrays("skin", key, lambda: _skin_arrays(_parse_ict_skin(path)))
    return Skin(z["vertices"], z["faces"], z["uv"] if z["has_uv"] else None, z["ict_index"], z["face_region"],
                z["corner_uv"] if z["has_corner_uv"] else None)


def _skin_arrays(skin: Skin) -> dict[str, np.ndarray]:
    return {"vertices": skin.vertices, "faces": skin.faces, "ict_index": skin.ict_index,
            "face_region": skin.face_region, "has_uv": np.array(skin.uv is not None),
            "uv": np.zeros((0, 2)) if skin.uv is None else skin.uv,
            "has_corner_uv": np.array(skin.corner_uv is not None),
            "corner_uv": np.zeros((0, 3, 2)) if skin.corner_uv is None else skin.corner_uv}


def _parse_ict_skin(path) -> Skin:
    obj = read_obj(path)
    keep = (obj.faces < N_SKIN).all(axis=1)
    faces = obj.faces[keep]
    v = obj.vertices[:N_SKIN] * CM_TO_MM
    uv = obj.per_vertex_uv(keep)
    sub = None if uv is None else uv[:N_SKIN]
    ict = np.arange(N_SKIN, dtype=np.int64)
    corner = None
    if len(obj.uv) and (obj.face_uv[keep] >= 0).all():
        corner = obj.uv[obj.face_uv[keep]]
    return Skin(v, faces, sub, ict, ict <= FACE_LAST, corner)


@functools.lru_cache(maxsize=2)
def _cached_skin(mirror: str | None) -> Skin:
    return _skin_from_ict()


def load_skin() -> Skin:
    """The prototype skin (cached per asset location).

    Returns
    -------
    Skin
        11,248 vertices, about 22k triangles, mm, ICT frame (y up, z forward,
        +x the subject's left).
    """
    m = assets.mirror_dir()
    return _cached_skin(None if m is None else str(m))


#: triangles of the coarse level (coarse-to-fine fitting; about 3.1k vertices)
COARSE_FACES = 6000
#: triangles of the slide level (the tangential relaxation's basis; about 850 vertices)
SLIDE_FACES = 1500


def build_coarse(skin: Skin, *, target_faces: int = COARSE_FACES) -> CoarseLevel:
    """Decimate the skin to a coarse level and map every full vertex onto it.

    Parameters
    ----------
    skin : Skin
    target_faces : int
        Approximate number of coarse triangles (about half as many vertices).

    Returns
    -------
    CoarseLevel
    """
    s = pyfqmr.Simplify()
    s.setMesh(skin.vertices, skin.faces.astype(np.int32))
    s.simplify_mesh(target_count=target_faces, aggressiveness=7, preserve_border=True, verbose=False)
    cv, cf, _ = s.getMesh()
    cv = np.asarray(cv, dtype=np.float64)
    cf = np.asarray(cf, dtype=np.int64)
    used = np.unique(cf)
    remap = -np.ones(len(cv), dtype=np.int64)
    remap[used] = np.arange(len(used))
    cv = cv[used]
    cf = remap[cf]
    q, _, face, bary = closest_points(cv, cf, skin.vertices)
    return CoarseLevel(cv, cf, face, bary, skin.vertices - q)


def _coarse_cache_path(skin: Skin, target_faces: int = COARSE_FACES):
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(skin.vertices).tobytes())
    h.update(np.ascontiguousarray(skin.faces).tobytes())
    h.update(_BUILD_VERSION.encode())
    if target_faces != COARSE_FACES:  # the coarse level's own cache name stays as it was
        h.update(f"faces={int(target_faces)}".encode())
    try:
        h.update(str(getattr(pyfqmr, "__version__", "?")).encode())
    except ImportError:  # pragma: no cover
        pass
    return assets.cache_dir() / "prototype" / f"coarse-{h.hexdigest()[:16]}.npz"


#: bump when build_coarse changes, to invalidate disk caches
_BUILD_VERSION = "coarse-1"


@functools.lru_cache(maxsize=4)
def _cached_coarse(mirror: str | None, target_faces: int = COARSE_FACES) -> CoarseLevel:
    skin = load_skin()
    path = _coarse_cache_path(skin, target_faces)
    if path.is_file():
        try:
            with np.load(path) as z:
                return CoarseLevel(z["vertices"], z["faces"], z["fine_face"], z["fine_bary"], z["fine_offset"])
        except (OSError, KeyError, ValueError):
            pass
    coarse = build_coarse(skin, target_faces=target_faces)
    try:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, vertices=coarse.vertices, faces=coarse.faces, fine_face=coarse.fine_face,
                         fine_bary=coarse.fine_bary, fine_offset=coarse.fine_offset)
    except OSError:  # read-only cache: rebuild next time
        pass
    return coarse


def load_coarse(target_faces: int = COARSE_FACES) -> CoarseLevel:
    """A decimated prototype level (cached in memory and on disk in the user cache).

    Parameters
    ----------
    target_faces : int
        :data:`COARSE_FACES` for the coarse level of the coarse-to-fine fit (default),
        :data:`SLIDE_FACES` for the slide level of the tangential relaxation.
    """
    m = assets.mirror_dir()
    return _cached_coarse(None if m is None else str(m), int(target_faces))
