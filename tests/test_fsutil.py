"""Atomic outputs: which existing folders may be replaced, and failures that leave nothing behind."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.fsutil import atomic_dir, atomic_path, check_output_dir


def _bundle(path, tag):
    np.savez(path, format=np.array("anatoface-model"), tag=np.array(tag))


def _tag(folder):
    return str(np.load(folder / "model.npz")["tag"])


def _write_model(folder, tag="new"):
    with atomic_dir(folder, kind="model") as tmp:
        _bundle(tmp / "model.npz", tag)
        (tmp / "report.json").write_text("{}")


def test_new_and_empty_folders_are_written(tmp_path):
    _write_model(tmp_path / "a")
    assert _tag(tmp_path / "a") == "new"
    (tmp_path / "empty").mkdir()
    _write_model(tmp_path / "empty")
    assert sorted(p.name for p in (tmp_path / "empty").iterdir()) == ["model.npz", "report.json"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_an_earlier_output_of_the_same_kind_is_replaced_whole(tmp_path):
    out = tmp_path / "m"
    out.mkdir()
    _bundle(out / "model.npz", "old")
    (out / "preview.png").write_bytes(b"x")  # written by the earlier run, not by this one
    _write_model(out)
    assert _tag(out) == "new"
    assert not (out / "preview.png").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_model_folder_with_files_anatoface_did_not_write_is_refused(tmp_path):
    out = tmp_path / "m"
    _write_model(out, "old")
    (out / "notes.txt").write_text("mine")
    (out / "data").mkdir()
    with pytest.raises(InputError, match="did not write"):
        check_output_dir(out, kind="model")
    (out / "notes.txt").unlink()
    with pytest.raises(InputError, match="data"):
        check_output_dir(out, kind="model")


def test_a_folder_with_a_foreign_model_npz_is_refused(tmp_path):
    out = tmp_path / "ml"
    out.mkdir()
    np.savez(out / "model.npz", w=np.zeros(3))  # someone else's weights
    with pytest.raises(InputError, match="not an anatoface model folder"):
        check_output_dir(out, kind="model")


def test_a_database_folder_may_hold_its_subject_folders(tmp_path):
    import json

    out = tmp_path / "db"
    (out / "alice").mkdir(parents=True)
    (out / "labels.csv").write_text("file\n")
    (out / "database.json").write_text(json.dumps({"subjects": ["alice"]}))
    check_output_dir(out, kind="database")
    (out / "bob").mkdir()
    with pytest.raises(InputError, match="bob"):
        check_output_dir(out, kind="database")


def test_a_symlink_loop_is_an_input_error(tmp_path):
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    with pytest.raises(InputError, match="cannot use the path"):
        check_output_dir(loop, kind="model")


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
    assert _tag(out) == "new"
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


def test_an_output_file_may_not_be_an_input(tmp_path):
    from anatoface.fsutil import atomic_files

    src = tmp_path / "scan.jpg"
    src.write_bytes(b"texture")
    with pytest.raises(InputError, match="it is an input"):
        with atomic_files([tmp_path / "x.png", src], inputs=[src]):
            pass
    assert src.read_bytes() == b"texture" and sorted(p.name for p in tmp_path.iterdir()) == ["scan.jpg"]


def test_remove_temporaries_clears_what_is_being_written(tmp_path):
    from anatoface.fsutil import _ACTIVE, atomic_files, remove_temporaries

    with atomic_dir(tmp_path / "m", kind="model") as tmp, atomic_files([tmp_path / "a.png"]) as (ta,):
        (tmp / "model.npz").write_bytes(b"half")
        assert tmp in _ACTIVE and ta in _ACTIVE
        remove_temporaries()  # what the SIGTERM handler does before it exits
        assert not tmp.exists() and not ta.exists() and not _ACTIVE
        tmp.mkdir()  # let the context managers finish normally in this test
        _bundle(tmp / "model.npz", "x")
        ta.write_bytes(b"png")


@pytest.mark.parametrize("earlier", [True, False])
def test_a_failed_final_rename_undoes_the_earlier_ones(tmp_path, monkeypatch, earlier):
    """Several outputs land together or not at all, even when the second rename fails."""
    import os as _os

    from anatoface.fsutil import _ACTIVE, atomic_files

    a, b = tmp_path / "a.glb", tmp_path / "a.ply"
    if earlier:
        a.write_bytes(b"old glb")
        b.write_bytes(b"old ply")
    real = _os.replace

    def replace(src, dst):
        if Path(dst) == b:
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr("anatoface.fsutil.os.replace", replace)
    with pytest.raises(InputError, match="cannot write .*a.ply: No space left on device"):
        with atomic_files([a, b]) as (ta, tb):
            ta.write_bytes(b"new glb")
            tb.write_bytes(b"new ply")
    if earlier:
        assert a.read_bytes() == b"old glb" and b.read_bytes() == b"old ply"
    assert sorted(p.name for p in tmp_path.iterdir()) == (["a.glb", "a.ply"] if earlier else [])
    assert not _ACTIVE
    monkeypatch.setattr("anatoface.fsutil.os.replace", real)
    with atomic_files([a, b]) as (ta, tb):  # and normally both land, with no backup left behind
        ta.write_bytes(b"new glb")
        tb.write_bytes(b"new ply")
    assert a.read_bytes() == b"new glb" and b.read_bytes() == b"new ply"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.glb", "a.ply"]


def test_a_full_disk_inside_the_block_names_the_output(tmp_path):
    """A write into the temporary file that fails (ENOSPC, no file name) is reported for the real output."""
    from anatoface.fsutil import atomic_files

    a, b = tmp_path / "m.glb", tmp_path / "m.ply"
    with pytest.raises(InputError, match=r"cannot write .*m\.glb and .*m\.ply: No space left on device"):
        with atomic_files([a, b]):
            raise OSError(28, "No space left on device")  # what fh.write raises: no file name
    with pytest.raises(InputError, match=r"cannot write .*m\.ply: No space left on device") as info:
        with atomic_files([a, b]) as (_, tb):
            raise OSError(28, "No space left on device", str(tb))
    assert "m.glb" not in str(info.value)
    with pytest.raises(PermissionError):  # an input that cannot be read keeps its own error
        with atomic_files([a]):
            raise PermissionError(13, "Permission denied", str(tmp_path / "scan.obj"))
    assert sorted(p.name for p in tmp_path.iterdir()) == []
