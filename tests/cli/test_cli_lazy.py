"""``anatoface --help`` lists the commands without importing them; a command imports only its module."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from anatoface.cli import COMMANDS, _register, app

_register()


def _callbacks(t) -> dict[str, str]:
    """Command name -> module of its callback (a group: of its first command)."""
    out = {c.name: c.callback.__module__ for c in t.registered_commands}
    for g in t.registered_groups:
        sub = g.typer_instance.registered_commands
        out[g.name] = sub[0].callback.__module__
    return out


def test_listing_is_the_full_apps_help():
    """In a fresh process: the full app lists its commands in the order their modules were imported, and a
    test module that imports some command modules itself (``test_cli_reconstruct``) changes that order in
    this one."""
    code = ("import json\nfrom typer.testing import CliRunner\nfrom anatoface.cli import _listing_app, _register, app\n"
            "_register()\nrunner = CliRunner()\n"
            "full = runner.invoke(app, ['--help'], terminal_width=100)\n"
            "lazy = runner.invoke(_listing_app(), ['--help'], terminal_width=100)\n"
            "print(json.dumps([full.exit_code, lazy.exit_code, full.output, lazy.output]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    full_code, lazy_code, full, lazy = json.loads(r.stdout.strip().splitlines()[-1])
    assert full_code == lazy_code == 0
    assert lazy == full


def test_every_command_is_listed_with_its_module():
    owners = _callbacks(app)
    assert set(owners) == set(COMMANDS)
    for name, (module, _) in COMMANDS.items():
        assert owners[name] == f"anatoface.cli.{module}", name


@pytest.mark.parametrize("args, heavy", [(["--help"], ("numpy", "scipy", "anatoface.io")),
                                         (["view", "--help"], ("matplotlib", "anatoface.skin")),
                                         (["reconstruct", "--help"], ("matplotlib", "anatoface.viewer"))])
def test_help_imports_no_heavy_module(args, heavy):
    code = (f"import sys\nfrom anatoface.cli import _run\nrc = _run({args!r})\n"
            f"print(rc, *[m for m in {heavy!r} if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "0"


def test_unknown_command_is_one_error_line():
    r = subprocess.run([sys.executable, "-c", "from anatoface.cli import main; main()", "frobnicate"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("error:") and "frobnicate" in r.stderr and len(r.stderr.splitlines()) == 1


@pytest.mark.parametrize("name", ["animate", "capture", "view", "batch", "prototype"])
def test_a_command_runs_with_only_its_module_imported(name):
    """With one module imported, the app stays a group (typer would run a lone command as the app)."""
    code = f"from anatoface.cli import _run\nraise SystemExit(_run([{name!r}, '--help']))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "COLUMNS": "100"})
    assert r.returncode == 0, r.stderr
    assert f"Usage: anatoface {name}" in r.stdout


@pytest.mark.parametrize("env, expected", [({}, "1"), ({"OPENBLAS_NUM_THREADS": "2"}, "2"),
                                           ({"OMP_NUM_THREADS": "2"}, None)])
def test_blas_runs_single_threaded_unless_chosen(env, expected):
    """The command line sets ``OPENBLAS_NUM_THREADS=1`` before numpy loads, unless a thread count was chosen."""
    base = {k: v for k, v in os.environ.items()
            if k not in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")}
    code = ("import os\nfrom anatoface.cli import _run\nrc = _run(['reconstruct', '--help'])\n"
            "print(rc, os.environ.get('OPENBLAS_NUM_THREADS'))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env={**base, **env})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == f"0 {expected}"


def test_blas_threads_are_left_alone_once_numpy_is_loaded(monkeypatch):
    """Embedded use (numpy already imported): too late for OpenBLAS, so nothing is set."""
    from anatoface.cli import single_threaded_blas

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    import numpy  # noqa: F401

    assert single_threaded_blas() is False
    assert "OPENBLAS_NUM_THREADS" not in os.environ
