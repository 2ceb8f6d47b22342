"""``anatoface prototype``: inspect and export the layered prototype head."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from . import QUIET_HELP, app, console, user_errors

prototype_app = typer.Typer(help="Inspect and export the layered prototype head (skin, skull, muscles, landmarks).",
                            no_args_is_help=True)
app.add_typer(prototype_app, name="prototype")

#: ``prototype export --dpi`` range (1200 dpi is a 14400 x 8640 picture)
MIN_DPI, MAX_DPI = 30, 1200


def _depth_rows(skull) -> list[dict]:
    from ..prototype.skull import depth_report

    return depth_report(skull)


@prototype_app.command("info")
@user_errors
def info(as_json: bool = typer.Option(False, "--json", help="Print machine-readable JSON instead of tables.")) -> None:
    """Print vertex/face counts, the 23 landmarks, muscles by type and the skull's tissue-depth table."""
    from ..mesh import boundary_loops
    from ..prototype import load_prototype

    proto = load_prototype()
    skin, skull, muscles = proto.skin, proto.skull, proto.muscles
    kinds: dict[str, list[str]] = {}
    for m in muscles:
        kinds.setdefault(m.kind, []).append(m.name)
    depth = _depth_rows(skull)
    if as_json:
        out = {
            "skin": {"vertices": len(skin.vertices), "faces": len(skin.faces),
                     "boundary_loops": len(boundary_loops(skin.faces))},
            "coarse": {"vertices": len(proto.coarse.vertices), "faces": len(proto.coarse.faces)},
            "skull": {"vertices": len(skull.vertices), "faces": len(skull.faces)},
            "landmarks": {n: {"vertex": i, "xyz": skin.vertices[i].round(3).tolist()} for n, i in proto.landmarks.items()},
            "muscles": kinds,
            "tissue_depth": depth,
        }
        typer.echo(json.dumps(out, indent=2, default=float))
        return
    t = Table(title="prototype layers")
    for c in ("layer", "vertices", "faces", "notes"):
        t.add_column(c)
    t.add_row("skin", str(len(skin.vertices)), str(len(skin.faces)), "ICT-FaceKit face + head/neck, mm")
    t.add_row("skin (coarse)", str(len(proto.coarse.vertices)), str(len(proto.coarse.faces)), "for coarse-to-fine fitting")
    t.add_row("skull", str(len(skull.vertices)), str(len(skull.faces)), "placed by similarity + warp")
    console.print(t)
    t = Table(title="landmarks (skin vertex, mm)")
    for c in ("name", "vertex", "x", "y", "z"):
        t.add_column(c, justify="right" if c != "name" else "left")
    for n, i in proto.landmarks.items():
        x, y, z = skin.vertices[i]
        t.add_row(n, str(i), f"{x:.1f}", f"{y:.1f}", f"{z:.1f}")
    console.print(t)
    t = Table(title=f"muscles ({len(muscles)})")
    t.add_column("type")
    t.add_column("count", justify="right")
    t.add_column("names")
    for k in ("linear", "sheet", "sphincter"):
        names = kinds.get(k, [])
        t.add_row(k, str(len(names)), ", ".join(names))
    console.print(t)
    t = Table(title="soft-tissue depth at craniometric points (mm; Rhine & Campbell 1980)")
    for c in ("point", "target", "achieved", "error"):
        t.add_column(c, justify="right" if c != "point" else "left")
    for r in depth:
        t.add_row(str(r["name"]), f"{r['target_mm']:.1f}", f"{r['achieved_mm']:.1f}",
                  f"{r['achieved_mm'] - r['target_mm']:+.1f}")
    console.print(t)


@prototype_app.command("export")
@user_errors
def export(
    output: Path = typer.Option(..., "-o", "--output", help="Folder to write (replaced as a whole when it exists)."),
    dpi: int = typer.Option(110, help=f"Resolution of prototype.png, {MIN_DPI} to {MAX_DPI} dots per inch (the "
                            "figure is 12 x 7.2 inches)."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help=QUIET_HELP),
) -> None:
    """Write the prototype's layers to a folder.

    Files: skin.ply (prototype skin, its vertex order), skull.ply, muscles.json,
    landmarks.json ({"name": {"vertex": i, "xyz": [...]}}) and landmarks.mrk.json (a 3D Slicer
    point list), ict_index.npy, tissue_depth.json and prototype.png (front and side picture
    of skin, skull, muscles and landmarks).
    """
    from ..errors import InputError
    from ..fsutil import atomic_dir
    from ..outputs import write_layers
    from ..prototype import load_prototype
    from ..viewer.anatomy_figure import render_anatomy

    if not (MIN_DPI <= dpi <= MAX_DPI):
        raise InputError(f"--dpi should be from {MIN_DPI} to {MAX_DPI}, got {dpi}")
    proto = load_prototype()
    skin, skull, muscles = proto.skin, proto.skull, proto.muscles
    with (contextlib.nullcontext() if quiet else console.status("exporting prototype"),
          atomic_dir(output, kind="prototype") as tmp):
        write_layers(tmp, skin_vertices=skin.vertices, skin_faces=skin.faces, skull_vertices=skull.vertices,
                     skull_faces=skull.faces, muscles=muscles.to_dict(), landmarks=dict(proto.landmarks))
        np.save(tmp / "ict_index.npy", skin.ict_index)
        (tmp / "tissue_depth.json").write_text(json.dumps(_depth_rows(skull), indent=2, default=float))
        render_anatomy(tmp / "prototype.png", skin.vertices, skin.faces, skull_vertices=skull.vertices,
                       skull_faces=skull.faces, muscles=muscles.to_dict(),
                       landmarks={n: skin.vertices[i] for n, i in proto.landmarks.items()},
                       title="anatoface prototype: skin, skull, muscles, landmarks", dpi=dpi)
    if not quiet:
        console.print(f"wrote prototype to {escape(str(output))}/ (skin.ply, skull.ply, muscles.json, landmarks.json, "
                      "landmarks.mrk.json, ict_index.npy, tissue_depth.json, prototype.png)")
