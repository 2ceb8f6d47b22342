"""The binary PLY reader without trimesh gives what the trimesh path gives, or hands the file over."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from damage import damage, read_or_refuse
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import anatoface.io.scans as scans
from anatoface.errors import InputError
from anatoface.io import read_scan
from anatoface.io._plybinary import read_binary_ply
from anatoface.io.writers import write_ply

HEADER = ("ply\nformat binary_{order}_endian 1.0\ncomment UNITS=mm\nelement vertex {nv}\n"
          "property float x\nproperty float y\nproperty float z\n{extra}element face {nf}\n"
          "property list uchar int vertex_indices\nend_header\n")


def _mesh(rng: np.random.Generator, n: int = 300, m: int = 500) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(size=(n, 3)) * 40.0, rng.integers(0, n, size=(m, 3))


def _by_trimesh(path: Path, monkeypatch) -> dict:
    with monkeypatch.context() as mp:
        mp.setattr(scans, "read_binary_ply", lambda p: None)
        return scans._read_trimesh(path, ".ply", scans._header_lines(path))


def _assert_same(fast: dict, ref: dict) -> None:
    assert set(fast) == set(ref)
    for k, a in fast.items():
        b = ref[k]
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), k


def _hand_written(path: Path, v: np.ndarray, f: np.ndarray, *, order: str = "little", normals: bool = False,
                  quad: bool = False) -> Path:
    e = "<" if order == "little" else ">"
    names = ["x", "y", "z"] + (["nx", "ny", "nz"] if normals else [])
    vd = np.zeros(len(v), dtype=[(n, e + "f4") for n in names])
    for i, n in enumerate("xyz"):
        vd[n] = v[:, i]
    if normals:
        for i, n in enumerate(("nx", "ny", "nz")):
            vd[n] = v[:, (i + 1) % 3] / 40.0
    fd = np.zeros(len(f), dtype=[("n", "u1"), ("i", e + "i4", (3,))])
    fd["n"], fd["i"] = 3, f
    body = vd.tobytes() + fd.tobytes()
    nf = len(f)
    if quad:
        q = np.zeros(1, dtype=[("n", "u1"), ("i", e + "i4", (4,))])
        q["n"], q["i"] = 4, [0, 1, 2, 3]
        body += q.tobytes()
        nf += 1
    extra = "".join(f"property float {n}\n" for n in names[3:])
    head = HEADER.format(order=order, nv=len(v), nf=nf, extra=extra).encode()
    path.write_bytes(head + body)
    return path


def test_own_and_hand_written_files_read_as_trimesh_reads_them(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    v, f = _mesh(rng)
    files = [write_ply(tmp_path / "plain.ply", v, f),
             write_ply(tmp_path / "full.ply", v, f, normals=rng.normal(size=v.shape), colors=rng.random(v.shape)),
             _hand_written(tmp_path / "le.ply", v, f, normals=True),
             _hand_written(tmp_path / "be.ply", v, f, order="big", normals=True)]
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.Trimesh(v, f, process=False, vertex_colors=rng.integers(0, 256, size=(len(v), 4), dtype=np.uint8))
    (tmp_path / "trimesh.ply").write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary"))
    files.append(tmp_path / "trimesh.ply")
    for p in files:
        fast = read_binary_ply(p)
        assert fast is not None, p.name
        _assert_same(fast, _by_trimesh(p, monkeypatch))
    scan = read_scan(tmp_path / "full.ply")  # through read_scan: the header's UNITS, the normals from the file
    assert scan.faces.shape == (len(f), 3) and scan.units == "mm" and scan.colors is not None


def test_other_layouts_go_to_trimesh(tmp_path):
    rng = np.random.default_rng(4)
    v, f = _mesh(rng)
    ascii_ply = write_ply(tmp_path / "ascii.ply", v, f, binary=False)
    quad = _hand_written(tmp_path / "quad.ply", v, f, quad=True)
    extra = write_ply(tmp_path / "extra.ply", v, f, point_data={"observed": np.ones(len(v), dtype=np.int64)})
    cloud = write_ply(tmp_path / "cloud.ply", v)
    textured = tmp_path / "tex.ply"
    textured.write_bytes(write_ply(tmp_path / "t.ply", v, f).read_bytes().replace(
        b"comment UNITS=mm\n", b"comment UNITS=mm\ncomment TextureFile face.png\n", 1))
    cut = tmp_path / "cut.ply"
    cut.write_bytes(write_ply(tmp_path / "c.ply", v, f).read_bytes()[:-5])
    for p in (ascii_ply, quad, extra, cloud, textured, cut, tmp_path / "missing.ply"):
        assert read_binary_ply(p) is None, p.name


def test_out_of_range_indices_keep_the_readers_error(tmp_path):
    rng = np.random.default_rng(5)
    v, f = _mesh(rng)
    f[0, 0] = len(v) + 7
    p = _hand_written(tmp_path / "bad.ply", v, f)
    assert read_binary_ply(p) is None
    with pytest.raises(InputError):
        read_scan(p)


# property tests: any binary triangle mesh round-trips, and any damaged copy is read exactly or handed over
HYP = settings(max_examples=40, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@HYP
@given(n=st.integers(3, 40), m=st.integers(1, 60), seed=st.integers(0, 2**32 - 1), normals=st.booleans(),
       colors=st.booleans())
def test_any_binary_triangle_mesh_round_trips(tmp_path, n, m, seed, normals, colors):
    rng = np.random.default_rng(seed)
    v, f = rng.normal(size=(n, 3)) * 50.0, rng.integers(0, n, size=(m, 3))
    p = write_ply(tmp_path / "m.ply", v, f, normals=rng.normal(size=v.shape) if normals else None,
                  colors=rng.random(v.shape) if colors else None)
    out = read_binary_ply(p)
    assert out is not None and np.array_equal(out["faces"], f) and out["faces"].dtype == np.int64
    np.testing.assert_allclose(out["vertices"], v, rtol=1e-6, atol=1e-5)  # the file holds float32
    assert ("normals" in out) is normals and ("colors" in out) is colors


@HYP
@given(data=st.data())
def test_a_damaged_binary_ply_is_read_whole_or_handed_over(tmp_path, data):
    rng = np.random.default_rng(11)
    v, f = _mesh(rng, 30, 40)
    raw = write_ply(tmp_path / "ok.ply", v, f).read_bytes()
    p = tmp_path / "bad.ply"
    p.write_bytes(damage(data, raw))
    out = read_binary_ply(p)  # never raises: a file it cannot take whole goes to trimesh
    if out is not None:
        nv = len(out["vertices"])
        assert out["faces"].shape[1] == 3 and out["faces"].min() >= 0 and out["faces"].max() < nv
    read_or_refuse(p)  # and read_scan gives a valid scan or one InputError
