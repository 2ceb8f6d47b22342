"""``anatoface reconstruct`` and ``anatoface demo``: fit the prototype to a scan, write the outputs.

Outputs go into a temporary sibling folder that is renamed onto the output folder (``-o``)
at the end, so an existing one is replaced whole or left untouched, never half-overwritten.
Every fit option is derived from :class:`anatoface.params.FlatParams`, the flat union of the
stages' parameter classes (names, types, defaults, and the unit and help in each field's metadata); a ``--config`` TOML file (one
table per stage) sets them too, options on the command line win.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import os
import shutil
import time
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import typer
import typer.core
from rich.markup import escape

from ..errors import InputError
from ..params import FlatParams, stage_of
from ..paramspec import help_text as param_help
from ..paramspec import param_label
from . import app, console, name_list, units_option, user_errors
from .common import OUTPUT_UNITS_OPTION, THEME_OPTION, VMAX_OPTION, picture_options

if TYPE_CHECKING:
    from rich.progress import Progress

DEFAULT_DEMO_DIR = Path("anatoface-demo")


_HINTS = typing.get_type_hints(FlatParams)


#: the --help panel of each stage's parameters (the TOML config's table names, anatoface.params.STAGES)
_PANELS = {"align": "alignment [align]", "rest_shape": "rest shape [rest_shape]", "spring": "spring system [spring]",
           "correspondence": "correspondences [correspondence]", "finish": "finish [finish]"}


#: metavar shown in --help for the numeric options, which typer receives as text (parsed by _parse_value)
_NUMBER_METAVAR = {float: "<float>", int: "<int>"}


def _option_type(hint: Any) -> type:
    """The type typer parses a fit option as: bool flags as bool, everything else as text.

    Numbers are taken as text too and converted by :func:`_parse_value`, so that a bad
    number is one error line naming the option (not click's usage box).
    """
    return bool if hint is bool else str


def _parse_number(name: str, text: Any) -> Any:
    """Command-line text of a numeric option as an int or float; FlatParams checks the rest.

    Raises
    ------
    InputError
        ``text`` is not a number.
    """
    if not isinstance(text, str):
        return text
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        what = "an integer" if _HINTS[name] is int else "a number"
        raise InputError(f"{param_label(name)} must be {what}, got {text!r}") from None


def _parse_schedule(name: str, text: Any) -> Any:
    """Comma- (or semicolon-) separated command-line text as a tuple of floats.

    Raises
    ------
    InputError
        An item is not a number.
    """
    if not isinstance(text, str):
        return text
    try:
        return tuple(float(t) for t in text.replace(";", ",").split(",") if t.strip())
    except ValueError:
        raise InputError(f"{param_label(name)} must be comma-separated numbers, got {text!r}") from None


def _parse_value(name: str, text: Any) -> Any:
    """A fit option's command-line value converted for :class:`FlatParams` (which validates it)."""
    hint = _HINTS[name]
    if hint in (float, int):
        return _parse_number(name, text)
    if typing.get_origin(hint) is tuple:
        return _parse_schedule(name, text)
    return text


def fit_params_from_options(config: Path | None, options: dict[str, Any]) -> FlatParams:
    """FlatParams from an optional TOML file and command-line overrides (``None`` = not given).

    Raises
    ------
    InputError
        The config file is unusable, or a value (file or option) has the wrong type or range;
        one line naming the parameter as TOML key and option.
    """
    base = FlatParams.from_toml(config) if config is not None else FlatParams()
    given = {k: _parse_value(k, v) for k, v in options.items() if v is not None}
    return base.replace(**given) if given else base


def _fit_option_parameters() -> list[inspect.Parameter]:
    params = []
    defaults = FlatParams()
    for f in dataclasses.fields(FlatParams):
        hint = _HINTS[f.name]
        typ = _option_type(hint)
        default = getattr(defaults, f.name)
        shown = ",".join(f"{v:g}" for v in default) if isinstance(default, tuple) else default
        flag = "--" + f.name.replace("_", "-")
        decls = [f"{flag}/--no-{f.name.replace('_', '-')}"] if typ is bool else [flag]
        choices = typing.get_args(hint) if typing.get_origin(hint) is typing.Literal else ()
        help_text = param_help(FlatParams, f.name)
        if choices:
            help_text = f"{{{', '.join(choices)}}} " + help_text
        opt = typer.Option(None, *decls, help=f"{help_text} (default: {shown})", show_default=False,
                           metavar=_NUMBER_METAVAR.get(hint), rich_help_panel=escape(f"Fit parameters: {_PANELS[stage_of(f.name)]}"))
        params.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=opt,
                                        annotation=Optional[typ]))  # noqa: UP045 - built at run time for typer
    return params


