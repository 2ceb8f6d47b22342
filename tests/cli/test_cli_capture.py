"""``anatoface capture`` end to end, and ``animate --activations`` replaying what it captured."""

from __future__ import annotations

import json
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


def _bundle(v, f, ms) -> ModelBundle:
    return ModelBundle(skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)), status=np.ones(len(v), np.int8),
                       skull_vertices=v + [0, 0, -6.0], skull_faces=f, muscles=ms.to_dict())


@pytest.fixture()
def models(tmp_path):
    """A neutral sheet model with a muscle pair and that model posed (zygomaticus_major_R 0.6), moved rigidly."""
    from anatoface.animate import Animator

    v, f = grid_sheet(25, 2.0)
    ms = sheet_muscles(v, f)
    _bundle(v, f, ms).save(tmp_path / "neutral" / "model.npz")
    posed = Animator(v, f, ms, v + [0, 0, -6.0], f).pose({"zygomaticus_major_R": 0.6})
    c, s = np.cos(0.1), np.sin(0.1)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    _bundle(posed @ R.T + [3.0, 1.0, -2.0], f, ms).save(tmp_path / "smile" / "model.npz")
    return tmp_path / "neutral", tmp_path / "smile", posed


def test_capture_writes_activations_that_animate_replays(models, tmp_path):
    neutral, smile, posed = models
    out = tmp_path / "cap"
    r = runner.invoke(app, ["capture", str(neutral), str(smile), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "controls active" in r.output and "of the expression reproduced" in r.output
    doc = json.loads((out / "capture.json").read_text())
    assert doc["activations"]["zygomaticus_major_R"] == pytest.approx(0.6, abs=0.03)
    assert doc["activations"]["zygomaticus_major_L"] == pytest.approx(0.0, abs=0.03)
    assert list(doc["active"]) == ["zygomaticus_major_R"]
    assert doc["explained"] > 0.95 and doc["residual_rms_mm"] < 0.1
    assert (out / "capture.ply").stat().st_size > 0
    assert (out / "capture.png").read_bytes()[:4] == b"\x89PNG"
    # replayed on the neutral model (retargeting onto itself) gives the expression back
    rep = tmp_path / "replay"
    r = runner.invoke(app, ["animate", str(neutral), "--activations", str(out / "capture.json"), "--frames", "2",
                            "-o", str(rep)])
    assert r.exit_code == 0, r.output
    from anatoface.io import read_scan

    got = read_scan(rep / "capture.ply").vertices
    assert np.abs(got - posed).max() < 0.2


def test_animate_reads_a_plain_activations_object(models, tmp_path):
    neutral, _, posed = models
    f = tmp_path / "acts.json"
    f.write_text(json.dumps({"zygomaticus_major_R": 0.6}))
    r = runner.invoke(app, ["animate", str(neutral), "--activations", str(f), "--frames", "2", "-o",
                            str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    from anatoface.io import read_scan

    assert np.abs(read_scan(tmp_path / "o" / "acts.ply").vertices - posed).max() < 1e-6


@pytest.mark.parametrize("content, msg", [
    ("{nope", "not a JSON activations file"),
    ("[1, 2]", "object of control names"),
    ('{"activations": {}}', "object of control names"),
    ('{"zygomaticus_major_R": 1.5}', "level from 0 to 1"),
    ('{"zygomaticus_major_R": "high"}', "level from 0 to 1"),
])
def test_animate_refuses_bad_activation_files(models, tmp_path, content, msg):
    f = tmp_path / "bad.json"
    f.write_text(content)
    r = runner.invoke(app, ["animate", str(models[0]), "--activations", str(f), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    assert msg in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_animate_refuses_an_activations_file_of_another_model(models, tmp_path, caplog):
    import logging

    f = tmp_path / "other.json"
    f.write_text(json.dumps({"activations": {"orbicularis_oris": 0.5, "zygomaticus_major_R": 0.0}}))
    r = runner.invoke(app, ["animate", str(models[0]), "--activations", str(f), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    assert "none of its active controls" in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
    # some known, some not: posed with the known ones, the others named in a warning
    f.write_text(json.dumps({"orbicularis_oris": 0.5, "zygomaticus_major_R": 0.6}))
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        r = runner.invoke(app, ["animate", str(models[0]), "--activations", str(f), "--frames", "2", "-o",
                                str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert any("orbicularis_oris" in m.getMessage() and "left out" in m.getMessage() for m in caplog.records)


def test_capture_refuses_bad_input(models, tmp_path):
    neutral, smile, _ = models
    out = tmp_path / "cap"
    for args, msg in (([str(neutral), str(tmp_path / "none")], "no model"),
                      ([str(tmp_path / "none"), str(smile)], "no model"),
                      ([str(neutral), str(smile), "--name", ".x"], "--name"),
                      ([str(neutral), str(smile), "--iterations", "-1"], "iterations"),
                      ([str(neutral), str(smile), "--tangential-weight", "2"], "tangential_weight")):
        r = runner.invoke(app, ["capture", *args, "-o", str(out)])
        assert r.exit_code == 2, r.output
        assert msg in r.output and len(r.output.strip().splitlines()) == 1
    # another topology
    v, f = grid_sheet(5, 2.0)
    ModelBundle(skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)),
                status=np.ones(len(v), np.int8)).save(tmp_path / "other" / "model.npz")
    r = runner.invoke(app, ["capture", str(neutral), str(tmp_path / "other"), "-o", str(out)])
    assert r.exit_code == 2 and "topology" in r.output
    assert not out.exists()


def test_database_poses_every_subject_with_a_captured_expression(models, tmp_path):
    import csv

    neutral, smile, posed = models
    r = runner.invoke(app, ["capture", str(neutral), str(smile), "-o", str(tmp_path / "cap"), "--name", "grin"])
    assert r.exit_code == 0, r.output
    other = tmp_path / "other"
    b = ModelBundle.load(neutral)
    b.replace(skin_vertices=b.skin_vertices * [1.1, 0.95, 1.0], skull_vertices=b.skull_vertices * [1.1, 0.95, 1.0]
              ).save(other / "model.npz")
    out = tmp_path / "db"
    r = runner.invoke(app, ["database", str(neutral), str(other), "-o", str(out), "--expressions", "neutral",
                            "--intensities", "1.0", "--captured", str(tmp_path / "cap" / "grin.json")])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(open(out / "labels.csv")))
    assert {(row["subject"], row["expression"]) for row in rows} == {
        ("neutral", "neutral"), ("neutral", "grin"), ("other", "neutral"), ("other", "grin")}
    from anatoface.io import read_scan

    grin = [row for row in rows if row["subject"] == "neutral" and row["expression"] == "grin"][0]
    assert np.abs(read_scan(out / grin["file"]).vertices - posed).max() < 0.2  # the captured expression
    other_grin = [row for row in rows if row["subject"] == "other" and row["expression"] == "grin"][0]
    moved = read_scan(out / other_grin["file"]).vertices - b.skin_vertices * [1.1, 0.95, 1.0]
    assert np.linalg.norm(moved, axis=1).max() > 1.0  # retargeted: the other face makes it too
    meta = json.loads((out / "database.json").read_text())
    assert "zygomaticus_major_R" in meta["params"]["captured"]["grin"]
    # a clash with a preset's name is refused
    f = tmp_path / "happiness.json"
    f.write_text(json.dumps({"zygomaticus_major_R": 0.5}))
    r = runner.invoke(app, ["database", str(neutral), "-o", str(tmp_path / "db2"), "--expressions", "happiness",
                            "--captured", str(f)])
    assert r.exit_code == 2 and "differ from the presets" in r.output
    f = tmp_path / "alien.json"
    f.write_text(json.dumps({"orbicularis_oris": 0.5}))
    r = runner.invoke(app, ["database", str(neutral), "-o", str(tmp_path / "db3"), "--captured", str(f)])
    assert r.exit_code == 2 and "none of its active controls" in r.output
    assert not (tmp_path / "db3").exists()
