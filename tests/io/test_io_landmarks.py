"""read_landmarks / validate_landmarks / ibug68_to_prototype / writers: formats, errors, properties."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anatoface.errors import InputError
from anatoface.io import (
    BOSPHORUS_TO_PROTOTYPE,
    IBUG68_TO_PROTOTYPE,
    ScanWarning,
    UnitsWarning,
    ibug68_to_prototype,
    load_landmarks_for_fit,
    read_landmarks,
    validate_landmarks,
    write_landmarks_csv,
    write_landmarks_json,
    write_landmarks_slicer,
)
from anatoface.prototype.landmarks import LANDMARK_NAMES

HYP = settings(max_examples=50, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture()
def proto_lms(rng):
    names = ["pronasale", "nasion", "exocanthion_R", "exocanthion_L", "gnathion"]
    return {n: rng.normal(scale=50, size=3) for n in names}


def test_json_plain_and_export_forms(tmp_path, proto_lms):
    p = tmp_path / "a.json"
    p.write_text(json.dumps({k: v.tolist() for k, v in proto_lms.items()}))
    got = read_landmarks(p)
    assert list(got) == list(proto_lms)
    for k in proto_lms:
        np.testing.assert_array_equal(got[k], proto_lms[k])
    q = tmp_path / "export.json"  # as written by `anatoface prototype export`
    q.write_text(json.dumps({k: {"vertex": i, "xyz": v.tolist()} for i, (k, v) in enumerate(proto_lms.items())}))
    got = read_landmarks(q, units="cm")
    np.testing.assert_allclose(got["nasion"], proto_lms["nasion"] * 10)


def test_csv_named_with_and_without_header(tmp_path, proto_lms):
    body = "".join(f"{k},{float(v[0])!r},{float(v[1])!r},{float(v[2])!r}\n" for k, v in proto_lms.items())
    for text in (body, "name,x,y,z\n" + body, "# comment\n" + body.replace(",", ";")):
        p = tmp_path / "l.csv"
        p.write_text(text)
        got = read_landmarks(p)
        assert list(got) == list(proto_lms)
        np.testing.assert_array_equal(got["gnathion"], proto_lms["gnathion"])


def test_csv_without_names_gets_point_names_or_given_names(tmp_path):
    p = tmp_path / "pts.csv"
    p.write_text("10,20,30\n40,50,60\n70,80,90\n")
    got = read_landmarks(p)
    assert list(got) == ["point_00", "point_01", "point_02"]
    np.testing.assert_array_equal(got["point_02"], [70, 80, 90])
    with pytest.raises(InputError, match="does not name its 3 points"):
        validate_landmarks(got)
    named = read_landmarks(p, names=["nasion", "pronasale", "gnathion"])
    assert list(validate_landmarks(named)) == ["nasion", "pronasale", "gnathion"]
    with pytest.raises(InputError, match="3 points"):
        read_landmarks(p, names=["nasion"])


def test_meshlab_pp_skips_inactive(tmp_path):
    p = tmp_path / "picked.pp"
    p.write_text("""<!DOCTYPE PickedPoints>
<PickedPoints>
 <DocumentData><DataFileName name="scan.ply"/></DocumentData>
 <point x="1.5" y="2" z="3" active="1" name="pronasale"/>
 <point x="4" y="5" z="6" active="0" name="nasion"/>
 <point x="70" y="80" z="92.5" name="gnathion"/>
