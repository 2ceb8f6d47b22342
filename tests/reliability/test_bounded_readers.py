"""Tiny hostile files are refused quickly, in bounded memory, with one line (INPUT_TOO_LARGE)."""

from __future__ import annotations

import gzip
import subprocess
import sys
import time
import tracemalloc

import pytest

from anatoface.errors import InputError, InputTooLargeError
from anatoface.io import read_scan
from anatoface.io._gzip import read_maybe_gzipped
from anatoface.io.limits import Limits, current_limits

from .hostile import billion_laughs, gzip_bomb, vrml_def_use_bomb


def _refused_fast(fn, seconds: float = 2.0, mib: float = 200.0):
    """Run ``fn``, which must raise InputTooLargeError in ``seconds`` CPU s and ``mib`` MiB of Python memory."""
    tracemalloc.start()
    t = time.process_time()
    try:
        with pytest.raises(InputTooLargeError) as info:
            fn()
        cpu = time.process_time() - t
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert cpu <= seconds, f"refusing took {cpu:.2f} CPU s"
    assert peak <= mib * 2**20, f"refusing peaked at {peak / 2**20:.0f} MiB"
    assert "\n" not in str(info.value) and "INPUT_TOO_LARGE" in str(info.value)
    return info.value


@pytest.mark.slow
def test_a_16_gib_gzip_bomb_is_refused_in_bounded_time_and_memory(tmp_path):
    p = gzip_bomb(tmp_path / "bomb.wrl.gz", 16 * 1024)
    assert p.stat().st_size < 20 * 2**20
    err = _refused_fast(lambda: read_scan(p))
    assert err.code == "INPUT_TOO_LARGE" and "ANATOFACE_MAX_GZIP_RATIO" in str(err)


def test_a_gzip_bomb_is_refused_by_ratio_and_the_limit_can_be_raised(tmp_path, monkeypatch):
    p = gzip_bomb(tmp_path / "bomb.abs.gz", 192)
    _refused_fast(lambda: read_maybe_gzipped(p))
    # the absolute cap alone (ratio check out of the way)
    with pytest.raises(InputTooLargeError, match="ANATOFACE_MAX_INPUT_MB"):
        read_maybe_gzipped(p, Limits(max_gzip_ratio=1e9, max_input_mib=100))
    monkeypatch.setenv("ANATOFACE_MAX_GZIP_RATIO", "1e9")
    monkeypatch.setenv("ANATOFACE_MAX_INPUT_MB", "200")
    assert current_limits().max_gzip_ratio == 1e9
    assert len(read_maybe_gzipped(p)) == 192 * 2**20


def test_gzip_streams_members_truncation_and_trailing_data(tmp_path):
    p = tmp_path / "a.gz"
    p.write_bytes(gzip.compress(b"abc" * 1000) + gzip.compress(b"xyz") + bytes(16))
    assert read_maybe_gzipped(p) == b"abc" * 1000 + b"xyz"
    p.write_bytes(gzip.compress(bytes(range(256)) * 400)[:-12])
    with pytest.raises(InputError, match="ends early"):
        read_maybe_gzipped(p)
    p.write_bytes(gzip.compress(b"abc") + b"junk")
    with pytest.raises(InputError, match="not a readable gzip"):
        read_maybe_gzipped(p)


def test_bad_limit_settings_are_one_line_errors(monkeypatch):
    monkeypatch.setenv("ANATOFACE_MAX_VERTICES", "many")
    with pytest.raises(InputError, match="ANATOFACE_MAX_VERTICES"):
        current_limits()
    monkeypatch.setenv("ANATOFACE_MAX_VERTICES", "-5")
    with pytest.raises(InputError, match="positive"):
        current_limits()


@pytest.mark.parametrize("x3d", [False, True])
def test_a_40_level_def_use_doubling_is_refused_at_once(tmp_path, x3d):
    p = vrml_def_use_bomb(tmp_path / ("bomb.x3d" if x3d else "bomb.wrl"), 40, x3d=x3d)
    assert p.stat().st_size < 4096
    err = _refused_fast(lambda: read_scan(p))
    assert "ANATOFACE_MAX_INSTANCES" in str(err)


def test_instancing_within_the_limits_is_read_and_counted_by_vertices(tmp_path, monkeypatch):
    p = vrml_def_use_bomb(tmp_path / "ok.wrl", 4)
    s = read_scan(p)  # every top-level DEF is drawn too: 1 + 2 + 4 + 8 + 16 triangles
    assert len(s.vertices) == 3 * 31 and len(s.faces) == 31
    monkeypatch.setenv("ANATOFACE_MAX_VERTICES", "90")
    with pytest.raises(InputTooLargeError, match="93 vertices"):
        read_scan(p)


@pytest.mark.parametrize("root,suffix", [("X3D", ".x3d"), ("VTKFile", ".vtp"), ("PickedPoints", ".pp")])
def test_xml_with_entities_is_refused_before_expansion(tmp_path, root, suffix):
    p = billion_laughs(tmp_path / f"lol{suffix}", root)
    if suffix == ".pp":
        from anatoface.io import read_landmarks

        with pytest.raises(InputError, match="DTD or entities"):
            read_landmarks(p)
    else:
        with pytest.raises(InputError, match="DTD or entities"):
            read_scan(p)


def test_the_cli_refuses_a_bomb_with_one_line_and_exit_2(tmp_path):
    p = vrml_def_use_bomb(tmp_path / "bomb.wrl", 40)
    r = subprocess.run([sys.executable, "-m", "anatoface", "reconstruct", str(p), "--no-landmarks", "-o", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "INPUT_TOO_LARGE" in lines[0]
    assert not (tmp_path / "out").exists()


def _vtp_zlib(path, payload: bytes, declared_block: int):
    """A VTK XML PolyData whose Points array is one zlib block of ``payload``, header claiming ``declared_block``."""
    import base64
    import struct
    import zlib

    comp = zlib.compress(payload)
    head = struct.pack("<4I", 1, declared_block, declared_block, len(comp))
    text = base64.b64encode(head).decode() + base64.b64encode(comp).decode()
    path.write_text('<VTKFile type="PolyData" header_type="UInt32" compressor="vtkZLibDataCompressor">'
                    '<PolyData><Piece NumberOfPoints="3" NumberOfPolys="0"><Points>'
                    f'<DataArray type="Float32" NumberOfComponents="3" format="binary">{text}</DataArray>'
                    '</Points></Piece></PolyData></VTKFile>')
    return path


def test_a_vtk_xml_block_cannot_expand_past_its_declared_size(tmp_path):
    import numpy as np

    pts = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0]], np.float32).tobytes()
    assert len(read_scan(_vtp_zlib(tmp_path / "ok.vtp", pts, len(pts))).vertices) == 3
    with pytest.raises(InputError, match="larger than the header's block size"):  # 256 MiB of zeros, claimed 36 B
        read_scan(_vtp_zlib(tmp_path / "bomb.vtp", bytes(256 * 2**20), len(pts)))


def test_every_scan_format_is_refused_past_the_input_size(tmp_path, monkeypatch):
    monkeypatch.setenv("ANATOFACE_MAX_INPUT_MB", "0.001")  # 1 KiB
    for name in ("big.obj", "big.stl", "big.xyz"):
        p = tmp_path / name
        p.write_bytes(b"0 0 0\n" * 400)
        with pytest.raises(InputTooLargeError, match="ANATOFACE_MAX_INPUT_MB"):
            read_scan(p)
