"""Generators of hostile inputs for the reliability tests (built in memory or in ``tmp_path``)."""

from __future__ import annotations

import functools
import zlib
from pathlib import Path

TRIANGLE_SHAPE = ("Shape { geometry IndexedFaceSet { coord Coordinate { point [0 0 0, 100 0 0, 0 100 0] } "
                  "coordIndex [0 1 2 -1] } }")


@functools.cache
def _zero_member(mib: int) -> bytes:
    """One gzip member of ``mib`` MiB of zeros (about 1/1000 of that compressed)."""
    c = zlib.compressobj(9, zlib.DEFLATED, 31)
    block = bytes(1 << 20)
    return b"".join(c.compress(block) for _ in range(mib)) + c.flush()


def gzip_bomb(path: Path, mib: int = 16 * 1024) -> Path:
    """A gzip file of ``mib`` MiB of zeros (concatenated 64 MiB members: about 1 MB per GiB)."""
    member = _zero_member(64)
    with open(path, "wb") as fh:
        for _ in range(mib // 64):
            fh.write(member)
    return path


def vrml_def_use_bomb(path: Path, levels: int = 40, *, x3d: bool = False) -> Path:
    """A scene that doubles one triangle through ``levels`` levels of ``DEF``/``USE`` (2**levels shapes)."""
    if x3d:
        parts = ['<?xml version="1.0"?><X3D><Scene><Group DEF="L0"><Shape><IndexedFaceSet coordIndex="0 1 2 -1">'
                 '<Coordinate point="0 0 0 1 0 0 0 1 0"/></IndexedFaceSet></Shape></Group>']
        parts += [f'<Group DEF="L{i}"><Group USE="L{i - 1}"/><Group USE="L{i - 1}"/></Group>' for i in range(1, levels + 1)]
        parts.append("</Scene></X3D>")
        path.write_text("".join(parts))
    else:
        lines = ["#VRML V2.0 utf8", f"DEF L0 Group {{ children [ {TRIANGLE_SHAPE} ] }}"]
        lines += [f"DEF L{i} Group {{ children [ USE L{i - 1} USE L{i - 1} ] }}" for i in range(1, levels + 1)]
        path.write_text("\n".join(lines))
    return path


def billion_laughs(path: Path, root: str = "X3D") -> Path:
    """The classic entity-expansion XML file, with ``root`` as its root element."""
    ents = ['<!ENTITY lol "lol">'] + [f'<!ENTITY lol{i} "{("&lol%s;" % (i - 1 if i > 1 else "")) * 10}">'
                                       for i in range(1, 10)]
    path.write_text(f'<?xml version="1.0"?><!DOCTYPE {root} [{"".join(ents)}]><{root}>&lol9;</{root}>')
    return path


def deep_json(n: int = 200_000) -> str:
    """``[`` × n: a JSON text that overflows a recursive parser."""
    return "[" * n + "]" * n


def deep_toml(n: int = 200_000) -> str:
    """An inline array nested ``n`` deep under a key."""
    return "a = " + "[" * n + "]" * n + "\n"


#: names an HTML page must survive: markup, a comment that swallows </script>, JS, line separators
HOSTILE_NAMES = (
    "<!--<script>",
    "</script><script>window.__pwned=1</script>",
    "\"'><img src=x onerror=window.__pwned=1>",
    "a\u2028b\u2029c",
    "&amp;&lt;</style>",
)
