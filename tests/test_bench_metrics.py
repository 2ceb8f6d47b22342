"""The transfer-error metric of ``benchmarks/bench_simpop.py`` on meshes with a known answer."""

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_simpop import transfer_errors  # noqa: E402


def _case(v):
    return {"truth": v, "points": v.copy()}


def test_transfer_error_is_zero_for_exact_fits_and_the_offset_for_a_shifted_one():
    g = trimesh.creation.icosphere(3)
    tv, tf = np.asarray(g.vertices) * 50.0, np.asarray(g.faces)  # the "template" the fits share
    a = tv * [1.0, 1.1, 0.9]           # two subjects whose vertex t is the same point ...
    b = tv * [0.95, 1.0, 1.2] + 3.0
    ref, other = _case(a), _case(b)
    # ... fitted exactly (the fits are the subjects in the template's order)
    e = transfer_errors(ref, other, a, b, tf)
    assert len(e) == len(a) and np.abs(e).max() < 1e-9
    # a fit of b that is off by 0.5 mm everywhere gives 0.5 mm everywhere
    e = transfer_errors(ref, other, a, b + [0.5, 0.0, 0.0], tf)
    assert np.allclose(e, 0.5)
    # vertices that only one scan observed are left out
    other_partial = {"truth": b, "points": b[b[:, 2] > b[:, 2].mean()]}
    assert 0 < len(transfer_errors(ref, other_partial, a, b, tf)) < len(a)


def test_flipped_triangles_counts_the_triangles_a_fit_turned_over():
    from bench_fit import flipped_triangles

    g = trimesh.creation.icosphere(2)
    v, f = np.asarray(g.vertices) * 50.0, np.asarray(g.faces)
    everywhere = np.ones(len(v), bool)
    assert flipped_triangles(v * 1.3 + 2.0, v, f, everywhere) == 0  # scaled and moved: nothing turned over
    # one vertex pushed through the sphere's centre turns its fan of triangles over
    fitted = v.copy()
    fitted[0] = -fitted[0]
    fan = int((f == 0).any(axis=1).sum())
    assert flipped_triangles(fitted, v, f, everywhere) == fan
    # only triangles with all three vertices in the region count
    region = everywhere.copy()
    region[0] = False
    assert flipped_triangles(fitted, v, f, region) == 0
    # the same winding in both is no turn, however it winds; each triangle's own vertices in reverse
    # order (the same points) is a turn of every triangle
    assert flipped_triangles(v, v, f[:, ::-1], everywhere) == 0
    assert flipped_triangles(v[f[:, ::-1]].reshape(-1, 3), v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3),
                             np.ones(3 * len(f), bool)) == len(f)


def test_pose_free_error_takes_out_a_global_similarity_and_nothing_else():
    from bench_fit import pose_free_error
    from scipy.spatial.transform import Rotation

    g = trimesh.creation.icosphere(3)
    v = np.asarray(g.vertices) * [60.0, 80.0, 50.0]
    every = np.ones(len(v), bool)
    moved = 1.01 * Rotation.from_rotvec([0.01, -0.02, 0.015]).apply(v) + [0.4, -0.3, 0.2]
    assert np.linalg.norm(moved - v, axis=1).mean() > 0.5
    assert pose_free_error(moved, v, every).max() < 1e-9  # all of that error is pose and size
    # a local bump stays: it is no similarity
    bumped = v.copy()
    bumped[0] += [0.0, 0.0, 5.0]
    e = pose_free_error(bumped, v, every)
    assert e[0] > 4.5 and np.median(e) < 0.05
    # only the selected vertices are compared (and fit)
    half = v[:, 2] > 0
    assert len(pose_free_error(moved, v, half)) == int(half.sum())


def test_flipped_cosines_tell_a_fold_from_a_triangle_at_ninety_degrees():
    from bench_fit import flipped_cosines, flipped_triangles

    v = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 2, 0], [1, 1, 0]])
    f = np.array([[0, 1, 4], [1, 3, 4], [3, 2, 4], [2, 0, 4]])
    every = np.ones(len(v), bool)
    assert len(flipped_cosines(v, v, f, every)) == 0
    folded = v.copy()
    folded[4] = [3.0, 1.0, 0.0]  # the centre pushed past an edge: one triangle folded flat
    cos = flipped_cosines(folded, v, f, every)
    assert len(cos) == flipped_triangles(folded, v, f, every) == 1 and cos[0] < -0.99
    steep = v.copy()
    steep[4] = [2.01, 1.0, 0.5]  # just past the edge, lifted: that triangle stands at about 90°
    cos = flipped_cosines(steep, v, f, every)
    assert len(cos) == 1 and -0.1 < cos[0] < 0


