"""End-to-end tests of the application commands: texture, morph, stats, database, batch."""

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from anatoface.cli import _register, app
from anatoface.model import ModelBundle

_register()
runner = CliRunner()


def test_texture_transfer_reproduces_scan_texture(model_dir, tmp_path, prototype, textured_scan):
    out = tmp_path / "tex.png"
    r = runner.invoke(app, ["texture", str(model_dir), "--scan", str(textured_scan[0]), "-o", str(out),
                            "--height", "128"])
    assert r.exit_code == 0, r.output
    img = np.asarray(Image.open(out))
    assert img.shape == (128, 256, 3)
    # the scan texture is a ramp over u (red) and v (green); the atlas is that same ramp
    u = (np.arange(256) + 0.5) / 256
    red = img[..., 0].astype(float)
    covered = img.sum(axis=2) > 0
    cols = np.where(covered.any(0))[0]
    assert np.corrcoef(u[cols], red[:, cols].mean(0))[0, 1] > 0.95


@pytest.mark.parametrize("as_cloud", [False, True])
def test_texture_from_vertex_colours(model_dir, textured_scan, tmp_path, prototype, as_cloud):
    """A scan with colours per vertex (a coloured mesh, or a coloured point cloud) gives the same atlas."""
    from anatoface.io import write_ply

    v = prototype.skin.vertices * 1.03 + np.array([2.0, -1.0, 3.0])  # textured_scan's geometry
    # each vertex coloured by its prototype UV, as the textured scan's ramp colours it (red = u / 2)
    uv = np.zeros((len(v), 2))
    uv[prototype.skin.faces.ravel()] = prototype.skin.corner_uv.reshape(-1, 2)
    colours = np.stack([uv[:, 0] / 2.0, 1.0 - uv[:, 1], np.full(len(v), 0.5)], axis=1)
    scan = tmp_path / "coloured.ply"
    write_ply(scan, v, None if as_cloud else prototype.skin.faces, colors=colours)
    out = tmp_path / "tex.png"
    r = runner.invoke(app, ["texture", str(model_dir), "--scan", str(scan), "-o", str(out), "--height", "128"])
    assert r.exit_code == 0, r.output
    assert "vertex colours" in r.output
    img = np.asarray(Image.open(out))
    u = (np.arange(256) + 0.5) / 256
    covered = img.sum(axis=2) > 0
    cols = np.where(covered.any(0))[0]
    assert np.corrcoef(u[cols], img[..., 0].astype(float)[:, cols].mean(0))[0, 1] > 0.95


def test_texture_refuses_a_scan_without_texture_or_colours(model_dir, textured_scan, tmp_path, prototype):
    from anatoface.io import write_ply

    scan = tmp_path / "plain.ply"
    write_ply(scan, prototype.skin.vertices, prototype.skin.faces)
    r = runner.invoke(app, ["texture", str(model_dir), "--scan", str(scan), "-o", str(tmp_path / "t.png")])
    assert r.exit_code == 2 and "no vertex colours" in r.output
    assert not (tmp_path / "t.png").exists()


def test_stats_and_morph(model_dir, tmp_path):
    out = tmp_path / "shape.npz"
    b = ModelBundle.load(model_dir)  # a second, wider face (the same model twice is refused)
    b.replace(skin_vertices=b.skin_vertices * [1.05, 1.0, 0.97]).save(tmp_path / "wide" / "model.npz")
    r = runner.invoke(app, ["stats", str(model_dir), str(tmp_path / "wide"), "-o", str(out)])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    assert info["faces"] == 2 and np.load(out)["mean"].shape == (11248, 3)
    glb = tmp_path / "m.glb"
    r = runner.invoke(app, ["morph", str(model_dir), str(model_dir), "-o", str(glb), "--frames", "5"])
    assert r.exit_code == 0, r.output
    assert glb.is_file() and glb.with_suffix(".ply").is_file()
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))
    from gltf_oracle import assert_valid

    assert_valid(glb)  # the Khronos glTF-Validator: 0 errors, 0 warnings
    vtk = tmp_path / "m.vtk"  # for 3D Slicer
    r = runner.invoke(app, ["morph", str(model_dir), str(model_dir), "-o", str(vtk)])
    assert r.exit_code == 0, r.output
    from anatoface.io import read_scan

    assert np.allclose(read_scan(vtk).vertices, ModelBundle.load(model_dir).skin_vertices)


def _other_topology(model_dir, folder):
    """The reconstruction cut to its first 9,000 vertices (a model of another prototype), and one with
    the prototype's counts but its triangles in another order."""
    b = ModelBundle.load(model_dir)
    n = 9000
    keep = (b.skin_faces < n).all(axis=1)
    small = b.replace(skin_vertices=b.skin_vertices[:n], skin_faces=b.skin_faces[keep], ict_index=b.ict_index[:n],
                      status=b.status[:n], prototype_vertices=None, skin_uv=None, muscles=None,
                      skull_vertices=None, skull_faces=None, report={})
    small.save(folder / "small" / "model.npz")
    b.replace(skin_faces=b.skin_faces[::-1].copy()).save(folder / "shuffled" / "model.npz")
    return folder / "small", folder / "shuffled"


