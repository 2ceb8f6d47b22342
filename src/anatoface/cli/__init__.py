"""The ``anatoface`` command line.

Each command group lives in its own module of this package and registers itself
on :data:`app`. Every command turns user mistakes (:class:`~anatoface.errors.AnatofaceError`)
into one line on stderr and exit code 2; no traceback for those.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import gc
import importlib
import inspect
import logging
import os
import signal
import sys
import time
import typing
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import typer
import typer.core
from rich.console import Console
from rich.markup import escape

from ..errors import AnatofaceError, InputError


def _plain_runtime_param(param: Any) -> None:
    """Give a typer parameter a coercion that needs no pydantic for the values it usually gets (in place).

    Typer builds a pydantic ``TypeAdapter`` for every parameter a command processes, given or not,
    and so imports pydantic: a measurable part of the start of ``reconstruct``, whose 80-odd
    options are text and flags (``benchmarks/results_speed.md``). Text and flags come from click
    as ``str``/``bool`` already, a number default is an ``int``/``float`` already, and a path (or
    each path of a list) is ``Path(text)`` through typer's own checks
    (:func:`typer._param_types.coerce_cli_path`): those are returned as typer's adapters return
    them. Any other value or type (a number typed on the command line, for one) goes to typer's
    own coercion, built when first needed, so its messages stay typer's. A typer without these
    internals is left as it is.
    """
    descriptor = getattr(param, "type_descriptor", None)
    if getattr(param, "_runtime_param", False) is not None or descriptor is None or _PlainParam is None:
        return
    if descriptor.file_annotation is not None or descriptor.parameter_info.parser is not None:
        return
    try:
        plain = _PlainParam(parameter_info=descriptor.parameter_info, annotation=descriptor.annotation,
                            descriptor=descriptor)
    except (TypeError, AttributeError):  # pragma: no cover - typer's internals changed shape: its own coercion
        return
    param._runtime_param = plain  # type: ignore[attr-defined]


def _plain_param_class() -> type | None:
    """The class of :func:`_plain_runtime_param` (``None`` when typer lacks the internals it uses)."""
    try:
        from typer._coercion import RuntimeParam, TypeDescriptor, build_runtime_param
        from typer._param_types import coerce_cli_path
    except ImportError:  # pragma: no cover - another typer version: its own coercion throughout
        return None

    @dataclasses.dataclass(frozen=True)
    class PlainParam(RuntimeParam):
        descriptor: TypeDescriptor

        def _coerce_value(self, value, param, ctx):
            kind = self.annotation
            if (kind is str and isinstance(value, str)) or (kind is bool and isinstance(value, bool)):
                return value
            if kind in (int, float) and type(value) is kind and not self.descriptor.is_ranged:
                return value  # a number default (text from the command line goes through typer's check)
            if _is_path(kind) and isinstance(value, (str, kind)):  # text, or a path default as it is
                return self._path(kind, value, param, ctx)
            if (typing.get_origin(kind) is list and len(typing.get_args(kind)) == 1 and _is_path(typing.get_args(kind)[0])
                    and isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)):
                item = typing.get_args(kind)[0]  # a list of paths (``batch SCANS...``), item by item as typer does
                return [self._path(item, v, param, ctx) for v in value]
            return build_runtime_param(self.descriptor)._coerce_value(value, param=param, ctx=ctx)

        def _path(self, kind, value, param, ctx):
            path = value if isinstance(value, kind) else kind(value)  # what typer's pydantic adapter makes of text
            return coerce_cli_path(path, self.parameter_info, path_type=kind, param=param, ctx=ctx)

    return PlainParam


def _is_path(kind: Any) -> bool:
    return isinstance(kind, type) and issubclass(kind, Path)


_PlainParam = _plain_param_class()


class _Group(typer.core.TyperGroup):
    """The ``anatoface`` group: its commands' text, path and flag parameters skip pydantic
    (:func:`_plain_runtime_param`)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        todo: list[Any] = [self]
        while todo:
            cmd = todo.pop()
            for p in cmd.params:
                _plain_runtime_param(p)
            cmd.get_help_option = functools.partial(_plain_help_option, cmd.get_help_option)
            todo += getattr(cmd, "commands", {}).values()