def test_stage_table_gives_each_anatoface_method_its_own_row():
    from bench_fit import stage_table

    def row(method, case, seconds, stages=("index", "full-1")):
        return {"method": method, "case": case,
                "info": {"stages": {nm: {"seconds": seconds, "iterations": 3} for nm in stages}}}

    rows = [row("anatoface", "a", 1.0), row("anatoface", "b", 3.0),
            row("anatoface_verlet", "a", 10.0), row("anatoface_verlet", "b", 30.0),
            row("anatoface_no_landmarks", "a", 5.0, stages=("index", "pose search", "full-1", "first-index",
                                                              "first-full-1")),
            {"method": "rigid", "case": "a", "info": {}},
            {"method": "anatoface", "case": "c", "error": "timeout", "info": {}}]
    lines = stage_table(rows, ["rigid", "anatoface", "anatoface_verlet", "anatoface_no_landmarks"])
    assert lines[1] == "| method | index | full-1 | pose search |"
    assert lines[3] == "| anatoface | 2.00 (3) | 2.00 (3) | — |"  # its own two cases, not the Verlet fit's
    assert lines[4] == "| anatoface_verlet | 20.00 (3) | 20.00 (3) | — |"
    assert lines[5] == "| anatoface_no_landmarks, first fit | 5.00 (3) | 5.00 (3) | — |"  # before the second
    assert lines[6] == "| anatoface_no_landmarks | 5.00 (3) | 5.00 (3) | 5.00 (3) |"
    assert len(lines) == 7
    assert stage_table([{"method": "rigid", "case": "a", "info": {}}], ["rigid"]) == []


def test_error_map_means_count_only_the_cases_that_observed_a_vertex(tmp_path):
    from error_map import ErrorMap

    em = ErrorMap(4)
    em.add("a", np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, 1.0, 1.5, 2.0]), np.array([True, True, False, False]))
    em.add("a", np.array([3.0, 9.0, 5.0, 4.0]), np.array([1.5, 3.0, 2.5, 2.0]), np.array([True, False, True, False]))
    em.add("b", np.ones(4), np.zeros(4), np.ones(4, bool))
    m = em.mean("a")
    assert m[:3].tolist() == [2.0, 2.0, 5.0] and np.isnan(m[3])  # vertex 3 was never observed
    assert em.mean("a", sliding=True)[:3].tolist() == [1.0, 1.0, 2.5]
    twice = em.mean("a", min_cases=2)
    assert twice[0] == 2.0 and np.isnan(twice[1:]).all()
    path = tmp_path / "m.npz"
    em.save(path)
    back = ErrorMap.load(path)
    assert back.cases == {"a": 2, "b": 1} and np.array_equal(back.counts["a"], [2, 1, 1, 0])
    assert np.array_equal(back.mean("a"), m, equal_nan=True)
    with pytest.raises(ValueError, match="per-vertex arrays of 4"):
        em.add("a", np.ones(3), np.ones(3), np.ones(3, bool))


def test_error_map_picture_and_its_command(prototype, tmp_path):
    import error_map

    v = prototype.skin.vertices
    em = error_map.ErrorMap(len(v))
    em.add("anatoface", np.abs(v[:, 1]) / 50.0, np.abs(v[:, 1]) / 60.0, prototype.skin.face_region)
    em.save(tmp_path / "m.npz")
    assert error_map.main([str(tmp_path / "m.npz"), "-o", str(tmp_path / "m.png")]) == 0
    assert (tmp_path / "m.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a method that is not in the map, or a map that is not there: one line, exit 2
    assert error_map.main([str(tmp_path / "m.npz"), "-o", str(tmp_path / "x.png"), "--methods", "meshmonk"]) == 2
    assert error_map.main([str(tmp_path / "none.npz"), "-o", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()


def test_part_table_splits_face_and_neck():
    from bench_fit import part_table

    rows = [{"method": "anatoface", "by_part": {"face": [1.0, 2.0, 90, 3], "neck": [3.0, 6.0, 10, 7]}},
            {"method": "anatoface", "by_part": {"face": [2.0, 4.0, 90, 5], "neck": [5.0, 8.0, 30, 15]}},
            {"method": "rigid", "by_part": {"face": [4.0, 9.0, 100, 5], "neck": [None, None, 0, 0]}}]
    lines = part_table(rows, ["rigid", "anatoface", "trimesh"])
    body = [ln for ln in lines if ln.startswith("| anatoface") or ln.startswith("| rigid")]
    assert body[0] == "| rigid | 4.00 | 9.00 | — | — | 0 % | 0 % |"
    assert body[1] == "| anatoface | 1.50 | 3.00 | 4.00 | 7.00 | 18 % | 73 % |"
    assert part_table([{"method": "rigid"}], ["rigid"]) == []  # rows from runs before the split: no table


def test_refine_landmarks_moves_a_displaced_nose_tip_back(prototype):
    """On a scan of the prototype itself, a nose tip given 1.5 mm off along the face comes back nearer its
    vertex (the patch's shape is distinct there); the exact landmarks hardly move."""
    from peers import refine_landmarks

    from anatoface.mesh import vertex_normals

    skin = prototype.skin
    v, f = skin.vertices, skin.faces
    scan = {"points": v, "faces": f, "normals": vertex_normals(v, f)}
    idx = np.array(list(prototype.landmarks.values()))
    exact = refine_landmarks(scan, v, f, idx, v[idx])
    assert np.linalg.norm(exact - v[idx], axis=1).max() < 0.3
    k = list(prototype.landmarks).index("pronasale")
    given = v[idx].copy()
    given[k] += [1.5, 0.0, 0.0]  # sideways across the tip
    moved = refine_landmarks(scan, v, f, idx, given)
    assert np.linalg.norm(moved[k] - v[idx[k]]) < 0.75 * 1.5