def test_models_of_another_topology_are_refused(model_dir, tmp_path, textured_scan):
    """texture, stats and morph refuse a model that is not in the prototype's (or the other model's) topology."""
    small, shuffled = _other_topology(model_dir, tmp_path)
    scan = str(textured_scan[0])
    for args, words in (
        (["texture", str(small), "--scan", scan, "-o", str(tmp_path / "t.png")], "9,000 vertices, 17,585 triangles"),
        (["texture", str(shuffled), "--scan", scan, "-o", str(tmp_path / "t.png")], "but other triangles"),
        (["stats", str(model_dir), str(small), "-o", str(tmp_path / "s.npz")], "stats needs"),
        (["stats", str(model_dir), str(shuffled), "-o", str(tmp_path / "s.npz")], "but other triangles"),
        (["morph", str(model_dir), str(small), "-o", str(tmp_path / "m.ply")], "morph needs"),
        (["morph", str(model_dir), str(shuffled), "-o", str(tmp_path / "m.ply")], "but other triangles"),
    ):
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert words in r.output and "Traceback" not in r.output, (args, r.output)
        assert not any((tmp_path / n).exists() for n in ("t.png", "s.npz", "m.ply"))


def test_morph_refuses_different_muscle_sets(model_dir):
    """Bundles whose muscle lists differ are not paired muscle by muscle (they used to be cut to the shorter)."""
    from anatoface.apps.morph import morph_bundles
    from anatoface.errors import InputError

    b = ModelBundle.load(model_dir)
    fewer = b.replace(muscles={**b.muscles, "muscles": b.muscles["muscles"][:-1]})
    n = len(b.muscles["muscles"])
    with pytest.raises(InputError, match=rf"muscles\.muscles has {n} and {n - 1} entries"):
        morph_bundles(b, fewer, 0.5)
    renamed = [dict(m) for m in b.muscles["muscles"]]
    renamed[0]["name"] = "other_R"
    with pytest.raises(InputError, match=r"muscles\.muscles\[0\]\.name is"):
        morph_bundles(b, b.replace(muscles={**b.muscles, "muscles": renamed}), 0.5)
    mid = morph_bundles(b, b, 0.5).muscles["muscles"]
    assert [m["name"] for m in mid] == [m["name"] for m in b.muscles["muscles"]]
    assert np.allclose(mid[0]["fibre"]["attachment"], b.muscles["muscles"][0]["fibre"]["attachment"])



def test_stats_analyses_the_face_by_default_and_other_regions_on_request(model_dir, tmp_path, prototype):
    b = ModelBundle.load(model_dir)
    wide = b.skin_vertices * [1.05, 1.0, 0.97]
    # a second face that differs from the first on the face, with the back of the head pushed far off as well
    # (an interpolated region that a fit got wrong): the face model does not see it
    junk = wide.copy()
    junk[~prototype.skin.face_region] += [0.0, 0.0, 30.0]
    b.replace(skin_vertices=junk).save(tmp_path / "junk" / "model.npz")
    b.replace(skin_vertices=wide).save(tmp_path / "wide" / "model.npz")
    outs = {}
    for name, extra in (("face", []), ("head", ["--region", "head"]), ("jaw", ["--region", "face-above-jaw"]),
                        ("seen", ["--observed-only"])):
        out = tmp_path / f"{name}.npz"
        r = runner.invoke(app, ["stats", str(model_dir), str(tmp_path / "junk"), "-o", str(out), *extra])
        assert r.exit_code == 0, r.output
        outs[name] = (json.loads(r.stdout), np.load(out))
    info, z = outs["face"]
    face = prototype.skin.face_region
    assert info["region"] == "face" and info["vertices"] == int(face.sum())
    assert np.array_equal(z["region"], face) and z["mean"].shape == (len(face), 3)  # a whole skin: a template
    assert np.abs(z["modes"][:, ~face]).max() == 0.0
    # the same analysis of the face as with the clean second face: the back of the head does not count
    r = runner.invoke(app, ["stats", str(model_dir), str(tmp_path / "wide"), "-o", str(tmp_path / "w.npz")])
    assert r.exit_code == 0, r.output
    assert np.allclose(np.load(tmp_path / "w.npz")["stdev"], z["stdev"])
    # the whole head sees the junk as variation
    assert outs["head"][0]["vertices"] == len(face) and outs["head"][1]["stdev"][0] > 2 * z["stdev"][0]
    assert outs["jaw"][0]["vertices"] < info["vertices"]
    seen = face & (b.status > 0)
    assert outs["seen"][0]["observed_only"] and outs["seen"][0]["vertices"] == int(seen.sum())
    r = runner.invoke(app, ["stats", str(model_dir), str(tmp_path / "wide"), "-o", str(tmp_path / "x.npz"),
                            "--region", "nose"])
    assert r.exit_code == 2 and "--region must be one of face, face-above-jaw, head" in r.output
    assert not (tmp_path / "x.npz").exists()
    # a model whose fit found no data: nothing is observed in every model
    b.replace(skin_vertices=wide, status=np.zeros_like(b.status)).save(tmp_path / "blind" / "model.npz")
    r = runner.invoke(app, ["stats", str(model_dir), str(tmp_path / "blind"), "-o", str(tmp_path / "x.npz"),
                            "--observed-only"])
    assert r.exit_code == 2 and "--observed-only: only 0 of the" in r.output
    assert not (tmp_path / "x.npz").exists()

