"""``anatoface view MODEL_DIR`` and ``anatoface landmarks SCAN``: write (and optionally open) the self-contained HTML pages."""

from __future__ import annotations

import contextlib
import re
import webbrowser
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from . import QUIET_HELP, app, console, user_errors


@contextlib.contextmanager
def _fit_progress(disable: bool):
    """A progress bar per fitting stage (as ``reconstruct`` shows), yielding the callback."""
    from .reconstruct import _StageProgress, progress_bar

    with progress_bar(disable=disable) as prog:
        cb = _StageProgress(prog)
        yield cb
        cb.finish()


#: the options the viewer page and the landmark page share
OpenOption = Annotated[bool, typer.Option("--open", help="Open the page in the default web browser.")]
QuietOption = Annotated[bool, typer.Option("-q", "--quiet", help=QUIET_HELP)]
ScreenshotOption = Annotated[Path | None, typer.Option("--screenshot", help="Also save a picture (.png, .jpg or "
                                                       ".jpeg) of the page rendered by headless chromium (needs "
                                                       "playwright and chromium).")]

#: image types of ``--screenshot`` (what headless chromium can write)
SCREENSHOT_SUFFIXES = (".png", ".jpg", ".jpeg")

#: ``--size`` of a screenshot when none is given, and the longest side it may have, pixels
DEFAULT_SCREENSHOT_SIZE = (1400, 860)
MAX_SCREENSHOT_SIDE = 8192


