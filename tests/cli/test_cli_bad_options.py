"""Bad command-line options found by fuzzing: one clear line on stderr, exit code 2, nothing written.

Each test gives a command a mistake and checks the project rule: exit code 2, exactly one
non-empty line on stderr, no traceback, and no output file or folder left behind (not even
a temporary one). The model is the session's ``model_dir`` reconstruction (tests/conftest.py).
"""

from __future__ import annotations

import shutil
import socket
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from anatoface.cli import _register, app

_register()
runner = CliRunner()


def user_error(args: list[str], *absent: Path, match: str | None = None):
    """Run ``anatoface ARGS``; check the one-line user error and that no path in ``absent`` exists."""
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 2, (args, r.output)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, (args, r.stderr)
    assert "Traceback" not in r.output and lines[0].startswith("error:"), r.stderr
    if match is not None:
        assert match in lines[0], lines[0]
    for p in absent:
        assert not p.exists(), f"{p} was written"
    return r


def nothing_in(folder: Path, keep: tuple[str, ...] = ()) -> None:
    """``folder`` holds only ``keep`` (no output and no hidden temporary file)."""
    left = sorted(p.name for p in folder.iterdir() if p.name not in keep)
    assert left == [], left


@pytest.fixture()
def own_model(model_dir, tmp_path) -> Path:
    """A private copy of the session model folder (``model.npz`` only), to put files beside it."""
    d = tmp_path / "model"
    d.mkdir()
    shutil.copy(model_dir / "model.npz", d / "model.npz")
    return d


# ---------------------------------------------------------------- 1-3: texture


@pytest.mark.parametrize("opts, match", [
    (["--height", "0"], "--height"),
    (["--height", "-5"], "--height"),
    (["--height", "15"], "--height"),
    (["--height", "1000000"], "--height"),
])
def test_1_texture_height_out_of_range(model_dir, tmp_path, opts, match):
    user_error(["texture", model_dir, "-o", tmp_path / "t.png", *opts], match=match)
    nothing_in(tmp_path)


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf"])
def test_2_texture_max_distance_must_be_positive_finite(model_dir, tmp_path, value):
    user_error(["texture", model_dir, "-o", tmp_path / "t.png", "--max-distance", value], match="--max-distance")
    nothing_in(tmp_path)


@pytest.mark.parametrize("name", ["t.jpg2", "t", "t.glb"])
def test_3_texture_unknown_extension_is_refused(model_dir, tmp_path, name):
    user_error(["texture", model_dir, "-o", tmp_path / name, "--height", "16"], match="format")
    nothing_in(tmp_path)


def test_3_texture_writes_the_format_its_extension_names(model_dir, tmp_path, textured_scan):
    from PIL import Image

    out = tmp_path / "t.jpg"
    r = runner.invoke(app, ["texture", str(model_dir), "--scan", str(textured_scan[0]), "-o", str(out),
                            "--height", "16"])
    assert r.exit_code == 0, r.output
    with Image.open(out) as im:
        assert im.format == "JPEG" and im.size == (32, 16)
    nothing_in(tmp_path, keep=("t.jpg",))


# ---------------------------------------------------------------- 4-6: morph


@pytest.mark.parametrize("frames", ["-3", "0", "1", "100000000"])
def test_4_morph_frames_out_of_range(model_dir, tmp_path, frames):
    user_error(["morph", model_dir, model_dir, "-o", tmp_path / "x.glb", "--frames", frames], match="--frames")
    nothing_in(tmp_path)


@pytest.mark.parametrize("t", ["nan", "inf", "-5", "3"])
def test_5_morph_t_is_checked_before_writing(model_dir, tmp_path, t):
    user_error(["morph", model_dir, model_dir, "-o", tmp_path / "mo2.glb", "--t", t], match="--t")
    nothing_in(tmp_path)


def test_5_morph_failure_leaves_none_of_its_outputs(model_dir, tmp_path, monkeypatch):
    import anatoface.io
    from anatoface.errors import InputError

    def broken(*args, **kwargs):
        raise InputError("disk full (simulated)")

    monkeypatch.setattr(anatoface.io, "write_mesh", broken)  # the .ply, written after the .glb
    user_error(["morph", model_dir, model_dir, "-o", tmp_path / "out" / "mo2.glb", "--frames", "3"],
               match="simulated")
    nothing_in(tmp_path)  # neither mo2.glb nor the folder it would have created