def test_stats_with_one_model_is_a_user_error(model_dir, tmp_path):
    r = runner.invoke(app, ["stats", str(model_dir), "-o", str(tmp_path / "s.npz")])
    assert r.exit_code == 2, r.output
    assert "two or more model folders" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "s.npz").exists()


def test_app_commands_bad_input(tmp_path):
    for args in (["texture", str(tmp_path / "nope"), "-o", str(tmp_path / "t.png")],
                 ["stats", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(tmp_path / "s.npz")],
                 ["morph", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(tmp_path / "m.glb")],
                 ["batch", str(tmp_path / "missing.obj")]):
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert "error" in r.output and "Traceback" not in r.output


def test_database_inter_and_intra_subject(model_dir, tmp_path):
    import csv

    out = tmp_path / "db"
    other = tmp_path / "other" / "face"  # a second subject of the same folder name
    b = ModelBundle.load(model_dir)
    b.replace(skin_vertices=b.skin_vertices * [1.05, 1.0, 0.97]).save(other / "model.npz")
    r = runner.invoke(app, ["database", str(model_dir), str(model_dir), "-o", str(out)])
    assert r.exit_code == 2 and "same model" in r.output  # one subject twice is refused
    r = runner.invoke(app, ["database", str(model_dir), str(other), "-o", str(out), "--expressions",
                            "neutral,happiness", "--intensities", "1.0", "--poses", "1"])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(open(out / "labels.csv")))
    # 2 subjects (two folders of one name: the second gets a suffix) x (neutral + happiness) x 2 poses
    assert {row["expression"] for row in rows} == {"neutral", "happiness"}
    assert {row["subject"] for row in rows} == {"face", "face_2"} and len(rows) == 8
    assert all((out / row["file"]).is_file() for row in rows)
    from anatoface.io import read_scan

    neutral = read_scan(out / rows[0]["file"]).vertices
    happy = [row for row in rows if row["expression"] == "happiness" and float(row["yaw_deg"]) == 0.0][0]
    smile = read_scan(out / happy["file"]).vertices
    assert np.linalg.norm(smile - neutral, axis=1).max() > 2.0  # the muscles moved the face
    r = runner.invoke(app, ["database", str(model_dir), "-o", str(tmp_path / "x"), "--intensities", "2"])
    assert r.exit_code == 2 and "intensities" in r.output


def test_batch_command(textured_scan, tmp_path):
    scan, _, _ = textured_scan
    out = tmp_path / "batch"
    r = runner.invoke(app, ["batch", str(scan), "-o", str(out), "--scheduler", "serial", "--no-pictures"])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "batch.json").read_text())
    assert summary["ok"] == 1 and summary["results"][0]["report"]["scan_to_model_mm"]["median"] < 0.5
    assert (out / "face" / "model.npz").is_file()
    assert not any((out / "face" / n).exists() for n in ("preview.png", "anatomy.png", "view.html"))
    # refit from the first batch's result as the template; a bad template stops before any work
    again = tmp_path / "again"
    r = runner.invoke(app, ["batch", str(scan), "-o", str(again), "--scheduler", "serial", "--no-pictures",
                            "--template", str(out / "face")])
    assert r.exit_code == 0, r.output
    assert "template" in json.loads((again / "face" / "report.json").read_text())
    np.savez(tmp_path / "bad.npz", mean=np.zeros((10, 3)))
    r = runner.invoke(app, ["batch", str(scan), "-o", str(tmp_path / "never"), "--scheduler", "serial",
                            "--template", str(tmp_path / "bad.npz")])
    assert r.exit_code == 2 and "template" in r.output and not (tmp_path / "never").exists(), r.output


@pytest.mark.parametrize("bad", [["--theme", "neon"], ["--vmax", "0"], ["--vmax", "-1"], ["--vmax", "x"],
                                 ["--output-units", "ft"]])
