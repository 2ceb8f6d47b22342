"""Tests of the ``anatoface reconstruct`` and ``anatoface demo`` commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import anatoface.cli.apps  # noqa: F401  (registers the commands)
import anatoface.cli.reconstruct  # noqa: F401
from anatoface.cli import app
from anatoface.model import ModelBundle

runner = CliRunner()
QUICK = ["--levels", "coarse", "--max-iterations", "3", "-q", "--no-layers"]


@pytest.fixture(scope="module")
def files(prototype, tmp_path_factory):
    from anatoface.io import write_landmarks_json, write_ply

    d = tmp_path_factory.mktemp("scan")
    skin = prototype.skin
    v = skin.vertices + [1.0, 2.0, -1.0]
    write_ply(d / "face.ply", v, skin.faces)
    write_landmarks_json(d / "face.json", {n: v[i] for n, i in prototype.landmarks.items()})
    write_landmarks_json(d / "two.json", {n: v[i] for n, i in list(prototype.landmarks.items())[:2]})
    # MeshMonk-style file: x,y,z rows without names
    rows = [v[prototype.landmarks[n]] for n in FIVE]
    (d / "five.csv").write_text("".join(f"{x:.4f},{y:.4f},{z:.4f}\n" for x, y, z in rows))
    write_ply(d / "small.ply", v[:3], np.array([[0, 1, 2]]))  # a mesh, not in the prototype's topology
    np.savez(d / "nomean.npz", modes=np.zeros((2, 3)))
    return d


FIVE = ["endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"]


def test_reconstruct_writes_outputs(files, tmp_path, prototype):
    out = tmp_path / "out"
    with_layers = [a for a in QUICK if a != "--no-layers"]
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "--landmarks", str(files / "face.json"),
                              "-o", str(out), *with_layers])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["anatomy.png", "model.npz", "preview.png", "report.json",
                                                     "skin.ply", "view.html"]
    report = json.loads((out / "report.json").read_text())
    b = ModelBundle.load(out)
    assert b.muscles is not None and b.skull_vertices is not None  # the layers followed the skin
    assert report["scan_to_model_mm"]["median"] < 0.05
    assert "coarse-1" in report["stages"]
    # the skull's clearance under the skin (the prototype fitted to a shifted copy of itself: all clear)
    skull = report["skull"]
    assert {"ok", "vertices_under", "clearance_mm", "below_min", "outside", "rays", "rays_leaving",
            "ray_depth_min_mm", "rays_below_min", "stretched_triangles", "max_stretch", "min_clearance_mm",
            "stretch_limit"} == set(skull)
    assert skull["ok"] and skull["clearance_mm"]["min"] >= skull["min_clearance_mm"] == 1.0
    b = ModelBundle.load(out)
    assert b.skin_vertices.shape == prototype.skin.vertices.shape
    assert np.abs(b.skin_vertices - (prototype.skin.vertices + [1.0, 2.0, -1.0])).max() < 0.1
    assert b.meta["params"]["levels"] == "coarse"
    # rerun onto the same folder: replaced whole (the stale expressions of the old skin too), no
    # temporary folders left behind; a file anatoface did not write stops it instead
    args = ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"), "-o", str(out), *QUICK,
            "--integrator", "verlet"]
    (out / "notes.txt").write_text("mine")
    res = runner.invoke(app, args)
    assert res.exit_code == 2 and "notes.txt" in res.output and (out / "notes.txt").is_file()
    (out / "notes.txt").unlink()
    (out / "expressions.npz").write_bytes(b"old")
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert not (out / "expressions.npz").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert ModelBundle.load(out).meta["params"]["integrator"] == "verlet"


def test_config_file_and_overrides(files, tmp_path):
    cfg = tmp_path / "fit.toml"
    cfg.write_text('[fit]\nlevels = "coarse"\nmax_iterations = 2\ncoarse_schedule = [4, 1]\n')
    out = tmp_path / "o"
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"), "-o", str(out),
                              "--config", str(cfg), "--coarse-schedule", "2", "-q", "--no-layers"])
    assert res.exit_code == 0, res.output
    params = ModelBundle.load(out).meta["params"]
    assert params["coarse_schedule"] == [2.0] and params["max_iterations"] == 2


@pytest.mark.parametrize("args, message", [
    (["{scan}", "--no-detect"], "landmarks"),
    (["{scan}", "--detect", "--no-landmarks"], "exclude each other"),
    (["{scan}", "-l", "{dir}/face.json", "--no-landmarks"], "exclude each other"),
    (["{scan}", "-l", "{dir}/two.json"], "landmarks"),
    (["{dir}/missing.ply", "-l", "{dir}/face.json"], ""),
    (["{scan}", "-l", "{dir}/face.json", "--units", "inch"], "units"),
    (["{scan}", "-l", "{dir}/face.json", "--units", "m"], "units"),
    (["{scan}", "-l", "{dir}/face.json", "--alpha", "-1"], "alpha"),
    (["{scan}", "-l", "{dir}/face.json", "--config", "{dir}/none.toml"], "config"),
    (["{scan}", "-l", "{dir}/five.csv"], "does not name its 5 points"),
    (["{scan}", "-l", "{dir}/five.csv", "--landmark-names", "pronasale,nasion"], "2 landmark names given"),
    (["{scan}", "-l", "{dir}/five.csv", "--landmark-names", "a,b,c,d,e"], "unknown landmark names"),
    (["{scan}", "--no-landmarks", "--landmark-names", "pronasale"], "landmark-names"),
    (["{scan}", "-l", "{dir}/face.json", "--template", "{dir}/none.ply"], "template"),
    (["{scan}", "-l", "{dir}/face.json", "--template", "{dir}/small.ply"], "template: should have the prototype's"),
    (["{scan}", "-l", "{dir}/face.json", "--template", "{dir}/nomean.npz"], "without 'mean'"),
    (["{scan}", "-l", "{dir}/face.json", "--integrator", "verlet", "--spring-stiffness", "1e200"],
     "(verlet) integrator the stiffnesses (spring_stiffness=1e+200"),
    (["{scan}", "-l", "{dir}/face.json", "--theme", "neon"], "--theme should be one of dark, print"),
    (["{scan}", "-l", "{dir}/face.json", "--vmax", "0"], "--vmax should be a positive number"),
    (["{scan}", "-l", "{dir}/face.json", "--vmax", "-2"], "--vmax should be a positive number"),
    (["{scan}", "-l", "{dir}/face.json", "--vmax", "nan"], "--vmax should be a positive number"),
    (["{scan}", "-l", "{dir}/face.json", "--vmax", "two"], "--vmax should be a positive number"),
    (["{scan}", "-l", "{dir}/face.json", "--output-units", "inch"], "--output-units should be one of mm, cm, m"),
])
@pytest.mark.filterwarnings("ignore::anatoface.io.UnitsWarning")  # '--units m' on a mm scan: warned, then refused
def test_bad_input_exits_2_with_one_line(files, tmp_path, args, message):
    args = [a.format(scan=files / "face.ply", dir=files) for a in args]
    out = tmp_path / "out"
    res = runner.invoke(app, ["reconstruct", *args, "-o", str(out), *QUICK])
    assert res.exit_code == 2, res.output
    text = res.output.strip()
    assert len(text.splitlines()) <= 3  # one (possibly wrapped) line
    assert message in text.lower()
    assert not out.exists()


@pytest.mark.parametrize("bad", [["--theme", "neon"], ["--vmax", "0"], ["--output-units", "ft"]])
def test_picture_and_unit_options_are_checked_before_any_work(files, tmp_path, monkeypatch, bad):
    import anatoface.outputs

    def no_work(*_a, **_k):
        raise AssertionError("the scan was read before the options were checked")

    monkeypatch.setattr(anatoface.outputs, "read_scan", no_work)
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"),
                              "-o", str(tmp_path / "o"), *QUICK, *bad])
    assert res.exit_code == 2 and res.output.startswith("error:") and bad[0] in res.output, res.output
    res = runner.invoke(app, ["demo", "-o", str(tmp_path / "d"), "-q", *bad])
    assert res.exit_code == 2 and res.output.startswith("error:") and bad[0] in res.output, res.output
    assert not (tmp_path / "o").exists() and not (tmp_path / "d").exists()


def test_print_theme_fixed_vmax_and_output_units(files, tmp_path, prototype):
    """``--theme print --vmax``: a light preview.png; ``--output-units scan``: skin.ply in the scan's cm."""
    import meshio
    from PIL import Image

    from anatoface.io import write_landmarks_json, write_ply

    skin = prototype.skin
    v = skin.vertices + [1.0, 2.0, -1.0]
    write_ply(tmp_path / "cm.ply", v / 10.0, skin.faces, units="cm")
    write_landmarks_json(tmp_path / "cm.json", {n: v[i] / 10.0 for n, i in prototype.landmarks.items()})
    out = tmp_path / "m"
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "cm.ply"), "-l", str(tmp_path / "cm.json"), "-o", str(out),
                              "--units", "cm", "--output-units", "scan", "--theme", "print", "--vmax", "1.5", *QUICK])
    assert res.exit_code == 0, res.output
    b = ModelBundle.load(out)
    assert np.abs(b.skin_vertices - v).max() < 0.1  # model.npz stays in mm
    ply = out / "skin.ply"
    assert b"comment UNITS=cm\n" in ply.read_bytes()[:400]
    np.testing.assert_allclose(meshio.read(ply).points, b.skin_vertices / 10.0, rtol=0, atol=1e-9)
    report = json.loads((out / "report.json").read_text())
    assert report["units"] == {"coordinates": "mm", "distances": "mm", "scan_units": "cm", "mesh_files": "cm"}
    corner = np.asarray(Image.open(out / "preview.png").convert("RGB"))[2, 2]
    assert corner.min() > 200, corner  # the print theme's light background
    # the default: mm everywhere, as before
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "cm.ply"), "-l", str(tmp_path / "cm.json"),
                              "-o", str(tmp_path / "mm"), "--units", "cm", "--no-pictures", *QUICK])
    assert res.exit_code == 0, res.output
    assert b"comment UNITS=mm\n" in (tmp_path / "mm" / "skin.ply").read_bytes()[:400]
    assert json.loads((tmp_path / "mm" / "report.json").read_text())["units"]["mesh_files"] == "mm"


