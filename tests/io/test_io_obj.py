"""read_obj: the vectorised reader of regular files agrees with the line-by-line reader on every file."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.io.obj import _read_lines, _read_regular, read_obj

HYP = settings(max_examples=150, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
FIELDS = ("vertices", "colors", "uv", "normals", "faces", "face_uv", "face_material", "face_polygon",
          "face_normal")


def _text(p) -> str:
    return p.read_bytes().decode("utf-8", errors="replace")


def _same(a, b) -> None:
    for k in FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        assert (x is None) == (y is None), k
        if x is not None:
            assert x.shape == y.shape and x.dtype == y.dtype, k
            np.testing.assert_array_equal(x, y, err_msg=k)
    assert a.materials == b.materials and a.mtllib == b.mtllib


@st.composite
def obj_text(draw):
    """OBJ files as exporters write them, with now and then a form only the line reader takes."""
    nv = draw(st.integers(3, 12))
    coord = st.floats(-500, 500, allow_nan=False, width=32)
    colours = draw(st.booleans())
    rows = ["# exported"] + [f"mtllib face{k}.mtl" for k in range(draw(st.integers(0, 2)))]
    for _ in range(nv):
        c = [draw(coord) for _ in range(3)]
        extra = [draw(st.integers(0, 255)) for _ in range(3)] if colours else []
        rows.append("v " + " ".join(repr(float(x)) for x in c + extra))
    nt = draw(st.integers(0, 6))
    rows += [f"vt {draw(st.floats(0, 1)):.6f} {draw(st.floats(0, 1)):.6f}" for _ in range(nt)]
    nn = draw(st.integers(0, 4))
    rows += [f"vn 0 0 {draw(st.sampled_from([1, -1]))}" for _ in range(nn)]
    forms = ["a"] + (["a/b"] if nt else []) + (["a//c"] if nn else []) + (["a/b/c"] if nt and nn else [])
    form = draw(st.sampled_from(forms))
    for _ in range(draw(st.integers(0, 8))):
        if draw(st.integers(0, 4)) == 0:
            rows.append(f"usemtl {draw(st.sampled_from(['skin', 'lips', 'eyes']))}")
        k = draw(st.integers(3, 5))
        corners = []
        for _ in range(k):
            a = draw(st.integers(1, nv))
            b = draw(st.integers(1, max(nt, 1)))
            c = draw(st.integers(1, max(nn, 1)))
            corners.append({"a": f"{a}", "a/b": f"{a}/{b}", "a//c": f"{a}//{c}", "a/b/c": f"{a}/{b}/{c}"}[form])
        rows.append("f " + " ".join(corners))
    irregular = draw(st.sampled_from(["", "", "", "negative", "indent", "mixed", "g", "crlf", "cr"]))
    if irregular == "negative" and any(r.startswith("f ") for r in rows):
        rows.append("f -1 -2 -3")
    elif irregular == "indent":
        rows.insert(len(rows) // 2, "  # an indented comment")
    elif irregular == "mixed" and nt:
        rows.append("f 1/1 2 3")
    elif irregular == "g":
        rows.insert(1, "g head")
        rows.append("s off")
    sep = {"crlf": "\r\n", "cr": "\r"}.get(irregular, "\n")
    return sep.join(rows) + sep


@given(obj_text())
@HYP
def test_the_fast_reader_agrees_with_the_line_reader(tmp_path, text):
    p = tmp_path / "m.obj"
    p.write_bytes(text.encode())
    try:
        slow = _read_lines(p, _text(p))
    except InputError:
        with pytest.raises(InputError):
            read_obj(p)
        return
    fast = _read_regular(_text(p))
    if fast is not None:
        _same(fast, slow)
    _same(read_obj(p), slow)


def test_regular_files_take_the_fast_path_and_irregular_ones_do_not(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl a\nf 1/1 2/2 3/3\n"
                 "usemtl b\nf 2/2 4/1 3/3\n")
    d = _read_regular(_text(p))
    assert d is not None and d.materials == ["a", "b"] and d.face_material.tolist() == [0, 1]
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n")  # relative indices
    assert _read_regular(_text(p)) is None and read_obj(p).faces.tolist() == [[0, 1, 2]]
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 5\n")
    with pytest.raises(InputError, match="does not exist"):
        read_obj(p)


def test_faces_of_different_forms_whose_token_counts_coincide(tmp_path):
    """a/b first, then a/b/c and a faces: as many numbers as all-a/b faces would have, yet not that form."""
    p = tmp_path / "m.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\nvn 0 0 1\n"
                 "f 1/1 2/2 3/3\nf 2/2/1 4/1/1 3/3/1\nf 1 2 4\n")
    assert _read_regular(_text(p)) is None
    d = read_obj(p)
    assert d.faces.tolist() == [[0, 1, 2], [1, 3, 2], [0, 1, 3]]