def test_batch_picture_and_unit_options_are_checked_before_any_work(prototype, tmp_path, monkeypatch, bad):
    import anatoface.batch

    def no_work(*_a, **_k):
        raise AssertionError("the scans were planned before the options were checked")

    monkeypatch.setattr(anatoface.batch, "plan", no_work)
    (tmp_path / "face.ply").write_text("not read")
    r = runner.invoke(app, ["batch", str(tmp_path / "face.ply"), "-o", str(tmp_path / "o"), *bad])
    assert r.exit_code == 2 and r.output.startswith("error:") and bad[0] in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1 and not (tmp_path / "o").exists(), r.output


def test_batch_theme_vmax_and_output_units_reach_every_model_folder(prototype, tmp_path):
    """``batch --theme print --vmax 1.5 --units cm --output-units scan`` on a local Dask cluster (the
    jobs carry the options to the worker): each model folder's preview.png is the print theme's,
    drawn with the 1.5 mm scale (``preview --vmax 1.5`` redraws it pixel for pixel), and its
    skin.ply is in cm."""
    pytest.importorskip("dask.distributed")
    import meshio

    from anatoface.io import write_landmarks_json, write_ply

    s = prototype.skin
    scans = tmp_path / "scans"
    scans.mkdir()
    for k, shift in enumerate([(0.0, 0.0, 0.0), (1.0, -2.0, 0.5)]):
        v = (s.vertices + shift) / 10.0  # cm
        write_ply(scans / f"s{k}.ply", v, s.faces, units="cm")
        write_landmarks_json(scans / f"s{k}.json", {n: v[i] for n, i in prototype.landmarks.items()})
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[rest_shape]\nlevels = "coarse"\n[spring]\nmax_iterations = 3\n')
    out = tmp_path / "out"
    r = runner.invoke(app, ["batch", str(scans), "-o", str(out), "--workers", "1", "--config", str(cfg), "--units", "cm",
                            "--output-units", "scan", "--theme", "print", "--vmax", "1.5", "--no-detect"])
    assert r.exit_code == 0, r.output
    for k in range(2):
        folder = out / f"s{k}"
        b = ModelBundle.load(folder)
        assert b"comment UNITS=cm\n" in (folder / "skin.ply").read_bytes()[:400]
        np.testing.assert_allclose(meshio.read(folder / "skin.ply").points, b.skin_vertices / 10.0, atol=1e-9)
        assert json.loads((folder / "report.json").read_text())["units"]["mesh_files"] == "cm"
        shown = np.asarray(Image.open(folder / "preview.png").convert("RGB"))
        assert shown[2, 2].min() > 200, shown[2, 2]  # the print theme's light background
        for vmax, same in (("1.5", True), ("0.01", False)):
            again = tmp_path / f"again{k}_{vmax}.png"
            r = runner.invoke(app, ["preview", str(folder), "-o", str(again), "--theme", "print", "--vmax", vmax, "-q"])
            assert r.exit_code == 0, r.output
            assert np.array_equal(np.asarray(Image.open(again).convert("RGB")), shown) == same, vmax


def _nose_scan(prototype, tmp_path):
    """A folder with the prototype skin as ``nose.ply`` whose pronasale landmark lies 30 mm off it
    (a fit warning), and a quick fit config; returns (folder, config file)."""
    from anatoface.io import write_landmarks_json, write_ply

    s = prototype.skin
    scans = tmp_path / "scans"
    scans.mkdir()
    write_ply(scans / "nose.ply", s.vertices, s.faces)
    lms = {n: s.vertices[i].copy() for n, i in prototype.landmarks.items()}
    lms["pronasale"] = lms["pronasale"] + [0.0, 0.0, 30.0]
    write_landmarks_json(scans / "nose.json", lms)
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[rest_shape]\nlevels = "coarse"\n[spring]\nmax_iterations = 3\n')
    return scans, cfg


def test_batch_quiet_prints_only_the_failed_scans(prototype, tmp_path):
    """``batch -q``: no progress, notes, warnings or summary; a failed scan's line (an error) still shows."""
    scans, cfg = _nose_scan(prototype, tmp_path)  # its warning is one the quiet run does not print
    (scans / "broken.ply").write_bytes(b"ply\nformat nonsense\n")
    out = tmp_path / "out"
    r = runner.invoke(app, ["batch", str(scans), "-o", str(out), "--scheduler", "serial", "--no-pictures",
                            "--config", str(cfg), "-q"])
    assert r.exit_code == 1, r.output
    text = " ".join(r.output.split())  # the failure's line, as the terminal's width wraps it
    assert text.startswith("broken.ply: INVALID_INPUT: ") and "cannot read PLY file" in text, r.output
    assert not any(w in text for w in ("warning", "nose", "reconstructed", "batch.json")), r.output
    assert (out / "nose" / "model.npz").is_file()
    summary = json.loads((out / "batch.json").read_text())
    assert summary["ok"] == 1 and any("landmarks away" in w for row in summary["results"] for w in row["warnings"])
    # the good scan again: kept, and nothing printed; bad input is still its one error line
    r = runner.invoke(app, ["batch", str(scans / "nose.ply"), "-o", str(out), "--scheduler", "serial",
                            "--no-pictures", "--config", str(cfg), "--quiet"])
    assert r.exit_code == 0 and r.output.strip() == "", r.output
    r = runner.invoke(app, ["batch", str(scans), "-o", str(tmp_path / "never"), "--workers", "0", "-q"])
    assert r.exit_code == 2 and r.output.startswith("error:") and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "never").exists()


