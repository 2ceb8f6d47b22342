"""Atomic outputs: which existing folders may be replaced, and failures that leave nothing behind."""

from __future__ import annotations

import os

import pytest

from anatoface.errors import InputError
from anatoface.fsutil import atomic_dir, atomic_path, check_output_dir


def _write_model(folder):
    with atomic_dir(folder, kind="model") as tmp:
        (tmp / "model.npz").write_bytes(b"new")
        (tmp / "report.json").write_text("{}")


def test_new_and_empty_folders_are_written(tmp_path):
    _write_model(tmp_path / "a")
    assert (tmp_path / "a" / "model.npz").read_bytes() == b"new"
    (tmp_path / "empty").mkdir()
    _write_model(tmp_path / "empty")
    assert sorted(p.name for p in (tmp_path / "empty").iterdir()) == ["model.npz", "report.json"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_an_earlier_output_of_the_same_kind_is_replaced_whole(tmp_path):
    out = tmp_path / "m"
    out.mkdir()
    (out / "model.npz").write_bytes(b"old")
    (out / "stale.png").write_bytes(b"x")
    _write_model(out)
    assert (out / "model.npz").read_bytes() == b"new"
    assert not (out / "stale.png").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("kind", ["model", "database", "prototype"])
def test_a_folder_of_other_files_is_refused_and_kept(tmp_path, kind):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    with pytest.raises(InputError, match="not an anatoface"):
        with atomic_dir(out, kind=kind) as tmp:
            (tmp / "x").write_text("x")
    assert (out / "keep.txt").read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_a_model_folder_is_not_a_database_folder(tmp_path):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "model.npz").write_bytes(b"m")
    with pytest.raises(InputError, match="database"):
        check_output_dir(out, kind="database")


def test_the_current_folder_and_its_parents_are_refused(tmp_path, monkeypatch):
    inner = tmp_path / "inner"
    inner.mkdir()
    monkeypatch.chdir(inner)
    for target in (".", str(inner), str(tmp_path)):
        with pytest.raises(InputError, match="current folder"):
            check_output_dir(target, kind="model")
    with pytest.raises(InputError, match="empty"):
        check_output_dir("", kind="model")


def test_a_folder_holding_an_input_is_refused(tmp_path):
    scan = tmp_path / "subject" / "scan.obj"
    scan.parent.mkdir()
    scan.write_text("v 0 0 0\n")
    with pytest.raises(InputError, match="holds the input"):
        check_output_dir(scan.parent, kind="model", inputs=[scan])
    # the same folder name is fine once it holds no input
    check_output_dir(tmp_path / "other", kind="model", inputs=[scan])


def test_a_file_is_refused(tmp_path):
    f = tmp_path / "f.txt"
    f.write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        check_output_dir(f, kind="model")


def test_failure_inside_leaves_the_old_output(tmp_path):
    out = tmp_path / "m"
    _write_model(out)
    with pytest.raises(RuntimeError):
        with atomic_dir(out, kind="model") as tmp:
            (tmp / "model.npz").write_bytes(b"half")
            raise RuntimeError("boom")
    assert (out / "model.npz").read_bytes() == b"new"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores permissions")
def test_unwritable_parent_is_an_input_error(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(InputError, match="cannot write"):
            with atomic_dir(ro / "out", kind="model"):
                pass
        with pytest.raises(InputError, match="cannot write"):
            with atomic_path(ro / "x.png"):
                pass
    finally:
        ro.chmod(0o755)


def test_write_errors_inside_become_input_errors(tmp_path):
    import errno

    with pytest.raises(InputError, match="No space left"):
        with atomic_dir(tmp_path / "m", kind="model"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert not list(tmp_path.iterdir())


def test_atomic_path_refuses_a_folder(tmp_path):
    with pytest.raises(InputError, match="is a folder"):
        with atomic_path(tmp_path):
            pass
