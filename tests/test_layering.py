"""The package's imports: no cycles, no import against the layering (ADR 011), imports at module top."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_TOOL = Path(__file__).resolve().parents[1] / "tools" / "layering.py"


@pytest.fixture(scope="module")
def layering():
    spec = importlib.util.spec_from_file_location("layering", _TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_no_cycles_no_upward_or_hidden_imports(layering):
    assert layering.problems() == []


def test_every_module_has_a_layer(layering):
    assert all(layering.layer(m) is not None for m in layering.graph())


def test_cycles_are_found(layering):
    g = {"anatoface.a": [("anatoface.b", 1, False)], "anatoface.b": [("anatoface.c", 3, True)],
         "anatoface.c": [("anatoface.a", 5, False)], "anatoface.d": [("anatoface.a", 2, False)]}
    assert layering.cycles(g) == [["anatoface.a", "anatoface.b", "anatoface.c"]]
    assert layering.cycles({"anatoface.a": [("anatoface.b", 1, False)], "anatoface.b": []}) == []


def test_imports_are_read_with_their_place(layering, tmp_path, monkeypatch):
    pkg = tmp_path / "anatoface"
    (pkg / "mesh").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "mesh" / "__init__.py").write_text("")
    (pkg / "errors.py").write_text("")
    (pkg / "mesh" / "ray.py").write_text("from ..errors import x\n\ndef f():\n    from .. import cli\n")
    (pkg / "cli.py").write_text("")
    monkeypatch.setattr(layering, "ROOT", pkg)
    known = {"anatoface", "anatoface.errors", "anatoface.mesh", "anatoface.mesh.ray", "anatoface.cli"}
    got = layering.imports(pkg / "mesh" / "ray.py", known)
    assert ("anatoface.errors", 1, False) in got and ("anatoface.cli", 4, True) in got
    assert layering.layer("anatoface.cli") > layering.layer("anatoface.mesh.ray")
    assert layering.layer("anatoface.prototype.landmarks") < layering.layer("anatoface.prototype.skin")