def test_batch_names_the_scan_of_each_warning(prototype, tmp_path):
    """A warning of one scan's fit is printed once, after that scan's name."""
    scans, cfg = _nose_scan(prototype, tmp_path)
    r = runner.invoke(app, ["batch", str(scans), "-o", str(tmp_path / "out"), "--scheduler", "serial",
                            "--no-pictures", "--config", str(cfg)])
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "warning: nose.ply: landmarks away from the scan data" in text
    assert text.count("landmarks away from the scan data") == 1
    row = json.loads((tmp_path / "out" / "batch.json").read_text())["results"][0]
    assert any("pronasale" in w for w in row["warnings"])


def test_batch_landmark_names_option(prototype, tmp_path):
    from anatoface.io import write_ply

    names = ["endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"]
    v = prototype.skin.vertices + [1.0, -2.0, 0.5]
    scans = tmp_path / "scans"
    scans.mkdir()
    write_ply(scans / "mm.ply", v, prototype.skin.faces)
    np.savetxt(scans / "mm.csv", v[[prototype.landmarks[n] for n in names]], delimiter=",", fmt="%.4f")
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[fit]\nlevels = "coarse"\nmax_iterations = 3\n')
    common = [str(scans), "--scheduler", "serial", "--no-pictures", "--config", str(cfg)]
    r = runner.invoke(app, ["batch", *common, "-o", str(tmp_path / "a")])
    assert r.exit_code == 1 and "does not name its 5 points" in r.output  # recorded, the batch goes on
    r = runner.invoke(app, ["batch", *common, "-o", str(tmp_path / "b"), "--landmark-names", ",".join(names)])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "b" / "batch.json").read_text())["ok"] == 1
    r = runner.invoke(app, ["batch", *common, "-o", str(tmp_path / "c"), "--landmark-names", " , "])
    assert r.exit_code == 2 and "needs comma-separated names" in r.output
    # a mixed folder: the names serve the bare CSV; a scan whose landmark file names its points keeps them
    from anatoface.io import write_landmarks_json

    write_ply(scans / "named.ply", v, prototype.skin.faces)
    write_landmarks_json(scans / "named.json", {n: v[prototype.landmarks[n]] for n in names[::-1]})
    r = runner.invoke(app, ["batch", *common, "-o", str(tmp_path / "d"), "--landmark-names", ",".join(names)])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "d" / "batch.json").read_text())["ok"] == 2
    (scans / "mm.csv").unlink()
    (scans / "mm.ply").unlink()
    r = runner.invoke(app, ["batch", *common, "-o", str(tmp_path / "e"), "--landmark-names", ",".join(names)])
    assert r.exit_code == 2 and "no scan here has one" in r.output
    assert not (tmp_path / "e").exists()


