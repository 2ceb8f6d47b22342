"""The commands never delete what they were not asked to replace, and say so in one line."""

from __future__ import annotations

import shutil

import pytest
from typer.testing import CliRunner

import anatoface.cli.apps  # noqa: F401  (registers the commands)
import anatoface.cli.reconstruct  # noqa: F401
from anatoface.cli import _os_error_text, app

runner = CliRunner()
QUICK = ["--levels", "coarse", "--max-iterations", "2", "-q", "--no-layers", "--no-pictures"]


@pytest.fixture(scope="module")
def subject(prototype, tmp_path_factory):
    """A folder ``james/`` with a scan and its landmarks, the usual one-folder-per-subject layout."""
    from anatoface.io import write_landmarks_json, write_ply

    d = tmp_path_factory.mktemp("subjects") / "james"
    d.mkdir()
    skin = prototype.skin
    v = skin.vertices + [1.0, 2.0, -1.0]
    write_ply(d / "james.ply", v, skin.faces)
    write_landmarks_json(d / "james.json", {n: v[i] for n, i in prototype.landmarks.items()})
    return d


def _one_line_error(res) -> str:
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert len(lines) == 1 and lines[0].startswith("error:"), res.output
    return lines[0]


def _copy(subject, tmp_path):
    d = tmp_path / "james"
    shutil.copytree(subject, d)
    return d


def test_reconstruct_refuses_the_folder_holding_the_scan(subject, tmp_path):
    d = _copy(subject, tmp_path)
    res = runner.invoke(app, ["reconstruct", str(d / "james.ply"), "-l", str(d / "james.json"), "-o", str(d), *QUICK])
    assert "holds the input" in _one_line_error(res)
    assert sorted(p.name for p in d.iterdir()) == ["james.json", "james.ply"]


def test_reconstruct_refuses_the_current_folder(subject, tmp_path, monkeypatch):
    here = tmp_path / "here"
    here.mkdir()
    (here / "precious.txt").write_text("x")
    monkeypatch.chdir(here)
    for target in (".", str(tmp_path)):
        res = runner.invoke(app, ["reconstruct", str(subject / "james.ply"), "-l", str(subject / "james.json"),
                                  "-o", target, *QUICK])
        assert "current folder" in _one_line_error(res)
    assert (here / "precious.txt").read_text() == "x"


def test_reconstruct_refuses_a_folder_of_other_files_but_replaces_its_own(subject, tmp_path):
    other = tmp_path / "exist"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    args = ["reconstruct", str(subject / "james.ply"), "-l", str(subject / "james.json")]
    res = runner.invoke(app, [*args, "-o", str(other), *QUICK])
    assert "not an anatoface model folder" in _one_line_error(res)
    assert (other / "keep.txt").read_text() == "mine"
    out = tmp_path / "model"
    for _ in range(2):  # the second run replaces the first run's folder
        res = runner.invoke(app, [*args, "-o", str(out), *QUICK])
        assert res.exit_code == 0, res.output
    assert (out / "model.npz").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_batch_refuses_to_write_over_a_subject_folder_before_any_work(subject, tmp_path):
    d = _copy(subject, tmp_path)
    res = runner.invoke(app, ["batch", str(d / "james.ply"), "-o", str(tmp_path), "--scheduler", "serial",
                              "--no-pictures"])
    assert "holds the input" in _one_line_error(res)
    assert sorted(p.name for p in d.iterdir()) == ["james.json", "james.ply"]
    assert not (tmp_path / "batch.json").exists()


def test_os_errors_are_one_line_without_temporary_names(tmp_path):
    import errno
    import os

    exc = OSError(errno.EROFS, os.strerror(errno.EROFS), str(tmp_path / ".out-abc123"))
    assert _os_error_text(exc) == f"{tmp_path}: {os.strerror(errno.EROFS)}"
    assert _os_error_text(OSError("plain")) == "plain"


def test_library_warnings_print_once_on_one_line():
    import subprocess
    import sys

    code = ("from anatoface.cli import _setup_output; _setup_output()\n"
            "from anatoface.io._warn import warn, UnitsWarning\n"
            "import logging; warn('scan spans 2 mm', UnitsWarning); logging.getLogger('anatoface.x').warning('w2')\n"
            "logging.getLogger('anatoface.x').info('not shown')\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stderr.splitlines() == ["warning: scan spans 2 mm", "warning: w2"]


def test_sigterm_removes_temporary_outputs(tmp_path):
    import subprocess
    import sys

    code = ("import os, signal, time\n"
            "from pathlib import Path\n"
            "from anatoface.cli import _setup_output; _setup_output()\n"
            "from anatoface.fsutil import atomic_dir\n"
            f"with atomic_dir(Path({str(tmp_path / 'out')!r}), kind='model') as tmp:\n"
            "    (tmp / 'model.npz').write_bytes(b'half')\n"
            "    os.kill(os.getpid(), signal.SIGTERM)\n"
            "    time.sleep(30)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 143, res.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, needle", [
    (["animate", "prototype", "-e", "happiness", "--fps", "1e-300", "-o", "{tmp}/a"], "--fps"),
    (["database", "{tmp}/m", "-o", "{tmp}/db", "--intensities", "0.001,0.002"], "differ by at least 0.01"),
    (["database", "{tmp}/m", "-o", "{tmp}/db", "--expressions", "happiness,happiness"], "twice"),
])
def test_more_option_checks(tmp_path, args, needle):
    import anatoface.cli.animate  # noqa: F401

    res = runner.invoke(app, [a.format(tmp=tmp_path) for a in args])
    assert needle in _one_line_error(res)
    assert list(tmp_path.iterdir()) == []
