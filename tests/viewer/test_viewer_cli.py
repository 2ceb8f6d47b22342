"""``anatoface view MODEL_DIR``."""

from __future__ import annotations

from typer.testing import CliRunner
from viewer_testdata import small_bundle

from anatoface.cli import _register, app

runner = CliRunner()
_register()


def test_view_writes_the_page(tmp_path):
    small_bundle().save(tmp_path / "m" / "model.npz")
    r = runner.invoke(app, ["view", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output
    page = tmp_path / "m" / "view.html"
    assert page.is_file() and "window.__anatoface" in page.read_text()
    out = tmp_path / "elsewhere" / "page.html"
    r = runner.invoke(app, ["view", str(tmp_path / "m" / "model.npz"), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.is_file() and out.read_text() != ""


def test_view_missing_folder_is_one_line_exit_2(tmp_path):
    r = runner.invoke(app, ["view", str(tmp_path / "missing")])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "model folder not found" in lines[0]
    assert "Traceback" not in r.output


def test_view_folder_without_bundle_and_bad_scan(tmp_path):
    (tmp_path / "empty").mkdir()
    r = runner.invoke(app, ["view", str(tmp_path / "empty")])
    assert r.exit_code == 2 and "no model bundle" in r.output
    small_bundle().save(tmp_path / "m" / "model.npz")
    r = runner.invoke(app, ["view", str(tmp_path / "m"), "--scan", str(tmp_path / "nope.obj")])
    assert r.exit_code == 2 and "scan not found" in r.output