</PickedPoints>
""")
    got = read_landmarks(p)
    assert list(got) == ["pronasale", "gnathion"]
    np.testing.assert_array_equal(got["gnathion"], [70, 80, 92.5])


def test_ljson_v2_names_ibug_and_nulls(tmp_path, rng):
    pts = rng.normal(scale=40, size=(68, 3))
    rows = pts.tolist()
    rows[30] = [None, None, None]
    p = tmp_path / "f.ljson"
    p.write_text(json.dumps({"version": 2, "labels": [], "landmarks": {"points": rows, "connectivity": []}}))
    got = read_landmarks(p)
    assert list(got) == [f"ibug_{i:02d}" for i in range(68)]
    assert np.isnan(got["ibug_30"]).all()
    np.testing.assert_array_equal(got["ibug_45"], pts[45])
    with pytest.warns(ScanWarning, match="NaN"):
        fit = validate_landmarks(got, allowed=None)
    assert "ibug_30" not in fit
    proto = load_landmarks_for_fit(p)
    assert "pronasale" not in proto and len(proto) == len(IBUG68_TO_PROTOTYPE) - 1
    np.testing.assert_array_equal(proto["exocanthion_R"], pts[36])


def test_ljson_labels_reorder_grouped_files(tmp_path, rng):
    """Older menpo files group the 68 points as chin, leye, reye, leyebrow, nose, reyebrow, mouth."""
    std = rng.normal(scale=40, size=(68, 3))
    groups = [("chin", range(0, 17)), ("leye", range(36, 42)), ("reye", range(42, 48)),
              ("leyebrow", range(17, 22)), ("nose", range(27, 36)), ("reyebrow", range(22, 27)),
              ("mouth", range(48, 68))]
    file_pts, labels = [], []
    for label, idx in groups:
        labels.append({"label": label, "mask": list(range(len(file_pts), len(file_pts) + len(idx)))})
        file_pts += [std[i].tolist() for i in idx]
    p = tmp_path / "old.ljson"
    p.write_text(json.dumps({"version": 1, "groups": {"LJSON": {
        "labels": labels, "landmarks": {"points": file_pts, "connectivity": []}}}}))
    got = read_landmarks(p)
    np.testing.assert_array_equal(np.vstack(list(got.values())), std)
    # without labels the file order is taken as iBUG order
    p.write_text(json.dumps({"landmarks": {"points": file_pts}}))
    np.testing.assert_array_equal(read_landmarks(p)["ibug_17"], file_pts[17])
    # iBUG group labels whose masks do not add up: the file order, with a warning
    broken = [dict(lab, mask=lab["mask"][:-1]) if lab["label"] == "nose" else lab for lab in labels]
    p.write_text(json.dumps({"version": 1, "groups": {"LJSON": {
        "labels": broken, "landmarks": {"points": file_pts, "connectivity": []}}}}))
    with pytest.warns(ScanWarning, match="incomplete or out of range"):
        assert np.array_equal(read_landmarks(p)["ibug_17"], file_pts[17])


def test_ibug68_mapping_matches_definitions(rng):
    pts = rng.normal(size=(68, 3))
    got = ibug68_to_prototype(pts)
    expected = {"exocanthion_R": 36, "exocanthion_L": 45, "endocanthion_R": 39, "endocanthion_L": 42,
                "pronasale": 30, "subnasale": 33, "cheilion_R": 48, "cheilion_L": 54,
                "labiale_superius": 51, "labiale_inferius": 57, "nasion": 27, "gnathion": 8}
    assert set(got) == set(expected) and set(got) <= set(LANDMARK_NAMES)
    for k, i in expected.items():
        np.testing.assert_array_equal(got[k], pts[i])
    as_dict = ibug68_to_prototype({f"ibug_{i:02d}": p for i, p in enumerate(pts)})
    np.testing.assert_array_equal(as_dict["gnathion"], pts[8])
    partial = ibug68_to_prototype({"ibug_30": pts[30], "ibug_08": pts[8], "ibug_00": pts[0]})
    assert sorted(partial) == ["gnathion", "pronasale"]
    with pytest.raises(InputError, match="68"):
        ibug68_to_prototype(pts[:60])
    with pytest.raises(InputError, match="lack all"):
        ibug68_to_prototype({"ibug_00": pts[0]})


def test_fit_loader_converts_ibug_named_json(tmp_path, rng):
    pts = rng.normal(scale=40, size=(68, 3))
    p = write_landmarks_json(tmp_path / "ibug.json", {f"ibug_{i:02d}": pts[i] for i in (8, 27, 30, 33)})
    got = load_landmarks_for_fit(p)
    assert list(got) == ["pronasale", "subnasale", "nasion", "gnathion"]
    np.testing.assert_array_equal(got["subnasale"], pts[33])


def test_validate_drops_nan_and_counts(proto_lms):
    lm = dict(proto_lms)
    lm["glabella"] = np.array([np.nan, 0, 0])
    with pytest.warns(ScanWarning, match="glabella"):
        out = validate_landmarks(lm)
    assert "glabella" not in out and len(out) == 5
    few = {"pronasale": [0, 0, 1], "nasion": [0, 1, 0], "glabella": [np.nan] * 3}
    with pytest.warns(ScanWarning), pytest.raises(InputError, match="2 usable landmarks"):
        validate_landmarks(few)
    with pytest.raises(InputError, match=r"unknown landmark names \['nose'\]; allowed: glabella"):
        validate_landmarks({"nose": [0, 0, 0], **proto_lms})
    with pytest.raises(InputError, match="shape"):
        validate_landmarks({"nasion": [0, 0]})


def test_invalid_input(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_landmarks(tmp_path / "none.json")
    (tmp_path / "l.txt").write_text("a,1,2,3")
    with pytest.raises(InputError, match="unknown landmark format"):
        read_landmarks(tmp_path / "l.txt")
    (tmp_path / "e.json").write_text("  ")
    with pytest.raises(InputError, match="empty"):
        read_landmarks(tmp_path / "e.json")
    (tmp_path / "b.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        read_landmarks(tmp_path / "b.json")
    (tmp_path / "c.json").write_text('{"nasion": [1, 2]}')
    with pytest.raises(InputError, match="three coordinates"):
        read_landmarks(tmp_path / "c.json")
    (tmp_path / "d.csv").write_text("nasion,1,2,3\nnasion,4,5,6\n")
    with pytest.raises(InputError, match="twice"):
        read_landmarks(tmp_path / "d.csv")
    (tmp_path / "m.csv").write_text("nasion,1,2,3\n4,5,6\n")
    with pytest.raises(InputError, match="row 2"):
        read_landmarks(tmp_path / "m.csv")
    (tmp_path / "x.pp").write_text("<PickedPoints><point x='a' y='1' z='2' name='n'/></PickedPoints>")
    with pytest.raises(InputError, match="not a number"):
        read_landmarks(tmp_path / "x.pp")
    (tmp_path / "y.pp").write_text("<PickedPoints><point")
    with pytest.raises(InputError, match="XML"):
        read_landmarks(tmp_path / "y.pp")
    (tmp_path / "z.ljson").write_text('{"landmarks": {}}')
    with pytest.raises(InputError, match="points"):
        read_landmarks(tmp_path / "z.ljson")
    (tmp_path / "two.csv").write_text("nasion,1,2,3\npronasale,1,20,40\n")
    with pytest.raises(InputError, match="need at least 3"):
        load_landmarks_for_fit(tmp_path / "two.csv")
    with pytest.raises(InputError, match="units"):
        read_landmarks(tmp_path / "two.csv", units="ft")


def test_unit_warning_for_tiny_span(tmp_path):
    p = write_landmarks_json(tmp_path / "cm.json", {"nasion": [0, 3.0, 11.0], "pronasale": [0, 0, 13.1],
                                                    "gnathion": [0, -8.0, 9.5]})
    with pytest.warns(UnitsWarning, match="implausible"):
        read_landmarks(p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = read_landmarks(p, units="cm")
    np.testing.assert_allclose(got["pronasale"], [0, 0, 131.0])


def test_writers_atomic_and_round_trip(tmp_path, proto_lms):
    lm = dict(proto_lms)
    lm["glabella"] = np.array([np.nan, 1.0, 2.0])
    for writer, name in ((write_landmarks_json, "o.json"), (write_landmarks_csv, "o.csv")):
        p = writer(tmp_path / name, lm)
        got = read_landmarks(p)
        assert list(got) == list(lm)
        np.testing.assert_array_equal(got["glabella"], lm["glabella"])
        for k in proto_lms:
            np.testing.assert_array_equal(got[k], lm[k])
    with pytest.raises(InputError, match="shape"):
        write_landmarks_json(tmp_path / "bad.json", {"nasion": [1, 2]})
    with pytest.raises(InputError, match="does not exist"):
        write_landmarks_json(tmp_path / "no" / "dir.json", proto_lms)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.csv", "o.json"]


# ---------------------------------------------------------------- property tests

names_st = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_RL0123456789", min_size=1, max_size=12).filter(
    lambda s: not s[0].isdigit())
coord = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
lms_st = st.dictionaries(names_st, st.tuples(coord, coord, coord), min_size=1, max_size=25)


@HYP
@given(lms=lms_st, fmt=st.sampled_from(["json", "csv", "pp"]))
def test_landmark_round_trip_property(tmp_path_factory, lms, fmt):
    p = tmp_path_factory.mktemp("lm") / f"l.{fmt}"
    if fmt == "json":
        write_landmarks_json(p, lms)
    elif fmt == "csv":
        write_landmarks_csv(p, lms)
    else:
        pts = "".join(f'<point name="{k}" x="{v[0]!r}" y="{v[1]!r}" z="{v[2]!r}"/>' for k, v in lms.items())
        p.write_text(f"<PickedPoints>{pts}</PickedPoints>")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = read_landmarks(p)
    assert list(got) == list(lms)
    for k, v in lms.items():
        np.testing.assert_array_equal(got[k], v)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=300),
                      st.text(alphabet='{}[]":,0123456789.- abcnul<>/=\'\nxyzpoint', max_size=200).map(str.encode)),
       suffix=st.sampled_from([".json", ".csv", ".pp", ".ljson", ".fcsv"]))
def test_junk_raises_input_error_only(tmp_path_factory, data, suffix):
    p = tmp_path_factory.mktemp("junk") / f"j{suffix}"
    p.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            got = read_landmarks(p)
        except InputError:
            return
    assert all(np.asarray(v).shape == (3,) for v in got.values())


def test_absurd_landmark_files_are_input_errors(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(InputError, match="nested too deep"):
        read_landmarks(deep)
    huge = tmp_path / "huge.json"
    huge.write_text(json.dumps({"pronasale": [1e308, 0, 0]}))
    with pytest.raises(InputError, match="beyond"):
        read_landmarks(huge)


# ---------------------------------------------------------------- 3D Slicer markups

def _mrk_json(points, space="LPS", status=None):
    cps = []
    for i, (label, pos) in enumerate(points.items()):
        cp = {"id": str(i + 1), "label": label, "position": [float(c) for c in pos]}
        if status and label in status:
            cp["positionStatus"] = status[label]
        cps.append(cp)
    return json.dumps({"@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/"
                                  "Markups/Resources/Schema/markups-schema-v1.0.3.json#",
                       "markups": [{"type": "Fiducial", "coordinateSystem": space, "controlPoints": cps}]})


def _fcsv(points, version="4.11", space="LPS"):
    head = [f"# Markups fiducial file version = {version}", f"# CoordinateSystem = {space}",
            "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID"]
    rows = [f"vtkMRMLMarkupsFiducialNode_{i},{float(p[0])!r},{float(p[1])!r},{float(p[2])!r},0,0,0,1,1,1,0,{k},,"
            for i, (k, p) in enumerate(points.items())]
    return "\n".join(head + rows) + "\n"


def test_slicer_mrk_json_in_the_scans_coordinates(tmp_path, proto_lms):
    """LPS markups are kept for an LPS (or undeclared) scan and turned for a RAS one; labels can be renamed."""
    p = tmp_path / "face.mrk.json"
    p.write_text(_mrk_json(proto_lms, status={"gnathion": "missing"}))
    got = read_landmarks(p)
    assert list(got) == list(proto_lms)
    np.testing.assert_array_equal(got["pronasale"], proto_lms["pronasale"])
    assert np.isnan(got["gnathion"]).all()  # a point not placed yet
    np.testing.assert_array_equal(read_landmarks(p, space="LPS")["nasion"], proto_lms["nasion"])
    ras = read_landmarks(p, space="RAS")["nasion"]
    np.testing.assert_array_equal(ras, proto_lms["nasion"] * [-1, -1, 1])
    generic = {f"F-{i + 1}": v for i, v in enumerate(proto_lms.values())}
    p.write_text(_mrk_json(generic, space="RAS"))
    named = read_landmarks(p, names=list(proto_lms), space="RAS")
    assert list(named) == list(proto_lms)
    np.testing.assert_array_equal(named["exocanthion_R"], proto_lms["exocanthion_R"])
    with pytest.raises(InputError, match="does not name its 5 points.*label each point"):
        load_landmarks_for_fit(p)
    with pytest.raises(InputError, match="2 landmark names given .* 5 control points"):
        read_landmarks(p, names=["pronasale", "nasion"])
    with pytest.raises(InputError, match="space"):
        read_landmarks(p, space="XYZ")


def test_slicer_fcsv_versions_and_coordinate_systems(tmp_path, proto_lms):
    """Legacy .fcsv: the label column names the points; Slicer < 4.11 saved meshes in RAS, later in LPS."""
    p = tmp_path / "face.fcsv"
    p.write_text(_fcsv(proto_lms, version="4.10", space="0"))  # RAS markups of a RAS-era Slicer
    got = read_landmarks(p)
    assert list(got) == list(proto_lms)
    np.testing.assert_array_equal(got["pronasale"], proto_lms["pronasale"])
    p.write_text(_fcsv(proto_lms, version="4.11", space="RAS"))  # RAS markups beside an LPS mesh
    np.testing.assert_array_equal(read_landmarks(p)["pronasale"], proto_lms["pronasale"] * [-1, -1, 1])
    np.testing.assert_array_equal(read_landmarks(p, space="RAS")["pronasale"], proto_lms["pronasale"])
    p.write_text(_fcsv(proto_lms, version="5.6", space="LPS"))
    np.testing.assert_array_equal(load_landmarks_for_fit(p)["nasion"], proto_lms["nasion"])
    p.write_text(_fcsv(proto_lms, space="ABC"))
    with pytest.raises(InputError, match="unknown coordinate system"):
        read_landmarks(p)


def test_slicer_files_with_generic_labels_do_not_name_their_points(tmp_path, proto_lms):
    from anatoface.io.landmarks import names_its_points

    generic = {f"F-{i + 1}": v for i, v in enumerate(proto_lms.values())}
    (tmp_path / "a.fcsv").write_text(_fcsv(generic))
    (tmp_path / "b.mrk.json").write_text(_mrk_json(generic))
    (tmp_path / "c.mrk.json").write_text(_mrk_json(proto_lms))
    assert not names_its_points(tmp_path / "a.fcsv") and not names_its_points(tmp_path / "b.mrk.json")
    assert names_its_points(tmp_path / "c.mrk.json")
    numbered = {str(i + 1): v for i, v in enumerate(proto_lms.values())}  # a numbered landmark template
    (tmp_path / "e.mrk.json").write_text(_mrk_json(numbered))
    assert not names_its_points(tmp_path / "e.mrk.json")
    with pytest.raises(InputError, match="does not name its 5 points"):
        load_landmarks_for_fit(tmp_path / "e.mrk.json")
    assert list(load_landmarks_for_fit(tmp_path / "e.mrk.json", names=list(proto_lms))) == list(proto_lms)
    with pytest.raises(InputError, match="only for CSV files without names and for 3D Slicer"):
        write_landmarks_json(tmp_path / "d.json", proto_lms)
        read_landmarks(tmp_path / "d.json", names=list(proto_lms))


def test_slicer_markups_without_point_list_or_with_mixed_systems(tmp_path):
    p = tmp_path / "line.mrk.json"
    p.write_text(json.dumps({"markups": [{"type": "Line", "controlPoints": []}]}))
    with pytest.raises(InputError, match="without a point list .*Line"):
        read_landmarks(p)
    p.write_text(json.dumps({"markups": [
        {"type": "Fiducial", "coordinateSystem": "LPS", "controlPoints": [{"label": "nasion", "position": [0, 0, 1]}]},
        {"type": "Fiducial", "coordinateSystem": "RAS", "controlPoints": [{"label": "pronasale", "position": [0, 0, 2]}]},
    ]}))
    with pytest.raises(InputError, match="several or unknown coordinate systems"):
        read_landmarks(p)
    p.write_text(json.dumps({"markups": [{"type": "Fiducial", "controlPoints": [
        {"label": "nasion", "position": [0, 0, 1]}, {"label": "nasion", "position": [0, 0, 2]}]}]}))
    with pytest.raises(InputError, match="appears twice"):
        read_landmarks(p)


def test_slicer_writer_round_trip(tmp_path, proto_lms):
    """write_landmarks_slicer writes the scan's coordinates with its system; NaN points as not placed."""
    lms = dict(proto_lms, gnathion=np.full(3, np.nan))
    for space in (None, "LPS", "RAS"):
        p = write_landmarks_slicer(tmp_path / f"{space}.mrk.json", lms, space=space)
        doc = json.loads(p.read_text())
        assert doc["markups"][0]["coordinateSystem"] == (space or "LPS")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            back = read_landmarks(p, space=space)
        assert list(back) == list(lms) and np.isnan(back["gnathion"]).all()
        np.testing.assert_array_equal(back["nasion"], lms["nasion"])
    other = read_landmarks(tmp_path / "RAS.mrk.json", space="LPS")
    np.testing.assert_array_equal(other["nasion"], lms["nasion"] * [-1, -1, 1])
    with pytest.raises(InputError, match="space"):
        write_landmarks_slicer(tmp_path / "x.mrk.json", lms, space="ras")
    assert not (tmp_path / "x.mrk.json").exists()


