"""End-to-end tests of the application commands: texture, morph, stats, database, batch."""

import json

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from anatoface.cli import _register, app

_register()
runner = CliRunner()


def test_texture_transfer_reproduces_scan_texture(model_dir, tmp_path, prototype):
    out = tmp_path / "tex.png"
    r = runner.invoke(app, ["texture", str(model_dir), "-o", str(out), "--height", "128"])
    assert r.exit_code == 0, r.output
    img = np.asarray(Image.open(out))
    assert img.shape == (128, 256, 3)
    # the scan texture is a ramp over u (red) and v (green); the atlas is that same ramp
    u = (np.arange(256) + 0.5) / 256
    red = img[..., 0].astype(float)
    covered = img.sum(axis=2) > 0
    cols = np.where(covered.any(0))[0]
    assert np.corrcoef(u[cols], red[:, cols].mean(0))[0, 1] > 0.95


def test_stats_and_morph(model_dir, tmp_path):
    out = tmp_path / "shape.npz"
    r = runner.invoke(app, ["stats", str(model_dir), str(model_dir), "-o", str(out)])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    assert info["faces"] == 2 and np.load(out)["mean"].shape == (11248, 3)
    glb = tmp_path / "m.glb"
    r = runner.invoke(app, ["morph", str(model_dir), str(model_dir), "-o", str(glb), "--frames", "5"])
    assert r.exit_code == 0, r.output
    assert glb.is_file() and glb.with_suffix(".ply").is_file()


def test_app_commands_bad_input(tmp_path):
    for args in (["texture", str(tmp_path / "nope"), "-o", str(tmp_path / "t.png")],
                 ["stats", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(tmp_path / "s.npz")],
                 ["morph", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(tmp_path / "m.glb")],
                 ["batch", str(tmp_path / "missing.obj")]):
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert "error" in r.output and "Traceback" not in r.output
