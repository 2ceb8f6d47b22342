"""A fast, order-preserving Wavefront OBJ reader.

trimesh splits vertices at UV seams and merges duplicates; a template mesh must keep
its vertex order exactly, so anatoface reads OBJ itself: positions, texture
coordinates, normals and polygon faces (any arity, fan-triangulated), with the
per-corner UV indices and the material of each face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class ObjData:
    """Raw OBJ content, vertex order preserved.

    Attributes
    ----------
    vertices : (V, 3) float64
        Positions, file units.
    colors : (V, 3) float64 or None
        Per-vertex RGB in [0, 1] when the file has ``v x y z r g b`` lines.
    uv : (T, 2) float64
        Texture coordinates (``vt``), possibly empty.
    normals : (N, 3) float64
        ``vn`` normals, possibly empty.
    faces : (F, 3) int64
        Triangles (polygons fan-triangulated).
    face_uv : (F, 3) int64
        ``vt`` index per triangle corner, -1 where absent.
    face_material : (F,) int64
        Index into ``materials``.
    face_polygon : (F,) int64
        Index of the source polygon of each triangle.
    materials : list of str
    mtllib : str or None
    face_normal : (F, 3) int64 or None
        ``vn`` index per triangle corner, -1 where absent (``None`` when the file has no ``vn``).
    """

    vertices: np.ndarray
    colors: np.ndarray | None
    uv: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    face_uv: np.ndarray
    face_material: np.ndarray
    face_polygon: np.ndarray
    materials: list[str] = field(default_factory=list)
    mtllib: str | None = None
    face_normal: np.ndarray | None = None

    def per_vertex_uv(self, faces: np.ndarray | None = None) -> np.ndarray | None:
        """One UV per vertex (first corner wins at seams); ``None`` without UVs, (V, 2).

        Parameters
        ----------
        faces : (F,) bool, optional
            Use only these triangles' corners (vertices of no selected triangle get NaN).
        """
        if len(self.uv) == 0:
            return None
        uv = np.full((len(self.vertices), 2), np.nan)
        sel = slice(None) if faces is None else np.asarray(faces, dtype=bool)
        fv = self.faces[sel].ravel()
        ft = self.face_uv[sel].ravel()
        ok = ft >= 0
        # reversed so that the first occurrence is written last and wins
        uv[fv[ok][::-1]] = self.uv[ft[ok][::-1]]
        return uv


def read_obj(path: str | Path) -> ObjData:
    """Read a Wavefront OBJ file, keeping vertex order.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ObjData

    Raises
    ------
    InputError
        Missing file, no vertices, or malformed lines.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no such file: {path}")
    verts: list[list[float]] = []
    uvs: list[list[float]] = []
    norms: list[list[float]] = []
    tri_v: list[tuple[int, int, int]] = []
    tri_t: list[tuple[int, int, int]] = []
    tri_n: list[tuple[int, int, int]] = []
    tri_m: list[int] = []
    tri_p: list[int] = []
    materials: list[str] = []
    mat_index: dict[str, int] = {}
    current = -1
    mtllib = None
    npoly = 0
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for lineno, line in enumerate(fh, 1):  # noqa: B007  (used in the error message)
                if not line or line[0] == "#":
                    continue
                parts = line.split()
                if not parts:
                    continue
                tag = parts[0]
                if tag == "v":
                    if len(parts) < 4:
                        raise ValueError("a vertex needs three coordinates")
                    verts.append([float(x) for x in parts[1:7]])
                elif tag == "vt":
                    uvs.append([float(x) for x in parts[1:3]])
                elif tag == "vn":
                    norms.append([float(x) for x in parts[1:4]])
                elif tag == "f":
                    vi = []
                    ti = []
                    ni = []
                    for tok in parts[1:]:
                        s = tok.split("/")
                        a = int(s[0])
                        vi.append(a - 1 if a > 0 else len(verts) + a)
                        if len(s) > 1 and s[1]:
                            b = int(s[1])
                            ti.append(b - 1 if b > 0 else len(uvs) + b)
                        else:
                            ti.append(-1)
                        if len(s) > 2 and s[2]:
                            c = int(s[2])
                            ni.append(c - 1 if c > 0 else len(norms) + c)
                        else:
                            ni.append(-1)
                    for k in range(1, len(vi) - 1):
                        tri_v.append((vi[0], vi[k], vi[k + 1]))
                        tri_t.append((ti[0], ti[k], ti[k + 1]))
                        tri_n.append((ni[0], ni[k], ni[k + 1]))
                        tri_m.append(current)
                        tri_p.append(npoly)
                    npoly += 1
                elif tag == "usemtl" and len(parts) > 1:
                    name = parts[1]
                    if name not in mat_index:
                        mat_index[name] = len(materials)
                        materials.append(name)
                    current = mat_index[name]
                elif tag == "mtllib" and len(parts) > 1:
                    mtllib = " ".join(parts[1:])
    except (ValueError, IndexError) as exc:
        raise InputError(f"{path}: malformed OBJ line {lineno}: {exc}") from None
    if not verts:
        raise InputError(f"{path}: OBJ file has no vertices")
    widths = {len(v) for v in verts}
    if widths == {6}:
        arr = np.asarray(verts, dtype=np.float64)
        v, col = arr[:, :3], arr[:, 3:6]
        if col.max() > 1.0:
            col = col / 255.0
    else:
        v = np.asarray([r[:3] for r in verts], dtype=np.float64)
        col = None
    if v.shape[1] != 3:
        raise InputError(f"{path}: vertices need three coordinates")
    faces = np.asarray(tri_v, dtype=np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(v)):
        raise InputError(f"{path}: face refers to a vertex that does not exist")
    return ObjData(
        vertices=v, colors=col,
        uv=np.asarray(uvs, dtype=np.float64).reshape(-1, 2),
        normals=np.asarray(norms, dtype=np.float64).reshape(-1, 3),
        faces=faces,
        face_uv=np.asarray(tri_t, dtype=np.int64).reshape(-1, 3),
        face_material=np.asarray(tri_m, dtype=np.int64),
        face_polygon=np.asarray(tri_p, dtype=np.int64),
        materials=materials, mtllib=mtllib,
        face_normal=np.asarray(tri_n, dtype=np.int64).reshape(-1, 3) if norms else None,
    )
