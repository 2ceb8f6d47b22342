"""Strict text formats: PLY counts, repeated landmark keys, capped messages, one safe JSON/TOML loader."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from anatoface.errors import InputError, InputTooLargeError
from anatoface.io import read_landmarks, read_scan, validate_landmarks
from anatoface.io.structured import capped, load_json, loads_json, loads_toml

from .hostile import deep_json, deep_toml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "animate"))
from animate_testdata import grid_sheet, sheet_muscles  # noqa: E402

from anatoface.cli import _register, app  # noqa: E402
from anatoface.model import ModelBundle  # noqa: E402

_register()
runner = CliRunner()

PLY_HEAD = ("ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
            "element face {nf}\nproperty list uchar int vertex_indices\nend_header\n")
VERTS = "0 0 0\n100 0 0\n0 100 0\n100 100 0\n"
FACES = "3 0 1 2\n3 1 3 2\n"


def _ply(tmp_path, nv, nf, body, name="t.ply"):
    p = tmp_path / name
    p.write_text(PLY_HEAD.format(nv=nv, nf=nf) + body)
    return p


def test_a_good_ascii_ply_is_read(tmp_path):
    s = read_scan(_ply(tmp_path, 4, 2, VERTS + FACES))
    assert s.faces.tolist() == [[0, 1, 2], [1, 3, 2]]
    s = read_scan(_ply(tmp_path, 4, 2, (VERTS + FACES).replace("\n", "\r\n"), "crlf.ply"))
    assert len(s.faces) == 2


@pytest.mark.parametrize("nv,nf,body,needle", [
    (5, 2, VERTS + FACES, "fewer than the 7"),
    (4, 3, VERTS + FACES, "fewer than the 7"),
    (3, 1, VERTS + FACES, "more than the 4"),
    (4, 2, VERTS + "3 0 1 2\n3 1 3\n", "face on line 15 has 3 values, 4 expected"),
    (4, 2, VERTS + "3 0 1 2 9\n3 1 3 2\n", "face on line 14 has 5 values, 4 expected"),
    (4, 2, "0 0 0\n100 0\n0 100 0\n100 100 0\n" + FACES, "vertex on line 11 has 2 values, 3 expected"),
    (4, 2, VERTS + "x 0 1 2\n3 1 3 2\n", "list count is not"),
])
def test_an_ascii_ply_whose_data_does_not_match_its_header_is_refused(tmp_path, nv, nf, body, needle):
    with pytest.raises(InputError, match=needle):
        read_scan(_ply(tmp_path, nv, nf, body))


@given(cut=st.integers(1, len(VERTS + FACES) - 1))
@settings(max_examples=40, deadline=None)
def test_a_truncated_ascii_ply_is_refused_or_exact(tmp_path_factory, cut):
    body = (VERTS + FACES)[:cut]
    p = _ply(tmp_path_factory.mktemp("ply"), 4, 2, body)
    try:
        s = read_scan(p)
    except InputError:
        return
    # accepted only when the cut removed nothing but the final newline or trailing digits of a whole token set
    assert s.faces is not None and len(s.faces) == 2 and len(s.vertices) == 4


def test_a_repeated_landmark_key_is_an_error_in_json(tmp_path):
    p = tmp_path / "lm.json"
    p.write_text('{"pronasale": [0, 0, 1], "nasion": [0, 1, 0], "pronasale": [5, 5, 5]}')
    with pytest.raises(InputError, match="'pronasale' appears twice"):
        read_landmarks(p)
    p.write_text('{"landmarks": {"nasion": [0, 1, 0], "nasion": [0, 2, 0]}}')
    with pytest.raises(InputError, match="appears twice"):
        read_landmarks(p)


def test_a_hundred_thousand_unknown_names_give_a_short_line():
    lms = {f"bad{i}": [0.0, 0.0, float(i)] for i in range(100_000)}
    with pytest.raises(InputError) as info:
        validate_landmarks(lms)
    msg = str(info.value)
    assert "and 99992 more" in msg and len(msg) < 2000


def test_capped():
    assert capped([]) == ""
    assert capped(["a"] * 10, 2) == "'a', 'a' and 8 more"


@pytest.mark.parametrize("text", [deep_json(200_000), deep_json(300), '{"a": ' * 5000 + "1" + "}" * 5000])
def test_deep_json_is_one_line(text):
    with pytest.raises(InputTooLargeError, match="INPUT_TOO_LARGE") as info:
        loads_json(text, "x.json")
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text", [deep_toml(200_000), deep_toml(300)])
def test_deep_toml_is_one_line(text):
    with pytest.raises(InputTooLargeError, match="nested"):
        loads_toml(text, "x.toml")


@given(st.binary(max_size=64))
@settings(max_examples=100, deadline=None)
def test_the_safe_loaders_raise_only_input_errors(raw):
    for fn in (loads_json, loads_toml):
        try:
            fn(raw, "x")
        except InputError:
            pass


def test_load_json_of_missing_folder_and_bad_bytes(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_json(tmp_path / "nope.json")
    with pytest.raises(InputError, match="is a folder"):
        load_json(tmp_path)
    (tmp_path / "b.json").write_bytes(b"\xff\xfe{")
    with pytest.raises(InputError, match="not UTF-8"):
        load_json(tmp_path / "b.json")


@pytest.fixture()
def model_dir(tmp_path):
    v, f = grid_sheet(25, 2.0)
    ms = sheet_muscles(v, f)
    b = ModelBundle(skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)), status=np.ones(len(v), np.int8),
                    skull_vertices=v + [0, 0, -6.0], skull_faces=f, muscles=ms.to_dict())
    d = tmp_path / "model"
    b.save(d / "model.npz")
    return d


def _one_error_line(r):
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.output
    return lines[0]


def test_cli_deep_json_and_toml_inputs_are_one_line_errors(model_dir, tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text(deep_json(200_000))
    line = _one_error_line(runner.invoke(app, ["animate", str(model_dir), "--activations", str(deep),
                                               "-o", str(tmp_path / "o")]))
    assert "nested" in line
    line = _one_error_line(runner.invoke(app, ["database", str(model_dir), "--captured", str(deep),
                                               "-o", str(tmp_path / "db")]))
    assert "nested" in line
    toml = tmp_path / "deep.toml"
    toml.write_text(deep_toml(200_000))
    scan = tmp_path / "s.ply"
    scan.write_text(PLY_HEAD.format(nv=4, nf=2) + VERTS + FACES)
    line = _one_error_line(runner.invoke(app, ["reconstruct", str(scan), "--no-landmarks", "--config", str(toml),
                                               "-o", str(tmp_path / "m")]))
    assert "nested" in line
    dup = tmp_path / "dup.json"
    dup.write_text(json.dumps({"jaw": 0.5})[:-1] + ', "jaw": 0.2}')
    line = _one_error_line(runner.invoke(app, ["animate", str(model_dir), "--activations", str(dup),
                                               "-o", str(tmp_path / "o2")]))
    assert "appears twice" in line


def test_a_model_folder_is_not_trusted_with_paths(tmp_path):
    """Only a relative path that stays inside the model folder is opened; others are shown, never read."""
    from anatoface.model import model_file, stored_path

    d = tmp_path / "model"
    d.mkdir()
    (d / "scan.obj").write_text("v 0 0 0\n")
    secret = tmp_path / "secret.txt"
    secret.write_text("private")
    (d / "link.obj").symlink_to(secret)
    assert model_file(d, "scan.obj") == (d / "scan.obj").resolve()
    assert model_file(d / "model.npz", "scan.obj") == (d / "scan.obj").resolve()
    for bad in (str(secret), "../secret.txt", "link.obj", "sub/../../secret.txt", "", None, "missing.obj"):
        assert model_file(d, bad) is None, bad
    assert stored_path(tmp_path / "scans" / "a.obj", d) == "../scans/a.obj"


@pytest.mark.slow
def test_view_does_not_inline_a_file_the_model_names_outside_its_folder(tmp_path):
    """A hostile model whose meta names a local file: the page embeds nothing of it."""
    import dataclasses

    from anatoface.viewer import write_page

    secret = tmp_path / "secret.obj"
    secret.write_text("# SECRET-CONTENT\nv 1 2 3\nv 4 5 6\nv 7 8 9\nf 1 2 3\n")
    d = tmp_path / "m"
    v, f = grid_sheet(25, 2.0)
    b = ModelBundle(skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)), status=np.ones(len(v), np.int8),
                    meta={"scan_path": str(secret), "scan": "../secret.obj"})
    b.save(d / "model.npz")
    page = write_page(d).read_text()
    assert '"scan":null' in page.replace(" ", "")
    b = dataclasses.replace(b, meta={"scan_path": "../secret.obj"})
    b.save(d / "model.npz")
    assert '"scan":null' in write_page(d).read_text().replace(" ", "")
