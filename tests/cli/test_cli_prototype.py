"""End-to-end tests of ``anatoface prototype info`` and ``anatoface prototype export``."""

import json

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from anatoface.cli import _register, app
from anatoface.io import read_scan
from anatoface.prototype import LANDMARK_NAMES

_register()
runner = CliRunner()


def test_info_json(prototype):
    r = runner.invoke(app, ["prototype", "info", "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    assert info["skin"] == {"vertices": 11248, "faces": 22288, "boundary_loops": 4}
    assert list(info["landmarks"]) == list(LANDMARK_NAMES)
    assert len(info["muscles"]["linear"]) >= 21 and len(info["muscles"]["sheet"]) >= 2
    assert len(info["muscles"]["sphincter"]) == 3
    rows = {r["name"]: r for r in info["tissue_depth"]}
    assert abs(rows["glabella"]["achieved_mm"] - 5.3) < 1.0


def test_info_tables():
    r = runner.invoke(app, ["prototype", "info"])
    assert r.exit_code == 0, r.output
    for word in ("skin", "skull", "landmarks", "pronasale", "zygomaticus_major_R", "tissue depth"):
        assert word in r.output


def test_export_writes_every_layer(tmp_path, prototype):
    out = tmp_path / "proto"
    r = runner.invoke(app, ["prototype", "export", "-o", str(out), "--dpi", "40"])
    assert r.exit_code == 0, r.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["ict_index.npy", "landmarks.json", "landmarks.mrk.json", "muscles.json", "prototype.png", "skin.ply", "skull.ply",
                     "tissue_depth.json"]
    skin = read_scan(out / "skin.ply")
    assert np.allclose(skin.vertices, prototype.skin.vertices) and np.array_equal(skin.faces, prototype.skin.faces)
    lms = json.loads((out / "landmarks.json").read_text())
    assert lms["pronasale"]["vertex"] == prototype.landmarks["pronasale"]
    assert np.allclose(lms["pronasale"]["xyz"], prototype.skin.vertices[prototype.landmarks["pronasale"]])
    assert np.array_equal(np.load(out / "ict_index.npy"), prototype.skin.ict_index)
    muscles = json.loads((out / "muscles.json").read_text())
    assert len(muscles["muscles"]) >= 24
    img = np.asarray(Image.open(out / "prototype.png"))
    assert img.ndim == 3 and img.std() > 10  # a real picture, not a blank canvas


def test_export_bad_output(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    r = runner.invoke(app, ["prototype", "export", "-o", str(f)])
    assert r.exit_code == 2, r.output
    assert "error" in r.output and "Traceback" not in r.output
    assert f.read_text() == "x"
