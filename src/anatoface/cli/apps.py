"""Application commands: ``batch``, ``texture``, ``morph``, ``export``, ``stats``, ``measure``, ``database``.

Every option is checked before anything is loaded or written; the outputs of a command
are written to temporary files beside their targets and renamed onto them together at
the end (:func:`anatoface.fsutil.atomic_files`), so a failure leaves none of them behind.
"""

from __future__ import annotations

import contextlib
import json
import socket
import tempfile
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ..errors import InputError
from ..fsutil import atomic_files, os_reason, resolve
from . import QUIET_HELP, app, console, name_list, units_option, user_errors
from .common import (  # noqa: F401  (used by the commands here and in animate)
    OUTPUT_UNITS_OPTION,
    THEME_OPTION,
    VMAX_OPTION,
    check_range,
    input_files,
    picture_options,
)

#: image formats ``texture`` writes, by extension (Pillow format names)
TEXTURE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF",
                   ".webp": "WEBP", ".bmp": "BMP"}
#: most animation frames of ``morph`` (and ``animate``): memory grows with frames x vertices
MAX_FRAMES = 10_000
#: ``morph --t`` range: 0 = A, 1 = B, beyond extrapolates (caricature)
T_RANGE = (-1.0, 2.0)
#: most ``batch --workers`` and ``database --poses``
MAX_WORKERS = 1024
MAX_POSES = 1000
#: expressions of ``database`` by default (the six basic emotions and neutral)
DATABASE_EXPRESSIONS = ("neutral", "happiness", "sadness", "surprise", "anger", "disgust", "fear")
#: Dask address schemes ``batch --scheduler`` accepts, and those probed with a TCP connection first
DASK_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_PROBED = ("tcp", "tls", "ws", "wss")
#: seconds to wait for the scheduler's port to answer
CONNECT_TIMEOUT_S = 5.0


def check_scheduler(scheduler: str | None) -> tuple[str, str, int] | None:
    """Check a ``batch --scheduler`` value; return ``(scheme, host, port)`` for an address.

    ``None``, ``'processes'`` and ``'serial'`` give ``None``; anything else must be a Dask
    address ``[scheme://]host:port`` with a scheme of :data:`DASK_SCHEMES` (``tcp`` when
    omitted).

    Raises
    ------
    InputError
        Not one of those forms, or the port is not 1 to 65535.
    """
    if scheduler is None or scheduler in ("processes", "serial"):
        return None
    text = scheduler.strip()
    form = "give 'processes', 'serial' or a Dask scheduler address like tcp://host:8786"
    scheme = text.split("://", 1)[0].lower() if "://" in text else "tcp"
    if scheme not in DASK_SCHEMES:
        raise InputError(f"--scheduler {scheduler!r}: unknown address scheme {scheme!r}; {form}")
    try:
        parts = urlsplit(text if "://" in text else f"tcp://{text}")
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None or port < 1 or (parts.path not in ("", "/")) or parts.query:
        raise InputError(f"--scheduler {scheduler!r} is not a host:port address; {form}")
    return scheme, host, port