@pytest.mark.parametrize("name", ["x.stl", "x", "x.png"])
def test_6_morph_unknown_extension_is_refused(model_dir, tmp_path, name):
    user_error(["morph", model_dir, model_dir, "-o", tmp_path / name], match="format")
    nothing_in(tmp_path)


@pytest.mark.parametrize("suffix, magic", [(".ply", b"ply"), (".obj", b"# written by anatoface")])
def test_6_morph_mesh_output_follows_its_extension(model_dir, tmp_path, suffix, magic):
    out = tmp_path / f"mo10{suffix}"
    r = runner.invoke(app, ["morph", str(model_dir), str(model_dir), "-o", str(out), "--t", "0.25"])
    assert r.exit_code == 0, r.output
    assert out.read_bytes().startswith(magic)
    assert "wrote" in r.output and r.output.count(out.name) == 1  # names the one real file
    nothing_in(tmp_path, keep=(out.name,))


# ---------------------------------------------------------------- 7: stats


@pytest.mark.parametrize("variance", ["0", "2", "-1", "nan"])
def test_7_stats_variance_and_distinct_models(model_dir, tmp_path, variance):
    out = tmp_path / "s.npz"
    user_error(["stats", model_dir, tmp_path / "other", "-o", out, "--variance", variance], match="--variance")
    user_error(["stats", model_dir, model_dir, "-o", out], match="same model")
    user_error(["stats", model_dir, model_dir / "model.npz", "-o", out], match="same model")
    nothing_in(tmp_path)


def test_7_identical_faces_are_refused_by_the_api():
    from anatoface.apps.stats import fit_shape_model
    from anatoface.errors import InputError

    face = np.random.default_rng(0).normal(size=(30, 3))
    with pytest.raises(InputError, match="same shape"):
        fit_shape_model(np.stack([face, face + 1.0]))
    with pytest.raises(InputError, match="variance"):
        fit_shape_model(np.stack([face, face * 1.1]), variance=float("nan"))


# ---------------------------------------------------------------- 8: database


@pytest.mark.parametrize("opts, match", [
    (["--seed", "-1", "--poses", "1"], "--seed"),
    (["--intensities", ""], "--intensities"),
    (["--intensities", " , "], "--intensities"),
    (["--intensities", "0.5,nan"], "--intensities"),
    (["--intensities", "0"], "--intensities"),
    (["--poses", "-1"], "--poses"),
    (["--expressions", "happiness,smug"], "unknown expression"),
])
def test_8_database_options(model_dir, tmp_path, opts, match):
    user_error(["database", model_dir, "-o", tmp_path / "db", *opts], match=match)
    nothing_in(tmp_path)


# ---------------------------------------------------------------- 9: prototype export


@pytest.mark.parametrize("dpi", ["0", "-10", "29", "100000"])
def test_9_prototype_export_dpi_range(tmp_path, dpi):
    user_error(["prototype", "export", "-o", tmp_path / "pe", "--dpi", dpi], match="--dpi")
    nothing_in(tmp_path)


# ---------------------------------------------------------------- 10-11: animate


@pytest.mark.parametrize("opts, match", [
    (["--frames", "100000000"], "--frames"),
    (["--frames", "10001"], "--frames"),
    (["--name", ".."], "--name"),
    (["--name", "."], "--name"),
    (["--name", ".hidden"], "--name"),
    (["--name", "a/b"], "--name"),
    (["--name", ""], "--name"),
])
def test_10_animate_frames_cap_and_plain_name(own_model, tmp_path, opts, match):
    user_error(["animate", own_model, "-o", tmp_path / "a", "-e", "happiness", *opts], match=match)
    nothing_in(tmp_path, keep=("model",))
    nothing_in(own_model, keep=("model.npz",))


def _garbage(path: Path) -> None:
    path.write_bytes(b"not an npz file\n")


def _other_skin(path: Path) -> None:
    np.savez(path, names=np.array(["smile"]), displacements=np.zeros((1, 5, 3), np.float32))