def _with_fit_options(fn):
    """Add one option per FlatParams field to a command; they arrive as ``fit_options``."""
    sig = inspect.signature(fn)
    hints = typing.get_type_hints(fn)  # resolve the postponed (string) annotations for typer
    base = [p.replace(annotation=hints.get(p.name, p.annotation)) for p in sig.parameters.values()
            if p.name != "fit_options"]
    names = [f.name for f in dataclasses.fields(FlatParams)]

    def wrapper(**kwargs):
        fit_opts = {n: kwargs.pop(n) for n in names if n in kwargs}
        return fn(**kwargs, fit_options=fit_opts)

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    wrapper.__signature__ = sig.replace(parameters=base + _fit_option_parameters())  # type: ignore[attr-defined]
    return wrapper


class _StageProgress:
    """A rich progress bar per fitting stage (passed to :func:`anatoface.reconstruct`)."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.tasks: dict[str, int] = {}

    def __call__(self, stage: str, iteration: int, cap: int, info: dict) -> None:
        if stage not in self.tasks:
            self.finish()  # the previous stage is done
            self.tasks[stage] = self.progress.add_task(stage, total=cap, info="")
        extra = f"residual {info['residual_mm']:.3f} mm" if "residual_mm" in info else ""
        self.progress.update(self.tasks[stage], completed=iteration, info=extra)

    def finish(self) -> None:
        """Close every stage at the iterations it took (a stage that converged early shows e.g. 7/7, not 20/20)."""
        for tid in self.tasks.values():
            done = max(int(self.progress.tasks[tid].completed), 1)
            self.progress.update(tid, total=done, completed=done)


@functools.cache
def _stage_bars() -> type:
    """The class of :func:`progress_bar`'s display: :mod:`rich.progress` loads when a display is made
    (``reconstruct -q`` makes none)."""
    from rich.progress import Progress

    class _StageBars(Progress):
        """A :class:`rich.progress.Progress` that leaves nothing behind when it never showed a bar.

        Outside a terminal (a log, a pipe) rich ends every display with an empty line; when a user error
        ends the command before its first stage, the one-line ``error:`` message would follow it.
        """

        def stop(self) -> None:
            if self.tasks:
                super().stop()
            elif not self.disable:
                self.live.transient = True
                self.live.stop()

    return _StageBars


def progress_bar(*, disable: bool = False) -> Progress:
    """The progress display of the fitting commands: one bar per stage, its iterations and residual."""
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    return _stage_bars()(TextColumn("{task.description:<10}"), BarColumn(),
                         TextColumn("{task.completed}/{task.total}"), TextColumn("{task.fields[info]}"),
                         TimeElapsedColumn(), console=console, disable=disable, transient=False)


def _run(scan_path: Path, landmarks_path: Path | None, params: FlatParams, outdir: Path, *, units: str | None = None,
         meta: dict | None = None, quiet: bool = False, layers: bool = True, pictures: bool = True,
         landmark_names: list[str] | None = None, template: Path | None = None, detect: str = "off",
         absolute_paths: bool = False, theme: str = "dark", vmax: float | None = None, output_units: str = "mm"):
    """Reconstruct a scan file into ``outdir`` with a progress bar per stage (:func:`anatoface.outputs.reconstruct_file`)."""
    from ..outputs import closing_line, reconstruct_file
    from . import started

    t_start = started()  # the command's start, so the closing line gives the whole wall time
    options = dict(units=units, params=params.grouped(), pictures=pictures, layers=layers, meta=meta,
                   landmark_names=landmark_names, template=template, detect=detect, absolute_paths=absolute_paths,
                   theme=theme, vmax=vmax, output_units=output_units)
    if quiet:  # nothing to display (a disabled display would show nothing either)
        recon = reconstruct_file(scan_path, landmarks_path, outdir, **options)
    else:
        with progress_bar() as prog:
            cb = _StageProgress(prog)
            writing: list[int] = []

            def fitted(_stage: str) -> None:
                cb.finish()
                what = "model folder, pictures, viewer page" if pictures else "model folder"
                writing.append(prog.add_task("writing", total=1, info=what))

            recon = reconstruct_file(scan_path, landmarks_path, outdir, progress=cb, on_written=fitted, **options)
            for tid in writing:
                prog.update(tid, completed=1)
    r = recon.report
    det = r.get("detection")  # the detect stage's record (ADR 012); None when detection was not tried
    comp = (det or {}).get("complement")
    if det is not None and det["status"] == "detected" and comp is not None:  # given landmarks complemented
        shown = {"texture": "texture", "colors": "vertex colours", "shading": "shaded geometry"}[det["source"]]
        given = sum(v["source"] == "given" for v in r.get("landmark_sources", {}).values())
        added = "none added: " + comp["rejected"] if "rejected" in comp else \
            f"{len(comp['added'])} points and {len(comp['contours'])} contours added from the scan's {shown}"
        console.print(f"landmarks: {given} given, the rest detected ({escape(added)}; {det['seconds']:.1f} s); "
                      "report.json lists each one's source", highlight=False)
    elif det is not None and det["status"] == "detected":
        used = sum(v["used"] for v in det["landmarks"].values())
        shown = {"texture": "texture", "colors": "vertex colours", "shading": "shaded geometry"}[det["source"]]
        console.print(f"landmarks: {used} detected on the scan's {shown} ({det['views']} views, "
                      f"{det['seconds']:.1f} s); report.json lists each one's confidence", highlight=False)
    elif det is not None and landmarks_path is not None:
        console.print(f"[yellow]landmarks: none detected to complement the given ones[/]: "
                      f"{escape(str(det['reason']))}", highlight=False)
    elif det is not None:
        console.print(f"[yellow]landmarks: none detected[/]: {escape(str(det['reason']))}; "
                      "fitted without landmarks (geometric guesses)", highlight=False)
    console.print(f"[green]done[/] {escape(closing_line(outdir, time.perf_counter() - t_start))}", highlight=False)
    return recon


#: terminal columns below which ``reconstruct --help`` is printed plain: rich's option table
#: would shorten the longest fit-parameter names (``--landmark-warp-smoothing``) with "…"
WIDE_HELP_COLUMNS = 100


class _FitHelpCommand(typer.core.TyperCommand):
    """Rich help on a wide terminal; click's plain layout (nothing cut off) on a narrow one or a pipe."""

    def format_help(self, ctx, formatter) -> None:
        width = ctx.terminal_width or int(os.environ.get("TERMINAL_WIDTH") or 0) or \
            shutil.get_terminal_size((80, 24)).columns
        if width < WIDE_HELP_COLUMNS:
            return super(typer.core.TyperCommand, self).format_help(ctx, formatter)
        return super().format_help(ctx, formatter)