def test_measure_prints_and_writes_the_table(model_dir, tmp_path, prototype):
    import csv

    from anatoface.apps.anthropometry import labels

    b = ModelBundle.load(model_dir)
    big = tmp_path / "big"
    unseen = b.status.copy()
    unseen[prototype.landmarks["zygion_R"]] = 0  # no scan data at one landmark
    b.replace(skin_vertices=b.skin_vertices * 1.1, status=unseen).save(big / "model.npz")
    out = tmp_path / "m.csv"
    r = runner.invoke(app, ["measure", str(model_dir), str(big), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "intercanthal width (en–en), mm" in r.output and "no scan data at zygion_R" in r.output
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert [row["model"] for row in rows] == [str(model_dir), str(big)]
    assert list(rows[0])[1:-1] == list(labels())
    assert float(rows[1]["en_en"]) == pytest.approx(1.1 * float(rows[0]["en_en"]), rel=1e-3)
    assert float(rows[1]["nasal_index"]) == pytest.approx(float(rows[0]["nasal_index"]), rel=1e-3)
    assert "zygion_R" in rows[1]["unobserved_landmarks"].split(";")


def test_measure_bad_input(model_dir, tmp_path):
    small, _ = _other_topology(model_dir, tmp_path)
    for args, words in ((["measure", str(tmp_path / "nope")], "error"),
                        (["measure", str(model_dir), "-o", str(tmp_path / "m.txt")], "written as .csv"),
                        (["measure", str(model_dir), str(model_dir)], "measure each model once"),
                        (["measure", str(small), "-o", str(tmp_path / "m.csv")], "measure needs")):
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert words in r.output and "Traceback" not in r.output, (args, r.output)
    assert not (tmp_path / "m.csv").exists()


@pytest.mark.parametrize("fmt", ["ply", "obj", "vtk"])
def test_export_writes_every_layer_for_other_tools(model_dir, tmp_path, prototype, fmt):
    """``anatoface export`` writes skin, skull, muscles and landmarks that read back as the model's."""
    from anatoface.io import load_landmarks_for_fit, read_landmarks, read_scan

    out = tmp_path / "layers"
    r = runner.invoke(app, ["export", str(model_dir), "-o", str(out), "--format", fmt])
    assert r.exit_code == 0, r.output
    b = ModelBundle.load(model_dir)
    stem = b.meta["name"]  # the point lists are named after the model, so cohorts can share a folder
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"skin.{fmt}", f"skull.{fmt}", "muscles.json", "landmarks.json", f"{stem}.mrk.json", f"{stem}.fcsv",
         f"{stem}.pp", "ibug68.pts", "ibug68.json"])
    assert all(f"{stem}{ext}" in r.output for ext in (".mrk.json", ".fcsv", ".pp"))
    skin = read_scan(out / f"skin.{fmt}")
    np.testing.assert_allclose(skin.vertices, b.skin_vertices, atol=1e-9)
    np.testing.assert_array_equal(skin.faces, b.skin_faces)
    np.testing.assert_allclose(read_scan(out / f"skull.{fmt}").vertices, b.skull_vertices, atol=1e-9)
    assert json.loads((out / "muscles.json").read_text()) == json.loads(json.dumps(b.muscles))
    lms = load_landmarks_for_fit(out / "landmarks.json")
    assert len(lms) == 23
    assert all(np.allclose(lms[n], b.skin_vertices[i]) for n, i in prototype.landmarks.items())
    for ext in (".mrk.json", ".fcsv", ".pp"):
        pts = read_landmarks(out / f"{stem}{ext}", space=skin.space)
        assert list(pts) == list(lms) and all(np.allclose(pts[n], lms[n]) for n in lms), ext
    from anatoface.prototype.ibug68 import ibug68_indices

    ibug = read_landmarks(out / "ibug68.pts", units="mm")  # the iBUG-68 set, in iBUG order
    assert list(ibug) == [f"ibug_{i:02d}" for i in range(68)]
    np.testing.assert_allclose(np.stack(list(ibug.values())), b.skin_vertices[ibug68_indices()], atol=1e-9)
    assert len(load_landmarks_for_fit(out / "ibug68.pts", units="mm")) == 12  # mapped to prototype names
    # again into the same folder: an earlier export is replaced; a folder of other files is not
    assert runner.invoke(app, ["export", str(model_dir), "-o", str(out), "--format", fmt]).exit_code == 0
    (out / "notes.txt").write_text("mine")
    r = runner.invoke(app, ["export", str(model_dir), "-o", str(out)])
    assert r.exit_code == 2 and "notes.txt" in r.output