def test_a_skin_ply_written_in_metres_is_read_in_metres(files, tmp_path, prototype):
    """A skin.ply of ``--output-units m`` (``comment UNITS=m``) fed back: read in m without ``--units``
    (its landmarks too), recorded as the scan's unit; a ``--units`` that disagrees wins, with one warning."""
    from anatoface.io import write_landmarks_json, write_ply

    skin = prototype.skin
    v = skin.vertices + [1.0, 2.0, -1.0]
    write_ply(tmp_path / "skin.ply", v / 1000.0, skin.faces, units="m")
    write_landmarks_json(tmp_path / "skin.json", {n: v[i] / 1000.0 for n, i in prototype.landmarks.items()})
    out = tmp_path / "again"
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "skin.ply"), "-l", str(tmp_path / "skin.json"),
                              "-o", str(out), "--output-units", "scan", "--no-pictures", *QUICK])
    assert res.exit_code == 0, res.output
    assert "warning" not in res.output.lower(), res.output
    b = ModelBundle.load(out)
    assert np.abs(b.skin_vertices - v).max() < 0.1  # mm, not 1000 times too small
    assert json.loads((out / "report.json").read_text())["units"]["scan_units"] == "m"
    assert b"comment UNITS=m\n" in (out / "skin.ply").read_bytes()[:400]  # 'scan': the stated unit
    from anatoface.io import UnitsWarning

    with pytest.warns(UnitsWarning) as said:  # the command line prints each as one "warning:" line
        res = runner.invoke(app, ["reconstruct", str(tmp_path / "skin.ply"), "-l", str(tmp_path / "skin.json"),
                                  "-o", str(tmp_path / "cm"), "--units", "cm", "--no-pictures", *QUICK])
    stated = [str(w.message) for w in said if "states its coordinates are in m" in str(w.message)]
    assert len(stated) == 1 and "read in cm" in stated[0], stated
    # read in cm as asked, the scan is 10 times too small for its landmarks' prototype: refused in one line
    assert res.exit_code == 2 and res.output.startswith("error:") and "units" in res.output, res.output
    assert not (tmp_path / "cm").exists()


