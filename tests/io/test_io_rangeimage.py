"""Range images: grid triangulation, FRGC ``.abs`` (and ``.abs.gz``) and Bosphorus ``.bnt`` readers."""

from __future__ import annotations

import gzip
import struct

import numpy as np
import pytest
from damage import damage, read_or_refuse
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from anatoface.errors import InputError
from anatoface.io import read_scan
from anatoface.io.rangeimage import read_abs, read_bnt, triangulate_range_image
from anatoface.io.scans import scan_stem, scan_suffix
from anatoface.mesh import boundary_edges, face_normals

HYP = settings(max_examples=40, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def write_abs(path, xyz, valid, *, gz=False):
    """An FRGC range image as the FRGC distribution writes it (flags, then X, Y, Z lines)."""
    h, w = valid.shape
    bad = -999999.0
    rows = [f"{h} rows", f"{w} columns", "pixels (flag X Y Z):", " ".join(str(int(f)) for f in valid.ravel())]
    for k in range(3):
        rows.append(" ".join(f"{x:.6f}" for x in np.where(valid, xyz[..., k], bad).ravel()))
    data = ("\n".join(rows) + "\n").encode()
    path.write_bytes(gzip.compress(data) if gz else data)
    return path


def write_bnt(path, xyz, valid, uv, *, image="", zmin=-1e9):
    """A Bosphorus range image: header, then the X, Y, Z, u, v blocks (little-endian doubles)."""
    h, w = valid.shape
    blocks = [np.where(valid, xyz[..., k], zmin) for k in range(3)] + [uv[..., 0], uv[..., 1]]
    name = image.encode()
    head = struct.pack("<HHdH", h, w, zmin, len(name)) + name + struct.pack("<I", 5 * h * w)
    path.write_bytes(head + np.concatenate([b.ravel() for b in blocks]).astype("<f8").tobytes())
    return path


def _camera_grid(h=6, w=8, depth=-600.0, step=20.0):
    """A frontal plane in a scanner's frame: x right, y up, the sensor at the origin looking down -z."""
    jj, ii = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    return np.stack([(jj - w / 2) * step, -(ii - h / 2) * step, np.full_like(jj, depth)], axis=-1)


def test_triangulation_opens_depth_steps_and_faces_the_sensor():
    xyz = _camera_grid(8, 10)
    xyz[:, 5:, 2] -= 300.0  # a depth step (a head before a wall) between columns 4 and 5
    v, f, pix = triangulate_range_image(xyz, np.ones((8, 10), bool))
    assert len(v) == 80 and pix.tolist() == list(range(80))
    left, right = pix[f] % 10 < 5, pix[f] % 10 >= 5
    assert not (left.any(axis=1) & right.any(axis=1)).any()  # no triangle spans the step
    n = face_normals(v, f)
    assert (np.einsum("ij,ij->i", n, -v[f].mean(axis=1)) > 0).all()  # towards the sensor at the origin


def test_triangulation_outside_the_scanner_frame_faces_plus_z():
    xyz = _camera_grid(5, 5, depth=0.0)[:, ::-1]  # columns reversed: the other winding in the image
    v, f, _ = triangulate_range_image(xyz, np.ones((5, 5), bool))
    assert len(f) == 32 and (face_normals(v, f)[:, 2] > 0).all()


def test_read_abs_keeps_flagged_pixels_with_their_texture(tmp_path):
    xyz = _camera_grid(6, 8)
    valid = np.ones((6, 8), bool)
    valid[2, 3] = False
    valid[0, :] = False
    p = write_abs(tmp_path / "04200d74.abs", xyz, valid)
    Image.fromarray(np.zeros((6, 8, 3), np.uint8)).save(tmp_path / "04200d74.ppm")
    d = read_abs(p)
    assert d["source_index"].tolist() == np.flatnonzero(valid.ravel()).tolist()
    np.testing.assert_allclose(d["vertices"], xyz.reshape(-1, 3)[valid.ravel()], atol=1e-6)
    assert d["texture"].name == "04200d74.ppm"
    # texture coordinates at the pixel centres, v up
    r, c = divmod(int(d["source_index"][0]), 8)
    np.testing.assert_allclose(d["uv"][0], [(c + 0.5) / 8, 1 - (r + 0.5) / 6])
    np.testing.assert_allclose(d["corner_uv"], d["uv"][d["faces"]])
    # the hole at (2, 3) is bounded by its 4 grid neighbours only (three-corner blocks fill the rest)
    e = boundary_edges(d["faces"])
    hole = {int(np.flatnonzero(d["source_index"] == q)[0]) for q in (1 * 8 + 3, 2 * 8 + 2, 2 * 8 + 4, 3 * 8 + 3)}
    inner = [tuple(x) for x in e.tolist() if set(x) <= hole]
    assert len(inner) == 4


def test_read_scan_reads_abs_gz_as_distributed(tmp_path):
    xyz = _camera_grid(6, 8)
    valid = np.ones((6, 8), bool)
    plain = read_scan(write_abs(tmp_path / "a.abs", xyz, valid), units="mm")
    packed = read_scan(write_abs(tmp_path / "02463d452.abs.gz", xyz, valid, gz=True), units="mm")
    np.testing.assert_allclose(packed.vertices, plain.vertices)
    assert packed.faces.tolist() == plain.faces.tolist()
    assert packed.texture is None and packed.uv is None
    assert scan_suffix(tmp_path / "02463d452.abs.gz") == ".abs" and scan_stem(tmp_path / "02463d452.abs.gz") == "02463d452"
    assert (packed.normals[:, 2] > 0.99).all()


@pytest.mark.parametrize("text, match", [
    ("hello\n", "not an FRGC range image"),
    ("2 rows\n2 columns\npixels (flag X Y Z):\n1 1 1 1\n0 0 0 0\n", "values for a grid"),
    ("2 rows\n2 columns\npixels (flag X Y Z):\n" + "1 1 1 x\n" * 4, "not a number"),
    ("1 rows\n2 columns\npixels (flag X Y Z):\n", "1 x 2 pixels"),
])
def test_read_abs_refuses_bad_files(tmp_path, text, match):
    p = tmp_path / "bad.abs"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        read_scan(p)


def test_read_abs_refuses_a_broken_gzip(tmp_path):
    p = tmp_path / "bad.abs.gz"
    p.write_bytes(gzip.compress(b"480 rows\n")[:-6])
    with pytest.raises(InputError, match="gzip"):
        read_scan(p)


def test_read_bnt_drops_the_background_and_uses_the_named_texture(tmp_path):
    xyz = _camera_grid(5, 7, depth=0.0)
    valid = np.ones((5, 7), bool)
    valid[:, 0] = False
    jj, ii = np.meshgrid(np.arange(7), np.arange(5))
    uv = np.stack([(jj + 0.5) / 7, (ii + 0.5) / 5], axis=-1)  # the file's v runs down the image
    Image.fromarray(np.zeros((10, 14, 3), np.uint8)).save(tmp_path / "bs000_N_N_0.png")
    p = write_bnt(tmp_path / "bs000_N_N_0.bnt", xyz, valid, uv, image=r"C:\data\bs000_N_N_0.png")
    s = read_scan(p, units="mm")
    assert len(s.vertices) == 30 and s.texture.name == "bs000_N_N_0.png"
    np.testing.assert_allclose(s.vertices, xyz.reshape(-1, 3)[valid.ravel()])
    first = int(s.source_index[0])
    np.testing.assert_allclose(s.uv[0], [uv.reshape(-1, 2)[first, 0], 1 - uv.reshape(-1, 2)[first, 1]])
    assert s.faces is not None and len(s.faces) == 2 * 4 * 5


def test_read_bnt_refuses_a_header_that_does_not_match(tmp_path):
    xyz = _camera_grid(3, 3, depth=0.0)
    p = write_bnt(tmp_path / "x.bnt", xyz, np.ones((3, 3), bool), np.zeros((3, 3, 2)))
    raw = p.read_bytes()
    for damaged in (raw[:-8], raw[:10], struct.pack("<HH", 4, 3) + raw[4:]):
        p.write_bytes(damaged)
        with pytest.raises(InputError, match="Bosphorus"):
            read_bnt(p)


@pytest.mark.filterwarnings("ignore::anatoface.io.UnitsWarning", "ignore::anatoface.io.ScanWarning")
@given(st.data())
@HYP
def test_damaged_range_images_give_an_input_error_or_a_scan(tmp_path, data):
    """Cut or overwritten bytes: the readers answer with an InputError or a valid scan, never a crash."""
    xyz = _camera_grid(4, 5)
    valid = np.ones((4, 5), bool)
    kind = data.draw(st.sampled_from(["abs", "bnt"]))
    p = (write_abs(tmp_path / "d.abs", xyz, valid) if kind == "abs"
         else write_bnt(tmp_path / "d.bnt", xyz, valid, np.zeros((4, 5, 2))))
    p.write_bytes(damage(data, p.read_bytes()))
    read_or_refuse(p)