def test_export_bad_options(model_dir, tmp_path):
    r = runner.invoke(app, ["export", str(model_dir), "-o", str(tmp_path / "x"), "--format", "stl"])
    assert r.exit_code == 2 and "--format should be one of ply, obj, vtk" in r.output
    r = runner.invoke(app, ["export", str(tmp_path / "missing"), "-o", str(tmp_path / "y")])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1
    Image.new("RGB", (8, 4)).save(tmp_path / "atlas.png")
    for fmt in ("ply", "vtk"):  # a format that cannot hold what was asked: a texture
        r = runner.invoke(app, ["export", str(model_dir), "-o", str(tmp_path / "x"), "--format", fmt,
                                "--texture", str(tmp_path / "atlas.png")])
        assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
        assert r.output.startswith("error:") and f"--format {fmt} cannot hold a texture" in r.output, r.output
    r = runner.invoke(app, ["export", str(model_dir), "-o", str(tmp_path / "x"), "--format", "glb",
                            "--output-units", "cm"])  # glTF is metres: no other unit
    assert r.exit_code == 2 and "always written in metres" in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_stats_writes_what_r_and_slicermorph_read(model_dir, tmp_path, prototype):
    """PC scores, variance table, aligned coordinates (CSV for geomorph's arrayspecs, .npz p x 3 x n),
    the scree plot and the modes picture, with the subject IDs from the folder names."""
    b = ModelBundle.load(model_dir)
    rng = np.random.default_rng(3)
    names = ["s01", "s02", "s03"]
    for k, n in enumerate(names):
        bump = np.zeros_like(b.skin_vertices)
        bump[:, 0] = (k + 1) * 0.02 * b.skin_vertices[:, 0] + rng.normal(scale=0.05, size=len(bump))
        b.replace(skin_vertices=b.skin_vertices + bump).save(tmp_path / "cohort" / n / "model.npz")
    out = tmp_path / "res" / "shape.npz"
    r = runner.invoke(app, ["stats", *[str(tmp_path / "cohort" / n) for n in names], "-o", str(out)])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    assert info["subjects"] == names
    files = sorted(p.name for p in out.parent.iterdir())
    assert files == sorted(["shape.npz", "shape_scores.csv", "shape_variance.csv", "shape_aligned.csv",
                            "shape_aligned.npz", "shape_scree.png", "shape_modes.png"])
    assert all(f"wrote {out.parent / f}" in r.output.replace("\n", "") for f in files)
    z = np.load(out)
    k = len(z["modes"])
    scores = np.genfromtxt(out.parent / "shape_scores.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert list(scores["subject"]) == names and len(scores.dtype.names) == 1 + k
    a = np.load(out.parent / "shape_aligned.npz")
    face = prototype.skin.face_region
    assert a["coords"].shape == (int(face.sum()), 3, 3) and list(a["subjects"]) == names
    assert np.array_equal(a["vertices"], np.flatnonzero(face))
    # the scores are the aligned faces' projections on the modes
    centred = (np.transpose(a["coords"], (2, 0, 1)) - z["mean"][face]).reshape(3, -1)
    proj = centred @ z["modes"][:, face].reshape(k, -1).T
    np.testing.assert_allclose(proj, np.column_stack([scores[f"PC{i + 1}"] for i in range(k)]), atol=2e-5)
    # the CSV holds the same numbers in geomorph's x1, y1, z1, x2, ... order
    row = np.loadtxt(out.parent / "shape_aligned.csv", delimiter=",", skiprows=1, usecols=range(1, 7), max_rows=1)
    np.testing.assert_allclose(row, a["coords"][:2, :, 0].ravel(), atol=1e-6)
    var = np.genfromtxt(out.parent / "shape_variance.csv", delimiter=",", names=True)
    assert var["cumulative"][-1] == pytest.approx(1.0) and int(var["kept"].sum()) == k
    from PIL import Image

    modes = np.asarray(Image.open(out.parent / "shape_modes.png").convert("RGB"))
    assert modes.mean() > 200  # the print theme: a light background


def test_stats_bad_theme(model_dir, tmp_path):
    r = runner.invoke(app, ["stats", str(model_dir), str(model_dir), "-o", str(tmp_path / "s.npz"), "--theme", "neon"])
    assert r.exit_code == 2 and "--theme should be one of dark, print" in r.output
    assert not any(tmp_path.glob("s*"))


def test_preview_print_theme_fixed_scale_and_anatomy(model_dir, tmp_path):
    from PIL import Image

    dark, light = tmp_path / "dark.png", tmp_path / "print.png"
    assert runner.invoke(app, ["preview", str(model_dir), "-o", str(dark)]).exit_code == 0
    r = runner.invoke(app, ["preview", str(model_dir), "-o", str(light), "--theme", "print", "--vmax", "1.5"])
    assert r.exit_code == 0 and f"wrote {light}" in r.output.replace("\n", ""), r.output
    corner = lambda p: np.asarray(Image.open(p).convert("RGB"))[:20, :20].mean()  # noqa: E731
    assert corner(light) > 240 > 60 > corner(dark)
    r = runner.invoke(app, ["preview", str(model_dir), "-o", str(tmp_path / "a.png"), "--anatomy", "-q"])
    assert r.exit_code == 0 and r.output == "" and (tmp_path / "a.png").is_file()


@pytest.mark.parametrize("args,match", [
    (["--vmax", "0"], "--vmax should be a positive number"),
    (["--vmax", "-2"], "--vmax should be a positive number"),
    (["--vmax", "nan"], "--vmax should be a positive number"),
    (["--theme", "neon"], "--theme should be one of dark, print"),
])
def test_preview_bad_options(model_dir, tmp_path, args, match):
    r = runner.invoke(app, ["preview", str(model_dir), "-o", str(tmp_path / "p.png"), *args])
    assert r.exit_code == 2 and match in r.output, r.output
    assert len([ln for ln in r.output.splitlines() if ln.strip()]) == 1
    assert not (tmp_path / "p.png").exists()


def test_texture_alpha_marks_real_texels(model_dir, textured_scan, tmp_path):
    from PIL import Image

    out = tmp_path / "tex.png"
    r = runner.invoke(app, ["texture", str(model_dir), "--scan", str(textured_scan[0]), "-o", str(out), "--height", "64",
                            "--alpha"])
    assert r.exit_code == 0, r.output
    img = np.asarray(Image.open(out))
    assert img.shape == (64, 128, 4) and set(np.unique(img[..., 3])) <= {0, 255}
    assert 0 < (img[..., 3] == 255).mean() < 1
    r = runner.invoke(app, ["texture", str(model_dir), "--scan", str(textured_scan[0]), "-o", str(tmp_path / "t.jpg"),
                            "--alpha"])
    assert r.exit_code == 2 and "--alpha needs an image format with an alpha channel" in r.output


def test_batch_lists_the_scans_whose_landmark_detection_fell_back(prototype, tmp_path):
    """A scan without a landmark file is detected on (the bare prototype skin on its shaded geometry, ADR 024);
    one where no face is found falls back and is listed."""
    from anatoface.io import write_landmarks_json, write_ply

    s = prototype.skin
    scans = tmp_path / "scans"
    scans.mkdir()
    write_ply(scans / "bare.ply", s.vertices, s.faces)  # no landmarks, no texture, no colours
    write_ply(scans / "given.ply", s.vertices, s.faces)
    write_landmarks_json(scans / "given.json", {n: s.vertices[i] for n, i in prototype.landmarks.items()})
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[fit]\nlevels = "coarse"\nmax_iterations = 3\n')
    quick = ["--scheduler", "serial", "--no-pictures", "--config", str(cfg)]
    r = runner.invoke(app, ["batch", str(scans), "-o", str(tmp_path / "out"), *quick])
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "landmarks detected on 0 scan(s) without a landmark file; 1 fell back to the landmark-free fit:" in text
    # on the cavity-shaded renders (ADR 021) a search view of the bare prototype skin passes for a face and the five
    # fused views then fail the face-shape check (as with --detect below): NO_FACE either way, with either reason
    assert ("bare.ply: no face was found" in text or "bare.ply: the face found does not hold up" in text), text
    assert "given.ply:" not in text
    rows = {r["scan"].rsplit("/", 1)[-1]: r for r in json.loads((tmp_path / "out" / "batch.json").read_text())
            ["results"]}
    assert rows["bare.ply"]["report"]["detection"]["code"] == "NO_FACE"
    assert {v["source"] for v in rows["given.ply"]["report"]["landmark_sources"].values()} == {"given"}
    assert "detection" not in rows["given.ply"]["report"]
    # --no-detect: the landmark-free fit, nothing listed
    r = runner.invoke(app, ["batch", str(scans / "bare.ply"), "-o", str(tmp_path / "off"), "--no-detect", *quick])
    assert r.exit_code == 0 and "fell back" not in r.output, r.output
    assert "detection" not in json.loads((tmp_path / "off" / "bare" / "report.json").read_text())
    # --detect: detection on the shaded geometry, and a scan where it finds no face fails (the batch goes on). On
    # the cavity-shaded renders (ADR 021) a search view of the bare prototype skin passes for a face and the five
    # fused views then fail the face-shape check: NO_FACE either way, with either reason
    r = runner.invoke(app, ["batch", str(scans / "bare.ply"), "-o", str(tmp_path / "on"), "--detect", *quick])
    out = " ".join(r.output.split())
    assert r.exit_code == 1 and ("bare.ply: NO_FACE: no face was found" in out
                                 or "bare.ply: NO_FACE: the face found does not hold up" in out), r.output


@pytest.mark.slow
def test_batch_detects_the_landmarks_of_a_textured_scan(tmp_path):
    """james (textured, its .ljson left behind) is fitted from landmarks detected on its texture."""
    import os
    import shutil

    from anatoface.detect import available

    james = __import__("pathlib").Path(os.environ["ANATOFACE_DATA"]) / "scans" / "james"
    if not (james / "james.obj").is_file() or not available():
        pytest.skip("needs the james scan and the detect extra")
    scans = tmp_path / "scans"
    scans.mkdir()
    for name in ("james.obj", "james.obj.mtl", "james.jpg"):  # a temporary copy without its landmark file
        shutil.copy(james / name, scans / name)
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[fit]\nlevels = "coarse"\nmax_iterations = 3\n')
    r = runner.invoke(app, ["batch", str(scans), "-o", str(tmp_path / "out"), "--scheduler", "serial",
                            "--no-pictures", "--config", str(cfg)])
    assert r.exit_code == 0, r.output
    assert "landmarks detected on 1 scan(s) without a landmark file; 0 fell back" in " ".join(r.output.split())
    report = json.loads((tmp_path / "out" / "james" / "report.json").read_text())
    assert report["detection"]["status"] == "detected" and "detect" in report["stages"]
    assert sum(v["source"] == "detected" for v in report["landmark_sources"].values()) >= 15
