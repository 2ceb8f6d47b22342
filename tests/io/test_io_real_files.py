"""Real public scans and landmark files from the data mirror (``ANATOFACE_DATA``)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from anatoface import assets
from anatoface.errors import InputError
from anatoface.io import (
    load_landmarks_for_fit,
    read_landmarks,
    read_scan,
    validate_landmarks,
    write_mesh,
)


@pytest.fixture(scope="module")
def james(data_dir):
    for key in ("scans/james/james.obj", "scans/james/james.obj.mtl", "scans/james/james.jpg"):
        assets.fetch(key)
    return read_scan(assets.fetch("scans/james/james.obj"))


def test_james_obj_texture_via_mtl(james, data_dir):
    s = james
    # james.obj has 6393 `v` lines and 6680 `vt` lines (UV seams); vertex order is the file's
    assert s.vertices.shape == (6393, 3) and s.faces.shape == (12228, 3)
    first = [float(x) for x in next(ln for ln in open(s.path) if ln.startswith("v ")).split()[1:4]]
    np.testing.assert_array_equal(s.vertices[0], first)
    assert s.texture.resolve() == (data_dir / "scans" / "james" / "james.jpg").resolve()
    assert s.uv.shape == (6393, 2) and s.corner_uv.shape == (12228, 3, 2)
    assert np.isfinite(s.corner_uv).all() and (s.corner_uv >= 0).all() and (s.corner_uv <= 1).all()
    assert 150 < s.diagonal < 500  # a face, in mm
    assert s.normals_source == "faces" and np.allclose(np.linalg.norm(s.normals, axis=1), 1)


def test_james_ljson_lies_on_scan_and_converts(james):
    lms = read_landmarks(assets.fetch("scans/james/james.ljson"))
    assert len(lms) == 68 and list(lms)[0] == "ibug_00"
    pts = np.vstack(list(lms.values()))
    dist, _ = cKDTree(james.vertices).query(pts)
    assert np.median(dist) < 3.0  # same frame and unit as the mesh
    fit = load_landmarks_for_fit(assets.fetch("scans/james/james.ljson"))
    assert len(fit) == 12
    np.testing.assert_array_equal(fit["pronasale"], lms["ibug_30"])

    # james.ljson groups its points (chin, leye, reye, leyebrow, nose, reyebrow, mouth), not in
    # iBUG order; after reordering, the mapped points have adult proportions (Farkas 1994, mm)
    def d(a, b):
        return np.linalg.norm(fit[a] - fit[b])

    assert 80 < d("exocanthion_R", "exocanthion_L") < 110
    assert 25 < d("endocanthion_R", "endocanthion_L") < 45
    assert 40 < d("cheilion_R", "cheilion_L") < 65
    assert 100 < d("nasion", "gnathion") < 150
    # and _L is the subject's left: +x of a frame with y up (gnathion -> nasion) and z out of the face
    up = fit["nasion"] - fit["gnathion"]
    forward = fit["pronasale"] - (fit["exocanthion_R"] + fit["exocanthion_L"] + fit["gnathion"]) / 3
    left = np.cross(up, forward)
    for name in ("exocanthion", "endocanthion", "cheilion"):
        assert np.dot(fit[name + "_L"] - fit[name + "_R"], left) > 0


@pytest.mark.parametrize(("key", "n_vertices", "diag"), [
    ("scans/demoface/DemoFace_10K.obj", 10000, (600, 900)),
    ("scans/nefertiti/nefertiti-lowres.obj", 35002, (500, 800)),
])
def test_other_real_scans(data_dir, key, n_vertices, diag):
    path = assets.fetch(key) if key in assets.ASSETS else data_dir / key
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # mm scans of a head or bust: no unit warning
        s = read_scan(path)
    assert len(s.vertices) == n_vertices
    assert diag[0] < s.diagonal < diag[1]
    assert s.texture is None and np.isfinite(s.normals).all()


def test_meshmonk_template_landmarks_are_unnamed(data_dir):
    p = data_dir / "meshmonk" / "TemplateLandmarks.csv"
    lms = read_landmarks(p)
    assert list(lms) == [f"point_{i:02d}" for i in range(5)]
    np.testing.assert_allclose(lms["point_02"], [1.9291, 18.14, 53.572])
    with pytest.raises(InputError, match="does not name its 5 points"):
        validate_landmarks(lms)
    # naming the rows makes them usable (MeshMonk's order: two eye corners, nose tip, mouth corners)
    named = read_landmarks(p, names=MESHMONK_FIVE)
    assert len(validate_landmarks(named)) == 5


MESHMONK_FIVE = ["endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"]


@pytest.mark.parametrize("path", ["meshmonk/TemplateLandmarks.csv", "scans/demoface/DemoFaceLandmarks.csv"])
def test_meshmonk_five_points_are_the_inner_eye_corners_nose_tip_and_mouth_corners(data_dir, prototype, path):
    """The names README gives MeshMonk's files fit the prototype's landmarks by a similarity within ~2 mm."""
    from anatoface.align import umeyama
    from anatoface.io.landmarks import load_landmarks_for_fit

    lms = load_landmarks_for_fit(data_dir / path, names=MESHMONK_FIVE)
    src = prototype.landmark_positions(MESHMONK_FIVE)
    dst = np.array([lms[n] for n in MESHMONK_FIVE])
    t = umeyama(src, dst, scale=True)
    res = np.linalg.norm(t.apply(src) - dst, axis=1)
    assert res.max() < 3.0, res  # naming them the outer eye corners leaves far larger residuals


def test_real_scan_round_trips_through_writers(james, tmp_path):
    for suffix in (".ply", ".obj", ".glb"):
        kw = {"uv": np.nan_to_num(james.uv), "texture": james.texture} if suffix != ".ply" else {}
        p = write_mesh(tmp_path / f"james{suffix}", james.vertices, james.faces, **kw)
        back = read_scan(p)
        tol = 1e-4 if suffix == ".glb" else 0.0
        np.testing.assert_allclose(back.vertices, james.vertices, atol=tol, rtol=0)
        np.testing.assert_array_equal(back.faces, james.faces)
        if suffix != ".ply":
            assert back.texture is not None or back.texture_image is not None