def test_an_error_before_the_first_stage_is_the_only_line(files, tmp_path):
    """With the progress display on (no -q), an input error is not preceded by the display's empty line."""
    res = runner.invoke(app, ["reconstruct", str(files / "missing.ply"), "-l", str(files / "face.json"),
                              "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.output.startswith("error:") and res.output.count("\n") == 1, repr(res.output)


def test_template_from_a_model_folder_a_mesh_and_a_shape_model(files, tmp_path, prototype):
    first = tmp_path / "first"
    args = ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"), *QUICK]
    assert runner.invoke(app, [*args, "-o", str(first)]).exit_code == 0
    shape_model = tmp_path / "cohort.npz"
    np.savez(shape_model, mean=prototype.skin.vertices * 1.02, modes=np.zeros((0, 11248, 3)))
    for k, template in enumerate((first, first / "skin.ply", shape_model)):
        out = tmp_path / f"o{k}"
        res = runner.invoke(app, [*args, "-o", str(out), "--template", str(template)])
        assert res.exit_code == 0, res.output
        report = json.loads((out / "report.json").read_text())
        assert report["template"]["rms_from_prototype_mm"] < 1.0
        assert report["scan_to_model_mm"]["median"] < 0.1
        assert ModelBundle.load(out).meta["template"] == template.name  # the file name alone (issue 33: no local paths)
    # the template's folder is an input: a fit into it is refused before any work
    res = runner.invoke(app, [*args, "-o", str(first), "--template", str(first)])
    assert res.exit_code == 2 and "template" not in json.loads((first / "report.json").read_text())


def test_a_template_file_that_is_no_mesh_is_named_as_the_template(files, tmp_path):
    bad = tmp_path / "notes.txt"
    bad.write_text("not a mesh")
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"), *QUICK,
                              "-o", str(tmp_path / "o"), "--template", str(bad)])
    assert res.exit_code == 2
    assert "template:" in res.output and "notes.txt" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_landmark_names_for_a_csv_without_names(files, tmp_path):
    out = tmp_path / "o"
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "-l", str(files / "five.csv"),
                              "--landmark-names", ",".join(FIVE), "-o", str(out), *QUICK])
    assert res.exit_code == 0, res.output
    b = ModelBundle.load(out)
    assert list(b.landmark_names) == FIVE
    assert b.meta["name"] == "face"  # the scan's name titles the pictures and the viewer page


