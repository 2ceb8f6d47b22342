"""The landmark picking page (``anatoface landmarks SCAN``): its data, its file, the command."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner
from viewer_testdata import JAMES

from anatoface.cli import _register, app
from anatoface.errors import InputError
from anatoface.io import write_landmarks_json, write_ply
from anatoface.prototype.landmarks import LANDMARK_NAMES
from anatoface.viewer.picker import LANDMARK_DEFINITIONS, build_picker_page, picker_data, scan_frame
from anatoface.viewer.scene import ScanMesh

runner = CliRunner()
_register()


def _plate() -> ScanMesh:
    g = np.stack(np.meshgrid(np.linspace(-50, 50, 21), np.linspace(-60, 60, 25)), -1).reshape(-1, 2)
    v = np.c_[g, 5 * np.cos(g[:, 0] / 40)]
    i = np.arange(21 * 25).reshape(25, 21)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return ScanMesh(v, np.r_[np.c_[a, b, d], np.c_[a, d, c]])


def _data_block(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="anatoface-data">(.*?)</script>', page, re.S)
    assert m is not None
    return json.loads(m.group(1))


def test_every_landmark_has_a_definition():
    assert set(LANDMARK_DEFINITIONS) == set(LANDMARK_NAMES)
    for name, text in LANDMARK_DEFINITIONS.items():
        side = name[-2:]
        if side in ("_R", "_L"):
            assert ("right" if side == "_R" else "left") in text, name


def test_scan_frame_follows_the_rotation():
    v = _plate().vertices
    f = scan_frame(v)
    assert np.allclose(f["centre"], (v.min(0) + v.max(0)) / 2)
    assert np.allclose(f["forward"], [0, 0, 1]) and np.allclose(f["up"], [0, 1, 0])
    assert f["radius"] == pytest.approx(np.linalg.norm(np.ptp(v, axis=0)) / 2)
    # a scan written z up, facing -y: the prototype's +z (facing) becomes -y, its +y (up) becomes +z
    r = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    f = scan_frame(v, r)
    assert np.allclose(f["forward"], [0, -1, 0]) and np.allclose(f["up"], [0, 0, 1])


def test_start_landmarks_win_over_guesses_and_bad_names_are_refused():
    d = picker_data(_plate(), start={"pronasale": [0, 0, 5], "nasion": [np.nan, 0, 0]},
                    guesses={"pronasale": [1, 1, 1], "glabella": [0, 30, 4]}, file_scale=10.0, title="t")
    assert d["placed"] == {"pronasale": [0.0, 0.0, 5.0]}          # NaN entries are dropped
    assert d["guesses"] == {"glabella": [0.0, 30.0, 4.0]}
    assert d["names"] == list(LANDMARK_NAMES) and d["file_scale"] == 10.0
    with pytest.raises(InputError, match="unknown landmark name 'nose'"):
        picker_data(_plate(), start={"nose": [0, 0, 0]})
    with pytest.raises(InputError, match="expected 3 coordinates"):
        picker_data(_plate(), guesses={"nasion": [0, 0]})
    # detected landmarks (anatoface.detect) win over guesses, the given ones over both
    d = picker_data(_plate(), start={"pronasale": [0, 0, 5]}, detected={"pronasale": [1, 1, 1], "nasion": [0, 9, 4]},
                    guesses={"nasion": [0, 30, 4], "glabella": [0, 30, 4]})
    assert d["detected"] == {"nasion": [0.0, 9.0, 4.0]} and d["guesses"] == {"glabella": [0.0, 30.0, 4.0]}


def test_reference_inset_carries_the_prototype_and_its_landmarks(prototype):
    d = picker_data(_plate())
    ref = d["reference"]
    assert ref["n"] == len(prototype.coarse.vertices) and set(ref["landmarks"]) == set(LANDMARK_NAMES)
    assert np.allclose(ref["landmarks"]["pronasale"], prototype.skin.vertices[prototype.landmarks["pronasale"]])
    assert picker_data(_plate(), reference=False)["reference"] is None


def test_page_is_self_contained():
    page = build_picker_page(_plate(), start={"pronasale": [0, 0, 5]}, title="plate </script> x")
    assert "window.__anatoface_picker" in page and "OrbitControls" in page
    assert page.count("</script>") == 4             # data, three.js, common.js, picker.js: nothing closes early
    assert 'src="http' not in page and "href=\"http" not in page
    d = _data_block(page)
    assert d["title"] == "plate </script> x" and d["scan"]["n"] == 21 * 25


def test_cli_writes_the_page_from_a_start_file(tmp_path):
    s = _plate()
    write_ply(tmp_path / "plate.ply", s.vertices / 10.0, s.faces, units="cm")  # written in cm
    write_landmarks_json(tmp_path / "start.json", {"pronasale": [0.0, 0.0, 0.5], "gnathion": [0.0, -5.0, 0.4]})
    r = runner.invoke(app, ["landmarks", str(tmp_path / "plate.ply"), "--start", str(tmp_path / "start.json"),
                            "--units", "cm"])
    assert r.exit_code == 0, r.output
    page = tmp_path / "plate.ply.landmarks.html"
    assert "2 from start.json" in r.output and page.is_file()
    d = _data_block(page.read_text())
    assert d["file_scale"] == 10.0                              # the page exports in the file's cm
    assert d["placed"]["pronasale"] == pytest.approx([0.0, 0.0, 5.0])   # shown in mm
    assert d["guesses"] == {}
    # a CSV of bare x,y,z rows, named in file order
    (tmp_path / "bare.csv").write_text("0,0,0.5\n0,-5,0.4\n")
    r = runner.invoke(app, ["landmarks", str(tmp_path / "plate.ply"), "--start", str(tmp_path / "bare.csv"),
                            "--landmark-names", "pronasale,gnathion", "--units", "cm", "-o", str(tmp_path / "b.html")])
    assert r.exit_code == 0, r.output
    assert _data_block((tmp_path / "b.html").read_text())["placed"]["gnathion"] == pytest.approx([0.0, -50.0, 4.0])


@pytest.mark.parametrize("args, message", [
    (["{dir}/missing.ply"], "scan not found"),
    (["{dir}/plate.ply", "-o", "{dir}/page.txt"], "ending in .html"),
    (["{dir}/plate.ply", "-o", "{dir}"], "is a folder"),
    (["{dir}/plate.ply", "--units", "inch"], "units"),
    (["{dir}/plate.ply", "--start", "{dir}/none.json"], "none.json"),
    (["{dir}/plate.ply", "--start", "{dir}/bad.json"], "unknown landmark"),
    (["{dir}/plate.ply", "--select", "nose"], "not a landmark name"),
    (["{dir}/plate.ply", "--landmark-names", "pronasale"], "no --start given"),
    (["{dir}/plate.ply", "--start", "{dir}/bare.csv"], "does not name its"),
    (["{dir}/plate.ply", "--screenshot", "{dir}/shot.gif"], "unsupported image type"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, args, message):
    s = _plate()
    write_ply(tmp_path / "plate.ply", s.vertices, s.faces)
    (tmp_path / "bad.json").write_text('{"nose": [0, 0, 0]}')
    (tmp_path / "bare.csv").write_text("0,0,5\n0,-50,4\n")
    r = runner.invoke(app, ["landmarks", *[a.format(dir=tmp_path) for a in args]])
    assert r.exit_code == 2, r.output
    text = r.output.strip()
    assert len(text.splitlines()) <= 3 and message in text
    assert not (tmp_path / "plate.ply.landmarks.html").exists()


@pytest.mark.skipif(not JAMES.is_file(), reason="james scan not in ANATOFACE_DATA")
def test_guesses_on_james_lie_near_its_annotated_landmarks():
    """The landmark-free fit's landmark vertices, as first guesses, against james' own iBUG-68 annotation."""
    from anatoface.io import read_scan
    from anatoface.io.landmarks import load_landmarks_for_fit
    from anatoface.viewer import guess_landmarks

    scan = read_scan(JAMES)
    ref = load_landmarks_for_fit(JAMES.with_suffix(".ljson"))
    guesses, rot = guess_landmarks(scan)
    assert set(guesses) == set(LANDMARK_NAMES)
    err = np.array([np.linalg.norm(guesses[k] - ref[k]) for k in ref])
    assert np.median(err) < 4.0 and (err < 8.0).mean() >= 0.75, err.round(1)
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) and np.linalg.det(rot) > 0


def test_large_meshes_stay_meshes_on_the_picking_page(monkeypatch):
    """The viewer shows scans beyond MAX_SCAN_POINTS as a point subset; the picking page keeps meshes up to
    MAX_MESH_VERTICES so that their features are shaded and can be clicked."""
    import anatoface.viewer.html as html_mod
    import anatoface.viewer.picker as picker_mod

    monkeypatch.setattr(html_mod, "MAX_SCAN_POINTS", 100)      # the plate has 525 vertices
    d = picker_data(_plate(), reference=False)["scan"]
    assert d["points"] is False and d["n"] == 525 and "indices" in d
    assert html_mod._scan_payload(_plate(), np.random.default_rng(0))["points"] is True
    monkeypatch.setattr(picker_mod, "MAX_MESH_VERTICES", 500)
    d = picker_data(_plate(), reference=False)["scan"]
    assert d["points"] is True and d["n"] == 100


def test_point_clouds_get_baked_shading(tmp_path, monkeypatch):
    """Points are drawn unlit, so the pages bake a Lambert shade into their colours: brightest facing the
    light, the same for flipped (unoriented PCA) normals; the CLI applies it to a bare .xyz cloud, and a mesh
    shown as points is shaded from its triangles' normals."""
    from anatoface.viewer.html import point_shading

    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    light = np.array([0.0, 0.45, 1.0])
    c = point_shading(n, light)
    assert c.shape == (4, 3) and (c >= 0).all() and (c <= 1).all()
    assert np.allclose(c[0], c[1]) and c[0, 0] > c[3, 0] > c[2, 0]
    assert point_shading(n, 10 * light)[0, 0] == pytest.approx(c[0, 0])    # the light's length does not matter
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2) * 2.0
    np.savetxt(tmp_path / "cloud.xyz", np.c_[g, np.sin(g[:, 0] / 9.0) * 4], fmt="%.4f")
    r = runner.invoke(app, ["landmarks", str(tmp_path / "cloud.xyz"), "-o", str(tmp_path / "c.html")])
    assert r.exit_code == 0, r.output
    d = _data_block((tmp_path / "c.html").read_text())["scan"]
    assert d["points"] is True and "colors" in d and d["n"] == 900
    import anatoface.viewer.html as html_mod

    monkeypatch.setattr(html_mod, "MAX_SCAN_POINTS", 100)
    d = html_mod._scan_payload(_plate(), np.random.default_rng(0))
    assert d["points"] is True and d["n"] == 100 and "colors" in d