def probe_scheduler(scheduler: str, scheme: str, host: str, port: int, *,
                    timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Open (and close) a TCP connection to a scheduler's port, so an unreachable one fails at once.

    Raises
    ------
    InputError
        ``cannot reach the Dask scheduler at ADDRESS: <reason>``.
    """
    if scheme not in _PROBED:
        return
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = f"no answer within {timeout_s:g} s" if isinstance(exc, TimeoutError) else os_reason(exc)
        raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {reason}") from None


def _silent(*_args: Any, **_kwargs: Any) -> None:
    """A ``console.print`` that prints nothing (``-q``)."""


@app.command("batch")
@user_errors
def batch(
    scans: list[Path] = typer.Argument(..., help="Scan files or folders of scans. Landmarks are found beside "
                                       "each scan by stem (.ljson, .mrk.json, .json, .csv, .pp, .fcsv, .lm3)."),
    output: Path = typer.Option(Path("anatoface-batch"), "-o", "--output", help="Folder with one model folder per scan."),
    scheduler: str = typer.Option(None, help="Dask scheduler address (tcp://host:8786) of a cluster; default: a "
                                  "local Dask cluster; 'processes' for no Dask; 'serial' for debugging."),
    workers: int = typer.Option(2, help=f"Local worker processes, 1 to {MAX_WORKERS} (ignored with a cluster "
                                "address)."),
    units: str = typer.Option(None, help="Scan units mm|cm|m (default: the unit each file's header states, UNITS=, "
                              "else mm with a unit check)."),
    config: Path = typer.Option(None, help="TOML file of fit parameters (one table per stage, as for reconstruct --config)."),
    pictures: bool = typer.Option(True, "--pictures/--no-pictures",
                                  help="Write preview.png, anatomy.png and the viewer page view.html per scan "
                                       "(--no-pictures: the model files only, faster)."),
    landmark_names: str = typer.Option(None, "--landmark-names",
                                       help="Comma-separated prototype names for the rows of landmark CSV files "
                                            "of x,y,z rows (and 3D Slicer files of generic labels such as F-1), "
                                            "in file order; landmark files that name their points keep their "
                                            "names."),
    template: Path = typer.Option(None, "--template",
                                  help="Fit every scan from this skin instead of the prototype's (see reconstruct "
                                       "--template): e.g. the mean of a first batch (`anatoface stats`), to refit "
                                       "the cohort from its own mean face."),
    detect: bool | None = typer.Option(None, "--detect/--no-detect",
                                       help="Scans without a landmark file: detect their landmarks (default when the "
                                            "detect extra is installed and the scan has a texture or vertex colours; "
                                            "otherwise, or when no face is found, the landmark-free fit runs, and "
                                            "the scan is listed at the end). Landmark files of fewer than the 23 "
                                            "prototype landmarks are completed by detected ones, as reconstruct -l "
                                            "does. --detect: a failed detection fails the scan (and shaded geometry "
                                            "completes files too). --no-detect: no detection; files as they are."),
    theme: str = THEME_OPTION,
    vmax: str | None = VMAX_OPTION,
    output_units: str = OUTPUT_UNITS_OPTION,
    quiet: bool = typer.Option(False, "-q", "--quiet", help=QUIET_HELP + " Failed scans are still listed."),
) -> None:
    """Reconstruct many scans in parallel, on this machine or an existing Dask cluster.

    Failures are recorded per scan with their error code in OUTPUT/batch.json and the batch
    carries on; the exit code is 0 when every scan succeeded, 1 when some failed. Each
    scan's warnings (a turned scan, landmarks off the scan, ...) are printed after its file
    name and kept in its row of batch.json.
    """
    import importlib.util

    from ..batch import BatchInterrupted, detection_outcomes, plan, run_batch
    from ..params import FlatParams

    # every option before any work, and before the output folder exists
    units_option(units)
    vmax_mm = picture_options(theme, vmax, output_units, units)
    address = check_scheduler(scheduler)
    if not (1 <= workers <= MAX_WORKERS):
        raise InputError(f"--workers should be from 1 to {MAX_WORKERS}, got {workers}")
    if address is not None and importlib.util.find_spec("distributed") is None:
        raise InputError("Dask is not installed, and a cluster address needs it: pip install 'anatoface[batch]'")
    if output.exists() and not output.is_dir():
        raise InputError(f"output path {output} exists and is not a folder")
    jobs = plan(scans, output, units=units, pictures=pictures,
                landmark_names=name_list(landmark_names, "--landmark-names"), template=template,
                detect="auto" if detect is None else ("on" if detect else "off"), theme=theme, vmax=vmax_mm,
                output_units=output_units)
    cfg = FlatParams.from_toml(config).to_dict() if config else None
    if address is not None:
        from ..batch import check_workers_data

        probe_scheduler(scheduler, *address)
        try:  # a worker without the base data: one line now, rather than every scan failing on it
            check_workers_data(scheduler, jobs[0].data_dir if jobs else None)
        except OSError as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {os_reason(exc)}") from None
    # every check passed: the output folder now (a read-only or full disk shows before any work)
    try:
        output.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=output, prefix=".anatoface-probe-")
        probe.close()
    except OSError as exc:
        raise InputError(f"cannot write the output folder {output}: {os_reason(exc)}") from None
    say = _silent if quiet else console.print  # -q: only errors (failed scans) are printed
    with Progress(TextColumn("[bold]batch"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, disable=quiet) as prog:
        task = prog.add_task("batch", total=len(jobs))

        def tick(r):
            prog.advance(task)
            name = escape(Path(r.scan).name)
            if r.skipped:
                say(f"{name}: kept (its model is complete and its inputs are unchanged)", highlight=False)
            elif r.redo_reason and r.redo_reason != "new scan":
                say(f"{name}: fitted again ({escape(r.redo_reason)})", highlight=False)
            if r.landmarks == "guessed" and not r.skipped:
                say(f"[yellow]note:[/] {name}: no landmark file beside it; fitted landmark-free "
                    "(landmarks guessed from the fit; check its preview.png)", highlight=False)
            for w in r.warnings:
                say(f"[yellow]warning:[/] {escape(f'{Path(r.scan).name}: {w}')}", highlight=False, soft_wrap=True)
            if not r.ok:
                kept = (" (its model folder holds an earlier run's model, left as it was)"
                        if r.earlier_output_kept else "")
                console.print(f"[yellow]{escape(f'{Path(r.scan).name}: {r.code}: {r.message}{kept}')}")

        def note(text):
            say(f"[yellow]note:[/] {escape(text)}", highlight=False, soft_wrap=True)

        try:
            results = run_batch(jobs, scheduler=scheduler, workers=workers, config=cfg, on_result=tick,
                                journal=output / "batch.json", on_note=note)
        except BatchInterrupted as exc:
            console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(128 + exc.signum) from None
        except OSError as exc:  # TimeoutError included: the scheduler answered the probe, not the client
            if address is None:
                raise
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {os_reason(exc)}") from None
    # --- landmark detection (ADR 012): which scans were fitted from detected landmarks, which fell back
    detected, fell_back = detection_outcomes(results)
    if detected or fell_back:
        say(f"landmarks detected on {len(detected)} scan(s) without a landmark file; "
            f"{len(fell_back)} fell back to the landmark-free fit{':' if fell_back else ''}", highlight=False)
        for scan, why in fell_back:
            say(f"  [yellow]{escape(f'{Path(scan).name}: {why}')}[/]", highlight=False, soft_wrap=True)
    # partial landmark files completed by detection (ADR 027), and those fitted from their own points alone
    completed, alone = detection_outcomes(results, complements=True)
    if completed or alone:
        say(f"landmark files of {len(completed)} scan(s) completed by detected landmarks; "
            f"{len(alone)} fitted from their own points alone{':' if alone else ''}", highlight=False)
        for scan, why in alone:
            say(f"  [yellow]{escape(f'{Path(scan).name}: {why}')}[/]", highlight=False, soft_wrap=True)
    # ---
    n_ok = sum(r.ok for r in results)
    say(f"{n_ok}/{len(results)} scans reconstructed; summary in {escape(str(output / 'batch.json'))}")
    if n_ok < len(results):
        raise typer.Exit(1)


@app.command("texture")
@user_errors
def texture(
    model: Path = typer.Argument(..., help="Model folder (or model.npz) of a reconstruction of a scan with a "
                                 "texture (UVs and an image) or with vertex colours (meshes and point clouds)."),
    output: Path = typer.Option(..., "-o", "--output", help="Output image in the prototype's UV atlas; the "
                                "format follows the extension: .png, .jpg/.jpeg, .tif/.tiff, .webp or .bmp."),
    scan: Path = typer.Option(None, help="Textured or coloured scan (default: the scan recorded in the model)."),
    height: int = typer.Option(1024, help="Atlas height in texels, 16 to 8192 (width follows the UV layout; "
                               "time and memory grow with its square)."),
    max_distance: float = typer.Option(3.0, help="Texels farther than this from the scan (mm, > 0) get no scan "
                                       "colour."),
    alpha: bool = typer.Option(False, "--alpha", help="Add an alpha channel that marks the texels coloured from "
                               "the scan (255) and those filled from their neighbours (0); .png, .tif or .webp."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Print nothing but errors."),
) -> None:
    """Transfer a scan's texture into the prototype's UV atlas (usable on every reconstruction).

    The colour comes from the scan's texture image through its UVs, or, for scans that carry colour
    per vertex (coloured meshes and point clouds), from the colours of the scan points nearest each
    texel's point on the fitted skin.
    """
    from PIL import Image, features

    from ..apps.texture import check_texture_options, transfer_texture, transfer_vertex_colors
    from ..io import read_scan
    from ..model import ModelBundle, check_topology
    from ..prototype import load_skin

    check_texture_options(height, max_distance, names=("--height", "--max-distance"))
    fmt = TEXTURE_FORMATS.get(output.suffix.lower())
    if fmt is None:
        raise InputError(f"--output {output}: unknown image format {output.suffix or '(no extension)'!r}; "
                         f"use one of {', '.join(TEXTURE_FORMATS)}")
    if fmt == "WEBP" and not features.check("webp"):
        raise InputError("this Pillow cannot write WebP; use .png")
    if alpha and fmt not in ("PNG", "TIFF", "WEBP"):
        raise InputError(f"--alpha needs an image format with an alpha channel (.png, .tif, .webp), got "
                         f"{output.suffix!r}")
    if output.is_dir():
        raise InputError(f"--output {output} is a folder; give an image file name")
    b = ModelBundle.load(model)
    from ..model import model_file

    stored = b.meta.get("scan_path")
    scan_path = scan or model_file(model, stored)  # a model's own path is opened only inside its folder
    if not scan_path:
        raise InputError("the model does not record its scan; pass --scan" if not stored else
                         f"the model's scan {stored} is not inside the model folder, so it is not opened "
                         "(a model folder is not trusted); pass --scan")
    s = read_scan(scan_path, units=b.meta.get("units"))
    textured = s.corner_uv is not None and (s.texture is not None or s.texture_image is not None)
    if not textured and s.colors is None:
        raise InputError(f"{scan_path} has no texture (needs UVs and an image) and no vertex colours")
    skin = load_skin()
    check_topology([(str(model), b)], skin.faces, len(skin.vertices), reference="the prototype",
                   why="texture transfer into the prototype's UV atlas")
    sources = [*input_files(model), Path(scan_path)] + ([Path(s.texture)] if textured and s.texture else [])
    # the temporary output exists before the work: an unwritable destination fails at once
    with atomic_files([output], inputs=sources) as (tmp,):
        with contextlib.nullcontext() if quiet else console.status("transferring texture"):
            if textured:
                img = (s.texture_image if s.texture_image is not None
                       else np.asarray(Image.open(s.texture).convert("RGB")))
                res = transfer_texture(b.skin_vertices, b.skin_faces, skin.corner_uv, s.vertices, s.faces,
                                       s.corner_uv, img, height=height, reach_mm=max_distance)
            else:
                res = transfer_vertex_colors(b.skin_vertices, b.skin_faces, skin.corner_uv, s.vertices, s.colors,
                                             s.faces, height=height, reach_mm=max_distance)
        img = res.image
        if alpha:
            img = np.dstack([img, np.where(res.mask, 255, 0).astype(np.uint8)])
        Image.fromarray(img).save(tmp, format=fmt, **({"quality": 95} if fmt in ("JPEG", "WEBP") else {}))
    source = "the scan's texture" if textured else "the scan's vertex colours"
    if not quiet:
        console.print(f"wrote {escape(str(output))} ({res.image.shape[1]}x{res.image.shape[0]}, "
                      f"{100 * res.mask.mean():.0f}% of texels from {source}"
                      f"{'; alpha 255 where they are' if alpha else ''})", highlight=False)


@app.command("morph")
@user_errors
def morph_cmd(
    a: Path = typer.Argument(..., help="First model folder."),
    b: Path = typer.Argument(..., help="Second model folder."),
    output: Path = typer.Option(..., "-o", "--output", help="Output file: .glb is the morph from A to B as an "
                                "animated morph target, plus the skin at --t as a .ply beside it; .ply, .obj "
                                "or .vtk is only the skin at --t."),
    t: float = typer.Option(0.5, help="Blend of the .ply/.obj/.vtk skin (0 = A, 1 = B; -1 to 2, values outside "
                            "[0, 1] exaggerate the difference)."),
    frames: int = typer.Option(30, help=f"Animation frames from A to B in the .glb (2 to {MAX_FRAMES})."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help=QUIET_HELP),
) -> None:
    """Morph between two reconstructions (skin, skull and muscles stay in correspondence)."""
    from ..apps.morph import morph, morph_bundles
    from ..io import write_mesh
    from ..model import ModelBundle
    from ..outputs import write_head_glb

    suffix = output.suffix.lower()
    if suffix not in (".glb", ".ply", ".obj", ".vtk"):
        raise InputError(f"--output {output}: unknown format {output.suffix or '(no extension)'!r}; use .glb "
                         "(animated morph and a .ply at --t), .ply, .obj or .vtk (the skin at --t)")
    check_range(t, "--t", *T_RANGE)
    if not (2 <= frames <= MAX_FRAMES):
        raise InputError(f"--frames should be from 2 to {MAX_FRAMES}, got {frames}")
    targets = [output, output.with_suffix(".ply")] if suffix == ".glb" else [output]
    with atomic_files(targets, inputs=input_files(a, b)) as tmps:  # checked (and reserved) before the work
        A, B = ModelBundle.load(a), ModelBundle.load(b)
        mid = morph_bundles(A, B, t, names=(str(a), str(b)))
        if suffix == ".glb":
            end = morph(A.skin_vertices, B.skin_vertices, 1.0)
            times = np.linspace(0, 2.0, frames)
            write_head_glb(tmps[0], A.skin_vertices, A.skin_faces, uv=A.skin_uv,
                           expressions={"morph": end - A.skin_vertices},
                           animations=[{"name": "a-to-b", "times": times,
                                        "weights": np.linspace(0, 1, frames)[:, None]}], name="skin")
            write_mesh(tmps[1], mid.skin_vertices, mid.skin_faces)
        else:
            write_mesh(tmps[0], mid.skin_vertices, mid.skin_faces, uv=mid.skin_uv if suffix == ".obj" else None)
    if not quiet:
        console.print(f"wrote {' and '.join(escape(str(p)) for p in targets)} (t={t:g}; the .glb in metres)"
                      if suffix == ".glb" else f"wrote {escape(str(targets[0]))} (t={t:g}, mm)", highlight=False)


@app.command("export")
@user_errors
def export_cmd(
    model: Path = typer.Argument(..., help="Model folder (or model.npz) of a reconstruction."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder to write (replaced as a whole when it is an "
                                "earlier export; a folder holding other files is refused)."),
    fmt: str = typer.Option("ply", "--format", help="Mesh format of skin and skull: ply, obj (one UV per vertex, "
                            "the vertex order kept), vtk, or glb (one head.glb for Blender: metres, skin, skull "
                            "and muscles as nodes, the model's 'animate' expressions as morph targets)."),
    texture: Path | None = typer.Option(None, "--texture", help="Texture atlas of the skin (from 'anatoface "  # noqa: B008
                                        "texture'): obj writes skin.mtl and the image beside skin.obj, glb "
                                        "embeds it; ply and vtk cannot hold one."),
    output_units: str = typer.Option("mm", "--output-units", help="Unit of the written coordinates: mm, cm, m, "
                                     "or scan (the unit the scan was read in); the files say which."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Print nothing but errors."),
) -> None:
    """Export a reconstruction's layers for other tools (Blender, 3D Slicer/SlicerMorph, MeshLab, R/Morpho).

    Files: skin and skull meshes (the scan's frame, the coordinate system the scan declared, the
    unit in the header; the skin in the prototype's vertex order, PLY and VTK with the per-vertex
    observed flag and skin-to-scan distance), muscles.json (the adapted muscle layer),
    landmarks.json (the 23 landmark vertices of the fitted skin: {"name": {"vertex": i, "xyz":
    [...]}}) and the same landmarks named after the model: NAME.mrk.json and NAME.fcsv (3D Slicer,
    SlicerMorph) and NAME.pp (MeshLab).
    """
    from ..outputs import LAYER_FORMATS, export_layers

    fmt = fmt.lower().lstrip(".")
    if fmt not in LAYER_FORMATS:
        raise InputError(f"--format should be one of {', '.join(LAYER_FORMATS)}, got {fmt!r}")
    if output_units not in ("mm", "cm", "m", "scan"):
        raise InputError(f"--output-units should be mm, cm, m or scan, got {output_units!r}")
    if texture is not None:
        if fmt not in ("obj", "glb"):
            raise InputError(f"--format {fmt} cannot hold a texture; use --format obj or glb with --texture")
        if not texture.is_file():
            raise InputError(f"--texture {texture}: no such image file")
    if fmt == "glb" and output_units not in ("mm",):
        raise InputError("--format glb is always written in metres (glTF's unit); leave out --output-units")
    written = export_layers(model, output, fmt=fmt, texture=texture, units=output_units)
    if not quiet:
        console.print(f"wrote {escape(str(output))}/ ({', '.join(written)})", highlight=False)


@app.command("preview")
@user_errors
def preview_cmd(
    model: Path = typer.Argument(..., help="Model folder (or model.npz) of a reconstruction."),
    output: Path = typer.Option(..., "-o", "--output", help="Picture to write (.png)."),
    theme: str = typer.Option("dark", "--theme", help="Colours: dark (screens) or print (light, for papers)."),
    vmax: float | None = typer.Option(None, "--vmax", help="Top of the skin→scan distance colour scale, mm (> 0); "
                                      "the same value for every subject makes their pictures comparable "
                                      "(default: chosen per model)."),
    anatomy: bool = typer.Option(False, "--anatomy", help="Draw the layers instead (skin, skull, muscles, "
                                 "labelled landmarks), as anatomy.png."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Print nothing but errors."),
) -> None:
    """Redraw a model's preview picture (front and side, coloured by skin→scan distance), e.g. for a paper."""
    from ..model import ModelBundle
    from ..viewer.preview import check_theme, check_vmax, render_preview

    check_theme(theme, name="--theme")
    check_vmax(vmax, name="--vmax")
    if output.suffix.lower() != ".png":
        raise InputError(f"--output {output}: the picture is written as .png, got {output.suffix or '(no extension)'!r}")
    if output.is_dir():
        raise InputError(f"--output {output} is a folder; give a .png file name")
    if anatomy and vmax is not None:
        raise InputError("--vmax colours the distance picture; leave it out with --anatomy")
    b = ModelBundle.load(model)
    folder = model if model.is_dir() else model.parent
    with atomic_files([output], inputs=input_files(model)) as (tmp,):
        if anatomy:
            if not b.muscles:
                raise InputError(f"{model} has no muscle layer to draw; reconstruct it with the layers")
            from ..viewer.anatomy_figure import render_anatomy

            lms = None if b.landmarks_model is None else dict(zip(b.landmark_names, np.asarray(b.landmarks_model),
                                                                  strict=False))
            render_anatomy(tmp, b.skin_vertices, b.skin_faces, skull_vertices=b.skull_vertices,
                           skull_faces=b.skull_faces, muscles=b.muscles, landmarks=lms,
                           title="reconstruction: skin, adapted skull and muscles")
        else:
            render_preview(b, tmp, model_dir=folder, theme=theme, vmax=vmax)
    if not quiet:
        console.print(f"wrote {escape(str(output))}", highlight=False)


def refuse_repeated_models(models: list[Path], why: str) -> None:
    """Refuse a model given twice (a folder and its own ``model.npz`` count as the same)."""
    seen: dict[Path, Path] = {}
    for m in models:
        key = resolve(Path(m) / "model.npz" if Path(m).is_dir() else m)
        if key in seen:
            raise InputError(f"{m} is the same model as {seen[key]}; {why}")
        seen[key] = m


#: ``stats --region`` choices: what each analyses of the prototype skin
STATS_REGIONS = {
    "face": "the face region of the ICT head (its vertices 0–9408: face, ears, front of the neck)",
    "face-above-jaw": "the face region above the mandible's lower border (no neck, no underside of the chin)",
    "head": "every skin vertex (the back of the head is interpolated on face scans)",
}


def stats_region(name: str, skin, landmarks: dict[str, int]) -> np.ndarray:
    """(V,) bool of a ``--region`` name (:data:`STATS_REGIONS`)."""
    if name not in STATS_REGIONS:
        raise InputError(f"--region must be one of {', '.join(STATS_REGIONS)}, got {name!r}")
    if name == "head":
        return np.ones(len(skin.vertices), dtype=bool)
    region = np.asarray(skin.face_region, dtype=bool).copy()
    if name == "face-above-jaw":
        from ..prototype.regions import below_mandible

        region &= ~below_mandible(skin.vertices, landmarks)
    return region


@app.command("stats")
@user_errors
def stats(
    models: list[Path] = typer.Argument(..., help="Two or more different model folders."),
    output: Path = typer.Option(..., "-o", "--output", help="Output .npz shape model (mean, modes, stdev, region)."),
    variance: float = typer.Option(0.98, help="Keep the fewest modes explaining this fraction of the variance, "
                                   "in (0, 1]."),
    keep_size: bool = typer.Option(False, help="Keep size in the analysis (default: removed by Procrustes)."),
    region: str = typer.Option("face", help="Vertices to analyse: " + "; ".join(
        f"{k}: {v}" for k, v in STATS_REGIONS.items()) + "."),
    observed_only: bool = typer.Option(False, help="Analyse only the region's vertices that found scan data in "
                                       "every model (status 1), leaving out what any fit interpolated."),
    theme: str = typer.Option("print", "--theme", help="Colours of the scree and modes pictures: print (light) "
                              "or dark."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="No 'wrote' lines (the JSON summary still goes to "
                               "stdout)."),
) -> None:
    """Procrustes-align reconstructions and fit a PCA shape model; print variance and asymmetry.

    The alignment, the variance and the modes come from the --region vertices (the face by
    default: on face scans the back of the head is the prototype's, interpolated, and would
    dilute both); the other vertices follow each model's alignment into the mean (which stays a
    whole skin, usable as a template: reconstruct --template shape.npz) and are zero in the modes.

    Beside OUTPUT (NAME.npz) go, for R (geomorph, Morpho) and SlicerMorph: NAME_scores.csv (PC
    scores per subject, mm), NAME_variance.csv (variance per component), NAME_aligned.csv and
    NAME_aligned.npz (the Procrustes-aligned region vertices per subject: a geomorph p x 3 x n
    array), NAME_scree.png and NAME_modes.png (the first three modes at mean +/- 2 SD). Subject
    IDs are the model folders' names.
    """
    from ..apps.stats import asymmetry, check_variance, fit_shape_model, mirror_correspondence
    from ..model import ModelBundle, check_topology
    from ..outputs import stats_paths, subject_ids, write_stats_files
    from ..prototype import load_prototype
    from ..viewer.preview import check_theme

    check_variance(variance, name="--variance")
    check_theme(theme, name="--theme")
    if output.suffix.lower() != ".npz":
        raise InputError(f"--output {output}: the shape model is written as .npz, got "
                         f"{output.suffix or '(no extension)'!r}")
    if len(models) < 2:
        raise InputError(f"stats needs two or more model folders to compare, got {len(models)}")
    refuse_repeated_models(models, "stats needs two or more different models")
    proto = load_prototype()  # its mirror map and regions serve every model: all must be in its topology
    skin = proto.skin
    mask = stats_region(region, skin, proto.landmarks)
    extra = stats_paths(output)
    with atomic_files([output, *extra.values()], inputs=input_files(*models)) as (tmp, *tmps):  # before the work
        bundles = [ModelBundle.load(m) for m in models]
        check_topology([(str(m), bb) for m, bb in zip(models, bundles, strict=True)], skin.faces,
                       len(skin.vertices), reference="the prototype", why="stats")
        if observed_only:
            seen = np.all([np.asarray(bb.status).reshape(-1) > 0 for bb in bundles], axis=0)
            n_region = int(mask.sum())
            mask = mask & seen
            if mask.sum() < 100:
                raise InputError(f"--observed-only: only {int(mask.sum())} of the {n_region} vertices of --region "
                                 f"{region} found scan data in all {len(bundles)} models; leave the option out or "
                                 "drop the models with the least coverage")
        shapes = np.stack([bb.skin_vertices for bb in bundles])
        model = fit_shape_model(shapes, faces=bundles[0].skin_faces, variance=variance, scale=not keep_size,
                                region=mask)
        mirror = mirror_correspondence(skin.vertices)
        both = mask & mask[mirror]
        asym = [float(np.median(asymmetry(s, mirror, region=mask)[both])) for s in shapes]
        ids = subject_ids(models)
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, mean=model.mean, modes=model.modes, stdev=model.stdev,
                                explained=model.explained, faces=model.faces, region=mask,
                                subjects=np.array(ids), scores=model.scores, variances=model.variances)
        write_stats_files(dict(zip(extra, tmps, strict=True)), model, ids, reference=skin.vertices, theme=theme)
    if not quiet:
        for p in (output, *extra.values()):
            console.print(f"wrote {escape(str(p))}", highlight=False)
    out = {"faces": len(shapes), "subjects": ids, "region": region, "observed_only": observed_only, "vertices": int(mask.sum()),
           "modes": len(model.modes), "explained": [round(float(e), 4) for e in model.explained],
           "median_asymmetry_mm": dict(zip([str(m) for m in models], [round(x, 3) for x in asym], strict=True))}
    typer.echo(json.dumps(out, indent=2))