def test_empty_scan_file(tmp_path):
    (tmp_path / "empty.xyz").write_text("")
    (tmp_path / "lm.json").write_text(json.dumps({"nasion": [0, 0, 0], "pronasale": [0, 0, 1], "gnathion": [1, 0, 0]}))
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "empty.xyz"), "-l", str(tmp_path / "lm.json"), *QUICK])
    assert res.exit_code == 2
    assert "error" in res.output.lower()


def test_help_lists_fit_options():
    res = runner.invoke(app, ["reconstruct", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    for opt in ("--integrator", "--alpha", "--q-ref", "--coarse-schedule", "--no-landmarks", "--config"):
        assert opt in res.output


@pytest.mark.slow
def test_demo(tmp_path):
    out = tmp_path / "demo"
    res = runner.invoke(app, ["demo", "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "report.json").read_text())
    assert report["scan_to_model_mm"]["median"] < 1.0
    assert report["coverage"]["face"] > 0.5
    # its last stage stops at the scan's noise floor, not at the iteration cap (the vertices at the scan's rim
    # that gain and lose their data from one iteration to the next kept it running to the cap before 2026-12-22)
    assert report["converged"], report["stages_at_cap"]
    b = ModelBundle.load(out)
    assert b.skull_vertices is not None and b.muscles  # the layers were adapted


def test_no_landmarks_scan_in_a_scanner_frame(prototype, tmp_path):
    """A scan written z up, facing -y and far from the origin reconstructs without landmarks (pose search);
    with --no-pose-search it is refused with the hint."""
    from anatoface.align import axis_rotations
    from anatoface.io import write_ply

    skin = prototype.skin
    rot = axis_rotations()[9]
    write_ply(tmp_path / "turned.ply", skin.vertices @ rot.T + [120.0, -340.0, 610.0], skin.faces)
    out = tmp_path / "out"
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "turned.ply"), "--no-landmarks", "-o", str(out), *QUICK])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "report.json").read_text())
    assert report["alignment"]["pose_search"]["score"] > 0.5
    assert report["scan_to_model_mm"]["median"] < 0.5
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "turned.ply"), "--no-landmarks", "--no-pose-search",
                              "-o", str(tmp_path / "off"), *QUICK])
    assert res.exit_code == 2 and "roughly aligned" in res.output, res.output
    assert not (tmp_path / "off").exists()


