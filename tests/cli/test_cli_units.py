"""Units and honesty on the command line: --version, -h, the closing line, the units in the outputs."""

from __future__ import annotations

import json
import re
import subprocess
import sys

from typer.testing import CliRunner

from anatoface.cli import _register, app

_register()
runner = CliRunner()


def test_version_and_short_help():
    import anatoface

    r = subprocess.run([sys.executable, "-m", "anatoface", "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"anatoface {anatoface.__version__}", r.stderr
    for args in (["-h"], ["export", "-h"], ["stats", "-h"], ["reconstruct", "-h"]):
        r = runner.invoke(app, args, env={"COLUMNS": "120"})
        assert r.exit_code == 0 and "Usage" in r.output, (args, r.output)


def test_reconstruct_help_names_no_outdir_argument():
    r = runner.invoke(app, ["reconstruct", "--help"], env={"COLUMNS": "160"})
    assert r.exit_code == 0 and "OUTDIR" not in r.output


def test_model_folder_says_its_units_and_the_closing_line_its_directions(model_dir):
    from anatoface.outputs import closing_line

    report = json.loads((model_dir / "report.json").read_text())
    assert report["units"]["coordinates"] == "mm" and report["units"]["distances"] == "mm"
    assert 0 <= report["skin_to_scan_mm"]["median"] <= report["skin_to_scan_mm"]["p95"]
    assert b"comment UNITS=mm\n" in (model_dir / "skin.ply").read_bytes()[:400]
    line = closing_line(model_dir, 12.34)
    assert line.startswith("in 12.3 s: scan→skin median ")
    m = re.search(r"skin→scan median ([0-9.]+) mm", line)
    assert m and float(m.group(1)) == round(report["skin_to_scan_mm"]["median"], 3)
    assert "report.json" in line and "skin.ply" in line


#: commands whose printed output is their result (``prototype info``)
NO_QUIET = {"prototype info"}


def test_every_command_has_quiet():
    import typer

    from anatoface.cli import app as the_app

    def walk(cmd, prefix=""):
        for name, sub in cmd.commands.items():
            full = f"{prefix}{name}"
            if hasattr(sub, "commands"):  # a group (typer may vendor its own click)
                yield from walk(sub, full + " ")
            else:
                yield full, sub

    lacking = [name for name, sub in walk(typer.main.get_command(the_app))
               if name not in NO_QUIET and "-q" not in {o for p in sub.params for o in getattr(p, "opts", [])}]
    assert lacking == [], f"commands without -q: {lacking}"