def parse_size(text: str) -> tuple[int, int]:
    """A ``--size`` value ``WxH`` as (width, height) in pixels, each from 1 to :data:`MAX_SCREENSHOT_SIDE`.

    Raises
    ------
    InputError
        Not two whole numbers joined by ``x``, or a side out of range.

    Examples
    --------
    >>> parse_size("1920x1080")
    (1920, 1080)
    """
    from ..errors import InputError

    m = re.fullmatch(r"\s*([+-]?\d+)\s*[x×]\s*([+-]?\d+)\s*", text, flags=re.IGNORECASE)
    if m is None:
        raise InputError(f"--size should be WIDTHxHEIGHT in pixels, e.g. 1920x1080; got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if not (1 <= w <= MAX_SCREENSHOT_SIDE and 1 <= h <= MAX_SCREENSHOT_SIDE):
        raise InputError(f"--size {text}: each side should be from 1 to {MAX_SCREENSHOT_SIDE} pixels")
    return w, h


def _check_outputs(page: Path, screenshot: Path | None) -> None:
    """Refuse an output page that is a folder or not .html, and a screenshot of a type chromium cannot write."""
    from ..errors import InputError

    if page.is_dir():
        raise InputError(f"cannot write {page}: it is a folder; give an .html file name")
    if page.suffix.lower() not in (".html", ".htm"):
        raise InputError(f"--output {page}: the page is HTML; give a file name ending in .html")
    if screenshot is not None:
        if screenshot.is_dir():
            raise InputError(f"--screenshot {screenshot} is a folder; give a .png or .jpg file name")
        if screenshot.suffix.lower() not in SCREENSHOT_SUFFIXES:
            raise InputError(f"--screenshot {screenshot}: unsupported image type "
                             f"{screenshot.suffix or '(no extension)'!r}; use .png, .jpg or .jpeg")


def _report(page: Path, extra: str, screenshot: Path | None, errors: list[str], open_browser: bool,
            fragment: str, quiet: bool = False) -> None:
    """Say what was written (page size, ``extra``), the page's console errors, and open the page if asked."""
    if open_browser:
        webbrowser.open(page.resolve().as_uri() + fragment)
    if quiet:
        return
    size = page.stat().st_size / 1e6
    console.print(f"wrote {escape(str(page))} ({size:.1f} MB{'; ' + extra if extra else ''})", highlight=False)
    if screenshot is not None:
        console.print(f"wrote {escape(str(screenshot))}", highlight=False)
        for e in errors:
            console.print(f"[yellow]page console error:[/] {escape(str(e))}", highlight=False)


@app.command("view")
@user_errors
def view(
    model_dir: Annotated[Path, typer.Argument(help="Folder written by `anatoface reconstruct` (with model.npz), "
                                                   "or the model .npz file.")],
    output: Annotated[Path | None, typer.Option("--output", "-o",
                                                help="HTML file to write (default: MODEL_DIR/view.html).")] = None,
    scan: Annotated[Path | None, typer.Option("--scan", help="Scan to overlay (default: the scan path stored "
                                                             "in the model).")] = None,
    open_browser: OpenOption = False,
    screenshot: ScreenshotOption = None,
    state: Annotated[str, typer.Option("--state", help="Initial page settings, also used for the screenshot, "
                                       "as key=value pairs joined by &, e.g. 'view=left&side_by_side=1' or "
                                       "'opacity.scan=1&muscles_linear=1' ('panel=0' hides the side "
                                       "panel).")] = "",
    size: Annotated[str | None, typer.Option("--size", metavar="WxH", help="Size of the --screenshot in "
                                             f"pixels, e.g. 1920x1080 (default {DEFAULT_SCREENSHOT_SIZE[0]}x"
                                             f"{DEFAULT_SCREENSHOT_SIZE[1]}; at most {MAX_SCREENSHOT_SIDE} a "
                                             "side).")] = None,
    no_panel: Annotated[bool, typer.Option("--no-panel", help="Leave the side panel (report, layers) out of the "
                                           "--screenshot: the 3-D view and its colour scale fill the "
                                           "picture.")] = False,
    quiet: QuietOption = False,
) -> None:
    """Write a self-contained HTML page (works offline) to inspect a reconstruction.

    Shows the textured scan and the fitted skin overlaid, distance colours in mm,
    landmarks with residuals, interpolated regions, skull and muscle layers, the
    fit report and expression sliders when the model has morph targets.
    """
    from ..errors import InputError
    from ..viewer import load_scan, write_page

    if not model_dir.exists():
        raise InputError(f"model folder not found: {model_dir}")
    folder = model_dir if model_dir.is_dir() else model_dir.parent
    page = output if output is not None else folder / "view.html"
    _check_outputs(page, screenshot)
    shot_size = DEFAULT_SCREENSHOT_SIZE if size is None else parse_size(size)
    if screenshot is None and (size is not None or no_panel):
        raise InputError(f"{'--size' if size is not None else '--no-panel'} is a setting of the screenshot; "
                         "no --screenshot given")
    scan_mesh = load_scan(scan) if scan is not None else None
    errors: list[str] = []
    if screenshot is None:
        out = write_page(model_dir, page, scan=scan_mesh)
    else:
        from ..fsutil import atomic_files
        from ..viewer.browser import screenshot_page

        # the page and its picture are renamed into place together: a failed render leaves neither
        sources = [p for p in (folder / "model.npz", scan) if p is not None]
        with atomic_files([page, screenshot], inputs=sources) as (tmp_page, tmp_shot):
            write_page(model_dir, tmp_page, scan=scan_mesh)
            errors = screenshot_page(tmp_page, tmp_shot, state=state, size=shot_size, panel=not no_panel)
        out = page
    _report(out, "", screenshot, errors, open_browser, "#" + state.lstrip("#") if state else "", quiet)


@app.command("landmarks")
@user_errors
def landmarks(
    scan: Annotated[Path, typer.Argument(help="The scan to place landmarks on (OBJ, PLY, STL, OFF, GLB, VTK/VTP, "
                                              "VRML/X3D, an FRGC or Bosphorus range image, or a point cloud).")],
    output: Annotated[Path | None, typer.Option("--output", "-o", help="HTML file to write (default: "
                                                "SCAN's name + '.landmarks.html' beside it).")] = None,
    start: Annotated[Path | None, typer.Option("--start", "-l", help="Landmark file to start from and "
                                               "correct (JSON, CSV, .pp, .ljson, .lm3, Slicer .mrk.json/.fcsv).")] = None,
    landmark_names: Annotated[str | None, typer.Option("--landmark-names", help="Comma-separated prototype names "
                                                       "for the rows of a --start CSV without names (or the "
                                                       "points of a 3D Slicer file), in file order.")] = None,
    guess: Annotated[bool, typer.Option("--guess", help="Fill the landmarks not given with first guesses "
                                        "from a landmark-free fit (pose search + skin fit, a few "
                                        "seconds).")] = False,
    detect: Annotated[bool, typer.Option("--detect", help="Fill the landmarks not given with ones detected on "
                                         "the scan's texture, colours or shaded geometry (the optional detect "
                                         "extra; violet markers). No face found: an error.")] = False,
    units: Annotated[str | None, typer.Option("--units", help="Units of the scan and landmark files {mm, cm, "
                                              "m}; the page exports landmarks in them (default: the unit the scan file's "
                                              "header states, UNITS=, else mm).")] = None,
    open_browser: OpenOption = False,
    screenshot: ScreenshotOption = None,
    select: Annotated[str | None, typer.Option("--select", help="Landmark selected when the page opens "
                                               "(default: the first one not placed).")] = None,
    quiet: QuietOption = False,
) -> None:
    """Write a page (works offline) to place the 23 prototype landmarks on a scan by clicking.

    The page lists the landmarks with their definitions; select one, click its place on
    the scan, and the next one is selected. 'download landmarks.json' saves them in the
    scan file's units for `anatoface reconstruct SCAN -l landmarks.json`. With --guess,
    a landmark-free fit places first guesses (orange) to confirm or move.
    """
    from ..errors import InputError
    from ..prototype.landmarks import LANDMARK_NAMES
    from ..viewer import write_picker_page
    from . import name_list, units_option

    units_option(units)
    if not scan.is_file():
        raise InputError(f"scan not found: {scan}")
    page = output if output is not None else scan.with_name(scan.name + ".landmarks.html")
    _check_outputs(page, screenshot)
    if page.resolve() in {scan.resolve(), *([start.resolve()] if start is not None else [])}:
        raise InputError(f"--output {page} is one of the inputs")
    names = None
    if landmark_names is not None:
        if start is None:
            raise InputError("--landmark-names names the rows of a --start file; no --start given")
        names = name_list(landmark_names, "--landmark-names")
    if select is not None and select not in LANDMARK_NAMES:
        raise InputError(f"--select {select!r} is not a landmark name; the prototype's are {', '.join(LANDMARK_NAMES)}")
    errors: list[str] = []
    if guess and not quiet:
        console.print("first guesses: fitting the prototype without landmarks", highlight=False)
    with _fit_progress(disable=not guess or quiet) as cb:
        kw = {"units": units, "start": start, "landmark_names": names, "guess": guess, "select": select,
              "progress": cb, "detect": detect}
        if screenshot is None:
            out, n_start, n_guess = write_picker_page(scan, page, **kw)
        else:
            from ..fsutil import atomic_files
            from ..viewer.browser import screenshot_page

            sources = [p for p in (scan, start) if p is not None]
            with atomic_files([page, screenshot], inputs=sources) as (tmp_page, tmp_shot):
                _, n_start, n_guess = write_picker_page(scan, tmp_page, **kw)
                errors = screenshot_page(tmp_page, tmp_shot, api="__anatoface_picker")
            out = page
    extra = ", ".join(s for s in (f"{n_start} from {start.name}" if start is not None else "",
                                  f"{n_guess} {'detected or guessed' if detect and guess else 'detected' if detect else 'guessed'}"
                                  if guess or detect else "") if s)
    _report(out, extra, screenshot, errors, open_browser, "", quiet)
