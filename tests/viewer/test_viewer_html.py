"""The HTML page builder and the scene data it draws (no browser; see test_viewer_browser.py)."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
from viewer_testdata import JAMES, fake_muscles, grid_mesh, small_bundle

from anatoface.errors import InputError
from anatoface.viewer import (
    ScanMesh,
    build_page,
    load_morph_targets,
    load_scan,
    muscle_lines,
    page_data,
    skin_distance,
    write_page,
)
from anatoface.viewer.html import report_rows
from anatoface.viewer.scene import distance_range, split_seams


def _payload(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="anatoface-data">(.*?)</script>', page, re.S)
    assert m is not None
    return json.loads(m.group(1))


def _decode(s: str, dtype) -> np.ndarray:
    return np.frombuffer(base64.b64decode(s), dtype=dtype)


def test_skin_distance_to_a_parallel_sheet_is_the_gap():
    scan_v, scan_f = grid_mesh(20, size=140.0, z=0.0)
    b = small_bundle(lift_mm=2.5)
    d = skin_distance(b, ScanMesh(scan_v, scan_f))
    np.testing.assert_allclose(d, 2.5, atol=1e-9)


def test_surface_distance_matches_exact_closest_points():
    import trimesh

    from anatoface.mesh import MeshClosestPoint
    from anatoface.viewer.scene import surface_distance

    rng = np.random.default_rng(3)
    m = trimesh.creation.icosphere(subdivisions=3, radius=50.0)
    v, f = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    p = rng.normal(size=(500, 3))
    p = p / np.linalg.norm(p, axis=1, keepdims=True) * rng.uniform(40, 60, (500, 1))
    _, exact, _, _ = MeshClosestPoint(v, f).query(p)
    d = surface_distance(v, f, p)
    np.testing.assert_allclose(d, exact, atol=1e-9)
    # point cloud: on its points, zero
    np.testing.assert_allclose(surface_distance(v, np.zeros((0, 3)), v[:5]), 0.0, atol=1e-6)


def test_cloud_distance_is_to_the_sampled_surface_not_the_nearest_point():
    from anatoface.viewer.scene import surface_distance

    rng = np.random.default_rng(4)
    # a sphere of radius 50 mm sampled about every 2.3 mm (Fibonacci points)
    n = 6000
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    cloud = 50.0 * np.c_[np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    off = rng.uniform(-3.0, 3.0, 400)
    p = u * (50.0 + off)[:, None]
    d = surface_distance(cloud, np.zeros((0, 3)), p)
    assert np.abs(d - np.abs(off)).max() < 0.1  # the patch planes' sagitta on the curved surface
    nearest = np.min(np.linalg.norm(p[:, None] - cloud[None], axis=2), axis=1)
    assert np.abs(nearest - np.abs(off)).mean() > 2 * np.abs(d - np.abs(off)).mean()
    # beside a flat patch: its distance to the patch's edge, roughly
    g = np.stack(np.meshgrid(np.arange(0, 40, 2.0), np.arange(0, 40, 2.0)), -1).reshape(-1, 2)
    plate = np.c_[g, np.zeros(len(g))]
    d = surface_distance(plate, np.zeros((0, 3)), np.array([[48.0, 20.0, 0.0], [20.0, 20.0, 4.0]]))
    assert abs(d[0] - 10.0) < 2.0 and abs(d[1] - 4.0) < 1e-9


def test_skin_distance_prefers_stored_values_and_handles_point_clouds():
    b = small_bundle(lift_mm=1.0)
    stored = np.linspace(0, 3, len(b.skin_vertices))
    np.testing.assert_allclose(skin_distance(b.replace(extra={"skin_distance": -stored}), None), stored)
    assert skin_distance(b, None) is None
    scan_v, _ = grid_mesh(12, z=0.0)
    d = skin_distance(b, ScanMesh(scan_v, np.zeros((0, 3), np.int64)))
    np.testing.assert_allclose(d, 1.0, atol=1e-9)


def test_distance_range_is_a_nice_upper_percentile():
    d = np.linspace(0, 3.3, 1000)
    assert distance_range(d) == 4.0  # 95th percentile 3.1 mm
    assert distance_range(d * 0.1) == 0.5
    status = np.r_[np.ones(500), np.zeros(500)]
    assert distance_range(d, status) == 2.0  # only the data-attached half counts
    assert distance_range(None) == 5.0


def test_split_seams_gives_each_corner_its_uv():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    f = np.array([[0, 1, 2], [1, 3, 2]])
    uv = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0.5], [1, 1]])
    fu = np.array([[0, 1, 2], [3, 4, 2]])  # vertex 1 has two UVs
    w, g, t, _ = split_seams(v, f, uv, fu)
    assert len(w) == 5
    np.testing.assert_array_equal(w[g], v[f])
    np.testing.assert_array_equal(t[g], uv[fu])


def test_muscle_lines_draws_each_kind():
    b = small_bundle()
    lm = {"cheilion_R": 40, "cheilion_L": 43, "zygion_R": 60, "zygion_L": 63, "glabella": 100,
          "nasion": 88, "labiale_superius": 65}
    m = fake_muscles(b.skin_vertices, b.skin_faces, lm)
    out = muscle_lines(m, b.skin_vertices, b.skin_faces)
    assert set(out) == {"linear", "sheet", "sphincter"}
    lin = out["linear"]
    assert lin["segments"].shape == (2, 2, 3) and lin["names"] == ["zygomaticus_major_R", "zygomaticus_major_L"]
    # linear fibres end at the skin insertion vertex
    np.testing.assert_allclose(lin["segments"][0, 1], b.skin_vertices[40])
    assert out["sheet"]["segments"].shape == (5, 2, 3)
    sph = out["sphincter"]["segments"]
    # a closed polyline: each segment starts where the previous one ended
    np.testing.assert_allclose(sph[1:, 0], sph[:-1, 1])
    np.testing.assert_allclose(sph[0, 0], sph[-1, 1])


def test_muscle_lines_skips_malformed_entries():
    v, f = grid_mesh(4)
    m = {"muscles": [{"kind": "linear", "name": "bad", "fibre": {"attachment": [0, 0]}},
                     {"kind": "weird", "name": "w"}, "not a dict",
                     {"kind": "linear", "name": "far", "fibre": {"attachment": [0, 0, -5],
                                                                "insertion": {"face": 999, "bary": [1, 0, 0]}}},
                     {"kind": "sphincter", "name": "s", "centre": [0, 0, 0], "axis_u": [1, 0, 0],
                      "axis_v": [0, 1, 0], "semi_u_mm": 3, "semi_v_mm": 2}]}
    out = muscle_lines(m, v, f)
    assert list(out) == ["sphincter"]
    r = np.linalg.norm(out["sphincter"]["segments"][:, 0, :2] / [3, 2], axis=1)
    np.testing.assert_allclose(r, 1.0)
    assert muscle_lines(None, v, f) == {}


def test_morph_targets_from_extra_and_from_expressions_npz(tmp_path):
    b = small_bundle()
    n = len(b.skin_vertices)
    d = np.zeros((2, n, 3), np.float32)
    d[0, :, 2] = 1.0
    b1 = b.replace(extra={"morph_names": np.array(["smile", "zygomaticus_major_R"]), "morph_targets": d},
                   muscles={"muscles": [{"kind": "linear", "name": "zygomaticus_major_R"}]})
    mt = load_morph_targets(b1)
    assert mt.names == ["smile", "zygomaticus_major_R"] and mt.groups == ["expression", "muscle"]
    np.testing.assert_allclose(mt.deltas, d)
    # absolute positions in expressions.npz become displacements
    np.savez(tmp_path / "expressions.npz", names=np.array(["up"]), positions=(b.skin_vertices + [0, 3, 0])[None])
    mt = load_morph_targets(b, tmp_path)
    np.testing.assert_allclose(mt.deltas[0], np.tile([0, 3, 0], (n, 1)), atol=1e-5)
    # wrong shapes are ignored, not fatal
    np.savez(tmp_path / "expressions.npz", names=np.array(["x"]), targets=np.zeros((1, 5, 3)))
    assert load_morph_targets(b, tmp_path) is None
    assert load_morph_targets(b) is None


def test_page_is_self_contained_and_carries_the_layers():
    b = small_bundle(lift_mm=2.0)
    lm = {"cheilion_R": 40, "cheilion_L": 43, "zygion_R": 60, "zygion_L": 63, "glabella": 100,
          "nasion": 88, "labiale_superius": 65}
    b = b.replace(muscles=fake_muscles(b.skin_vertices, b.skin_faces, lm),
                  skull_vertices=b.skin_vertices - [0, 0, 10], skull_faces=b.skin_faces)
    scan_v, scan_f = grid_mesh(20, size=140.0, z=0.0)
    page = build_page(b, scan=ScanMesh(scan_v, scan_f))
    # offline: no external scripts, styles or fetches
    assert not re.search(r"<script[^>]+src=", page)
    assert "<link" not in page and "cdn." not in page.lower()
    assert "window.__anatoface" in page
    data = _payload(page)
    pos = _decode(data["skin"]["positions"], "<f4").reshape(-1, 3)
    np.testing.assert_allclose(pos, b.skin_vertices, atol=1e-4)
    idx = _decode(data["skin"]["indices"], "<u2").reshape(-1, 3)
    np.testing.assert_array_equal(idx, b.skin_faces)
    np.testing.assert_allclose(_decode(data["skin"]["distance"], "<f4"), 2.0, atol=1e-5)
    assert data["colormap"]["max_mm"] == 2.0
    np.testing.assert_array_equal(_decode(data["skin"]["status"], "u1"), (b.status > 0).astype(np.uint8))
    assert data["scan"] is not None and data["scan"]["points"] is False
    assert data["skull"] is not None
    assert data["muscle_kinds"] == ["linear", "sheet", "sphincter"]
    assert data["landmarks"]["residual_mm"] == [2.0, 2.0, 2.0]
    assert ["iterations", "7"] in data["report"]
    assert ["scan→skin distance · median (mm)", "2"] in data["report"]


def test_unknown_distances_are_left_uncoloured(tmp_path):
    from anatoface.viewer import render_preview

    b = small_bundle()
    d = np.full(len(b.skin_vertices), np.nan)
    d[::2] = 1.0
    b = b.replace(extra={"skin_distance": d})
    data = page_data(b)
    sent = _decode(data["skin"]["distance"], "<f4")
    np.testing.assert_array_equal(sent[1::2], -1.0)
    np.testing.assert_array_equal(sent[::2], 1.0)
    assert data["skin"]["distance_stats"]["median"] == 1.0
    render_preview(b.replace(extra={"skin_distance": np.full(len(d), np.nan)}), tmp_path / "p.png")
    assert (tmp_path / "p.png").is_file()


def test_page_without_scan_or_optional_layers():
    b = small_bundle(landmarks_scan=None)
    data = page_data(b)
    assert data["scan"] is None and data["skull"] is None and data["muscles"] == {}
    assert data["ibug68"] is None  # not a skin in the prototype's topology
    assert "distance" not in data["skin"]
    assert "residual_mm" not in data["landmarks"]


def test_large_point_scans_are_subsampled(monkeypatch):
    import anatoface.viewer.html as h

    monkeypatch.setattr(h, "MAX_SCAN_POINTS", 50)
    b = small_bundle()
    pts = np.random.default_rng(0).normal(size=(400, 3)) * 30
    data = page_data(b, scan=ScanMesh(pts, np.array([[0, 1, 2]]), colors=np.full((400, 3), 0.5)))
    assert data["scan"]["points"] is True and data["scan"]["n"] == 50
    assert len(_decode(data["scan"]["colors"], "u1")) == 150


def test_report_rows_flatten_and_format():
    rows = report_rows({"a": {"b": 1.23456, "c": [1, 2]}, "ok": True, "n": 12345, "tiny": 1e-6,
                        "big": list(range(50))})
    assert rows == [["a · b", "1.235"], ["a · c", "1, 2"], ["ok", "yes"], ["count", "12,345"], ["tiny", "1e-06"],
                    ["big", "[50 values]"]]


def test_report_labels_are_written_for_people():
    from anatoface.viewer.html import report_label

    assert report_label(["scan_to_model_mm", "median"]) == "scan→skin distance · median (mm)"
    assert report_label(["skin_to_scan_mm", "p95"]) == "skin→scan distance · 95th percentile (mm)"
    assert report_label(["coverage", "face"]) == "coverage · face"
    assert report_label(["stages", "fine", "iterations"]) == "stage fine · iterations"
    assert "_" not in report_label(["alignment", "icp_rms_mm"])


@pytest.mark.skipif(not JAMES.is_file(), reason="james scan not in ANATOFACE_DATA")
def test_textured_scan_is_embedded(tmp_path):
    from viewer_testdata import make_model_dir

    d = make_model_dir(tmp_path / "m", muscles=False, morphs=False)
    out = write_page(d, scan=load_scan(JAMES))  # the model's own (absolute) scan path is never opened
    assert out == d / "view.html"
    data = _payload(out.read_text())
    assert data["scan"]["texture"].startswith("data:image/jpeg;base64,")
    uv = _decode(data["scan"]["uv"], "<f4").reshape(-1, 2)
    assert len(uv) == data["scan"]["n"] and 0 <= uv.min() and uv.max() <= 1
    assert out.stat().st_size < 4e6  # shareable: well under a few MB
    assert not list(tmp_path.glob("m/.tmp-*"))


def test_invalid_input(tmp_path):
    with pytest.raises(InputError, match="model folder not found"):
        write_page(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no model bundle"):
        write_page(tmp_path / "empty")
    b = small_bundle()
    with pytest.raises(InputError, match="skin_vertices"):
        page_data(b.replace(skin_vertices=np.zeros((0, 3))))
    with pytest.raises(InputError, match="scan vertices"):
        ScanMesh(np.zeros((4, 2)), np.zeros((0, 3)))


def test_scan_objects_with_corner_uvs_and_embedded_pixels():
    from anatoface.io import Scan
    from anatoface.viewer.scene import as_scan_mesh

    v = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0]])
    f = np.array([[0, 1, 2], [1, 3, 2]])
    cu = np.array([[[0, 0], [0.4, 0], [0, 0.4]], [[0.6, 0.6], [1, 1], [0.6, 1]]])  # vertices 1, 2 on a seam
    img = np.zeros((8, 8, 3), np.uint8)
    img[:, 4:] = 255
    m = as_scan_mesh(Scan(v, f, corner_uv=cu, texture_image=img))
    assert len(m.vertices) == 6
    np.testing.assert_allclose(m.uv[m.faces], cu)
    np.testing.assert_allclose(m.vertices[m.faces], v[f])
    data = page_data(small_bundle(), scan=m)
    assert data["scan"]["texture"].startswith("data:image/jpeg;base64,")
    # both triangles are compact in UV space: no seam triangles
    assert "seam" not in data["scan"]


def test_texture_seam_faces_finds_triangles_across_islands():
    from anatoface.viewer.html import texture_seam_faces

    v, f = grid_mesh(10, size=90.0)
    uv = (v[:, :2] + 45) / 90 * 0.04  # one compact island
    uv[v[:, 0] > 30] += [0.5, 0]      # columns right of x = 30 moved to a second island
    seam = texture_seam_faces(v, f, uv)
    t = v[f][:, :, 0]
    across = (t.min(axis=1) <= 30) & (t.max(axis=1) > 30)
    np.testing.assert_array_equal(seam, across)
    assert seam.sum() == 18


def test_local_closest_points_agree_with_exact_closest_points_and_never_undercut_them(monkeypatch):
    from anatoface.mesh import MeshClosestPoint, local_closest_points, points_from_barycentric
    from anatoface.viewer import scene

    rng = np.random.default_rng(5)
    n = 80  # a bumpy 80 x 80 vertex sheet, 1 mm spacing, with jittered vertices
    i, j = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    v = np.c_[i.ravel(), j.ravel(), 3 * np.sin(i.ravel() / 7) * np.cos(j.ravel() / 9)]
    v[:, :2] += rng.uniform(-0.3, 0.3, (len(v), 2))
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    p = np.c_[rng.uniform(-5, n + 5, (600, 2)), rng.uniform(-6, 6, 600)]
    exact = MeshClosestPoint(v, f).query(p)[1]
    local, face, bary = local_closest_points(v, f, p)
    assert (local >= exact - 1e-9).all()
    assert np.mean(np.abs(local - exact) < 1e-9) > 0.98 and np.abs(local - exact).max() < 0.5
    np.testing.assert_allclose(np.linalg.norm(points_from_barycentric(v, f, face, bary) - p, axis=1), local,
                               atol=1e-9)  # the face and barycentric coordinates give that point
    # surface_distance takes this path for a scan of many triangles and few queries
    monkeypatch.setattr(scene, "LOCAL_SEARCH_FACES", 1000)
    np.testing.assert_allclose(scene.surface_distance(v, f, p[:100]), local[:100])


def test_a_seamless_texture_keeps_the_scans_vertices_and_normals():
    """Corner UVs that agree with the per-vertex UVs (a range image's texture) are not split; vertices that no
    face uses are left out, as a split leaves them out, and the normals follow."""
    from anatoface.io import Scan
    from anatoface.viewer.scene import as_scan_mesh

    v = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0], [50, 50, 30]])
    f = np.array([[0, 1, 2], [1, 3, 2]])
    uv = v[:, :2] / 100.0
    s = Scan(v, f, uv=uv, corner_uv=uv[f], colors=np.tile([1.0, 0.5, 0.0], (5, 1)))
    m = as_scan_mesh(s)
    np.testing.assert_array_equal(m.vertices, v[:4])
    np.testing.assert_array_equal(m.faces, f)
    np.testing.assert_array_equal(m.uv, uv[:4])
    assert m.normals is not None and np.allclose(m.normals, [0, 0, 1])
    # a seam (vertex 1 with two UVs) is split as before
    cuv = uv[f].copy()
    cuv[1, 0] = [0.9, 0.1]
    m = as_scan_mesh(Scan(v, f, uv=uv, corner_uv=cuv))
    assert len(m.vertices) == 5 and m.normals is None


def test_ibug68_points_of_a_prototype_skin(prototype):
    """A skin in the prototype's topology carries its iBUG-68 points as a layer of their own."""
    from anatoface.prototype.ibug68 import ibug68_indices

    b = small_bundle().replace(skin_vertices=prototype.skin.vertices + [0, 0, 1.0], skin_faces=prototype.skin.faces,
                               status=np.ones(len(prototype.skin.vertices), dtype=np.int8))
    data = page_data(b)
    np.testing.assert_allclose(data["ibug68"], prototype.skin.vertices[ibug68_indices()] + [0, 0, 1.0], atol=1e-3)
    assert "iBUG-68 (model)" in build_page(b)


def test_detected_landmarks_are_flagged_for_their_own_colour():
    """report.json's landmark_sources marks the detected scan landmarks; the page draws them violet."""
    sources = {"a": {"source": "detected", "confidence": 0.9}, "b": {"source": "given", "confidence": None},
               "c": {"source": "detected", "confidence": 0.41}, "z": {"source": "guessed", "confidence": None}}
    b = small_bundle(report={"scan_to_model_mm": {"median": 1.0}, "landmark_sources": sources})
    lm = page_data(b)["landmarks"]
    assert lm["detected"] == [True, False, True] and lm["confidence"] == [0.9, None, 0.41]
    assert "detected" not in page_data(small_bundle())["landmarks"]  # given landmarks only: as before
    html = build_page(b)
    assert "landmarks_detected" in html and "0xd070ff" in html
