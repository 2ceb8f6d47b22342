"""``anatoface capture``: the muscle activations of an expressive reconstruction.

Reads the subject's neutral model (its skin, skull and muscles) and an expressive
reconstruction of the same subject, solves for the activations that pose the one into the
other (:func:`anatoface.apps.capture.capture_expression`) and writes, to temporary paths
renamed together at the end:

- ``OUT/<name>.json``: the activations (every control, and the active ones strongest
  first), the residual and the share of the expression reproduced; ``anatoface animate
  OTHER --activations OUT/<name>.json`` replays them on any other model (retargeting);
- ``OUT/<name>.ply``: the neutral model posed with them;
- ``OUT/<name>.png``: the expression, the captured pose and the residual, front view.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ..errors import InputError
from . import QUIET_HELP, app, console, user_errors
from .animate import EXPRESSION_NAME, load_head


def _expressive_skin(path: Path, faces: np.ndarray) -> np.ndarray:
    """The skin of an expressive model (folder or model.npz) with the neutral model's triangles."""
    from ..model import ModelBundle

    if not path.exists():
        raise InputError(f"no model at {path} (give the expressive reconstruction's model folder or model.npz)")
    b = ModelBundle.load(path)
    if b.skin_faces.shape != faces.shape or not np.array_equal(b.skin_faces, faces):
        raise InputError(f"{path} is not in the neutral model's topology ({len(b.skin_vertices)} vertices, "
                         f"{len(b.skin_faces)} triangles; the neutral model has {len(faces)} triangles): both "
                         "must be anatoface reconstructions")
    return np.asarray(b.skin_vertices, dtype=np.float64)


def _view(rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and up of a prototype-topology skin (the prototype's +z, +y turned onto it)."""
    from ..apps.stats import similarity_to
    from ..prototype import load_prototype

    proto = load_prototype().skin.vertices
    if len(proto) != len(rest):
        return np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    _, r, _ = similarity_to(proto, rest)
    return r @ [0.0, 0.0, 1.0], r @ [0.0, 1.0, 0.0]


@app.command("capture")
@user_errors
def capture(
    neutral: str = typer.Argument(..., help="The subject's neutral model: model folder, model.npz, or "
                                  "'prototype'."),
    expressive: Path = typer.Argument(..., help="An expressive reconstruction of the same subject (model folder "
                                      "or model.npz)."),
    out: Path = typer.Option(..., "-o", "--out", help="Output folder (created)."),  # noqa: B008
    symmetric: bool = typer.Option(False, "--symmetric", help="One activation per left/right muscle pair (for "
                                   "symmetric expressions; steadier on noisy reconstructions)."),
    whole_skin: bool = typer.Option(False, "--whole-skin", help="Fit every skin vertex, not only the face region "
                                    "(the scalp, ears and back of the head carry no expression and add noise)."),
    tangential_weight: float = typer.Option(0.1, "--tangential-weight", help="Weight (0 to 1) of the residual "
                                            "along the skin surface relative to across it: reconstructions differ "
                                            "mostly along it (layout noise); 1 for targets posed by a model."),
    iterations: int = typer.Option(6, "--iterations", help="Most pose solves of the nonlinear refinement "
                                   "(0 to 100; 0 keeps the linear estimate)."),
    name: str = typer.Option("capture", "--name", help="Output file stem: letters, digits, '_', '-', '.', not "
                             "starting with '.'."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help=QUIET_HELP),
) -> None:
    """Find the muscle activations that pose NEUTRAL into EXPRESSIVE (replay them with animate --activations)."""
    from ..animate import Animator
    from ..apps.capture import (
        CaptureParams,
        capture_expression,
        independent_controls,
        response_basis,
    )
    from ..fsutil import atomic_files
    from ..io.writers import write_mesh
    from ..prototype import load_prototype
    from ..viewer.capture_figure import render_capture
    from .common import input_files

    if not EXPRESSION_NAME.match(name):
        raise InputError(f"--name should be a plain file name stem (letters, digits, '_', '-', '.', not starting "
                         f"with '.', at most 100 characters), got {name!r}")
    params = CaptureParams(symmetric=symmetric, iterations=iterations, tangential_weight=tangential_weight)
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {out} exists and is not a folder")
    targets = [out / f"{name}{ext}" for ext in (".json", ".ply", ".png")]
    skin_v, skin_f, _, skull_v, skull_f, muscles, folder = load_head(neutral)
    target = _expressive_skin(expressive, skin_f)
    skin = load_prototype().skin
    region = None if whole_skin or len(skin_v) != len(skin.vertices) else skin.face_region
    sources = input_files(expressive, *([folder] if folder is not None else []))
    with atomic_files(targets, inputs=sources) as (t_json, t_ply, t_png):
        t0 = time.perf_counter()
        anim = Animator(skin_v, skin_f, muscles, skull_v, skull_f)
        controls = independent_controls(anim.controls)
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with Progress(*columns, console=console, transient=True, disable=quiet) as bar:
            tasks = {"basis": bar.add_task("muscle responses", total=len(controls)),
                     "solve": bar.add_task("activations", total=params.iterations + 1)}

            def progress(stage: str, done: int, total: int) -> None:
                bar.update(tasks[stage], completed=done, total=total)

            basis = response_basis(anim, controls, level=params.level, progress=progress)
            cap = capture_expression(anim, target, params=params, region=region, basis=basis, controls=controls,
                                     progress=progress)
        seconds = time.perf_counter() - t0  # the muscle responses included, which cap.seconds leaves out
        active = cap.active()
        doc = {
            "neutral": str(neutral), "expressive": str(expressive),
            "activations": cap.activations, "active": active,
            "residual_rms_mm": cap.residual_rms_mm, "expression_rms_mm": cap.expression_rms_mm,
            "explained": cap.explained, "residual_max_mm": float(cap.residual[cap.region].max()),
            "region": "whole skin" if region is None else "face region (prototype vertices 0-9408)",
            "symmetric": symmetric, "tangential_weight": tangential_weight, "refinement_solves": cap.iterations,
            "history_mm": list(cap.history_mm), "seconds": seconds, "solve_seconds": cap.seconds,
            "replay": f"anatoface animate MODEL --activations {out / (name + '.json')} -o OUT",
        }
        t_json.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        write_mesh(t_ply, cap.vertices, skin_f)
        fwd, up = _view(anim.rest)
        render_capture(t_png, anim.rest, skin_f, cap.target, cap.vertices, region=cap.region, forward=fwd, up=up,
                       title=f"{expressive.name}: {100 * cap.explained:.0f}% of the expression "
                             f"reproduced · residual RMS {cap.residual_rms_mm:.2f} mm of {cap.expression_rms_mm:.2f}")
    if quiet:
        return
    top = ", ".join(f"{k} {v:.2f}" for k, v in list(active.items())[:6]) or "none"
    console.print(f"{len(active)} controls active ({top}); {100 * cap.explained:.0f}% of the expression reproduced, "
                  f"residual RMS {cap.residual_rms_mm:.2f} mm of {cap.expression_rms_mm:.2f} mm; {seconds:.0f} s",
                  highlight=False)
    for p in targets:
        console.print(f"  wrote {escape(str(p))}", highlight=False)
