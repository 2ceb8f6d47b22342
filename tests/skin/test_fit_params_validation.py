"""Type and range validation of FitParams values (API, TOML config files, command line)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from anatoface.errors import InputError
from anatoface.params import FlatParams

runner = CliRunner()


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


@pytest.mark.parametrize("changes, words", [
    ({"dt_safety": "x"}, ["dt_safety", "--dt-safety", "must be a number", "'x'"]),
    ({"max_angle_deg": "a"}, ["max_angle_deg", "must be a number", "'a'"]),
    ({"icp_trim": "a"}, ["icp_trim", "must be a number"]),
    ({"icp_landmark_weight": [1]}, ["icp_landmark_weight", "must be a number", "[1]"]),
    ({"alpha": True}, ["alpha", "must be a number", "True"]),
    ({"alpha": None}, ["alpha", "must be a number", "None"]),
    ({"alpha": float("nan")}, ["alpha", "finite"]),
    ({"h_norm": float("inf")}, ["h_norm", "finite"]),
    ({"alpha": 10 ** 400}, ["alpha", "finite"]),
    ({"coarse_schedule": "8,2"}, ["coarse_schedule", "--coarse-schedule", "list of numbers", "'8,2'"]),
    ({"coarse_schedule": ["a"]}, ["coarse_schedule", "list of numbers", "['a']"]),
    ({"coarse_schedule": 5}, ["coarse_schedule", "list of numbers", "5"]),
    ({"coarse_schedule": [[1, 2]]}, ["coarse_schedule", "list of numbers", "[[1, 2]]"]),
    ({"fine_schedule": [1.0, True]}, ["fine_schedule", "list of numbers"]),
    ({"fine_schedule": [1.0, float("nan")]}, ["fine_schedule", "finite"]),
    ({"coarse_schedule": []}, ["coarse_schedule", "non-empty"]),
    ({"point_to_plane": "no"}, ["point_to_plane", "--point-to-plane", "true or false", "'no'"]),
    ({"icp": 0}, ["icp", "true or false", "0"]),
    ({"fill_unobserved": 1.0}, ["fill_unobserved", "true or false"]),
    ({"q_ref": 1.5}, ["q_ref", "--q-ref", "must be an integer", "1.5"]),
    ({"max_iterations": True}, ["max_iterations", "must be an integer"]),
    ({"max_iterations": "3"}, ["max_iterations", "must be an integer", "'3'"]),
    ({"integrator": "rk4"}, ["integrator", "--integrator", "'implicit', 'verlet'", "'rk4'"]),
    ({"levels": 1}, ["levels", "'coarse+full'", "got 1"]),
    ({"levels": ["full"]}, ["levels", "['full']"]),
])
def test_wrong_types_name_field_and_value(changes, words):
    with pytest.raises(InputError) as exc:
        FlatParams(**changes)
    text = _one_line(exc)
    assert text.startswith("fit parameter ")
    for w in words:
        assert w in text


@pytest.mark.parametrize("changes, words", [
    ({"h_norm": -1.0}, ["h_norm (--h-norm) must be positive, got -1.0"]),
    ({"alpha": 0}, ["alpha (--alpha) must be positive, got 0.0"]),
    ({"beta": -1}, ["beta (--beta) must be non-negative"]),
    ({"rim_tolerance_mm": -1.0}, ["rim_tolerance_mm (--rim-tolerance-mm) must be non-negative"]),
    ({"q_ref": -1}, ["q_ref (--q-ref) must be a non-negative integer, got -1"]),
    ({"max_iterations": 0}, ["max_iterations (--max-iterations) must be a positive integer"]),
    ({"fine_schedule": (1.0, -2.0)}, ["fine_schedule (--fine-schedule)", "positive multipliers"]),
    ({"dt_safety": 1.0}, ["dt_safety (--dt-safety) must lie in (0, 1), got 1.0"]),
    ({"max_angle_deg": 181}, ["max_angle_deg (--max-angle-deg) must lie in (0, 180]"]),
    ({"icp_trim": 0}, ["icp_trim (--icp-trim) must lie in (0, 1]"]),
    ({"icp_landmark_weight": 1}, ["icp_landmark_weight (--icp-landmark-weight) must lie in [0, 1)"]),
    ({"spring_stiffness": 0, "shape_stiffness": 0, "bending_stiffness": 0},
     ["spring_stiffness", "--spring-stiffness", "cannot all be 0"]),
])
def test_range_messages_name_key_and_option(changes, words):
    with pytest.raises(InputError) as exc:
        FlatParams(**changes)
    text = _one_line(exc)
    for w in words:
        assert w in text


def test_values_are_normalised():
    p = FlatParams(alpha=2, q_ref=3.0, coarse_schedule=[4, 1], fine_schedule=np.array([0.5, 0.1]),
                  icp=np.bool_(False), dt_safety=np.float32(0.5), scan_samples=np.int64(100))
    assert type(p.alpha) is float and p.alpha == 2.0
    assert type(p.q_ref) is int and p.q_ref == 3
    assert p.coarse_schedule == (4.0, 1.0) and all(type(s) is float for s in p.coarse_schedule)
    assert p.fine_schedule == (0.5, 0.1)
    assert p.icp is False
    assert type(p.dt_safety) is float and math.isclose(p.dt_safety, 0.5)
    assert type(p.scan_samples) is int
    assert FlatParams.from_dict(p.to_dict()) == p
    assert p.replace(alpha=3).alpha == 3.0


@pytest.mark.parametrize("line, words", [
    ('dt_safety = "x"', ["dt_safety", "must be a number", "'x'"]),
    ('max_angle_deg = "a"', ["max_angle_deg", "must be a number"]),
    ('icp_trim = "a"', ["icp_trim", "must be a number"]),
    ("icp_landmark_weight = [1]", ["icp_landmark_weight", "must be a number"]),
    ('coarse_schedule = "8,2"', ["coarse_schedule", "list of numbers"]),
    ('coarse_schedule = ["a"]', ["coarse_schedule", "list of numbers"]),
    ("coarse_schedule = 5", ["coarse_schedule", "list of numbers"]),
    ("coarse_schedule = [[1, 2]]", ["coarse_schedule", "list of numbers"]),
    ("coarse_schedule = []", ["coarse_schedule", "non-empty"]),
    ("alpha = nan", ["alpha", "finite"]),
    ("alpha = inf", ["alpha", "finite"]),
    ("alpha = 1979-05-27", ["alpha", "must be a number"]),
    ('point_to_plane = "no"', ["point_to_plane", "true or false", "'no'"]),
    ("icp = 0", ["icp", "true or false"]),
    ("q_ref = 1.5", ["q_ref", "must be an integer"]),
    ("h_norm = -1", ["h_norm (--h-norm) must be positive, got -1.0"]),
    ("[fit]\nintegrator = 3", ["integrator", "'implicit', 'verlet'"]),
])
def test_toml_values_are_type_checked(tmp_path, line, words):
    cfg = tmp_path / "c.toml"
    cfg.write_text(line + "\n")
    with pytest.raises(InputError) as exc:
        FlatParams.from_toml(cfg)
    text = _one_line(exc)
    for w in words:
        assert w in text


def test_toml_good_values_still_load(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("max_iterations = 3.0\ncoarse_schedule = [4, 1.5]\nicp = false\nalpha = 2\n")
    p = FlatParams.from_toml(cfg)
    assert (p.max_iterations, p.coarse_schedule, p.icp, p.alpha) == (3, (4.0, 1.5), False, 2.0)
    cfg.write_bytes(b"\xef\xbb\xbfalpha = 3\n")  # a UTF-8 byte-order mark, as some editors write
    assert FlatParams.from_toml(cfg).alpha == 3.0


def test_toml_file_problems(tmp_path):
    binary = tmp_path / "c.toml"
    binary.write_bytes(b"\xff\xfe\x00\x01alpha = 1\n\x89PNG")
    with pytest.raises(InputError, match=r"^config .*c\.toml is not UTF-8 text$"):
        FlatParams.from_toml(binary)
    folder = tmp_path / "cfg"
    folder.mkdir()
    with pytest.raises(InputError, match=r"^config .*cfg is a folder, not a TOML file$"):
        FlatParams.from_toml(folder)
    # missing files, invalid TOML and unknown keys: tests/skin/test_skin_fit.py::test_invalid_toml


# --- command line ---------------------------------------------------------------------------


def _cli(args: list[str]):
    import anatoface.cli.apps  # noqa: F401  (registers the commands)
    import anatoface.cli.reconstruct  # noqa: F401
    from anatoface.cli import app

    return runner.invoke(app, args)


def _assert_one_line_error(res, *words: str) -> None:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    assert lines[0].startswith("error: ")
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture()
def scan_files(tmp_path):
    """A scan and landmark path: the fit parameters are checked before either is read."""
    scan = tmp_path / "face.ply"
    scan.write_text("")
    lm = tmp_path / "face.json"
    lm.write_text("{}")
    return scan, lm


@pytest.mark.parametrize("content, words", [
    (b'dt_safety = "x"\n', ["dt_safety (--dt-safety) must be a number, got 'x'"]),
    (b"coarse_schedule = [[1, 2]]\n", ["coarse_schedule", "list of numbers"]),
    (b'point_to_plane = "no"\n', ["point_to_plane", "true or false"]),
    (b"\xff\xfe\x00binary", ["is not UTF-8 text"]),
])
def test_cli_reconstruct_bad_config(scan_files, tmp_path, content, words):
    scan, lm = scan_files
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(content)
    res = _cli(["reconstruct", str(scan), "-l", str(lm), "--config", str(cfg), "-q", "-o", str(tmp_path / "o")])
    _assert_one_line_error(res, *words)
    assert not (tmp_path / "o").exists()


def test_cli_reconstruct_config_folder(scan_files, tmp_path):
    scan, lm = scan_files
    res = _cli(["reconstruct", str(scan), "-l", str(lm), "--config", str(tmp_path), "-q"])
    _assert_one_line_error(res, "is a folder, not a TOML file")


@pytest.mark.parametrize("option, words", [
    (["--alpha", "x"], ["alpha (--alpha) must be a number, got 'x'"]),
    (["--q-ref", "1.5"], ["q_ref (--q-ref) must be an integer, got 1.5"]),
    (["--max-iterations", "many"], ["max_iterations (--max-iterations) must be an integer, got 'many'"]),
    (["--h-norm", "nan"], ["h_norm (--h-norm) must be a finite number"]),
    (["--h-norm", "-1"], ["h_norm (--h-norm) must be positive, got -1.0"]),
    (["--coarse-schedule", "8,x"], ["coarse_schedule (--coarse-schedule) must be comma-separated numbers"]),
    (["--coarse-schedule", ","], ["coarse_schedule (--coarse-schedule) must be a non-empty list"]),
    (["--integrator", "rk4"], ["integrator (--integrator) must be one of"]),
    (["--dt-safety", "2"], ["dt_safety (--dt-safety) must lie in (0, 1), got 2.0"]),
])
def test_cli_reconstruct_bad_option(scan_files, option, words):
    scan, lm = scan_files
    res = _cli(["reconstruct", str(scan), "-l", str(lm), *option, "-q"])
    _assert_one_line_error(res, *words)


def test_cli_options_parse_numbers():
    from anatoface.cli.reconstruct import fit_params_from_options

    p = fit_params_from_options(None, {"alpha": "2", "q_ref": "3", "coarse_schedule": "4;1", "icp": False,
                                       "integrator": "verlet", "beta": None})
    assert (p.alpha, p.q_ref, p.coarse_schedule, p.icp, p.integrator, p.beta) == (2.0, 3, (4.0, 1.0), False,
                                                                                   "verlet", FlatParams().beta)


def test_cli_batch_bad_config(tmp_path):
    from anatoface.io import write_landmarks_json

    scan = tmp_path / "face.ply"
    scan.write_text("")
    write_landmarks_json(tmp_path / "face.json", {"nasion": [0, 0, 0], "pronasale": [0, 0, 1],
                                                  "gnathion": [1, 0, 0]})
    cfg = tmp_path / "c.toml"
    cfg.write_text("icp = 0\n")
    res = _cli(["batch", str(scan), "--config", str(cfg), "-o", str(tmp_path / "out"), "--scheduler", "serial"])
    _assert_one_line_error(res, "icp (--icp) must be true or false, got 0")


def test_fit_table_with_stray_keys_is_refused(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("alpha = 5\n[fit]\nbeta = 1\n")
    with pytest.raises(InputError, match=r"besides its \[fit\] table it has alpha"):
        FlatParams.from_toml(cfg)
    cfg.write_text("[fit]\nbeta = 1\n[fitt]\nalpha = 2\n")
    with pytest.raises(InputError, match="fitt"):
        FlatParams.from_toml(cfg)
    cfg.write_text("fit = 3\n")
    with pytest.raises(InputError, match="should be a table"):
        FlatParams.from_toml(cfg)
    cfg.write_text("[fit]\nbeta = 1\n")
    assert FlatParams.from_toml(cfg).beta == 1.0