@app.command("reconstruct", cls=_FitHelpCommand)
@user_errors
@_with_fit_options
def reconstruct_cmd(
    scan: Path = typer.Argument(..., help="Scan file (.obj .ply .stl .off .glb .vtk .vtp .wrl .x3d meshes; FRGC .abs/.abs.gz and Bosphorus .bnt range images; .xyz .pts .csv clouds)."),
    landmarks: Path | None = typer.Option(None, "--landmarks", "-l",
                                             help="Landmark file (JSON/CSV/.pp with prototype names, iBUG-68 "
                                                  ".ljson, Bosphorus .lm3, or 3D Slicer .mrk.json/.fcsv)."),
    output: Path | None = typer.Option(None, "--output", "-o",
                                          help="Output folder (default: <scan name>-model next to the current folder)."),
    units: str | None = typer.Option(None, "--units", help="Units of the scan and landmark files {mm, cm, m} "
                                                              "(default: the unit the file's header states, UNITS=, else mm; a warning when "
                                                              "the size disagrees)."),
    landmark_names: str | None = typer.Option(
        None, "--landmark-names",
        help="Comma-separated prototype names for the rows of a landmark CSV without names, or for the "
             "points of a 3D Slicer file (replacing labels such as F-1), in file order; MeshMonk's five points are endocanthion_R, endocanthion_L, pronasale, cheilion_R, cheilion_L."),
    config: Path | None = typer.Option(None, "--config", help="TOML file of fit parameters, one table per stage ([align], [rest_shape], [spring], "
                                        "[correspondence], [finish]; the panels below)."),
    template: Path | None = typer.Option(
        None, "--template",
        help="Fit this skin instead of the prototype's: a model folder (or its model.npz or skin.ply) or the "
             ".npz shape model of `anatoface stats` (its mean), in the prototype's vertex order, mm. Faces fitted "
             "from one template share its layout: refit a cohort from its own mean, or a person's later scans "
             "from their first model."),
    no_landmarks: bool = typer.Option(False, "--no-landmarks",
                                      help="Fit without landmarks: the scan's pose is searched (any axis-aligned "
                                           "orientation and offset; --no-pose-search: the scan must be in the "
                                           "prototype's frame, y up, facing +z), rigid ICP with scale aligns it, "
                                           "and a second fit starts from the first one's landmark vertices "
                                           "(--no-landmark-free-refit: one fit). Check preview.png."),
    detect: bool | None = typer.Option(None, "--detect/--no-detect",
                                       help="Detect landmarks on the scan's own image (default when the optional "
                                            "detect extra is installed: on its texture, its vertex colours, or its "
                                            "shaded geometry when it has neither). Without --landmarks they are the "
                                            "fit's landmarks (without the extra, when its texture cannot be shown or "
                                            "when no face is found, the landmark-free fit runs); with a --landmarks "
                                            "file of fewer than the 23 prototype landmarks, detections on the scan's "
                                            "texture or colours complement it: the landmarks, lip points and "
                                            "contours it lacks are added, the given ones always winning (on shaded "
                                            "geometry only with --detect; without the extra or a face, the given "
                                            "ones alone). "
                                            "--detect: detect; a failure is an error. --no-detect: no detection "
                                            "(then pass -l or --no-landmarks)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    layers: bool = typer.Option(True, "--layers/--no-layers", help="Adapt the muscle and skull layers to the fit."),
    pictures: bool = typer.Option(True, "--pictures/--no-pictures",
                                  help="Also write preview.png, anatomy.png and the offline viewer page view.html."),
    absolute_paths: bool = typer.Option(False, "--absolute-paths",
                                        help="Store the scan's and landmarks' absolute paths in the model and "
                                             "report.json (default: relative to the output folder)."),
    theme: str = THEME_OPTION,
    vmax: str | None = VMAX_OPTION,
    output_units: str = OUTPUT_UNITS_OPTION,
    fit_options: dict | None = None,
) -> None:
    """Fit the prototype skin to SCAN and write its model folder (-o, default SCAN-model).

    The folder gets skin.ply (fitted skin, prototype vertex order, mm or --output-units), model.npz
    (every layer in mm: skin, per-vertex status, transform, adapted skull and muscles), report.json (scan→skin and
    skin→scan distances, landmark residuals, coverage, time per stage) and, unless --no-pictures,
    preview.png, anatomy.png and view.html. An existing folder is replaced only once the new
    one is complete, and only if it is empty or an earlier model folder.
    """
    units_option(units)
    vmax_mm = picture_options(theme, vmax, output_units, units)
    # without -l the landmarks are detected (the detect stage of anatoface.reconstruct) unless --no-detect;
    # with a partial -l set the detection complements it (anatoface.reconstruct.complement, ADR 027)
    if detect and no_landmarks:
        raise InputError("--detect and --no-landmarks exclude each other")
    if landmarks is None and not no_landmarks and detect is False:
        raise InputError("no --landmarks given and --no-detect: pass a landmark file (>= 3 prototype or iBUG-68 "
                         "points), or --no-landmarks if the scan is already aligned with the prototype")
    mode = "off" if no_landmarks or detect is False else ("on" if detect else "auto")
    if landmarks is not None and no_landmarks:
        raise InputError("--landmarks and --no-landmarks exclude each other")
    params = fit_params_from_options(config, fit_options or {})
    from ..io.scans import scan_stem

    outdir = output if output is not None else Path(f"{scan_stem(scan)}-model")
    names = None
    if landmark_names is not None:
        if landmarks is None:
            raise InputError("--landmark-names names the rows of a --landmarks file; no --landmarks given")
        names = name_list(landmark_names, "--landmark-names")
    _run(scan, landmarks, params, outdir, units=units, quiet=quiet, layers=layers, pictures=pictures,
         landmark_names=names, template=template, detect=mode, theme=theme, vmax=vmax_mm,
         output_units=output_units)


@app.command("demo")
@user_errors
def demo_cmd(
    output: Path = typer.Option(DEFAULT_DEMO_DIR, "--output", "-o", help="Output folder."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    theme: str = THEME_OPTION,
    vmax: str | None = VMAX_OPTION,
    output_units: str = OUTPUT_UNITS_OPTION,
) -> None:
    """Reconstruct the sample scan 'james' (menpo3d, BSD-3) with its iBUG-68 landmarks."""
    from ..assets import fetch

    vmax_mm = picture_options(theme, vmax, output_units, "mm")
    scan_path = fetch("scans/james/james.obj")
    lm_path = fetch("scans/james/james.ljson")
    console.print("demo: james.obj (menpo3d sample scan) with its iBUG-68 landmarks mapped to prototype names",
                  highlight=False)
    _run(scan_path, lm_path, FlatParams(), output, units="mm", meta={"demo": True, "name": "james (menpo3d sample scan)"},
         quiet=quiet, theme=theme, vmax=vmax_mm, output_units=output_units)
    if not quiet:
        console.print(f"next: open {escape(str(output / 'view.html'))} in a browser to inspect it; for a scan of your own, "
                      "`anatoface landmarks SCAN --guess --open` to place its landmarks, then "
                      "`anatoface reconstruct SCAN -l landmarks.json`", highlight=False)


__all__ = ["demo_cmd", "fit_params_from_options", "reconstruct_cmd"]
