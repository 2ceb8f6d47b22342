"""``ModelBundle.load`` on damaged and foreign files: one InputError line, never a traceback.

A small but complete bundle (sheet skin, skull, muscles of every kind, landmarks) is
built programmatically; each test corrupts a copy of its ``model.npz`` in ``tmp_path``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from anatoface.cli import _register, app
from anatoface.errors import InputError
from anatoface.model import ModelBundle
from anatoface.muscles import (
    Fibre,
    LinearMuscle,
    MuscleSet,
    SheetMuscle,
    SkinAnchor,
    SphincterMuscle,
)

runner = CliRunner()
_register()

N = 8  # sheet of N x N skin vertices


def _sheet(n: int, size: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.meshgrid(np.linspace(-size / 2, size / 2, n), np.linspace(-size / 2, size / 2, n))
    v = np.stack([x.ravel(), y.ravel(), np.full(n * n, z)], axis=1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int64)


def _bundle() -> ModelBundle:
    v, f = _sheet(N, 80.0, 0.0)
    anchor = SkinAnchor(3, np.array([0.2, 0.3, 0.5]))
    fib = Fibre(np.array([0.0, 0.0, -8.0]), anchor, SkinAnchor(5, np.ones(3) / 3), np.array([0, 0, 8.0]))
    muscles = MuscleSet((
        LinearMuscle("zygomaticus_major_R", "R", fib, 30.0, 10.0, 40.0),
        SheetMuscle("frontalis_M", "M", (fib,) * 5, 20.0, 5.0, 30.0),
        SphincterMuscle("orbicularis_oris", "M", np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                        20.0, 10.0, anchor, SkinAnchor(7, np.array([1.0, 0, 0]))),
    ))
    sk_v, sk_f = _sheet(5, 60.0, -8.0)
    lm = v[[0, 20, 40]]
    return ModelBundle(
        skin_vertices=v, skin_faces=f, ict_index=np.arange(len(v)), status=np.ones(len(v), np.int8),
        prototype_vertices=v + 0.5, skin_uv=v[:, :2] / 80 + 0.5, landmark_names=["a", "b", "c"],
        landmarks_scan=lm + 0.1, landmarks_model=lm, skull_vertices=sk_v, skull_faces=sk_f,
        muscles=muscles.to_dict(), report={"coverage": 1.0}, meta={"name": "sheet"})


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A valid ``model.npz`` (written once per module; tests copy and corrupt it)."""
    return _bundle().save(tmp_path_factory.mktemp("good") / "model" / "model.npz")


def _members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _write(tmp_path: Path, members: dict, *, compressed: bool = True) -> Path:
    d = tmp_path / "bad"
    d.mkdir(exist_ok=True)
    out = d / "model.npz"
    with open(out, "wb") as fh:
        (np.savez_compressed if compressed else np.savez)(fh, **members)
    return out


def _edit(good: Path, tmp_path: Path, **changes) -> Path:
    """A copy of ``good`` with members replaced (a value of None removes the member)."""
    m = _members(good)
    for k, v in changes.items():
        if v is None:
            m.pop(k, None)
        else:
            m[k] = v if isinstance(v, np.ndarray) else np.asarray(v)
    return _write(tmp_path, m)


def _json(obj) -> np.ndarray:
    return np.array(json.dumps(obj))


def _raises(path: Path, *needles: str) -> str:
    with pytest.raises(InputError) as ei:
        ModelBundle.load(path)
    msg = str(ei.value)
    assert "\n" not in msg
    assert ei.value.code == "INVALID_INPUT"
    for n in needles:
        assert n in msg, msg
    return msg


