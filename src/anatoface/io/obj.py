"""A fast, order-preserving Wavefront OBJ reader.

trimesh splits vertices at UV seams and merges duplicates; a template mesh must keep
its vertex order exactly, so anatoface reads OBJ itself: positions, texture
coordinates, normals and polygon faces (any arity, fan-triangulated), with the
per-corner UV indices and the material of each face.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .vtk import _polys_to_triangles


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
    text = path.read_bytes().decode("utf-8", errors="replace")
    fast = _read_regular(text)
    return fast if fast is not None else _read_lines(path, text)


def _numbers(text: str, dtype) -> np.ndarray | None:
    """The whitespace-separated numbers of ``text``, or ``None`` if one is not a number."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns (and stops) at the first token that is not a number
        try:
            return np.fromstring(text, sep=" ", dtype=dtype)
        except (ValueError, DeprecationWarning):
            return None


def _uniform_rows(lines: list[str], widths: tuple[int, ...], tag: int) -> np.ndarray | None:
    """The numbers after the tag (``tag`` characters) of lines that all hold one count of them (in ``widths``)."""
    if not lines:
        return None
    n = {len(ln.split()) - 1 for ln in lines}
    if len(n) != 1 or (w := n.pop()) not in widths:
        return None
    flat = _numbers(" ".join(ln[tag:] for ln in lines), np.float64)
    if flat is None or len(flat) != w * len(lines):
        return None
    return flat.reshape(len(lines), w)


def _read_regular(text: str) -> ObjData | None:
    """The vectorised reader of the files scanners and modellers write; ``None`` for anything irregular.

    It takes files whose ``v``/``vt``/``vn`` lines each have one token count, whose face corners all
    have one form (``a``, ``a/b``, ``a//c`` or ``a/b/c``) with positive indices, and without indented
    lines or tabs; the line-by-line reader takes the rest (and reports errors with their line).
    """
    if "\n " in text or "\t" in text or text[:1] == " ":
        return None
    # the lines as the line reader sees them (universal newlines)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    vl = [ln for ln in lines if ln[:2] == "v "]
    v6 = _uniform_rows(vl, (3, 6), 2)
    if v6 is None:
        return None
    tl = [ln for ln in lines if ln[:3] == "vt "]
    nl = [ln for ln in lines if ln[:3] == "vn "]
    uv = _uniform_rows(tl, (2, 3), 3) if tl else np.zeros((0, 3))
    nr = _uniform_rows(nl, (3,), 3) if nl else np.zeros((0, 3))
    if uv is None or nr is None:
        return None
    uv = uv[:, :2]
    f_at = [i for i, ln in enumerate(lines) if ln[:2] == "f "]
    m_at = [i for i, ln in enumerate(lines) if ln[:7] == "usemtl "]
    fl = [lines[i] for i in f_at]
    counts = np.fromiter((len(ln.split()) - 1 for ln in fl), dtype=np.int64, count=len(fl))
    corners = " ".join(ln[2:] for ln in fl)
    if "-" in corners or (len(counts) and counts.min() < 3):
        return None
    first = corners.split(maxsplit=1)[0] if corners.strip() else ""
    form = (first.count("/"), "//" in first)
    n_idx = {(0, False): 1, (1, False): 2, (2, True): 2, (2, False): 3}.get(form)
    if fl and n_idx is None:
        return None
    if fl:
        n_corners = int(counts.sum())
        # every corner of every face in the first one's form: each line has as many slashes (and double
        # slashes) as its corners in that form have
        slashes = np.fromiter((ln.count("/") for ln in fl), dtype=np.int64, count=len(fl))
        doubles = np.fromiter((ln.count("//") for ln in fl), dtype=np.int64, count=len(fl)) if form[1] else 0
        if (slashes != form[0] * counts).any() or (form[1] and (doubles != counts).any()):
            return None
        flat = _numbers(corners.replace("//", " ").replace("/", " "), np.int64)
        if flat is None or len(flat) != n_idx * n_corners:
            return None
        idx = flat.reshape(-1, n_idx) - 1
        if idx.min() < 0:
            return None
        cols = {(0, False): (0, None, None), (1, False): (0, 1, None), (2, True): (0, None, 1),
                (2, False): (0, 1, 2)}
        iv, it, inn = cols[form]
    else:
        idx, iv, it, inn = np.zeros((0, 1), np.int64), 0, None, None

    tri = _polys_to_triangles(counts, np.arange(len(idx)), strips=False)  # corner ordinals per triangle
    poly = np.repeat(np.arange(len(counts)), np.maximum(counts - 2, 0))
    faces = idx[tri, iv] if len(tri) else np.zeros((0, 3), np.int64)
    face_uv = idx[tri, it] if it is not None and len(tri) else np.full((len(tri), 3), -1, np.int64)
    face_n = idx[tri, inn] if inn is not None and len(tri) else np.full((len(tri), 3), -1, np.int64)
    if len(faces) and (faces.max() >= len(v6)):
        return None  # the line reader names the problem
    if (face_uv.max(initial=-1) >= len(uv)) or (face_n.max(initial=-1) >= len(nr)):
        return None
    # the material of each polygon: the last usemtl line before it
    materials: list[str] = []
    mat_of_line = np.full(len(m_at), -1, np.int64)
    for k, i in enumerate(m_at):
        parts = lines[i].split()
        if len(parts) > 1:
            if parts[1] not in materials:
                materials.append(parts[1])
            mat_of_line[k] = materials.index(parts[1])
        elif k:
            mat_of_line[k] = mat_of_line[k - 1]
    which = np.searchsorted(np.asarray(m_at, np.int64), np.asarray(f_at, np.int64)) - 1
    poly_mat = np.where(which >= 0, mat_of_line[np.maximum(which, 0)] if len(m_at) else -1, -1)
    # the last mtllib line counts, as in the line reader
    mtllib = next((" ".join(ln.split()[1:]) for ln in reversed(lines) if ln[:7] == "mtllib " and len(ln.split()) > 1),
                  None)
    if v6.shape[1] == 6:
        v, col = v6[:, :3], v6[:, 3:6]
        if col.max() > 1.0:
            col = col / 255.0
    else:
        v, col = v6, None
    return ObjData(vertices=np.ascontiguousarray(v), colors=None if col is None else np.ascontiguousarray(col),
                   uv=np.ascontiguousarray(uv), normals=nr.reshape(-1, 3), faces=faces.astype(np.int64),
                   face_uv=face_uv.astype(np.int64), face_material=poly_mat[poly].astype(np.int64),
                   face_polygon=poly.astype(np.int64), materials=materials, mtllib=mtllib,
                   face_normal=face_n.astype(np.int64) if len(nr) else None)


def _read_lines(path: Path, text: str) -> ObjData:
    """The line-by-line reader of ``text`` (read from ``path``): negative indices, mixed corner forms,
    indented lines and tabs; errors name their line."""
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
        with io.StringIO(text, newline=None) as fh:  # universal newlines, as open() reads files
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