def _lm3(path, points, info=True):
    """A Bosphorus .lm3 file: header, information block, count, then label and x y z lines (CRLF)."""
    rows = ["# 3D landmark coordinates"] + (["*", "Landmarking software: manual", ""] if info else [""])
    rows.append(f"{len(points)} landmarks:")
    for label, (x, y, z) in points.items():
        rows += [label, f"{x:.4f} {y:.4f} {z:.4f}"]
    path.write_bytes(("\r\n".join(rows) + "\r\n").encode())
    return path


_BOS_OF = {v: k for k, v in BOSPHORUS_TO_PROTOTYPE.items()}


@pytest.mark.parametrize("mirror_labels", [False, True])
def test_bosphorus_lm3_maps_to_prototype_names_and_settles_the_sides(prototype, tmp_path, mirror_labels):
    """Whichever side the labels' "left" names, the points come back under the subject's own sides."""
    from anatoface.io import load_landmarks_for_fit, read_landmarks

    v = prototype.skin.vertices
    pts = {}
    for name, i in prototype.landmarks.items():
        if name in _BOS_OF:
            label = _BOS_OF[name]
            if mirror_labels:
                label = label.replace("left", "@").replace("right", "left").replace("@", "right")
                label = label.replace("Left", "@").replace("Right", "Left").replace("@", "Right")
            pts[label] = v[i]
    pts["Outer left eyebrow"] = v[prototype.landmarks["glabella"]] + [30.0, 0, 0]  # not mapped
    pts["Left ear lobe"] = [np.nan, np.nan, np.nan]
    p = _lm3(tmp_path / "bs000_N_N_0.lm3", pts, info=not mirror_labels)
    raw = read_landmarks(p)
    assert list(raw)[0] in pts and len(raw) == len(pts)
    got = load_landmarks_for_fit(p)
    assert set(got) == set(_BOS_OF)
    for name in got:
        np.testing.assert_allclose(got[name], v[prototype.landmarks[name]], atol=1e-3)