@pytest.mark.parametrize("make, match", [(_garbage, "not an .npz"), (_other_skin, "another skin")])
def test_11_animate_checks_expressions_file_before_writing(own_model, tmp_path, make, match):
    store = own_model / "expressions.npz"
    make(store)
    before = store.read_bytes()
    user_error(["animate", own_model, "-o", tmp_path / "a", "-e", "happiness", "--frames", "2"], match=match)
    nothing_in(tmp_path, keep=("model",))
    nothing_in(own_model, keep=("model.npz", "expressions.npz"))
    assert store.read_bytes() == before  # earlier work is never replaced silently


def test_11_animate_unwritable_model_folder_writes_nothing(own_model, tmp_path, monkeypatch):
    # a read-only model folder (simulated: tests may run as root, who may write anywhere)
    import anatoface.fsutil as fsutil

    real = fsutil.tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).resolve() == own_model.resolve():
            raise PermissionError(13, "Permission denied", str(dir))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(fsutil.tempfile, "mkstemp", mkstemp)
    user_error(["animate", own_model, "-o", tmp_path / "a", "-e", "happiness", "--frames", "2"],
               match="Permission denied")
    nothing_in(tmp_path, keep=("model",))
    nothing_in(own_model, keep=("model.npz",))


# ---------------------------------------------------------------- 12: view


@pytest.mark.parametrize("shot", ["shot.jpg2", "shot", "folder"])
def test_12_view_screenshot_path_is_checked_first(model_dir, tmp_path, shot):
    (tmp_path / "folder").mkdir()
    user_error(["view", model_dir, "-o", tmp_path / "v.html", "--screenshot", tmp_path / shot], match="--screenshot")
    nothing_in(tmp_path, keep=("folder",))
    nothing_in(tmp_path / "folder")


@pytest.mark.parametrize("size, match", [
    ("big", "WIDTHxHEIGHT"), ("800", "WIDTHxHEIGHT"), ("800x", "WIDTHxHEIGHT"), ("1.5x2", "WIDTHxHEIGHT"),
    ("0x600", "from 1 to 8192"), ("800x-600", "from 1 to 8192"), ("8193x100", "from 1 to 8192"),
])
def test_12_view_screenshot_size_is_checked_first(model_dir, tmp_path, size, match):
    user_error(["view", model_dir, "-o", tmp_path / "v.html", "--screenshot", tmp_path / "s.png", "--size", size,
                "--no-panel"], match=match)
    nothing_in(tmp_path)


@pytest.mark.parametrize("opts", [["--size", "800x600"], ["--no-panel"]])
def test_12_view_size_and_panel_need_a_screenshot(model_dir, tmp_path, opts):
    user_error(["view", model_dir, "-o", tmp_path / "v.html", *opts], match="no --screenshot given")
    nothing_in(tmp_path)


def test_12_view_size_parses_width_by_height():
    from anatoface.cli.view import parse_size

    assert parse_size("1920x1080") == (1920, 1080) and parse_size(" 8192 X 1 ") == (8192, 1)


# ---------------------------------------------------------------- 13: batch


def _closed_port() -> int:
    with socket.socket() as s:  # a port nobody listens on (bound, then released)
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("opts, match", [
    (["--scheduler", "bogus"], "--scheduler"),
    (["--scheduler", "tcp://"], "--scheduler"),
    (["--scheduler", "http://host:8786"], "--scheduler"),
    (["--scheduler", "tcp://127.0.0.1:99999"], "--scheduler"),
    (["--scheduler", "tcp://127.0.0.1:{port}"], None),
    (["--units", "inch"], "--units"),
    (["--workers", "0"], "--workers"),
    (["--workers", "-2", "--scheduler", "serial"], "--workers"),
])
def test_13_batch_options_before_the_output_folder(textured_scan, tmp_path, opts, match):
    scan, _, _ = textured_scan
    opts = [o.format(port=_closed_port()) for o in opts]
    r = user_error(["batch", scan, "-o", tmp_path / "b", "--no-pictures", *opts], match=match)
    if match is None:  # unreachable scheduler (or no Dask at all): named, not a timeout traceback
        assert "cannot reach the Dask scheduler" in r.stderr or "Dask is not installed" in r.stderr
    nothing_in(tmp_path)
