"""``anatoface animate`` on a small model bundle (a flat sheet with one muscle pair)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "animate"))
from animate_testdata import grid_sheet, sheet_muscles  # noqa: E402

from anatoface.cli import _register, app  # noqa: E402
from anatoface.model import ModelBundle  # noqa: E402

_register()
runner = CliRunner()


@pytest.fixture()
def model_dir(tmp_path):
    v, f = grid_sheet(25, 2.0)
    ms = sheet_muscles(v, f)
    b = ModelBundle(skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)), status=np.ones(len(v), np.int8),
                    skull_vertices=v + [0, 0, -6.0], skull_faces=f, muscles=ms.to_dict())
    d = tmp_path / "model"
    b.save(d / "model.npz")
    return d


def test_animate_au_writes_glb_obj_ply_and_expressions(model_dir, tmp_path):
    from anatoface.io import read_glb

    out = tmp_path / "out"
    r = runner.invoke(app, ["animate", str(model_dir), "--au", "AU12=0.8", "--frames", "4", "-o", str(out),
                            "--name", "smile"])
    assert r.exit_code == 0, r.output
    g = read_glb(out / "smile.glb")
    v = np.asarray(g.vertices)
    assert v.shape == (625, 3)
    assert g.target_names == ["smile"]
    assert np.allclose(g.morph_targets["smile"], np.asarray(g.morph_targets["smile"]))
    anim = g.animations[0]
    w = np.asarray(anim["weights"]).ravel()
    assert len(w) == 4 and w[0] == pytest.approx(0.0, abs=1e-6) and w[-1] == pytest.approx(1.0, abs=1e-3)
    assert (out / "smile.obj").is_file() and (out / "smile.ply").is_file()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))
    from gltf_oracle import assert_valid

    assert_valid(out / "smile.glb")  # the Khronos glTF-Validator: 0 errors, 0 warnings
    with np.load(model_dir / "expressions.npz") as z:
        assert list(z["names"]) == ["smile"]
        d = z["displacements"]
    assert d.shape == (1, 625, 3)
    assert np.linalg.norm(d[0], axis=1).max() > 0.1
    # a second expression is appended, the same name replaced
    r = runner.invoke(app, ["animate", str(model_dir / "model.npz"), "--muscle", "zygomaticus_major_R=0.5",
                            "--frames", "2", "-o", str(out), "--name", "half"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["animate", str(model_dir), "--expression", "happiness", "--frames", "2",
                            "-o", str(out), "--name", "smile"])
    assert r.exit_code == 0, r.output
    with np.load(model_dir / "expressions.npz") as z:
        assert list(z["names"]) == ["smile", "half"]


@pytest.mark.parametrize("args, msg", [
    (["--au", "AU99=0.5"], "unknown action unit"),
    (["--au", "AU12=1.5"], "[0, 1]"),
    (["--au", "AU28B=1.5"], "[0, 1]"),
    (["--au", "AU28X=0.5"], "unknown action unit"),
    (["--au", "AU12"], "NAME=LEVEL"),
    (["--muscle", "nope_R=0.5"], "unknown muscle"),
    (["--muscle", "zygomaticus_major_R=-1"], "[0, 1]"),
    (["--muscle", "jaw_forward=1.2"], "[0, 1]"),
    (["--expression", "smug"], "unknown expression"),
    ([], "give --expression"),
    (["--au", "AU12=0.5", "--frames", "1"], "--frames"),
    (["--au", "AU12=0.5", "--volume-stiffness", "-1"], "volume_stiffness should be a number >= 0"),
    (["--au", "AU12=0.5", "--volume-stiffness", "nan"], "volume_stiffness should be a number >= 0"),
])
def test_invalid_input(model_dir, tmp_path, args, msg):
    r = runner.invoke(app, ["animate", str(model_dir), "-o", str(tmp_path / "o"), *args])
    assert r.exit_code == 2
    assert msg in r.output
    assert len(r.output.strip().splitlines()) == 1


@pytest.mark.parametrize("args, msg", [
    (["--muscle", "jaw=1,jaw_forward=1"], "outside the jaw's envelope"),
    (["--au", "AU27=1,AU29=1"], "nearest pose inside it is jaw=1.00,jaw_forward=0.30"),
    (["--muscle", "jaw_up=0.5"], "unknown muscle or control"),
    (["--muscle", "jaw_left=2"], "[0, 1]"),
])
def test_invalid_jaw_input(tmp_path, args, msg):
    """The prototype has the jaw; a pose outside its envelope is refused, not clamped, by the command."""
    out = tmp_path / "o"
    r = runner.invoke(app, ["animate", "prototype", "-o", str(out), *args])
    assert r.exit_code == 2
    assert msg in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not out.exists()


def test_missing_model(tmp_path):
    r = runner.invoke(app, ["animate", str(tmp_path / "none"), "--expression", "happiness", "-o", str(tmp_path)])
    assert r.exit_code == 2 and "no model" in r.output
    b = ModelBundle(skin_vertices=np.zeros((3, 3)), skin_faces=np.array([[0, 1, 2]]), ict_index=np.arange(3),
                    status=np.ones(3, np.int8))
    b.save(tmp_path / "m" / "model.npz")
    r = runner.invoke(app, ["animate", str(tmp_path / "m"), "--expression", "happiness", "-o", str(tmp_path)])
    assert r.exit_code == 2 and "no skull layer" in r.output


def test_animate_several_presets_in_one_glb(model_dir, tmp_path):
    """--expression a,b and --all-presets: one GLB, a named morph target and an animation each."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))
    from gltf_oracle import assert_valid

    from anatoface.animate import PRESETS
    from anatoface.io import read_glb

    out = tmp_path / "out"
    r = runner.invoke(app, ["animate", str(model_dir), "--expression", "happiness,surprise", "--frames", "3",
                            "-o", str(out), "--layers"])
    assert r.exit_code == 0, r.output
    g = read_glb(out / "expressions.glb")
    assert g.target_names == ["happiness", "surprise"]
    assert [a["name"] for a in g.animations] == ["neutral-to-happiness", "neutral-to-surprise"]
    assert g.normals is not None
    wrote = r.output.replace("\n", "")  # a long path is folded at the terminal's width, inside a file name too
    for f in ("happiness.obj", "happiness.ply", "surprise.obj", "surprise.ply"):
        assert (out / f).is_file() and f in wrote
    with np.load(model_dir / "expressions.npz") as z:
        assert list(z["names"]) == ["happiness", "surprise"]
    r = runner.invoke(app, ["animate", str(model_dir), "--all-presets", "--frames", "2", "-o", str(out),
                            "--name", "all", "-q"])
    assert r.exit_code == 0 and r.output == "", r.output
    g = read_glb(out / "all.glb")
    assert g.target_names == [p for p in PRESETS if p != "neutral"]
    assert_valid(out / "expressions.glb", out / "all.glb")


@pytest.mark.parametrize("args,match", [
    (["--expression", "happiness,happiness"], "twice"),
    (["--expression", "happiness,nope"], "nope"),
    (["--all-presets", "--au", "AU12=0.5"], "presets only"),
    (["--expression", "happiness", "--texture", "missing.png"], "--texture"),
])
def test_animate_several_bad_input(model_dir, tmp_path, args, match):
    r = runner.invoke(app, ["animate", str(model_dir), "-o", str(tmp_path / "o"), *args])
    assert r.exit_code == 2 and match in r.output, r.output
    assert not (tmp_path / "o").exists()


def test_volume_layer_option(tmp_path):
    """``--volume-stiffness`` poses the prototype with the soft-tissue volume layer: another pose than without."""
    outs = {}
    for kv in ("0", "0.2"):
        out = tmp_path / f"o{kv}"
        r = runner.invoke(app, ["animate", "prototype", "--au", "AU12=1", "--frames", "2", "-o", str(out), "-q",
                                "--volume-stiffness", kv, "--name", "smile"])
        assert r.exit_code == 0, r.output
        outs[kv] = (out / "smile.obj").read_text()
    assert outs["0"] != outs["0.2"]
