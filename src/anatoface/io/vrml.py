"""VRML97 (VRML 2.0) files (``.wrl``, gzip-compressed ``.wrl.gz``/``.wrz``) and X3D (``.x3d``): the meshes of a scene.

Face scanners (3dMD, Artec, Minolta's polygon software) and face databases (BU-3DFE, BU-4DFE)
write scans as VRML. The reader parses the whole scene graph (nodes, ``DEF``/``USE``,
``PROTO`` declarations skipped) and returns every ``IndexedFaceSet`` and ``PointSet`` it
reaches through ``Transform``, ``Group``, ``Anchor``, ``Collision``, ``Billboard``, ``Switch``
(the chosen child) and ``LOD`` (the first level), with the transforms applied, as one scan:

* vertices in file order, shape after shape (each shape's ``Coordinate`` points once per use);
* polygons split into triangle fans, wound as the file says (``ccw FALSE`` turned round, and
  so are shapes under a mirroring transform);
* texture coordinates (``texCoord`` through ``texCoordIndex``, or ``coordIndex`` without one)
  and the ``ImageTexture`` of the first textured shape (its first ``url`` that exists beside
  the file); shapes with another image lose their UVs, with a warning;
* colours per vertex (``Color`` per vertex or per face, through ``colorIndex`` when given;
  shapes without colours take their material's ``diffuseColor``);
* normals when every shape gives one per vertex (``Normal`` without a ``normalIndex`` of its
  own), else computed.

Numeric arrays are parsed in bulk with numpy (timings in ``benchmarks/results_io.md``).
Classic-encoded X3D (``#X3D V3``) is read the same way, and X3D's XML encoding by
:func:`read_x3d` into the same scene graph (``IndexedTriangleSet`` too). VRML 1.0 is refused with a
clear error (its scene graph is a different language).

References
----------
ISO/IEC 14772-1:1997, The Virtual Reality Modeling Language (VRML97), Part 1: functional
specification and UTF-8 encoding (https://www.web3d.org/documents/specifications/14772/V2.0/).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ._gzip import read_maybe_gzipped
from ._warn import warn as _warn
from ._xml import parse_xml
from .limits import Limits, current_limits
from .vtk import _polys_to_triangles

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|0[xX][0-9a-fA-F]+")
_WORD = re.compile(r"[^\s,\[\]{}\"#]+")
_MAX_DEPTH = 200  # nodes within nodes (scanners write 3 or 4); at most Limits.max_depth


def _to_float(w: str) -> float:
    """A VRML number token (decimal, or hexadecimal ``0x..`` as SFImage pixels are written)."""
    return float(int(w, 16)) if w[:2].lower() == "0x" else float(w)
_GROUPS = ("Transform", "Group", "Anchor", "Collision", "Billboard", "StaticGroup")


@dataclass(eq=False)
class _Node:
    kind: str
    fields: dict = field(default_factory=dict)


class _Parser:
    """A recursive-descent parser of the VRML97 classic encoding (schema-free)."""

    def __init__(self, text: str, path: Path) -> None:
        self.s, self.i, self.n, self.path = text, 0, len(text), path
        self.defs: dict[str, _Node] = {}
        self.depth = 0
        self.max_depth = min(_MAX_DEPTH, current_limits().max_depth)

    def fail(self, what: str) -> InputError:
        line = self.s.count("\n", 0, min(self.i, self.n)) + 1
        return InputError(f"{self.path}: not a readable VRML file ({what}, line {line})")

    def skip(self) -> None:
        s, n = self.s, self.n
        while self.i < n:
            c = s[self.i]
            if c in " \t\r\n,":
                self.i += 1
            elif c == "#":
                j = s.find("\n", self.i)
                self.i = n if j < 0 else j + 1
            else:
                return

    def peek(self) -> str:
        self.skip()
        return self.s[self.i] if self.i < self.n else ""

    def word(self) -> str:
        self.skip()
        m = _WORD.match(self.s, self.i)
        if not m:
            raise self.fail(f"expected a name, found {self.s[self.i:self.i + 1]!r}" if self.i < self.n
                            else "the file ends inside a node")
        self.i = m.end()
        return m.group()

    def expect(self, c: str) -> None:
        if self.peek() != c:
            raise self.fail(f"expected {c!r}")
        self.i += 1

    def string(self) -> str:
        self.skip()
        j = self.i + 1
        out = []
        while True:
            k = self.s.find('"', j)
            if k < 0:
                raise self.fail("a string that does not end")
            # a quote escaped by an odd run of backslashes does not end the string
            b = k
            while b > j and self.s[b - 1] == "\\":
                b -= 1
            out.append(self.s[j:k])
            j = k + 1
            if (k - b) % 2 == 0:
                break
            out.append('"')
        self.i = j
        return re.sub(r"\\(.)", r"\1", "".join(out))

    def skip_block(self, open_: str, close: str) -> None:
        """Past a balanced ``[...]`` or ``{...}`` (PROTO interfaces and bodies)."""
        self.expect(open_)
        depth = 1
        while depth:
            c = self.peek()
            if not c:
                raise self.fail("the file ends inside a PROTO")
            if c == '"':
                self.string()
                continue
            self.i += 1
            depth += (c == open_) - (c == close)

    def scene(self) -> list[_Node]:
        nodes = []
        while self.peek():
            if self.peek() in "]}":
                raise self.fail(f"an unexpected {self.peek()!r}")
            w = self.word()
            if w in ("PROTO",):
                self.word()
                self.skip_block("[", "]")
                self.skip_block("{", "}")
            elif w == "EXTERNPROTO":
                self.word()
                self.skip_block("[", "]")
                self.value()  # the URL(s)
            elif w == "ROUTE":
                self.word()
                if self.word() != "TO":
                    raise self.fail("a ROUTE without TO")
                self.word()
            else:
                node = self.node(w)
                if node is not None:
                    nodes.append(node)
        return nodes

    def node(self, w: str) -> _Node | None:
        if w == "NULL":
            return None
        if w == "USE":
            name = self.word()
            if name not in self.defs:
                raise self.fail(f"USE of {name!r}, which no DEF names")
            return self.defs[name]
        name = None
        if w == "DEF":
            name, w = self.word(), self.word()
        node = _Node(w)
        if name is not None:
            self.defs[name] = node
        self.expect("{")
        self.depth += 1
        if self.depth > self.max_depth:
            raise current_limits().too_large(f"{self.path}: nodes nested more than {self.max_depth} deep", "max_depth")
        try:
            return self._fields(node, w)
        finally:
            self.depth -= 1

    def _fields(self, node: _Node, w: str) -> _Node:
        while True:
            c = self.peek()
            if c == "}":
                self.i += 1
                return node
            if not c:
                raise self.fail(f"the file ends inside a node ({w})")
            key = self.word()
            if key in ("ROUTE",):
                self.word(), self.word(), self.word()
                continue
            node.fields[key] = self.value()

    def value(self):
        c = self.peek()
        if c == "[":
            return self.array()
        if c == '"':
            return self.string()
        if c == "{":
            raise self.fail("a '{' where a value should be")
        m = _WORD.match(self.s, self.i)
        if m is None:
            return None
        w = m.group()
        if w in ("DEF", "USE", "NULL") or (not _NUMBER.fullmatch(w) and w not in ("TRUE", "FALSE")
                                           and self._node_follows(m.end())):
            self.i = m.end()
            return self.node(w)
        vals = []
        while True:
            self.skip()
            m = _WORD.match(self.s, self.i)
            if m is None:
                break
            w = m.group()
            if w in ("TRUE", "FALSE"):
                vals.append(w == "TRUE")
            elif _NUMBER.fullmatch(w):
                vals.append(_to_float(w))
            else:
                break
            self.i = m.end()
        return vals[0] if len(vals) == 1 else vals

    def _node_follows(self, j: int) -> bool:
        """Whether the word ending at ``j`` opens a node (a ``{`` follows it)."""
        save = self.i
        self.i = j
        try:
            return self.peek() == "{"
        finally:
            self.i = save

    def array(self):
        self.expect("[")
        end = self.s.find("]", self.i)
        if end < 0:
            raise self.fail("an array that does not end")
        chunk = self.s[self.i:end]
        if "{" not in chunk and '"' not in chunk and "USE" not in chunk and "#" not in chunk:
            if "TRUE" in chunk or "FALSE" in chunk:
                vals = [w == "TRUE" for w in chunk.replace(",", " ").split()]
                self.i = end + 1
                return np.asarray(vals)
            try:
                vals = np.array(chunk.replace(",", " ").split(), dtype=np.float64)
            except ValueError:
                raise self.fail("an array value that is not a number") from None
            self.i = end + 1
            return vals
        # token by token (nodes, strings, or numbers with comments among them)
        items: list = []
        numbers: list[float] = []
        while True:
            c = self.peek()
            if c == "]":
                self.i += 1
                if numbers and items:
                    raise self.fail("an array of both numbers and nodes or strings")
                return np.asarray(numbers, dtype=np.float64) if numbers else items
            if not c:
                raise self.fail("an array that does not end")
            if c == '"':
                items.append(self.string())
                continue
            w = self.word()
            if _NUMBER.fullmatch(w):
                numbers.append(_to_float(w))
            elif w in ("TRUE", "FALSE"):
                numbers.append(float(w == "TRUE"))
            else:
                node = self.node(w)
                if node is not None:
                    items.append(node)


# --------------------------------------------------------------------------------------
# the scene graph -> one mesh


def _rotation(axis_angle) -> np.ndarray:
    a = np.asarray(axis_angle, dtype=np.float64).ravel()
    if a.shape != (4,):
        return np.eye(3)
    axis, angle = a[:3], a[3]
    ln = np.linalg.norm(axis)
    if ln == 0:
        return np.eye(3)
    x, y, z = axis / ln
    c, s, t = np.cos(angle), np.sin(angle), 1 - np.cos(angle)
    return np.array([[t * x * x + c, t * x * y - s * z, t * x * z + s * y],
                     [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
                     [t * x * z - s * y, t * y * z + s * x, t * z * z + c]])


def _vec(v, n: int, default) -> np.ndarray:
    try:
        a = np.asarray(default if v is None else v, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError(f"a field value that is not {n} numbers") from None
    return a if a.shape == (n,) else np.asarray(default, dtype=np.float64)


def _transform_matrix(f: dict) -> np.ndarray:
    """The 4x4 matrix of a Transform: T C R SR S -SR -C."""
    t = _vec(f.get("translation"), 3, [0, 0, 0])
    c = _vec(f.get("center"), 3, [0, 0, 0])
    r = _rotation(_vec(f.get("rotation"), 4, [0, 0, 1, 0]))
    sr = _rotation(_vec(f.get("scaleOrientation"), 4, [0, 0, 1, 0]))
    s = _vec(f.get("scale"), 3, [1, 1, 1])
    m = np.eye(4)
    m[:3, :3] = r @ sr @ np.diag(s) @ sr.T
    m[:3, 3] = t + c - m[:3, :3] @ c
    return m


def _points(node, key: str, width: int) -> np.ndarray | None:
    if not isinstance(node, _Node):
        return None
    a = node.fields.get(key)
    if a is None or (isinstance(a, list) and not a):
        return np.zeros((0, width))
    try:
        a = np.asarray(a, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError(f"a {node.kind} whose {key} is not a list of numbers") from None
    if len(a) % width:
        raise InputError(f"a {node.kind} whose {key} does not hold {width}-vectors ({len(a)} values)")
    return a.reshape(-1, width)


def _index(v) -> np.ndarray:
    if v is None or (isinstance(v, list) and not v):
        return np.zeros(0, dtype=np.int64)
    try:
        a = np.asarray(v, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError("an index list that is not a list of numbers") from None
    if not (np.isfinite(a).all() and (a == np.round(a)).all()):
        raise InputError("an index that is not an integer")
    return a.astype(np.int64)


def _polygons(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-polygon counts and the flat corners of a ``-1``-separated index list."""
    sep = np.flatnonzero(idx < 0)
    bounds = np.concatenate([[-1], sep, [len(idx)]])
    counts = np.diff(bounds) - 1
    counts = counts[: len(sep) + (1 if len(idx) and idx[-1] >= 0 else 0)]
    return counts, idx[idx >= 0]


@dataclass
class _Shape:
    vertices: np.ndarray
    faces: np.ndarray
    corner_uv: np.ndarray | None
    texture: Path | None
    colors: np.ndarray | None
    normals: np.ndarray | None
    diffuse: np.ndarray


def _texture_path(app: _Node | None, base: Path) -> Path | None:
    tex = app.fields.get("texture") if isinstance(app, _Node) else None
    if not isinstance(tex, _Node) or tex.kind != "ImageTexture":
        return None
    urls = tex.fields.get("url")
    urls = [urls] if isinstance(urls, str) else [u for u in (urls or []) if isinstance(u, str)]
    for u in urls:
        cand = base / re.split(r"[\\/]", u.replace("file://", ""))[-1]
        if cand.is_file():
            return cand
        cand = base / u
        if cand.is_file():
            return cand
    return None


def _diffuse(app: _Node | None) -> np.ndarray:
    mat = app.fields.get("material") if isinstance(app, _Node) else None
    if isinstance(mat, _Node):
        return _vec(mat.fields.get("diffuseColor"), 3, [0.8, 0.8, 0.8])
    return np.array([0.8, 0.8, 0.8])


def _shape(node: _Node, m: np.ndarray, base: Path) -> _Shape | None:
    geo = node.fields.get("geometry")
    app = node.fields.get("appearance")
    if not isinstance(geo, _Node) or geo.kind not in ("IndexedFaceSet", "IndexedTriangleSet", "PointSet"):
        return None
    g = geo.fields
    if geo.kind == "IndexedTriangleSet":  # X3D: one index list of whole triangles for points, UVs and colours
        tri = _index(g.get("index"))
        if len(tri) % 3:
            raise InputError(f"an IndexedTriangleSet index of {len(tri)} values (not whole triangles)")
        flat = np.column_stack([tri.reshape(-1, 3), np.full(len(tri) // 3, -1)]).ravel()
        g = {**g, "coordIndex": flat, "texCoordIndex": None, "colorIndex": None, "normalIndex": None}
    pts = _points(g.get("coord"), "point", 3)
    if pts is None or len(pts) == 0:
        return None
    lin = m[:3, :3]
    v = pts @ lin.T + m[:3, 3]
    n_v = len(v)
    if geo.kind == "PointSet":
        col = _points(g.get("color"), "color", 3)
        colors = col if col is not None and len(col) == n_v else None
        return _Shape(v, np.zeros((0, 3), np.int64), None, None, colors, None, _diffuse(app))
    counts, conn = _polygons(_index(g.get("coordIndex")))
    if len(conn) and conn.max() >= n_v:
        raise InputError(f"a coordIndex of {int(conn.max())} for {n_v} points")
    corners = _polys_to_triangles(counts, np.arange(len(conn)), strips=False)  # corner ordinals per triangle
    flip = (g.get("ccw", True) is False) != (np.linalg.det(lin) < 0)
    if flip:
        corners = corners[:, [0, 2, 1]]
    faces = conn[corners] if len(corners) else np.zeros((0, 3), np.int64)
    # texture coordinates, per corner
    corner_uv, texture = None, _texture_path(app, base)
    tc = _points(g.get("texCoord"), "point", 2)
    if tc is not None and len(tc) and len(corners):
        tci = _index(g.get("texCoordIndex"))
        if len(tci):
            tcounts, tconn = _polygons(tci)
            if not np.array_equal(tcounts, counts):
                raise InputError("a texCoordIndex whose polygons do not match coordIndex")
        else:
            tconn = conn
        if len(tconn) and tconn.max() >= len(tc):
            raise InputError(f"a texture coordinate index of {int(tconn.max())} for {len(tc)} coordinates")
        corner_uv = tc[tconn[corners]]
    # colours, per vertex (the first corner of a vertex gives its colour)
    colors = None
    col = _points(g.get("color"), "color", 3)
    if col is not None and len(col):
        ci = _index(g.get("colorIndex"))
        colors = col.copy() if len(col) == n_v and not len(ci) else np.tile(_diffuse(app), (n_v, 1))
        if g.get("colorPerVertex", True) is not False:
            which = _polygons(ci)[1] if len(ci) else conn
            if len(which) != len(conn):
                raise InputError("a colorIndex whose polygons do not match coordIndex")
        else:  # one colour per polygon, through colorIndex or in polygon order
            per_face = ci[ci >= 0][: len(counts)] if len(ci) else np.arange(len(counts))
            if len(per_face) < len(counts):
                raise InputError("a per-face colour list shorter than the polygons")
            which = np.repeat(per_face, counts)
        if len(which) and which.max() >= len(col):
            raise InputError(f"a colour index of {int(which.max())} for {len(col)} colours")
        used, first = np.unique(conn, return_index=True)
        colors[used] = col[which[first]]
    normals = None
    nr = _points(g.get("normal"), "vector", 3)
    if (nr is not None and len(nr) == n_v and g.get("normalPerVertex", True) is not False
            and not len(_index(g.get("normalIndex")))):
        inv_t = np.linalg.inv(lin).T if abs(np.linalg.det(lin)) > 0 else np.eye(3)
        normals = nr @ inv_t.T
    return _Shape(v, faces.astype(np.int64), corner_uv, texture, colors, normals, _diffuse(app))


def _walk(nodes, m: np.ndarray, path: Path, out: list, depth: int = 0) -> None:
    if depth > _MAX_DEPTH:
        raise InputError(f"a scene graph nested more than {_MAX_DEPTH} levels deep (a node that contains itself?)")
    for node in nodes:
        if not isinstance(node, _Node):
            continue
        f = node.fields
        if node.kind == "Shape":
            s = _shape(node, m, path.parent)
            if s is not None:
                out.append(s)
        elif node.kind in _GROUPS:
            mm = m @ _transform_matrix(f) if node.kind == "Transform" else m
            kids = f.get("children", [])
            _walk(kids if isinstance(kids, list) else [kids], mm, path, out, depth + 1)
        elif node.kind == "Switch":
            kids = f.get("choice", f.get("children", []))
            kids = kids if isinstance(kids, list) else [kids]
            k = f.get("whichChoice", -1)
            if isinstance(k, float) and 0 <= k < len(kids):
                _walk([kids[int(k)]], m, path, out, depth + 1)
        elif node.kind == "LOD":
            kids = f.get("level", f.get("children", []))
            kids = kids if isinstance(kids, list) else [kids]
            _walk(kids[:1], m, path, out, depth + 1)
        elif node.kind == "Inline":
            _warn(f"{path}: an Inline node (a scene in another file) is not read")


def _check_expanded(nodes, path: Path, limits: Limits) -> None:
    """Refuse a scene whose ``DEF``/``USE`` instancing expands past the limits, before any mesh is built.

    The scene graph is a DAG (a ``USE`` is the same node again), so the expanded counts of each
    node are computed once, in time linear in the file, as the walk of :func:`_walk` would reach
    them; a node that contains itself is refused too.
    """
    memo: dict[int, tuple[int, int, int]] = {}
    active: set[int] = set()

    def kids_of(node: _Node) -> list:
        f = node.fields
        if node.kind in _GROUPS:
            kids = f.get("children", [])
        elif node.kind == "Switch":
            kids = f.get("choice", f.get("children", []))
            kids = kids if isinstance(kids, list) else [kids]
            k = f.get("whichChoice", -1)
            return [kids[int(k)]] if isinstance(k, float) and 0 <= k < len(kids) else []
        elif node.kind == "LOD":
            kids = f.get("level", f.get("children", []))
            return (kids if isinstance(kids, list) else [kids])[:1]
        else:
            return []
        return kids if isinstance(kids, list) else [kids]

    def size(node, depth: int) -> tuple[int, int, int]:
        if not isinstance(node, _Node):
            return 0, 0, 0
        key = id(node)
        if key in memo:
            return memo[key]
        if key in active:
            raise InputError(f"{path}: a node that contains itself (DEF/USE cycle)")
        if depth > limits.max_depth:
            raise limits.too_large(f"{path}: a scene graph nested more than {limits.max_depth} levels deep",
                                   "max_depth")
        if node.kind == "Shape":
            geo = node.fields.get("geometry")
            g = geo.fields if isinstance(geo, _Node) else {}
            coord = g.get("coord")
            n_v = int(np.size(coord.fields.get("point", ()))) // 3 if isinstance(coord, _Node) else 0
            n_c = int(np.size(g.get("coordIndex", g.get("index", ()))))
            out = (n_v, n_c, 1)
        else:
            active.add(key)
            v = c = k = 0
            for kid in kids_of(node):
                dv, dc, dk = size(kid, depth + 1)
                v, c, k = v + dv, c + dc, k + dk
            active.discard(key)
            out = (v, c, k)
        memo[key] = out
        if out[2] > limits.max_instances:
            raise limits.too_large(f"{path}: DEF/USE instancing expands the scene past {limits.max_instances:,} "
                                   f"shapes ({out[2]:,} under one node already)", "max_instances")
        if out[0] > limits.max_vertices:
            raise limits.too_large(f"{path}: the scene expands to {out[0]:,} vertices", "max_vertices")
        if out[1] > limits.max_faces:
            raise limits.too_large(f"{path}: the scene expands to {out[1]:,} polygon corners", "max_faces")
        return out

    total = [0, 0, 0]
    for node in nodes:
        for i, x in enumerate(size(node, 0)):
            total[i] += x
    if total[2] > limits.max_instances:
        raise limits.too_large(f"{path}: DEF/USE instancing expands the scene to {total[2]:,} shapes", "max_instances")
    if total[0] > limits.max_vertices:
        raise limits.too_large(f"{path}: the scene expands to {total[0]:,} vertices", "max_vertices")
    if total[1] > limits.max_faces:
        raise limits.too_large(f"{path}: the scene expands to {total[1]:,} polygon corners", "max_faces")


def read_vrml(path: str | Path) -> dict:
    """Read the meshes of a VRML97 file as one scan.

    Parameters
    ----------
    path : str or Path
        ``.wrl`` (or gzip-compressed ``.wrl.gz``/``.wrz``).

    Returns
    -------
    dict
        Raw scan fields: ``vertices`` (N, 3) float64 and ``faces`` (F, 3) int64 (or ``None``
        for point sets), and where the file has them ``normals``, ``colors`` (N, 3) in [0, 1],
        ``corner_uv`` (F, 3, 2) with ``uv`` (N, 2) (the first corner of each vertex) and
        ``texture`` (Path).

    Raises
    ------
    InputError
        A file that is not VRML97, a VRML 1.0 file, a syntax error (with its line), an index out
        of range, or a scene without a mesh.
    InputTooLargeError
        A file past :mod:`~anatoface.io.limits` (decompressed size, nesting, ``DEF``/``USE``
        expansion).
    """
    path = Path(path)
    raw = read_maybe_gzipped(path)
    head = raw[:64].lstrip(b"\xef\xbb\xbf")
    if head.startswith(b"#VRML V1.0"):
        raise InputError(f"{path}: a VRML 1.0 file; anatoface reads VRML97 (2.0): convert it, e.g. with MeshLab, "
                         "to .wrl 2.0, .obj or .ply")
    if not (head.startswith(b"#VRML V2.0") or head.startswith(b"#X3D V3")):
        raise InputError(f"{path}: not a VRML97 file (it should start with '#VRML V2.0 utf8')")
    text = raw.decode("utf-8", errors="replace")
    parser = _Parser(text, path)
    parser.i = text.find("\n") + 1 if "\n" in text else len(text)
    try:
        return _scene_scan(parser.scene, path)
    except RecursionError:  # a max_depth raised past what Python's stack holds
        raise current_limits().too_large(f"{path}: nodes nested too deep for the parser", "max_depth") from None


#: the field an X3D child element fills when it names none (``containerField``)
_X3D_FIELD = {"Coordinate": "coord", "CoordinateDouble": "coord", "TextureCoordinate": "texCoord",
              "Color": "color", "ColorRGBA": "color", "Normal": "normal", "Appearance": "appearance",
              "Material": "material", "ImageTexture": "texture", "PixelTexture": "texture",
              "IndexedFaceSet": "geometry", "IndexedTriangleSet": "geometry", "PointSet": "geometry",
              "TriangleSet": "geometry", "Box": "geometry", "Sphere": "geometry", "Cylinder": "geometry",
              "Cone": "geometry", "ElevationGrid": "geometry", "Extrusion": "geometry", "IndexedLineSet": "geometry"}
#: fields that hold one node (the others hold lists of nodes)
_X3D_SINGLE = {"coord", "texCoord", "color", "normal", "appearance", "material", "texture", "geometry"}


def _x3d_value(text: str):
    """An X3D attribute: numbers (an array, or one number), booleans, or a list of quoted strings."""
    t = text.strip()
    if t in ("true", "false", "TRUE", "FALSE"):
        return t.lower() == "true"
    if t.startswith('"'):
        return re.findall(r'"((?:[^"\\]|\\.)*)"', t)
    parts = t.replace(",", " ").split()
    if not parts:
        return t
    try:
        vals = np.array(parts, dtype=np.float64)  # in bulk: the point lists are long
    except ValueError:
        if not all(_NUMBER.fullmatch(w) for w in parts):
            return t  # a name or some other text
        vals = np.array([_to_float(w) for w in parts])
    return float(vals[0]) if len(vals) == 1 else vals


def _x3d_nodes(elem, defs: dict, path: Path, depth: int = 0) -> _Node | None:
    if depth > min(_MAX_DEPTH, current_limits().max_depth):
        raise current_limits().too_large(f"{path}: nodes nested more than {min(_MAX_DEPTH, current_limits().max_depth)} "
                                         "deep", "max_depth")
    tag = elem.tag.rsplit("}", 1)[-1]
    if elem.get("USE"):
        name = elem.get("USE")
        if name not in defs:
            raise InputError(f"{path}: USE of {name!r}, which no DEF names")
        return defs[name]
    node = _Node(tag)
    if elem.get("DEF"):
        defs[elem.get("DEF")] = node
    for key, text in elem.attrib.items():
        key = key.rsplit("}", 1)[-1]
        if key not in ("DEF", "USE", "containerField", "class", "id"):
            try:
                node.fields[key] = _x3d_value(text)
            except ValueError:
                raise InputError(f"{path}: a {tag} attribute {key!r} that is not a number list") from None
    for child in elem:
        if not isinstance(child.tag, str):  # comments, processing instructions
            continue
        sub = _x3d_nodes(child, defs, path, depth + 1)
        ctag = child.tag.rsplit("}", 1)[-1]
        name = child.get("containerField") or _X3D_FIELD.get(ctag, "children")
        if name in _X3D_SINGLE:
            node.fields[name] = sub
        else:
            node.fields.setdefault(name, []).append(sub)
    return node


def read_x3d(path: str | Path) -> dict:
    """Read the meshes of an X3D file in its XML encoding (``.x3d``, gzip-compressed ``.x3dz``) as one scan.

    The scene graph is the one VRML97 describes (X3D is its successor), so the meshes are taken
    exactly as :func:`read_vrml` takes them, ``IndexedTriangleSet`` included. Child elements fill
    the field their ``containerField`` names, or their type's usual one.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        Raw scan fields as :func:`read_vrml` returns them.

    Raises
    ------
    InputError
        Not well-formed XML, not an X3D document, a ``USE`` without its ``DEF``, an index out of
        range, or a scene without a mesh.

    References
    ----------
    ISO/IEC 19775-1, Extensible 3D (X3D), and ISO/IEC 19776-1, X3D encodings: XML
    (https://www.web3d.org/standards).
    """
    path = Path(path)
    raw = read_maybe_gzipped(path)
    root = parse_xml(raw, path, "X3D")
    if root.tag.rsplit("}", 1)[-1] != "X3D":
        raise InputError(f"{path}: not an X3D document (its root element is <{root.tag.rsplit('}', 1)[-1]}>)")
    scene = next((e for e in root if isinstance(e.tag, str) and e.tag.rsplit("}", 1)[-1] == "Scene"), None)
    if scene is None:
        raise InputError(f"{path}: an X3D document without a <Scene>")
    return _scene_scan(lambda: _x3d_nodes(scene, {}, path).fields.get("children", []), path)


def _scene_scan(nodes, path: Path) -> dict:
    """The one scan of the meshes of the top-level ``nodes()`` (every error named after ``path``)."""
    shapes: list[_Shape] = []
    try:
        top = nodes()
        _check_expanded(top, path, current_limits())
        _walk(top, np.eye(4), path, shapes)
    except InputError as exc:
        msg = str(exc)
        raise type(exc)(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    if not shapes:
        raise InputError(f"{path}: no IndexedFaceSet, IndexedTriangleSet or PointSet in the scene")
    return _merge(shapes, path)


def _merge(shapes: list[_Shape], path: Path) -> dict:
    offsets = np.cumsum([0] + [len(s.vertices) for s in shapes])
    v = np.concatenate([s.vertices for s in shapes])
    faces = np.concatenate([s.faces + o for s, o in zip(shapes, offsets[:-1], strict=True)])
    out: dict = {"vertices": v, "faces": faces if len(faces) else None}
    textures = [s.texture for s in shapes if s.texture is not None and s.corner_uv is not None]
    if textures and len(faces):
        texture = textures[0]
        others = sum(1 for s in shapes if s.texture is not None and s.texture != texture)
        if others:
            _warn(f"{path}: {others} shape(s) use another texture image than {texture.name}; their UVs are dropped")
        cuv = np.concatenate([s.corner_uv if s.corner_uv is not None and s.texture == texture
                              else np.full((len(s.faces), 3, 2), np.nan) for s in shapes])
        uv = np.full((len(v), 2), np.nan)
        used, first = np.unique(faces.ravel(), return_index=True)  # the first corner of each vertex
        uv[used] = cuv.reshape(-1, 2)[first]
        out.update(corner_uv=cuv, uv=uv, texture=texture)
    if any(s.colors is not None for s in shapes):
        out["colors"] = np.concatenate([s.colors if s.colors is not None else np.tile(s.diffuse, (len(s.vertices), 1))
                                        for s in shapes])
    if all(s.normals is not None for s in shapes):
        out["normals"] = np.concatenate([s.normals for s in shapes])
    return out


__all__ = ["read_vrml", "read_x3d"]
