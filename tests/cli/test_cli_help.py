"""Help text and error lines of the ``anatoface`` command line."""

import pytest
from typer.testing import CliRunner

from anatoface.cli import _register, app, reflow, user_errors
from anatoface.errors import InputError

_register()
runner = CliRunner()


def test_reflow_joins_paragraph_lines_and_keeps_lists():
    doc = """First line.

    A paragraph written
    over three
    lines.

    - item one
    - item two
    """
    assert reflow(doc) == "First line.\n\nA paragraph written over three lines.\n\n- item one\n- item two"


@pytest.mark.parametrize("command", [[], ["reconstruct"], ["prototype", "export"], ["batch"], ["view"], ["database"],
                                     ["animate"], ["capture"], ["texture"], ["morph"], ["stats"]])
def test_help_paragraphs_are_wrapped_once(command):
    r = runner.invoke(app, [*command, "--help"], terminal_width=80)
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert max(len(ln) for ln in lines) <= 80
    # nothing is cut off: at 80 columns reconstruct's help is plain (rich would shorten the
    # longest fit-parameter names), at 100 it is rich
    assert "…" not in r.output, [ln for ln in lines if "…" in ln]
    wide = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "100"})
    assert "…" not in wide.output, [ln for ln in wide.output.splitlines() if "…" in ln]
    assert "``" not in wide.output and ":meth:" not in wide.output and ":func:" not in wide.output  # no reST
    # a paragraph re-wrapped on top of its docstring line breaks leaves a line of a word
    # or two followed by text: every text line before the first panel is either the last
    # of its paragraph or longer than half the width
    head = lines[:next((i for i, ln in enumerate(lines) if ln.startswith(("╭", "Arguments:", "Options:"))))]
    body = [ln.strip() for ln in head]
    for i, ln in enumerate(body[:-1]):
        if ln and body[i + 1] and not ln.startswith("Usage"):
            assert len(ln) > 40, f"ragged help line {ln!r} in {command}"


def test_error_messages_are_printed_literally(capsys):
    @user_errors
    def fail():
        raise InputError("landmarks [nasion] not found in file [/tmp/x].json")

    import typer

    with pytest.raises(typer.Exit) as e:
        fail()
    assert e.value.exit_code == 2
    err = capsys.readouterr().err
    assert "landmarks [nasion] not found in file [/tmp/x].json" in err.replace("\n", "")


def test_reconstruct_help_is_rich_when_wide_and_plain_when_narrow():
    wide = runner.invoke(app, ["reconstruct", "--help"], env={"COLUMNS": "120"})
    narrow = runner.invoke(app, ["reconstruct", "--help"], terminal_width=80)
    assert "╭─ Fit parameters" in wide.output
    assert "╭" not in narrow.output and "--landmark-warp-smoothing" in narrow.output
    assert "--landmark-warp-falloff-mm" in narrow.output and "--max-landmark-distance-mm" in narrow.output


@pytest.mark.parametrize("args, needle", [
    # a name like no option (click would otherwise suggest the nearest, e.g. --foo → --unfold)
    (["reconstruct", "--qqq"], "No such option: --qqq (see anatoface reconstruct --help)"),
    (["reconstruct"], "Missing argument"),
    (["texture", "m", "-o", "t.png", "--height", "abc"], "'--height'"),
    (["nosuch"], "No such command"),
])
def test_usage_errors_are_one_line(args, needle):
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "anatoface", *args], capture_output=True, text=True,
                         timeout=120, env={**__import__("os").environ, "COLUMNS": "200"})
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], res.stderr
    assert res.stdout == ""


def test_help_and_success_exit_0():
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "anatoface", "reconstruct", "--help"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "Usage" in res.stdout
    res = subprocess.run([sys.executable, "-m", "anatoface", "prototype", "info", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.lstrip().startswith("{")