@pytest.mark.parametrize("text, match", [
    ("# 3D landmark coordinates\n\n3 landmarks:\nNose tip\n0 0 0\n", "says 3 landmarks but holds 1"),
    ("# nothing here\n", "no 'N landmarks:' line"),
    ("#\n\n1 landmarks:\nNose tip\n0 zero 0\n", "not a number"),
    ("#\n\n2 landmarks:\nOuter left eyebrow\n0 0 0\nOuter right eyebrow\n50 0 0\n", "lack all of the mapped"),
])
def test_bosphorus_lm3_bad_files(tmp_path, text, match):
    from anatoface.io import load_landmarks_for_fit

    p = tmp_path / "a.lm3"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        load_landmarks_for_fit(p)


def test_bosphorus_without_a_mapped_point():
    from anatoface.io import bosphorus_to_prototype

    with pytest.raises(InputError, match="lack all"):
        bosphorus_to_prototype({"Left ear lobe": [0, 0, 0]})


@pytest.mark.parametrize("suffix", [".pp", ".fcsv"])
def test_pp_and_fcsv_writers_round_trip(tmp_path, suffix):
    from anatoface.io import write_landmarks_fcsv, write_landmarks_pp

    pts = {"pronasale": [1.5, -2.25, 3.0], "nasion": [0.1, 0.2, 0.30000000000000004], "odd <&\"> name": [4, 5, 6],
           "gone": [np.nan, np.nan, np.nan]}
    p = tmp_path / f"s{suffix}"
    if suffix == ".pp":
        write_landmarks_pp(p, pts, mesh_name="skin.ply")
    else:
        write_landmarks_fcsv(p, pts, space="RAS")
    back = read_landmarks(p, space="RAS") if suffix == ".fcsv" else read_landmarks(p)
    placed = {k: v for k, v in pts.items() if k != "gone"}
    if suffix == ".pp":  # inactive points are skipped by MeshLab and by the reader
        assert list(back) == list(placed)
    for k, v in placed.items():
        assert back[k].tolist() == [float(c) for c in v]