def _frgc_scan(prototype, d):
    """The prototype seen by a VIVID-like range camera, written as FRGC writes it: ``.abs.gz`` and a ``.ppm``
    in the scanner's frame (sensor at the origin looking down -z), with landmarks in that frame."""
    import gzip

    from PIL import Image

    from anatoface.io import write_landmarks_json
    from anatoface.synth import cast_rays, orbit_pose

    v, f = prototype.skin.vertices, prototype.skin.faces
    cam = orbit_pose(0.0, target=0.5 * (v.min(axis=0) + v.max(axis=0)), distance_mm=1100.0)
    w, h = 320, 240
    ri = cast_rays(v, f, cam, resolution=(w, h), fov_deg=22)
    hit = ri.face >= 0
    to_cam = lambda p: (p - cam.position) @ cam.rotation.T  # noqa: E731
    xyz = np.where(hit[..., None], to_cam(cam.position + np.where(hit, ri.depth, 0)[..., None] * ri.directions),
                   -999999.0)
    rows = [f"{h} rows", f"{w} columns", "pixels (flag X Y Z):", " ".join(map(str, hit.astype(int).ravel()))]
    rows += [" ".join(f"{x:.6f}" for x in xyz[..., k].ravel()) for k in range(3)]
    (d / "04200d74.abs.gz").write_bytes(gzip.compress(("\n".join(rows) + "\n").encode()))
    ramp = np.zeros((h, w, 3), np.uint8)
    ramp[..., 0] = np.arange(w)[None] * 255 // w
    Image.fromarray(ramp).save(d / "04200d74.ppm")
    write_landmarks_json(d / "04200d74.json", {n: to_cam(v[i]) for n, i in prototype.landmarks.items()})
    return d / "04200d74.abs.gz", d / "04200d74.json"


def test_an_frgc_range_image_is_reconstructed_with_its_texture(prototype, tmp_path):
    from anatoface.io import read_scan

    scan, lms = _frgc_scan(prototype, tmp_path)
    s = read_scan(scan)
    assert s.texture.name == "04200d74.ppm" and s.corner_uv is not None
    res = runner.invoke(app, ["reconstruct", str(scan), "-l", str(lms), "-o", str(tmp_path / "m"), *QUICK])
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "m" / "report.json").read_text())
    assert report["scan_to_model_mm"]["median"] < 0.1 and report["meta"]["name"] == "04200d74"
    res = runner.invoke(app, ["texture", str(tmp_path / "m"), "--scan", str(scan), "-o", str(tmp_path / "tex.png"),
                              "--height", "64"])
    assert res.exit_code == 0, res.output
    assert "of texels from the scan's texture" in " ".join(res.output.split())   # rich wraps at long paths


def test_batch_finds_frgc_scans_and_their_landmarks(prototype, tmp_path):
    from anatoface.batch import plan

    scan, lms = _frgc_scan(prototype, tmp_path)
    (job,) = plan([tmp_path], tmp_path / "out")
    assert job.scan.endswith("04200d74.abs.gz") and job.landmarks.endswith("04200d74.json")
    assert job.output.endswith("04200d74")