def _flip_member_bytes(path: Path, member: str) -> None:
    """Flip bytes in the middle of a member's stored data (the zip directory stays intact)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    raw = bytearray(path.read_bytes())
    # local header: 30 bytes + name + extra field, then the data
    name_len = int.from_bytes(raw[info.header_offset + 26: info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28: info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len
    mid = start + info.compress_size // 2
    for i in range(mid, mid + 8):
        raw[i] ^= 0xFF
    path.write_bytes(bytes(raw))


# --------------------------------------------------------------------------- the valid bundle


def test_valid_bundle_loads_from_folder_and_file(good):
    for p in (good, good.parent):
        b = ModelBundle.load(p)
        assert b.skin_vertices.shape == (N * N, 3) and b.skin_vertices.dtype == np.float64
        assert b.skin_faces.dtype == np.int64
        assert len(MuscleSet.from_dict(b.muscles)) == 3
        assert b.landmark_names == ["a", "b", "c"] and b.meta == {"name": "sheet"}


def test_real_reconstruction_loads(model_dir):
    """A model written by ``reconstruct_file`` passes every check (no false alarms)."""
    b = ModelBundle.load(model_dir)
    assert len(b.skin_vertices) == len(b.ict_index) == len(b.status)


def test_empty_muscle_object_means_no_muscle_layer(good, tmp_path):
    assert ModelBundle.load(_edit(good, tmp_path, muscles=_json({}))).muscles is None


# --------------------------------------------------------------------------- damaged archives


def test_bit_flipped_stored_member_names_the_layer(good, tmp_path):
    p = _write(tmp_path, _members(good), compressed=False)
    _flip_member_bytes(p, "skin_vertices.npy")
    msg = _raises(p, str(p), "damaged", "'skin_vertices'")
    assert "CRC" in msg


def test_bit_flipped_compressed_member(good, tmp_path):
    p = tmp_path / "model.npz"
    p.write_bytes(good.read_bytes())
    _flip_member_bytes(p, "skin_vertices.npy")
    _raises(p, str(p), "damaged", "'skin_vertices'")


def test_truncated_archive(good, tmp_path):
    p = tmp_path / "model.npz"
    p.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    _raises(p, str(p), "not a readable .npz")


@pytest.mark.parametrize("member", ["meta", "report", "muscles", "landmark_names"])
def test_json_member_that_is_not_json(good, tmp_path, member):
    p = _edit(good, tmp_path, **{member: np.array('{"name": "sheet", oops')})
    _raises(p, str(p), f"'{member}' layer is not valid JSON", "line 1 column")


@pytest.mark.parametrize("member, value, needle", [
    ("meta", [1, 2], "'meta' should be a JSON object"),
    ("report", "text", "'report' should be a JSON object"),
    ("landmark_names", {"a": 1}, "list of strings"),
    ("muscles", [1], "muscle layer should be a JSON object"),
])
def test_json_member_of_the_wrong_type(good, tmp_path, member, value, needle):
    _raises(_edit(good, tmp_path, **{member: _json(value)}), needle)


def test_json_member_stored_as_array(good, tmp_path):
    _raises(_edit(good, tmp_path, meta=np.zeros(3)), "'meta' layer should be a JSON string")


def test_object_array_member(good, tmp_path):
    m = _members(good)
    m["skin_vertices"] = np.array([object()] * 3, dtype=object)
    p = tmp_path / "model.npz"
    np.savez(p, **m)  # pickled member; the loader never unpickles
    _raises(p, "damaged", "'skin_vertices'")


# --------------------------------------------------------------------------- inconsistent layers


def test_truncated_skin(good, tmp_path):
    v = _members(good)["skin_vertices"][:10]
    _raises(_edit(good, tmp_path, skin_vertices=v), "ict_index has 64 entries", "skin_vertices has 10 rows")


def test_consistently_truncated_skin_is_caught_by_the_faces(good, tmp_path):
    m = _members(good)
    p = _edit(good, tmp_path, **{k: m[k][:10] for k in ("skin_vertices", "ict_index", "status",
                                                        "prototype_vertices", "skin_uv")})
    _raises(p, "skin_faces refers to vertex", "valid 0..9")


@pytest.mark.parametrize("member, rows", [("status", 63), ("skin_uv", 65), ("prototype_vertices", 1)])
def test_per_vertex_layer_of_the_wrong_length(good, tmp_path, member, rows):
    a = _members(good)[member]
    a = np.resize(a, (rows, *a.shape[1:]))
    _raises(_edit(good, tmp_path, **{member: a}), f"{member} has {rows} ", f"skin_vertices has {N * N}")


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_vertex(good, tmp_path, value):
    v = _members(good)["skin_vertices"].copy()
    v[5, 1] = value
    _raises(_edit(good, tmp_path, skin_vertices=v), "skin_vertices holds 1 non-finite value")


@pytest.mark.parametrize("value, needle", [
    (np.zeros((64, 2)), "(N, 3) array of numbers"),
    (np.zeros(64), "(N, 3) array of numbers"),
    (np.array([["a", "b", "c"]] * 64), "array of numbers"),
    (np.zeros((0, 3)), "no vertices"),
])
def test_skin_vertices_of_the_wrong_kind(good, tmp_path, value, needle):
    _raises(_edit(good, tmp_path, skin_vertices=value), needle)


@pytest.mark.parametrize("bad", [N * N, 10_000, -1])
def test_face_index_out_of_range(good, tmp_path, bad):
    f = _members(good)["skin_faces"].copy()
    f[7, 2] = bad
    _raises(_edit(good, tmp_path, skin_faces=f), f"skin_faces refers to vertex {bad}", f"valid 0..{N * N - 1}")


@pytest.mark.parametrize("value, needle", [
    (np.zeros((10, 3)) + 0.5, "integer vertex indices"),
    (np.zeros((10, 4), np.int64), "(F, 3)"),
    (np.zeros((0, 3), np.int64), "no triangles"),
])
def test_faces_of_the_wrong_kind(good, tmp_path, value, needle):
    _raises(_edit(good, tmp_path, skin_faces=value), needle)


def test_skull_layers(good, tmp_path):
    m = _members(good)
    f = m["skull_faces"].copy()
    f[0, 0] = 25
    _raises(_edit(good, tmp_path, skull_faces=f), "skull_faces refers to vertex 25", "skull has 25 vertices")
    sv = m["skull_vertices"].copy()
    sv[0] = np.nan
    _raises(_edit(good, tmp_path, skull_vertices=sv), "skull_vertices holds 3 non-finite values")
    _raises(_edit(good, tmp_path, skull_vertices=None), "skull_faces without skull_vertices")


def test_landmarks_and_transform(good, tmp_path):
    _raises(_edit(good, tmp_path, landmarks_scan=np.zeros((2, 3))), "landmarks_scan and landmarks_model")
    _raises(_edit(good, tmp_path, landmark_names=_json(["a"])), "1 landmark names for 3 landmark positions")
    _raises(_edit(good, tmp_path, landmarks_model=np.zeros((3, 2))), "landmarks_model should be a (N, 3)")
    _raises(_edit(good, tmp_path, transform=np.eye(3)), "transform should be a finite (4, 4) matrix")


def test_missing_required_layer(good, tmp_path):
    _raises(_edit(good, tmp_path, ict_index=None), "lacks the 'ict_index' layer")


def test_newer_version_and_bad_version(good, tmp_path):
    _raises(_edit(good, tmp_path, version=np.array(99)), "newer anatoface", "upgrade")
    _raises(_edit(good, tmp_path, version=np.array("one")), "bundle version")


# --------------------------------------------------------------------------- muscles


def _muscles(good: Path) -> dict:
    return json.loads(str(_members(good)["muscles"]))


def test_muscles_without_the_muscle_list(good, tmp_path):
    _raises(_edit(good, tmp_path, muscles=_json({"foo": 1})), "muscle layer is unreadable", "missing key 'muscles'")


@pytest.mark.parametrize("edit, needle", [
    (lambda m: m["muscles"][0].pop("fibre"), "missing key 'fibre'"),
    (lambda m: m["muscles"][1]["fibres"][0].pop("insertion"), "missing key 'insertion'"),
    (lambda m: m["muscles"][2].update(kind="spiral"), "unknown muscle kind"),
    (lambda m: m["muscles"][2].update(centre=[1, 2]), "muscle layer is unreadable"),
    (lambda m: m["muscles"][0].update(zone_angle_deg="wide"), "muscle layer is unreadable"),
    (lambda m: m["muscles"].__setitem__(0, "zygomaticus"), "muscle layer is unreadable"),
    (lambda m: m["muscles"][0]["fibre"]["insertion"].update(face=10_000), "skin triangle 10000"),
    (lambda m: m["muscles"][2]["ref_v"].update(face=-1), "skin triangle -1"),
    (lambda m: m["muscles"][1]["fibres"][2].update(attachment=[0, float("nan"), 0]), "non-finite geometry"),
])
def test_malformed_muscles(good, tmp_path, edit, needle):
    m = _muscles(good)
    edit(m)
    _raises(_edit(good, tmp_path, muscles=_json(m)), needle)


# --------------------------------------------------------------------------- other kinds of file


@pytest.mark.parametrize("name, content", [
    ("james.obj", b"# scan\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
    ("skin.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nend_header\n"),
    ("report.json", b'{"coverage": 0.8}'),
    ("preview.png", b"\x89PNG\r\n\x1a\n" + bytes(64)),
    ("empty.npz", b""),
])
def test_wrong_kind_of_file(tmp_path, name, content):
    p = tmp_path / name
    p.write_bytes(content)
    msg = _raises(p, str(p))
    assert "pickle" not in msg
    if p.suffix != ".npz":
        assert msg == (f"{p} is not an anatoface model: pass a model folder written by "
                       "`anatoface reconstruct` (with model.npz) or its model.npz")


def test_other_numpy_files_are_not_models(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros(3))
    _raises(tmp_path / "a.npy", "is not an anatoface model")
    np.savez(tmp_path / "b.npz", x=np.zeros(3))
    _raises(tmp_path / "b.npz", "is not an anatoface model (no bundle marker)")
    np.savez(tmp_path / "c.npz", format=np.array("something-else"), version=np.array(1))
    _raises(tmp_path / "c.npz", "is not an anatoface model (bundle marker 'something-else')")
    with zipfile.ZipFile(tmp_path / "d.zip", "w") as zf:
        zf.writestr("readme.txt", "hello")
    _raises(tmp_path / "d.zip", "is not an anatoface model")


def test_missing_paths(tmp_path):
    _raises(tmp_path / "nope", "no model bundle at", "anatoface reconstruct")
    _raises(tmp_path, "no model bundle in", "(no model.npz)")


# --------------------------------------------------------------------------- the CLI


def _one_error_line(r) -> str:
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1, r.output
    assert lines[0].startswith("error: ")
    return lines[0]


def test_cli_view_of_a_bad_face_index_writes_nothing(good, tmp_path):
    f = _members(good)["skin_faces"].copy()
    f[0, 0] = 999
    bad = _edit(good, tmp_path, skin_faces=f)
    out = tmp_path / "x.html"
    line = _one_error_line(runner.invoke(app, ["view", str(bad.parent), "-o", str(out)]))
    assert "skin_faces refers to vertex 999" in line
    assert not out.exists()


def test_cli_morph_and_stats_on_damaged_models(good, tmp_path):
    bad = _edit(good, tmp_path, muscles=_json({"foo": 1}))
    out = tmp_path / "m.glb"
    line = _one_error_line(runner.invoke(app, ["morph", str(good.parent), str(bad.parent), "-o", str(out)]))
    assert "missing key 'muscles'" in line and not out.exists()
    short = _edit(good, tmp_path, skin_vertices=_members(good)["skin_vertices"][:10])
    out = tmp_path / "s.npz"
    line = _one_error_line(runner.invoke(app, ["stats", str(good.parent), str(short), "-o", str(out)]))
    assert "skin_vertices has 10 rows" in line and not out.exists()


def test_cli_view_of_a_scan_file_subprocess(tmp_path):
    """The real entry point: one line on stderr, exit 2, no traceback, no page."""
    scan = tmp_path / "james.obj"
    scan.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    out = tmp_path / "x.html"
    r = subprocess.run([sys.executable, "-c", "from anatoface.cli import main; main()", "view", str(scan),
                        "-o", str(out)], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "COLUMNS": "80"})
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "is not an anatoface model" in lines[0] and "pickle" not in lines[0]
    assert not out.exists()


def test_member_that_is_not_npy_data(good, tmp_path):
    import zipfile

    d = tmp_path / "raw"
    d.mkdir()
    out = d / "model.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, b"not an npy member" if name == "meta.npy" else src.read(name))
    _raises(out, "'meta' layer is not array data")


def test_huge_coordinates(good, tmp_path):
    v = _members(good)["skin_vertices"] * 1e300
    _raises(_edit(good, tmp_path, skin_vertices=v), "beyond")