def _plain_help_option(get_help_option: Callable, ctx: Any) -> Any:
    """A command's ``--help`` option (which click makes when first asked) with :func:`_plain_runtime_param`."""
    option = get_help_option(ctx)
    if option is not None:
        _plain_runtime_param(option)
    return option


app = typer.Typer(
    name="anatoface",
    cls=_Group,
    help="Animatable, anatomy-based head models (skin, skull, muscles) from 3D face scans.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
console = Console(stderr=True, soft_wrap=True)  # rich never breaks a line: paths stay whole (the terminal wraps)
F = TypeVar("F", bound=Callable)


def _print_version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"anatoface {__version__}")
        raise typer.Exit()


@app.callback()
def _main_options(
    version: bool = typer.Option(False, "--version", "-V", callback=_print_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """Animatable, anatomy-based head models (skin, skull, muscles) from 3D face scans."""

#: modules that add commands to :data:`app` (imported in order; missing ones are skipped)
COMMAND_MODULES = ("prototype", "reconstruct", "animate", "capture", "view", "apps")

#: command -> (module of this package that defines it, first paragraph of its help), in the
#: order ``anatoface --help`` lists them. :func:`main` imports only the module of the command it
#: runs, and lists the commands from this table (``tests/cli/test_cli_lazy.py`` checks it against
#: the commands themselves), so that ``anatoface --help`` does not load numpy/scipy.
COMMANDS: dict[str, tuple[str, str]] = {
    "reconstruct": ("reconstruct", "Fit the prototype skin to SCAN and write its model folder (-o, default SCAN-model)."),
    "demo": ("reconstruct", "Reconstruct the sample scan 'james' (menpo3d, BSD-3) with its iBUG-68 landmarks."),
    "animate": ("animate", "Pose MODEL with muscle activations (preset, FACS AUs or muscles) and export it."),
    "capture": ("capture", "Find the muscle activations that pose NEUTRAL into EXPRESSIVE (replay them with "
                           "animate --activations)."),
    "view": ("view", "Write a self-contained HTML page (works offline) to inspect a reconstruction."),
    "landmarks": ("view", "Write a page (works offline) to place the 23 prototype landmarks on a scan by "
                          "clicking."),
    "batch": ("apps", "Reconstruct many scans in parallel, on this machine or an existing Dask cluster."),
    "texture": ("apps", "Transfer a scan's texture into the prototype's UV atlas (usable on every "
                        "reconstruction)."),
    "morph": ("apps", "Morph between two reconstructions (skin, skull and muscles stay in correspondence)."),
    "export": ("apps", "Export a reconstruction's layers for other tools (Blender, 3D Slicer/SlicerMorph, "
                       "MeshLab, R/Morpho)."),
    "preview": ("apps", "Redraw a model's preview picture (front and side, coloured by skin→scan distance), "
                        "e.g. for a paper."),
    "stats": ("apps", "Procrustes-align reconstructions and fit a PCA shape model; print variance and "
                      "asymmetry."),
    "measure": ("apps", "Anthropometric measurements of reconstructions: Farkas' distances (mm) and indices "
                        "(%)."),
    "database": ("apps", "Build a face-recognition database: each subject in every expression, intensity and "
                         "pose, labelled."),
    "prototype": ("prototype", "Inspect and export the layered prototype head (skin, skull, muscles, "
                               "landmarks)."),
}


def user_errors(fn: F) -> F:
    """Decorator: report :class:`AnatofaceError`/``OSError`` as one line and exit 2."""


    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except AnatofaceError as exc:
            console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except OSError as exc:  # missing, unreadable or unwritable paths; a full or read-only disk
            console.print(f"[bold red]error:[/] {escape(_os_error_text(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def _os_error_text(exc: OSError) -> str:
    """One line for an ``OSError``: what failed and on which path, without temporary names."""
    what = exc.strerror or type(exc).__name__
    name = exc.filename
    if name is not None and Path(str(name)).name.startswith("."):
        # a temporary sibling of the real output (``.name-XXXX``): name the folder instead
        name = Path(str(name)).parent
    if name is None:
        return str(exc)
    return f"{name}: {what}"


class _ConsoleLog(logging.Handler):
    """Warnings of the library, one line each on stderr (``warning: ...``)."""

    def emit(self, record: logging.LogRecord) -> None:
        # a batch job runs inside anatoface.batch: where that module was never loaded (reconstruct, and the
        # other commands) no thread can be in one, and loading it (multiprocessing, sockets) for the question
        # would cost the first warning of such a command more than printing it
        batch = sys.modules.get(f"{__package__.rpartition('.')[0]}.batch")
        if batch is not None and batch.in_batch_job() and record.levelno < logging.ERROR:
            return  # `anatoface batch` prints it with its scan's name
        try:
            msg = record.getMessage()
        except Exception:  # pragma: no cover - a malformed log call must not break the command
            msg = str(record.msg)
        console.print(f"[yellow]warning:[/] {escape(msg)}", highlight=False, soft_wrap=True)


def _setup_output() -> None:
    """Library warnings once, as one line: the logger prints them, the Python warnings are muted.

    The I/O layer both logs a warning and raises it with :mod:`warnings` (for API users);
    on the command line that printed every warning twice, the second time with a source line.
    On SIGTERM the temporary outputs are removed before the process exits.
    """
    from ..io._warn import ScanWarning, UnitsWarning

    logger = logging.getLogger("anatoface")
    if not any(isinstance(h, _ConsoleLog) for h in logger.handlers):
        handler = _ConsoleLog(level=logging.WARNING)
        logger.addHandler(handler)
        logger.propagate = False
    if logger.level == logging.NOTSET:
        logger.setLevel(logging.WARNING)
    for cat in (ScanWarning, UnitsWarning):
        warnings.filterwarnings("ignore", category=cat)
    with contextlib.suppress(ValueError):  # not in the main thread (embedded use)
        signal.signal(signal.SIGTERM, _terminate)


def _terminate(signum, frame) -> None:
    """SIGTERM: remove the temporary outputs and exit at once (128 + signal number).

    Raising an exception from the handler instead could unwind through native code that
    a worker thread is running (KD-tree queries, sparse solves) and crash at shutdown.
    """
    from ..fsutil import remove_temporaries

    remove_temporaries()
    os._exit(128 + signum)


#: help of every command's ``-q/--quiet``
QUIET_HELP = "Print nothing but errors (no progress, no 'wrote' lines)."


def units_option(units: str | None) -> str | None:
    """The ``--units`` value checked (``None``: millimetres, with the reader's plausibility check)."""
    from ..io import UNIT_SCALE

    if units is not None and units not in UNIT_SCALE:
        raise InputError(f"--units must be one of {', '.join(UNIT_SCALE)}, got {units!r}")
    return units


def name_list(text: str | None, option: str) -> list[str] | None:
    """A comma-separated command-line list of names (``None`` stays ``None``)."""
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise InputError(f"{option} needs comma-separated names, got {text!r}")
    return names


def reflow(doc: str) -> str:
    """A docstring as help text: the lines of each paragraph joined, so the terminal wraps them.

    Typer's rich help keeps a docstring's line breaks and then wraps the lines again at the
    terminal width, which leaves ragged half-lines; paragraphs that are lists or indented
    blocks keep their lines.
    """
    out = []
    for para in inspect.cleandoc(doc).split("\n\n"):
        lines = para.splitlines()
        keep = any(ln.lstrip().startswith(("- ", "* ")) or ln.startswith(" ") for ln in lines)
        out.append(para if keep else " ".join(ln.strip() for ln in lines))
    return "\n\n".join(out)


def _reflow_help(t: typer.Typer) -> None:
    for cmd in t.registered_commands:
        if cmd.help is None and cmd.callback is not None and cmd.callback.__doc__:
            cmd.help = reflow(cmd.callback.__doc__)
    for group in t.registered_groups:
        if group.typer_instance is not None:
            _reflow_help(group.typer_instance)


def _register(modules: tuple[str, ...] = COMMAND_MODULES) -> None:
    """Import the command modules (all by default), which add their commands to :data:`app`."""
    for name in modules:
        try:
            importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    _reflow_help(app)


def _listing_app() -> typer.Typer:
    """:data:`app`'s twin whose commands only carry their help (:data:`COMMANDS`), for the listing."""
    listing = typer.Typer(name=app.info.name, help=app.info.help, no_args_is_help=True, add_completion=False,
                          pretty_exceptions_enable=False, context_settings={"help_option_names": ["-h", "--help"]})
    listing.callback()(_main_options)
    for name, (_, text) in COMMANDS.items():
        listing.command(name, help=text)(_never_run)
    return listing


def _never_run() -> None:  # pragma: no cover - the listing app never gets a command to run
    raise AssertionError("the command listing was asked to run a command")


def _app_for(args: list[str]) -> typer.Typer:
    """The app to run ``args`` with: the real one with only the named command's module imported,
    or the listing when no known command is named (``anatoface``, ``anatoface --help``)."""
    name = next((a for a in args if not a.startswith("-")), None)
    if name in COMMANDS:
        _register((COMMANDS[name][0],))
        return app
    return _listing_app()


def _usage_error_class() -> type[Exception]:
    """Click's ``UsageError`` (typer vendors click in recent versions, so find it through typer)."""
    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``anatoface`` script: runs the command and exits with its status.

    Usage mistakes (an unknown option, a missing argument, a value of the wrong type) are
    one ``error:`` line with a pointer to ``--help`` and exit code 2, like every other user
    mistake, instead of click's boxed usage message.
    """
    code = _run(argv)
    _leave_heap_to_exit()
    sys.exit(code)


def _leave_heap_to_exit() -> None:
    """Spare the interpreter's shutdown its garbage collections of the heap: the command is done.

    After :func:`main`'s command returned (its files written and closed, its workers joined),
    Python's shutdown still runs atexit handlers, then clears the modules and runs full cyclic
    garbage collections over every object left, the ~50,000 of numpy, scipy, typer, rich and
    this package (a measurable part of a ``reconstruct``'s CPU: ``benchmarks/results_e2e.md``),
    for memory the operating system takes back anyway. ``gc.freeze()`` moves those objects to
    the collector's permanent generation, which its collections skip; objects still freed by
    reference counting are freed as before, atexit handlers (and ``weakref.finalize``) still
    run, and the streams are flushed as usual. Only :func:`main`, the process's entry point,
    does this; embedded calls of the commands (``typer.testing.CliRunner``) are untouched.
    """
    gc.freeze()


#: when :func:`main` started (perf_counter seconds), for closing lines that give the whole wall time
_STARTED: float | None = None


def started() -> float:
    """When this command started: :func:`main`'s start (imports included), else now (embedded use).

    Read once per command: a second call, or a call without :func:`main`, gives the present time.
    """
    global _STARTED
    t, _STARTED = _STARTED, None
    return time.perf_counter() if t is None else t


#: the environment variables OpenBLAS takes its thread count from, in its order
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def single_threaded_blas() -> bool:
    """Run numpy's and scipy's OpenBLAS on one thread in this process (and its children), unless
    the user chose a thread count; True when it was set here.

    The commands' dense algebra is small (a skull warp of 800 centres, 3-column products), and a
    second BLAS thread that waits for work spins, which on a few cores shared with other processes
    costs the warp CPU and wall time (``benchmarks/results_speed.md``). OpenBLAS reads
    the variable when it loads, so this only acts before numpy is first imported; set
    ``OPENBLAS_NUM_THREADS`` to choose another count.
    """
    if "numpy" in sys.modules or any(v in os.environ for v in BLAS_THREAD_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    return True


def _run(argv: list[str] | None) -> int:
    global _STARTED
    _STARTED = time.perf_counter()
    single_threaded_blas()
    args = sys.argv[1:] if argv is None else list(argv)
    run_app = _app_for(args)
    if run_app is app:  # (the listing prints help only: no library warnings, no outputs to clean up)
        _setup_output()
    usage_error = _usage_error_class()
    command = typer.main.get_group(run_app)  # a group even when one command is imported
    try:
        rv = command.main(args=args, prog_name="anatoface",
                          standalone_mode=False)
    except usage_error as exc:
        if not exc.format_message().strip():  # a group called without a command: its help was printed
            return 2
        ctx = getattr(exc, "ctx", None)
        where = f"{ctx.command_path} --help" if ctx is not None else "anatoface --help"
        console.print(f"[bold red]error:[/] {escape(exc.format_message())} (see {escape(where)})",
                      highlight=False, soft_wrap=True)
        return 2
    except typer.Abort:
        console.print("aborted", highlight=False)
        return 130
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
