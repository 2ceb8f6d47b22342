"""Import cycles and layering violations of the anatoface package, read from the source (AST).

The layering (ADR 011), lowest first; a module may import its own layer's and lower layers' modules:

    errors, paramspec, sides, assets, fsutil  →  mesh, pairs  →  io  →  muscles, align  →  prototype  →  params
    →  skin, identity, synth, detect  →  model  →  reconstruct (pipeline)  →  animate  →  apps, viewer
    →  outputs, batch  →  cli

Every import counts, at module top or inside a function, for the cycles and the layering.
Imports belong at module top; one inside a function is reported unless

- it names an optional extra (:data:`OPTIONAL`: installed with an extra, or heavy and used by
  one feature);
- it is in ``anatoface.cli`` (a command loads its implementation when it runs, so that
  ``anatoface --help`` starts fast) or loads the viewer (matplotlib), which only the pictures need;
- its line says ``(LAZY)`` in a comment, with the reason (a layer built on first use).

``anatoface/__init__.py`` (the lazy public names) is the package's front door and is left out.

Usage::

    python tools/layering.py          # prints the problems, exit 1 when there are any
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "src" / "anatoface"

#: layer of each top-level module or subpackage of anatoface (or of a submodule named in full), lowest 0
LAYERS: dict[str, int] = {
    "errors": 0, "paramspec": 0, "sides": 0, "assets": 0, "fsutil": 0,
    "mesh": 1, "pairs": 1,  # the correspondence rules and their capped nearest search (rigid ICP takes them)
    "io": 2, "prototype.landmarks": 2,  # the prototype's landmark names: the vocabulary landmark files use
    "muscles": 3, "align": 3,
    "prototype": 4,
    "params": 5,
    "skin": 6, "identity": 6, "synth": 6, "detect": 6,  # detect: landmarks from the scan's image (ADR 012)
    "model": 7,
    "reconstruct": 8, "pipeline": 8,
    "animate": 9,
    "apps": 10, "viewer": 10,
    "outputs": 11, "batch": 11,
    "cli": 12, "__main__": 12,
}

#: third-party packages that are optional extras, or heavy and needed by one feature (trimesh: a few
#: formats): imported where they are used, not at module top
OPTIONAL = {"meshmonk", "embreex", "point_cloud_utils", "igl", "pyvista", "playwright", "mediapipe", "dask",
            "distributed", "matplotlib", "PIL", "pygltflib", "rich", "typer", "pooch", "potpourri3d", "robust_laplacian",
            "pytest", "hypothesis", "trimesh", "IPython", "skimage", "vtk", "openmesh", "gpytoolbox", "torch"}


def module_name(path: Path) -> str:
    """``anatoface.x.y`` of a source file."""
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> list[str]:
    """The anatoface modules an ``import from`` names (a name may be a submodule)."""
    if node.level:
        base = mod.split(".") if is_pkg else mod.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    if not target.startswith("anatoface"):
        return []
    return [target] + [f"{target}.{a.name}" for a in node.names]


def imports(path: Path, known: set[str]) -> list[tuple[str, int, bool]]:
    """(imported anatoface module, line, inside a function) of one file."""
    mod = module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.ImportFrom):
                names = [n for n in _resolve(mod, path.name == "__init__.py", child) if n in known]
                out.extend((n, child.lineno, nested) for n in dict.fromkeys(names))
            elif isinstance(child, ast.Import):
                out.extend((a.name, child.lineno, nested) for a in child.names if a.name in known)
            visit(child, inner)

    visit(tree, False)
    return out


def nested_third_party(path: Path) -> list[tuple[str, int]]:
    """Imports inside functions of packages that are no optional extra (and not anatoface's)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            out += [(n, node.lineno) for n in names
                    if n.split(".")[0] not in OPTIONAL and not n.startswith("anatoface")]
    return out


def layer(mod: str) -> int | None:
    """The layer of module ``anatoface.x[.y...]``: its own entry in :data:`LAYERS`, else its package's."""
    parts = mod.split(".")[1:]
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in LAYERS:
            return LAYERS[".".join(parts[:k])]
    return None


def graph() -> dict[str, list[tuple[str, int, bool]]]:
    """Module → its anatoface imports (the package root left out)."""
    files = {module_name(p): p for p in ROOT.rglob("*.py")}
    known = set(files)
    return {m: [e for e in imports(p, known) if e[0] != "anatoface"] for m, p in files.items() if m != "anatoface"}


def cycles(g: dict[str, list[tuple[str, int, bool]]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    sys.setrecursionlimit(10000)

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w, _, _ in g.get(v, []):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            strong(v)
    return out


def _is_package_parent(src: str, dst: str) -> bool:
    """``dst`` is a package containing ``src`` (a submodule importing its own package's ``__init__``)."""
    return src.startswith(dst + ".")


#: where a function-level import is by design (see the module docstring)
LAZY_SOURCES = ("anatoface.cli",)
LAZY_TARGETS = ("anatoface.viewer",)


def _lazy_ok(src: str, dst: str, line: int) -> bool:
    if src.startswith(LAZY_SOURCES) or dst.startswith(LAZY_TARGETS):
        return True
    path = _FILES[src]
    return "(LAZY)" in path.read_text(encoding="utf-8").splitlines()[line - 1]


_FILES = {module_name(p): p for p in ROOT.rglob("*.py")}


def problems() -> list[str]:
    """Every cycle, upward import and function-level import, one line each."""
    g = graph()
    out = [f"import cycle: {' <-> '.join(c)}" for c in cycles(g)]
    for src, edges in sorted(g.items()):
        ls = layer(src)
        if ls is None:
            out.append(f"{src}: not in the layering (tools/layering.py LAYERS)")
            continue
        for dst, line, nested in edges:
            ld = layer(dst)
            if ld is not None and ld > ls:
                out.append(f"{src}:{line} imports {dst} from a higher layer ({ld} > {ls})")
            if nested and not _is_package_parent(src, dst) and not _lazy_ok(src, dst, line):
                out.append(f"{src}:{line} imports {dst} inside a function")
    for p in sorted(ROOT.rglob("*.py")):
        if p == ROOT / "__init__.py" or module_name(p).startswith(LAZY_SOURCES):
            continue
        for name, line in nested_third_party(p):
            if "(LAZY)" in p.read_text(encoding="utf-8").splitlines()[line - 1]:
                continue
            out.append(f"{module_name(p)}:{line} imports {name} inside a function (not an optional extra)")
    return out


def main() -> int:
    found = problems()
    for line in found:
        print(line)
    print(f"{len(found)} problem(s)")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())