def test_a_textured_vrml_scan_is_reconstructed(prototype, tmp_path):
    """A BU-3DFE-style VRML97 file (one textured IndexedFaceSet under a Transform) goes through the pipeline."""
    from PIL import Image

    from anatoface.io import write_landmarks_json

    skin = prototype.skin
    cuv = skin.corner_uv.reshape(-1, 2) / [2.0, 1.0]  # the atlas spans u in [0, 2]
    pts = ", ".join(f"{x:.5f} {y:.5f} {z:.5f}" for x, y, z in skin.vertices / 1000.0)  # in metres, as VRML says
    idx = ", ".join(f"{a} {b} {c} -1" for a, b, c in skin.faces)
    tc = ", ".join(f"{u:.6f} {v:.6f}" for u, v in cuv)
    tci = ", ".join(f"{3 * k} {3 * k + 1} {3 * k + 2} -1" for k in range(len(skin.faces)))
    (tmp_path / "F0001_NE00WH_F3D.wrl").write_text(f"""#VRML V2.0 utf8
Transform {{ scale 1000 1000 1000 children [ Shape {{
  appearance Appearance {{ texture ImageTexture {{ url "F0001_NE00WH_F3D.bmp" }} }}
  geometry IndexedFaceSet {{ coord Coordinate {{ point [ {pts} ] }} coordIndex [ {idx} ]
    texCoord TextureCoordinate {{ point [ {tc} ] }} texCoordIndex [ {tci} ] }} }} ] }}
""")
    Image.fromarray(np.full((32, 32, 3), 200, np.uint8)).save(tmp_path / "F0001_NE00WH_F3D.bmp")
    write_landmarks_json(tmp_path / "F0001_NE00WH_F3D.json",
                         {n: skin.vertices[i] for n, i in prototype.landmarks.items()})
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "F0001_NE00WH_F3D.wrl"), "-l",
                              str(tmp_path / "F0001_NE00WH_F3D.json"), "-o", str(tmp_path / "m"), *QUICK])
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "m" / "report.json").read_text())
    assert report["scan_to_model_mm"]["median"] < 0.05
    res = runner.invoke(app, ["texture", str(tmp_path / "m"), "--scan", str(tmp_path / "F0001_NE00WH_F3D.wrl"),
                              "-o", str(tmp_path / "tex.png"), "--height", "64"])
    assert res.exit_code == 0 and "from the scan's texture" in res.output, res.output


def test_identity_prior_from_the_command_line(files, tmp_path, monkeypatch):
    """--identity-modes turns the prior on (reported); without its modes file: one line, exit 2, no output."""
    out = tmp_path / "out"
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"), "-o", str(out),
                              *QUICK, "--identity-modes", "10"])
    assert res.exit_code == 0, res.output
    ident = json.loads((out / "report.json").read_text())["alignment"]["identity"]
    assert ident["modes"] == 10 and ident["matched"] > 1000
    assert ident["weights_rms"] < 0.5  # the prototype itself: the mean face

    import anatoface.identity
    from anatoface.errors import AssetError

    def missing(n):
        raise AssetError("ANATOFACE_DATA=/x has no ict/ict_identity_modes.npz; point it at a folder with the "
                         "layout of the development mirror")

    monkeypatch.setattr(anatoface.identity, "identity_modes", missing)
    out2 = tmp_path / "out2"
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"),
                              "-o", str(out2), *QUICK, "--identity-modes", "10"])
    assert res.exit_code == 2, res.output
    assert "ict_identity_modes.npz" in res.output and len(res.output.strip().splitlines()) <= 3
    assert not out2.exists()
    res = runner.invoke(app, ["reconstruct", str(files / "face.ply"), "-l", str(files / "face.json"),
                              "-o", str(out2), *QUICK, "--identity-modes", "101"])
    assert res.exit_code == 2 and "identity_modes" in res.output