def test_pp_and_fcsv_writers_invalid_input(tmp_path):
    from anatoface.io import write_landmarks_fcsv, write_landmarks_pp

    with pytest.raises(InputError, match="shape"):
        write_landmarks_pp(tmp_path / "a.pp", {"a": [1, 2]})
    with pytest.raises(InputError, match="dict"):
        write_landmarks_fcsv(tmp_path / "a.fcsv", [[1, 2, 3]])
    with pytest.raises(InputError):
        write_landmarks_fcsv(tmp_path / "a.fcsv", {"a": [1, 2, 3]}, space="XYZ")
    assert not any(tmp_path.iterdir())


def test_pts_round_trip_names_ibug(tmp_path, rng):
    """iBUG ``.pts`` (3D): written and read back in order; 68 points are the iBUG-68 names."""
    from anatoface.io import write_landmarks_pts

    pts = rng.normal(0, 40, (68, 3))
    p = write_landmarks_pts(tmp_path / "f.pts", pts)
    got = read_landmarks(p, units="mm")
    assert list(got) == [f"ibug_{i:02d}" for i in range(68)]
    np.testing.assert_array_equal(np.stack(list(got.values())), pts)
    five = write_landmarks_pts(tmp_path / "g.pts", pts[:5])
    assert list(read_landmarks(five, units="mm")) == [f"point_{i:02d}" for i in range(5)]


@pytest.mark.parametrize("text, words", [
    ("version: 1\nn_points: 2\n{\n1 2\n3 4\n}\n", "2D .pts"),
    ("version: 1\nn_points: 3\n{\n1 2 3\n}\n", "says 3 points but holds 1"),
    ("1 2 3\n", "not an iBUG .pts file"),
    ("version: 1\nn_points: 1\n{\n1 x 3\n}\n", "point 0"),
])
def test_pts_invalid_input(tmp_path, text, words):
    p = tmp_path / "bad.pts"
    p.write_text(text)
    with pytest.raises(InputError, match=words):
        read_landmarks(p, units="mm")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(*[st.floats(-1e4, 1e4, allow_nan=False)] * 3), min_size=1, max_size=70))
def test_pts_round_trip_property(tmp_path, rows):
    from anatoface.io import write_landmarks_pts

    p = write_landmarks_pts(tmp_path / "h.pts", np.array(rows, dtype=np.float64).reshape(-1, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tiny or huge spans warn about units
        got = read_landmarks(p)
    np.testing.assert_array_equal(np.stack(list(got.values())), np.array(rows).reshape(-1, 3))