@app.command("measure")
@user_errors
def measure_cmd(
    models: list[Path] = typer.Argument(..., help="One or more model folders (or their model.npz)."),
    output: Path | None = typer.Option(None, "-o", "--output",
                                       help="Also write the table as CSV: a row per model, a column per "
                                            "measurement (mm, indices in %), then the unobserved landmarks."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Print nothing but errors (no table: use -o)."),
) -> None:
    """Anthropometric measurements of reconstructions: Farkas' distances (mm) and indices (%).

    Every model is measured at the prototype's 23 landmark vertices, so models are measured
    alike, landmarks that were not placed on the scan included. Paired measurements (eye
    fissure, mandible body) are given per side. A value marked * depends on a landmark whose
    skin vertex found no scan data (it followed the elastic skin: an estimate, not a
    measurement). Prints a table; -o also writes a CSV.
    """
    from rich.table import Table

    from ..apps.anthropometry import depends_on, labels, measure, model_landmarks
    from ..model import ModelBundle, check_topology
    from ..prototype import load_prototype

    if output is not None and output.suffix.lower() != ".csv":
        raise InputError(f"--output {output}: the measurements are written as .csv, got "
                         f"{output.suffix or '(no extension)'!r}")
    refuse_repeated_models(models, "measure each model once")
    targets = [output] if output is not None else []
    with atomic_files(targets, inputs=input_files(*models)) as tmps:  # checked before the work
        bundles = [ModelBundle.load(m) for m in models]
        proto = load_prototype()
        check_topology([(str(m), bb) for m, bb in zip(models, bundles, strict=True)], proto.skin.faces,
                       len(proto.skin.vertices), reference="the prototype", why="measure")
        rows = [measure(model_landmarks(bb.skin_vertices, proto.landmarks)) for bb in bundles]
        unseen = [{n for n, i in proto.landmarks.items() if bb.status[i] == 0} for bb in bundles]
        names = labels()
        if tmps:
            import csv

            with open(tmps[0], "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(["model", *names, "unobserved_landmarks"])
                w.writerows([str(m), *(f"{r[k]:.3f}" for k in names), ";".join(n for n in proto.landmarks if n in u)]
                            for m, r, u in zip(models, rows, unseen, strict=True))
    if quiet:
        return
    table = Table(title="anthropometric measurements (Farkas 1994)")
    table.add_column("measurement", no_wrap=True)
    for m in models:
        table.add_column(escape(m.name if m.name not in ("", "model.npz") else str(m)), justify="right")
    for k, label in names.items():
        table.add_row(label, *(f"{r[k]:.1f}{'*' if u.intersection(depends_on(k)) else ' '}"
                               for r, u in zip(rows, unseen, strict=True)))
    console.print(table)
    for m, u in zip(models, unseen, strict=True):
        if u:
            console.print(f"* {escape(str(m))}: no scan data at {', '.join(n for n in proto.landmarks if n in u)}",
                          highlight=False, soft_wrap=True)
    if output is not None:
        console.print(f"wrote {escape(str(output))}", highlight=False, soft_wrap=True)


def parse_intensities(text: str) -> tuple[float, ...]:
    """``"0.5,1.0"`` as ``(0.5, 1.0)``; every value must lie in (0, 1].

    Raises
    ------
    InputError
        No value, a value that is not a number, or one outside (0, 1].
    """
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise InputError(f"--intensities needs comma-separated numbers in (0, 1], got {text!r}")
    out = []
    for x in items:
        try:
            v = float(x)
        except ValueError:
            raise InputError(f"--intensities must be numbers in (0, 1], got {x!r}") from None
        if not (np.isfinite(v) and 0 < v <= 1):
            raise InputError(f"--intensities must lie in (0, 1], got {x}")
        if any(round(v, 2) == round(w, 2) for w in out):
            # the sample files are named with two decimals: they would overwrite each other
            raise InputError(f"--intensities must differ by at least 0.01, got {text!r}")
        out.append(v)
    return tuple(out)


@app.command("database")
@user_errors
def database(
    models: list[Path] = typer.Argument(..., help="Model folders of the subjects (reconstructions with muscles)."),
    output: Path = typer.Option(..., "-o", "--output", help="Database folder (replaced as a whole)."),
    expressions: str = typer.Option(",".join(DATABASE_EXPRESSIONS), show_default=False,
                                    help="Comma-separated expression presets (default: "
                                         f"{', '.join(DATABASE_EXPRESSIONS)})."),
    intensities: str = typer.Option("0.5,1.0", help="Comma-separated expression intensities in (0, 1]."),
    poses: int = typer.Option(0, help=f"Random head poses per expression (besides the frontal one), 0 to {MAX_POSES}."),
    seed: int = typer.Option(0, help="Random seed for the poses (>= 0)."),
    captured: list[Path] = typer.Option(None, "--captured", help="An expression captured by 'anatoface "  # noqa: B008
                                        "capture' (its .json; repeat for more): every subject also makes it, named "
                                        "after the file."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help=QUIET_HELP),
) -> None:
    """Build a face-recognition database: each subject in every expression, intensity and pose, labelled."""
    from ..animate import preset
    from ..apps.database import DatabaseParams, build_database
    from ..model import ModelBundle

    lv = parse_intensities(intensities)
    exprs = tuple(name_list(expressions, "--expressions") or ())
    for e in exprs:
        preset(e)  # an unknown name fails here, before any model is loaded
    if len(set(exprs)) != len(exprs):
        raise InputError(f"--expressions names an expression twice: {expressions!r}")
    # the same model twice would be two "subjects" with identical faces
    refuse_repeated_models(models, "give each subject once")
    if not (0 <= poses <= MAX_POSES):
        raise InputError(f"--poses should be from 0 to {MAX_POSES}, got {poses}")
    if seed < 0:
        raise InputError(f"--seed should be a non-negative integer, got {seed}")
    from .animate import EXPRESSION_NAME, read_activations

    caps = []
    for path in captured or []:
        label = path.stem
        if not EXPRESSION_NAME.match(label):
            raise InputError(f"--captured {path}: its file name should be a plain stem (letters, digits, '_', '-', "
                             "'.'), as it names the expression")
        caps.append((label, tuple(read_activations(path).items())))
    params = DatabaseParams(exprs, lv, poses, captured=tuple(caps))
    subjects = []
    for m in models:
        b = ModelBundle.load(m)
        name = Path(m).name if Path(m).is_dir() else Path(m).stem
        taken = {n for n, _ in subjects}
        base, k = name, 2
        while name in taken:  # the same folder twice, or two folders of one name
            name, k = f"{base}_{k}", k + 1
        subjects.append((name, b))
    status = contextlib.nullcontext(None) if quiet else console.status("building database")
    with status as st:
        build_database(subjects, output, params=params, rng=np.random.default_rng(seed),
                       progress=(lambda n: None) if st is None else (lambda n: st.update(f"built {n}")),
                       inputs=models)
    if not quiet:
        console.print(f"wrote {escape(str(output))}/ (labels.csv, database.json, one folder per subject)",
                      highlight=False)
