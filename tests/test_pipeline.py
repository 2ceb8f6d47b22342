"""Tests of anatoface.reconstruct: the skin fit end to end."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from anatoface.errors import AnatofaceError, InputError
from anatoface.mesh import adjacency, flipped_faces
from anatoface.params import FlatParams
from anatoface.reconstruct import Reconstruction, reconstruct

FAST = FlatParams(max_iterations=12)
LAST_FULL = f"full-{len(FAST.fine_schedule)}"  # the last fit stage's name


def _subject(prototype, n_modes=10, seed=0):
    """A known face: ICT neutral + Σ w_i mode_i with w_i ~ N(0, 1) (mm)."""
    from anatoface.assets import fetch

    with np.load(fetch("ict/ict_identity_modes.npz")) as z:
        deltas = z["deltas"][:n_modes, : len(prototype.skin.vertices)].astype(np.float64) * 10.0
    w = np.random.default_rng(seed).normal(size=n_modes)
    return prototype.skin.vertices + np.einsum("m,mvc->vc", w, deltas)


def _face_faces(prototype):
    return prototype.skin.faces[prototype.skin.face_region[prototype.skin.faces].all(axis=1)]


def _landmarks(prototype, verts, noise=0.0, seed=1, names=None):
    rng = np.random.default_rng(seed)
    names = names if names is not None else list(prototype.landmarks)
    return {n: verts[prototype.landmarks[n]] + rng.normal(scale=noise, size=3) for n in names}


@pytest.fixture(scope="module")
def subject(prototype):
    return _subject(prototype)


@pytest.fixture(scope="module")
def subject_fit(prototype, subject):
    """The FAST fit (no layers) of :func:`subject` from all its landmarks, 0.5 mm noise: several tests read it."""
    return reconstruct((subject, _face_faces(prototype)), _landmarks(prototype, subject, noise=0.5), params=FAST,
                       adapt_layers=False)


def test_prototype_fits_itself(prototype):
    skin = prototype.skin
    r = reconstruct((skin.vertices, skin.faces), _landmarks(prototype, skin.vertices), params=FAST,
                    adapt_layers=False)
    assert isinstance(r, Reconstruction)
    assert r.vertices.shape == skin.vertices.shape
    assert np.abs(r.vertices - skin.vertices).max() < 0.1
    assert np.allclose(r.transform, np.eye(4), atol=1e-6)
    lining = prototype.nostril_lining
    assert r.status[skin.face_region & ~lining].mean() > 0.95
    # the nostril linings take no data even where the scan has them (no real scanner does)
    assert not r.status[lining].any()
    assert r.report["scan_to_model_mm"]["median"] < 0.01
    assert set(r.report["landmark_residuals_mm"]) == set(prototype.landmarks)
    assert all(s["seconds"] >= 0 for s in r.stages.values())


def test_known_subject_converges(prototype, subject, subject_fit):
    """Coarse-to-fine fit of a known ICT identity: bounded correspondence error, far below rigid."""
    r = subject_fit
    face = prototype.skin.face_region & (r.status == 1)
    err = np.linalg.norm(r.vertices - subject, axis=1)[face]
    err0 = np.linalg.norm(r.prototype_vertices - subject, axis=1)[face]
    assert err.mean() < 0.6 * err0.mean()
    assert err.mean() < 1.5
    assert r.report["scan_to_model_mm"]["median"] < 0.2
    assert r.report["coverage"]["face"] > 0.8
    # no triangle is left turned over; the report says how many were turned back
    assert r.report["flipped_triangles"] == 0 and r.report["unfolded_triangles"] >= 0
    assert not flipped_faces(r.prototype_vertices, r.vertices, prototype.skin.faces).any()


def test_tangential_relaxation_is_a_stage_and_brings_the_layout_closer(prototype, subject, subject_fit):
    """The slide stage (on by default) is reported and moves the skin towards the subject's true
    layout; with slide_iterations=0 it is not run."""
    faces = _face_faces(prototype)
    lm = _landmarks(prototype, subject, noise=0.5)
    errs = {}
    assert FAST.slide_iterations == 2  # subject_fit is the fit with n = 2
    for n in (0, 2):
        r = subject_fit if n == 2 else reconstruct((subject, faces), lm, params=FAST.replace(slide_iterations=n),
                                                   adapt_layers=False)
        face = prototype.skin.face_region & (r.status == 1)
        errs[n] = float(np.linalg.norm(r.vertices - subject, axis=1)[face].mean())
        assert ("slide" in r.stages) is (n > 0)
        assert r.report["scan_to_model_mm"]["median"] < 0.2
    assert r.stages["slide"]["iterations"] == 2 and r.stages["slide"]["rms_move_mm"] > 0
    assert errs[2] < errs[0], errs


def test_a_fit_from_few_landmarks_relaxes_with_the_bending_dominated_regulariser(prototype, subject,
                                                                                 subject_fit):
    """With at least one and fewer than slide_bending_below landmarks the slide stage uses slide_bending_few and
    projects the skin onto the scan; with the full set (or slide_bending_below=0) slide_bending (issue 29)."""
    faces = _face_faces(prototype)
    five = _landmarks(prototype, subject, noise=0.5,
                      names=["endocanthion_R", "endocanthion_L", "pronasale", "cheilion_R", "cheilion_L"])
    for params, bending in ((FAST, FAST.slide_bending_few), (FAST.replace(slide_bending_below=0), FAST.slide_bending)):
        r = reconstruct((subject, faces), five, params=params, adapt_layers=False)
        assert r.stages["slide"]["bending"] == bending
        assert r.report["scan_to_model_mm"]["median"] < 0.2
    assert FAST.slide_bending_few != FAST.slide_bending and 5 < FAST.slide_bending_below <= len(prototype.landmarks)
    assert subject_fit.stages["slide"]["bending"] == FAST.slide_bending  # the full landmark set


def test_the_tangential_layout_is_an_opt_in_stage_that_keeps_the_skin_on_the_scan(prototype, subject,
                                                                                  subject_fit):
    """FinishParams.layout (off by default) runs after the relaxation as stage ``layout`` (ADR 025)."""
    faces = _face_faces(prototype)
    lm = _landmarks(prototype, subject, noise=0.5)
    r = reconstruct((subject, faces), lm, params=FAST.replace(layout="similar", layout_iterations=2,
                                                              layout_symmetry=1.0), adapt_layers=False)
    assert r.stages["layout"]["iterations"] == 2 and r.stages["layout"]["rms_move_mm"] > 0
    assert list(r.stages).index("layout") == list(r.stages).index("slide") + 1
    assert r.report["scan_to_model_mm"]["median"] < 0.2
    face = prototype.skin.face_region & (r.status == 1)
    assert float(np.linalg.norm(r.vertices - subject, axis=1)[face].mean()) < 1.5
    assert "layout" not in subject_fit.stages


def test_slide_operators_use_the_fit_laplacian(prototype):
    from anatoface.reconstruct.finish import slide_operators as _slide_operators
    from anatoface.skin.model import SkinModel

    ops = _slide_operators(prototype, 0.0)
    lap = SkinModel.from_mesh(prototype.skin.vertices, prototype.skin.faces).laplacian
    assert abs(ops.stiffness - lap).max() == 0
    assert ops.basis.shape == (len(prototype.skin.vertices), len(prototype.slide_level.vertices))
    assert np.allclose(ops.basis @ np.ones(ops.basis.shape[1]), 1.0)  # barycentric rows
    fine = _slide_operators(prototype, 0.0, "coarse")  # FinishParams.slide_basis
    assert fine.basis.shape == (len(prototype.skin.vertices), len(prototype.coarse.vertices))
    assert fine.basis.shape[1] > 2 * ops.basis.shape[1]
    assert np.allclose(fine.basis @ np.ones(fine.basis.shape[1]), 1.0)


def test_nostril_linings_take_data_when_asked(prototype):
    skin = prototype.skin
    r = reconstruct((skin.vertices, skin.faces), _landmarks(prototype, skin.vertices),
                    params=FAST.replace(nostril_data=True), adapt_layers=False)
    assert r.status[prototype.nostril_lining].mean() > 0.9


def test_alignment_and_identity_samples_leave_the_linings_out(prototype):
    """The vertex samples matched with the scan (rigid ICP, pose search, identity prior) skip the
    nostril linings unless they take data."""
    from anatoface.reconstruct.align import face_sample as _face_sample
    from anatoface.reconstruct.align import unseen as _unseen

    skin = prototype.skin
    lining = prototype.nostril_lining
    hidden = _unseen(prototype, FlatParams())
    assert hidden is lining and _unseen(prototype, FlatParams(nostril_data=True)) is None
    idx = _face_sample(skin, np.random.default_rng(0), n=10**6, hidden=hidden)
    assert not lining[idx].any()
    everyone = _face_sample(skin, np.random.default_rng(0), n=10**6)
    assert set(everyone) - set(idx) == set(np.flatnonzero(lining & skin.face_region & ~skin.boundary))


def test_unfold_can_be_switched_off(prototype, subject):
    r = reconstruct((subject, _face_faces(prototype)), _landmarks(prototype, subject), params=FAST.replace(unfold=False),
                    adapt_layers=False)
    assert "unfolded_triangles" not in r.report and "flipped_triangles" not in r.report


def test_transformed_scan_gives_transformed_fit(prototype, subject):
    """The fit is equivariant: a rotated and shifted scan gives the same fit, transformed."""
    from scipy.spatial.transform import Rotation

    from anatoface.align import Similarity

    faces = _face_faces(prototype)
    p = FlatParams(levels="coarse", max_iterations=8)
    lm = _landmarks(prototype, subject)
    a = reconstruct((subject, faces), lm, params=p, adapt_layers=False)
    T = Similarity(1.0, Rotation.from_euler("xyz", [10, 25, -5], degrees=True).as_matrix(), np.array([5., -30, 400]))
    b = reconstruct((T.apply(subject), faces), {k: T.apply(v[None])[0] for k, v in lm.items()}, params=p,
                    adapt_layers=False)
    assert np.abs(b.vertices - T.apply(a.vertices)).max() < 0.05


def _cut_holes(prototype, verts, faces, centres, radius):
    c = verts[[prototype.landmarks[n] for n in centres]]
    cent = verts[faces].mean(axis=1)
    d = np.min(np.linalg.norm(cent[:, None] - c[None], axis=2), axis=1)
    return faces[d > radius]


def test_holes_stay_smooth(prototype, subject):
    """Vertices over holes follow the elastic skin: no data, no spikes, no fold-overs."""
    skin = prototype.skin
    faces = _cut_holes(prototype, subject, _face_faces(prototype), ["zygion_R", "orbitale_L"], 14.0)
    lm = _landmarks(prototype, subject, names=[n for n in prototype.landmarks if n not in ("zygion_R", "orbitale_L")])
    # the elastic skin itself, without the last unfolding step (which would hide a fold over a hole)
    r = reconstruct((subject, faces), lm, params=FAST.replace(unfold=False), adapt_layers=False)
    for name in ("zygion_R", "orbitale_L"):
        near = np.linalg.norm(subject - subject[prototype.landmarks[name]], axis=1) < 8.0
        assert r.status[near].mean() < 0.2  # interpolated, not attached
    assert not flipped_faces(r.prototype_vertices, r.vertices, skin.faces).any()
    # no spikes: every vertex's displacement stays close to its neighbours' mean
    u = r.vertices - r.prototype_vertices
    a = adjacency(skin.faces, len(u))
    deg = np.asarray(a.sum(axis=1)).ravel()
    dev = np.linalg.norm(u - (a @ u) / deg[:, None], axis=1)
    assert dev[skin.face_region].max() < 1.5
    # the filled holes land near the true surface
    hole = r.status == 0
    region = hole & skin.face_region & np.isin(np.arange(len(u)), np.unique(_face_faces(prototype)))
    err = np.linalg.norm(r.vertices - subject, axis=1)
    assert np.median(err[region & (np.linalg.norm(subject - subject[prototype.landmarks["zygion_R"]], axis=1) < 8)]) < 3.0


def test_point_cloud_input(prototype, subject):
    import trimesh

    faces = _face_faces(prototype)
    mesh = trimesh.Trimesh(subject, faces, process=False)
    pts, _ = trimesh.sample.sample_surface(mesh, 40000, seed=3)
    r = reconstruct(np.asarray(pts), _landmarks(prototype, subject, noise=0.5),
                    params=FlatParams(levels="coarse", max_iterations=10), adapt_layers=False)
    face = prototype.skin.face_region & (r.status == 1)
    err = np.linalg.norm(r.vertices - subject, axis=1)[face]
    err0 = np.linalg.norm(r.prototype_vertices - subject, axis=1)[face]
    assert err.mean() < 0.8 * err0.mean()
    assert r.report["scan_to_model_mm"]["median"] < 0.5


def test_no_landmarks_finds_the_pose_of_a_scan_in_a_scanner_frame(prototype, subject):
    """Without landmarks the pose search finds a face written z up, facing -y, half a metre away."""
    from anatoface.align import axis_rotations

    skin = prototype.skin
    faces = _face_faces(prototype)
    rot = axis_rotations()[9]
    assert not np.allclose(rot, np.eye(3))
    shift = np.array([120.0, -340.0, 610.0])
    scan = subject @ rot.T + shift
    r = reconstruct((scan, faces), None, params=FAST, adapt_layers=False)
    assert "pose_search" in r.report["alignment"]
    # the second fit, from the first one's landmark vertices, is reported as such: no landmarks were given
    assert r.report["alignment"]["landmarks"].startswith("none given") and "first_fit" in r.report["alignment"]
    assert any(k.startswith("first-full") for k in r.stages) and LAST_FULL in r.stages
    assert r.landmark_names == () and r.report["landmark_residuals_mm"] == {}
    once = reconstruct((scan, faces), None, params=FAST.replace(landmark_free_refit=False), adapt_layers=False)
    assert "first_fit" not in once.report["alignment"] and not any(k.startswith("first-") for k in once.stages)
    assert np.allclose(r.transform[:3, :3] / np.cbrt(np.linalg.det(r.transform[:3, :3])), rot, atol=0.1)
    face = skin.face_region & (r.status == 1)
    err = np.linalg.norm(r.vertices - scan, axis=1)[face]
    assert face.mean() > 0.5 and err.mean() < 2.5
    # a scan already in the prototype's frame keeps that pose
    shifted = skin.vertices + [2.0, -3.0, 1.5]
    r = reconstruct((shifted, skin.faces), None, params=FlatParams(levels="coarse", max_iterations=5),
                    adapt_layers=False)
    assert np.abs(r.transform[:3, 3] - [2.0, -3.0, 1.5]).max() < 0.5


def test_no_landmarks_without_pose_search_needs_rough_alignment(prototype):
    skin = prototype.skin
    far = skin.vertices + [0.0, 0.0, 500.0]
    with pytest.raises(InputError, match="roughly aligned"):
        reconstruct((far, skin.faces), None, params=FlatParams(levels="coarse", max_iterations=3, pose_search=False),
                    adapt_layers=False)


def test_no_landmarks_on_something_else_warns(prototype, caplog):
    """A flat plate is no face: the best pose fits little of the prototype's face, and the user is told."""
    import logging

    g = np.stack(np.meshgrid(np.arange(-100.0, 100.0, 2.0), np.arange(-100.0, 100.0, 2.0)), -1).reshape(-1, 2)
    plate = np.c_[g, np.zeros(len(g))]
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        r = reconstruct(plate, None, params=FlatParams(levels="coarse", max_iterations=3))
    assert r.report["alignment"]["pose_search"]["score"] < 0.35
    assert any("is it a face scan" in m.getMessage() for m in caplog.records)
    # no second fit from landmarks estimated on something that is no face: the first fit is kept, layers added
    assert "first_fit" not in r.report["alignment"] and not any(k.startswith("first-") for k in r.stages)
    assert r.report["seconds"] >= sum(v["seconds"] for v in r.stages.values()) * 0.9


@pytest.mark.parametrize("shape", ["sphere", "hemisphere"])
def test_no_landmarks_on_a_head_sized_ball_warns(prototype, caplog, shape):
    """A ball of a head's size (r 80-90 mm) fits the prototype's face poorly in every pose: the user is told."""
    import logging

    import trimesh

    s = trimesh.creation.icosphere(subdivisions=5, radius=90.0 if shape == "sphere" else 80.0)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    if shape == "hemisphere":
        f = f[(v[f][:, :, 2] > 0).all(axis=1)]
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        try:
            r = reconstruct((v + [0.0, 0.0, 40.0], f), None, params=FlatParams(levels="coarse", max_iterations=3),
                            adapt_layers=False)
        except InputError as exc:
            # the best pose's ICP keeps too little overlap: refused, with the same question. Which of the two
            # a ball gets is decided by an inlier share near its threshold (0.3), and floating-point
            # differences between machines move the ICP's path enough to cross it
            assert "is it a face scan" in str(exc)
            return
    assert r.report["alignment"]["pose_search"]["score"] < 0.35
    assert any("is it a face scan" in m.getMessage() for m in caplog.records)


def test_bundle_roundtrip(prototype, tmp_path):
    from anatoface.model import ModelBundle

    skin = prototype.skin
    r = reconstruct((skin.vertices, skin.faces), _landmarks(prototype, skin.vertices),
                    params=FlatParams(levels="coarse", max_iterations=3), adapt_layers=False)
    b = r.to_bundle(meta={"scan": "x"})
    b.save(tmp_path / "model.npz")
    c = ModelBundle.load(tmp_path)
    assert np.array_equal(c.skin_vertices, r.vertices)
    assert np.array_equal(c.status, r.status)
    assert np.allclose(c.transform, r.transform)
    assert c.landmark_names == list(r.landmark_names)
    assert c.report["coverage"] == r.report["coverage"]
    assert c.meta["scan"] == "x" and c.meta["params"]["integrator"] == r.params.integrator


def test_invalid_input(prototype):
    skin = prototype.skin
    lm = _landmarks(prototype, skin.vertices)
    p = FlatParams(levels="coarse", max_iterations=2)
    with pytest.raises(InputError, match="empty"):
        reconstruct(np.zeros((0, 3)), lm, params=p)
    bad = skin.vertices.copy()
    bad[5] = np.nan
    with pytest.raises(InputError, match="NaN"):
        reconstruct((bad, skin.faces), lm, params=p)
    with pytest.raises(InputError, match="at least 3"):
        reconstruct((skin.vertices, skin.faces), dict(list(lm.items())[:2]), params=p)
    with pytest.raises(InputError, match="unknown landmark"):
        reconstruct((skin.vertices, skin.faces), {**lm, "tragion": [0, 0, 0]}, params=p)
    far = {k: v + [0, 0, 300.0] if k == "pronasale" else v for k, v in lm.items()}
    far = {k: v * 1.0 for k, v in far.items()}
    with pytest.raises(AnatofaceError):
        reconstruct((skin.vertices, skin.faces), far, params=p)
    off = {k: v + [0, 0, 200.0] for k, v in lm.items()}  # all landmarks off the scan
    with pytest.raises(InputError, match="far off the scan"):
        reconstruct((skin.vertices, skin.faces), off, params=p)
    # scan and landmarks in metres
    with pytest.raises(InputError, match="units"):
        reconstruct((skin.vertices / 1000.0, skin.faces), {k: v / 1000.0 for k, v in lm.items()}, params=p)
    # scan in metres, landmarks in millimetres: the landmarks fit the prototype, the scan is a thousandth their size
    with pytest.raises(InputError, match=r"scan file is probably in other units than the landmark file"):
        reconstruct((skin.vertices / 1000.0, skin.faces), lm, params=p)
    # scan in millimetres, landmarks in centimetres: --units (both files) is not the fix
    with pytest.raises(InputError, match="other units than the scan"):
        reconstruct((skin.vertices, skin.faces), {k: v / 10.0 for k, v in lm.items()}, params=p)
    with pytest.raises(InputError, match="FitParams"):
        reconstruct((skin.vertices, skin.faces), lm, params={"alpha": 1})


def test_outliers_are_rejected(prototype, subject):
    """Spikes, a background wall and a 'shoulder' blob do not pull the skin off the face."""
    import trimesh

    rng = np.random.default_rng(7)
    faces = _face_faces(prototype)
    mesh = trimesh.Trimesh(subject, faces, process=False)
    pts, fi = trimesh.sample.sample_surface(mesh, 40000, seed=5)
    pts = np.asarray(pts)
    clean_pts = pts.copy()
    spikes = rng.choice(len(pts), 800, replace=False)  # 2 % spikes of 3–15 mm along the normal
    pts[spikes] += mesh.face_normals[fi[spikes]] * rng.uniform(3, 15, size=(800, 1))
    wall = np.c_[rng.uniform(-150, 150, (8000, 2)), np.full(8000, -120.0)]  # background behind the head
    blob = rng.normal(scale=25, size=(4000, 3)) + [0, -230, 20]  # shoulders below the chin
    cloud = np.vstack([pts, wall, blob])
    p = FlatParams(levels="coarse", max_iterations=10)
    clean = reconstruct(clean_pts, _landmarks(prototype, subject), params=p, adapt_layers=False)
    noisy = reconstruct(cloud, _landmarks(prototype, subject), params=p, adapt_layers=False)
    face = prototype.skin.face_region & (clean.status == 1)
    e_clean = np.linalg.norm(clean.vertices - subject, axis=1)[face]
    e_noisy = np.linalg.norm(noisy.vertices - subject, axis=1)[face]
    assert e_noisy.mean() < e_clean.mean() + 0.3
    assert np.percentile(e_noisy, 99) < np.percentile(e_clean, 99) + 1.5


def test_landmark_on_unscanned_region_is_kept(prototype):
    """A minority of landmarks over regions the scanner missed is kept, with a note in the report."""
    from anatoface.params import FlatParams
    from anatoface.reconstruct import reconstruct

    skin = prototype.skin
    keep = skin.vertices[:, 0] < 45  # the scan misses the subject's far left side
    faces = skin.faces[keep[skin.faces].all(axis=1)]
    lm = {k: skin.vertices[i] for k, i in prototype.landmarks.items()}
    rec = reconstruct((skin.vertices, faces), lm, params=FlatParams(levels="coarse", max_iterations=5),
                      adapt_layers=False)
    off = rec.report["alignment"].get("landmarks_off_scan", {})
    assert "zygion_L" in off and "zygion_R" not in off


def test_biharmonic_fill_extends_displacement_smoothly(prototype):
    """Free vertices take the smoothest extension of the fixed vertices' displacement."""
    from anatoface.reconstruct import biharmonic_fill

    skin = prototype.skin
    rest = skin.vertices
    fixed = rest[:, 2] > 60  # the face is fixed, the back of the head is free
    # a constant displacement of the fixed part extends exactly (L of a constant is 0)
    x = rest.copy()
    x[fixed] += [1.0, -2.0, 0.5]
    y = biharmonic_fill(x, rest, skin.adjacency, fixed=fixed)
    assert np.allclose(y[fixed], x[fixed])
    assert np.allclose(y - rest, [1.0, -2.0, 0.5], atol=1e-3)
    # fixed vertices never move; free ones no longer jump at the border of the fixed region
    x = rest.copy()
    x[fixed] += np.array([0, 0, 3.0])
    y = biharmonic_fill(x, rest, skin.adjacency, fixed=fixed)
    e = skin.edges
    jump_before = np.abs((x - rest)[e[:, 0]] - (x - rest)[e[:, 1]]).max()
    jump_after = np.abs((y - rest)[e[:, 0]] - (y - rest)[e[:, 1]]).max()
    assert jump_before == pytest.approx(3.0) and jump_after < 0.5


def test_biharmonic_fill_minimises_the_bilaplacian_energy(prototype):
    """The free displacement solves the normal equations of min |L d|² (the sparse LDLᵀ solve is
    exact), and a free patch with no fixed vertex at all leaves the fit finite."""
    import scipy.sparse as sp

    from anatoface.reconstruct import biharmonic_fill

    skin = prototype.skin
    rest = skin.vertices
    rng = np.random.default_rng(3)
    fixed = rest[:, 2] > 40
    x = rest + rng.normal(0, 0.5, rest.shape)
    y = biharmonic_fill(x, rest, skin.adjacency, fixed=fixed)
    a = sp.csr_matrix(skin.adjacency, dtype=np.float64)
    deg = np.asarray(a.sum(axis=1)).ravel()
    lap = sp.identity(len(x), format="csr") - sp.diags(1.0 / deg) @ a
    grad = (lap.T @ lap) @ (y - rest)  # gradient of |L d|² / 2 with respect to d
    assert np.abs(grad[~fixed]).max() < 1e-6 * np.abs((lap.T @ lap) @ (x - rest)).max()
    # two separate components, one wholly free: no fixed vertex anchors it
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0]])
    adj = sp.csr_matrix((np.ones(12), ([0, 1, 0, 2, 1, 2, 3, 4, 3, 5, 4, 5], [1, 0, 2, 0, 2, 1, 4, 3, 5, 3, 5, 4])),
                        shape=(6, 6))
    out = biharmonic_fill(v + 0.1, v, adj, fixed=np.array([True, False, False, False, False, False]))
    assert np.isfinite(out).all() and np.allclose(out[:3], v[:3] + 0.1)


def test_landmark_warp_sets_the_tangential_layout(prototype, subject):
    """With the landmark warp the fit lands closer to the known subject than without, and
    the report says how far the warp moved the prototype."""
    from anatoface.assets import fetch

    with np.load(fetch("ict/ict_expression_shapes.npz")) as z:
        names = [str(n) for n in z["names"]]
        smile = sum(z["deltas"][names.index(k), : len(subject)].astype(np.float64) for k in
                    ("mouthSmile_L", "mouthSmile_R")) * 10.0
    smiling = subject + smile  # mouth corners ~1 cm from the neutral prototype's
    faces = _face_faces(prototype)
    lm = _landmarks(prototype, smiling, noise=0.5)
    errs = {}
    for warp in (True, False):
        r = reconstruct((smiling, faces), lm, params=FAST.replace(landmark_warp=warp), adapt_layers=False)
        face = prototype.skin.face_region & (r.status == 1)
        errs[warp] = float(np.linalg.norm(r.vertices - smiling, axis=1)[face].mean())
        assert ("landmark_warp_max_mm" in r.report["alignment"]) is warp
    assert errs[True] < 0.95 * errs[False], errs


def test_noisy_scan_stage_stops_at_the_noise_floor(prototype, subject):
    """Scan noise keeps the closest points changing; stages still end before the cap."""
    faces = _face_faces(prototype)
    rng = np.random.default_rng(4)
    noisy = subject + rng.normal(scale=0.3, size=subject.shape)
    params = FlatParams(max_iterations=40)
    r = reconstruct((noisy, faces), _landmarks(prototype, subject, noise=0.5), params=params, adapt_layers=False)
    full = [s for name, s in r.stages.items() if name.startswith("full-")]
    assert full and all(s["iterations"] < params.max_iterations for s in full)
    assert sum(s["converged"] for s in full) == len(full)


def test_converged_follows_the_last_stage_and_a_capped_one_warns(prototype, subject, subject_fit, caplog):
    """``converged`` speaks of the final stage; stages at the cap are listed; a capped final stage warns."""
    import logging

    faces = _face_faces(prototype)
    lm = _landmarks(prototype, subject, noise=0.5)
    ok = subject_fit
    capped = [name for name, s in ok.stages.items() if "converged" in s and not s["converged"]]
    assert ok.report["stages_at_cap"] == capped
    assert ok.report["converged"] is ok.stages[LAST_FULL]["converged"]
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        short = reconstruct((subject, faces), lm, params=FlatParams(max_iterations=1), adapt_layers=False)
    assert short.report["converged"] is False
    assert short.report["stages_at_cap"] == [n for n in short.stages if n.startswith(("coarse-", "full-"))]
    assert any("stopped at its iteration cap (1)" in r.getMessage() for r in caplog.records)


def test_reconstruct_file_writes_one_folder_and_refuses_a_file(textured_scan, tmp_path):
    import json

    from anatoface.model import ModelBundle
    from anatoface.outputs import reconstruct_file

    scan, lms, _ = textured_scan
    target = tmp_path / "taken"
    target.write_text("not a folder")
    with pytest.raises(InputError, match="not a folder"):
        reconstruct_file(scan, lms, target, pictures=False)
    assert target.read_text() == "not a folder"
    out = tmp_path / "model"
    seen = []
    rec = reconstruct_file(scan, lms, out, pictures=False, layers=False, meta={"subject": "s1"},
                           on_written=seen.append)
    assert seen == ["fitted"]
    assert sorted(p.name for p in out.iterdir()) == ["model.npz", "report.json", "skin.ply"]
    text = (out / "report.json").read_text()
    meta = json.loads(text)["meta"]
    assert meta["subject"] == "s1" and meta["landmarks"] == Path(lms).name and meta["units"] == "mm"
    # paths relative to the model folder: the folder can be shared without the local layout
    assert (out / meta["landmarks_path"]).resolve() == Path(lms).resolve()
    assert str(Path(scan).resolve().parent) not in text
    b = ModelBundle.load(out)
    assert not b.muscles and np.allclose(b.skin_vertices, rec.vertices)


def test_snap_landmarks_moves_noisy_landmarks_onto_the_scan(prototype, subject):
    """Landmarks off the surface are moved onto its tangent plane; far ones and a limit of 0 leave them."""
    from anatoface.reconstruct import snap_landmarks
    from anatoface.skin.correspond import ScanIndex

    faces = _face_faces(prototype)
    index = ScanIndex.build(subject, faces)
    names = ["pronasale", "nasion", "pogonion", "exocanthion_R"]
    ids = [prototype.landmarks[n] for n in names]
    on = subject[ids]
    normal = index.normals[np.searchsorted(np.unique(faces), ids)]
    pts = on + np.array([1.5, -1.0, 2.0, 12.0])[:, None] * normal  # the last one beyond the limit
    out, moved = snap_landmarks(index, pts, 3.0)
    assert np.linalg.norm(out[:3] - on[:3], axis=1).max() < 0.15
    assert np.allclose(moved[:3], [1.5, 1.0, 2.0], atol=0.15) and moved[3] == 0
    assert np.array_equal(out[3], pts[3])
    same, none = snap_landmarks(index, pts, 0.0)
    assert np.array_equal(same, pts) and not none.any()


def test_reconstruct_reports_the_landmark_snap(prototype, subject):
    faces = _face_faces(prototype)
    lm = _landmarks(prototype, subject, noise=1.0)
    r = reconstruct((subject, faces), lm, params=FlatParams(levels="coarse", max_iterations=3), adapt_layers=False)
    snapped = r.report["alignment"]["landmarks_snapped_mm"]
    assert set(snapped) == set(lm) and 0 < max(snapped.values()) <= 3.0
    r0 = reconstruct((subject, faces), lm, params=FlatParams(levels="coarse", max_iterations=3, snap_landmarks_mm=0),
                     adapt_layers=False)
    assert not any(r0.report["alignment"]["landmarks_snapped_mm"].values())
    assert np.allclose(r0.landmarks_scan, np.array([lm[n] for n in r0.landmark_names]))


def test_report_scan_to_model_distance_is_exact_where_the_nearest_vertex_misses_the_closest_face():
    # a big triangle and a small one 5 mm above it: scan points 1.5 mm below the big one lie
    # nearest to a vertex of the small one, whose one ring alone would say 6.5 mm
    from types import SimpleNamespace

    from anatoface.reconstruct.measure import scan_measures as _report
    from anatoface.skin.correspond import ScanIndex

    x = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [30, 30, 5], [31, 30, 5], [30, 31, 5]], dtype=float)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    skin = SimpleNamespace(faces=faces, boundary=np.zeros(6, dtype=bool), face_region=np.ones(6, dtype=bool))
    rng = np.random.default_rng(0)
    pts = np.array([30.0, 30.0, -1.5]) + rng.uniform(-0.2, 0.2, size=(200, 3)) * [1, 1, 0]
    index = ScanIndex.build(pts, None, np.tile([0.0, 0.0, 1.0], (200, 1)))
    rep = _report(index, x, skin, np.ones(6, dtype=np.int8), (), np.zeros((0, 3)), np.zeros(0, dtype=np.int64),
                  FlatParams(), rng)
    s2m = rep["scan_to_model_mm"]
    assert s2m["n"] == 200
    assert s2m["median"] == pytest.approx(1.5) and s2m["p95"] == pytest.approx(1.5)


@pytest.mark.parametrize("with_landmarks", [True, False])
def test_a_scan_wound_the_other_way_round_is_turned_outwards(prototype, subject, subject_fit, caplog,
                                                              with_landmarks):
    """Reversed triangles (normals into the head) are detected after the alignment and turned."""
    faces = _face_faces(prototype)
    lm = _landmarks(prototype, subject, noise=0.5) if with_landmarks else None
    params = FAST
    good = subject_fit if with_landmarks else reconstruct((subject, faces), lm, params=params, adapt_layers=False)
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        r = reconstruct((subject, faces[:, ::-1]), lm, params=params, adapt_layers=False)
    assert caplog.text.count("wound the other way round") == 1  # once, also with the landmark-free refit
    assert r.report["alignment"]["scan_normals_turned"] is True
    assert "scan_normals_turned" not in good.report["alignment"]
    assert r.report["coverage"]["face"] == pytest.approx(good.report["coverage"]["face"], abs=0.02)
    face = prototype.skin.face_region & (r.status == 1)
    err = np.linalg.norm(r.vertices - subject, axis=1)[face].mean()
    err_good = np.linalg.norm(good.vertices - subject, axis=1)[prototype.skin.face_region & (good.status == 1)].mean()
    assert err < err_good + 0.1


def test_a_scan_wound_both_ways_gets_normals_from_its_points(prototype, subject, caplog):
    faces = _face_faces(prototype).copy()
    flip = np.random.default_rng(0).random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    with caplog.at_level(logging.WARNING, logger="anatoface"):
        r = reconstruct((subject, faces), _landmarks(prototype, subject, noise=0.5), params=FAST, adapt_layers=False)
    assert "wound inconsistently" in caplog.text
    face = prototype.skin.face_region & (r.status == 1)
    assert face.sum() > 0.8 * prototype.skin.face_region.sum()
    assert np.linalg.norm(r.vertices - subject, axis=1)[face].mean() < 1.5


@pytest.mark.parametrize("fmt", ["ply", "vtk", "vtp"])
def test_slicer_markups_meet_a_slicer_scan_in_its_coordinates(prototype, tmp_path, fmt):
    """A scan saved by 3D Slicer in RAS (SPACE=RAS) with LPS markups: the landmarks are turned into RAS."""
    import json

    from anatoface.io import write_ply
    from anatoface.outputs import reconstruct_file

    s = prototype.skin
    if fmt == "ply":
        ply = write_ply(tmp_path / "face.ply", s.vertices, s.faces)
        ply.write_bytes(ply.read_bytes().replace(b"\nelement vertex", b"\ncomment SPACE=RAS\nelement vertex", 1))
    elif fmt == "vtp":  # VTK XML with Slicer's SPACE field (ASCII arrays, for brevity)
        ply = tmp_path / "face.vtp"
        space = " ".join(str(b) for b in b"RAS") + " 0"
        ply.write_text(
            '<VTKFile type="PolyData" version="1.0"><PolyData><FieldData><DataArray type="String" Name="SPACE" '
            f'format="ascii">{space}</DataArray></FieldData><Piece NumberOfPoints="{len(s.vertices)}" '
            f'NumberOfPolys="{len(s.faces)}"><Points><DataArray type="Float64" NumberOfComponents="3">'
            + " ".join(map(repr, s.vertices.ravel().tolist())) + '</DataArray></Points><Polys>'
            '<DataArray type="Int64" Name="connectivity">' + " ".join(map(str, s.faces.ravel().tolist()))
            + '</DataArray><DataArray type="Int64" Name="offsets">'
            + " ".join(map(str, range(3, 3 * len(s.faces) + 1, 3))) + "</DataArray></Polys></Piece></PolyData></VTKFile>")
    else:  # binary legacy VTK polydata, as Slicer saves models by default
        ply = tmp_path / "face.vtk"
        cells = np.column_stack([np.full(len(s.faces), 3), s.faces]).astype(">i4")
        ply.write_bytes(b"# vtk DataFile Version 4.2\n3D Slicer output. SPACE=RAS\nBINARY\nDATASET POLYDATA\n"
                        + f"POINTS {len(s.vertices)} float\n".encode() + s.vertices.astype(">f4").tobytes()
                        + f"\nPOLYGONS {len(s.faces)} {cells.size}\n".encode() + cells.tobytes() + b"\n")
    lps = {n: (s.vertices[i] * [-1, -1, 1]).tolist() for n, i in prototype.landmarks.items()}
    mrk = tmp_path / "face.mrk.json"
    mrk.write_text(json.dumps({"markups": [{"type": "Fiducial", "coordinateSystem": "LPS", "controlPoints": [
        {"label": n, "position": p} for n, p in lps.items()]}]}))
    rec = reconstruct_file(ply, mrk, tmp_path / "out", pictures=False, layers=False,
                           config={"levels": "coarse", "max_iterations": 3})
    assert rec.report["landmark_residual_mean_mm"] < 1.0
    assert rec.report["scan_to_model_mm"]["median"] < 0.5
    from anatoface.io import read_scan

    assert read_scan(tmp_path / "out" / "skin.ply").space == "RAS"  # Slicer places the skin on the scan
    if fmt == "vtk":  # the exported layers carry it too
        from anatoface.outputs import export_layers

        export_layers(tmp_path / "out", tmp_path / "layers", fmt="vtk")
        assert read_scan(tmp_path / "layers" / "skin.vtk").space == "RAS"
        (slicer,) = (tmp_path / "layers").glob("*.mrk.json")  # named after the model
        assert json.loads(slicer.read_text())["markups"][0][
            "coordinateSystem"] == "RAS"


def test_landmark_symmetry_moves_noisy_landmarks_and_reports_it(prototype):
    skin = prototype.skin
    lm = _landmarks(prototype, skin.vertices, noise=1.5, seed=4)
    p = FlatParams(levels="coarse", max_iterations=3)
    plain = reconstruct((skin.vertices, skin.faces), lm, params=p, adapt_layers=False)
    assert "landmarks_symmetrised_mm" not in plain.report["alignment"]
    sym = reconstruct((skin.vertices, skin.faces), lm, params=p.replace(landmark_symmetry=1.0), adapt_layers=False)
    moved = sym.report["alignment"]["landmarks_symmetrised_mm"]
    assert set(moved) == set(lm) and max(moved.values()) > 0.3
    # the prototype is symmetric: the symmetrised landmarks lie nearer its own landmark vertices
    true = skin.vertices[[prototype.landmarks[n] for n in sym.landmark_names]]
    assert np.linalg.norm(sym.landmarks_scan - true, axis=1).mean() < np.linalg.norm(
        plain.landmarks_scan - true, axis=1).mean()
    with pytest.raises(InputError, match="landmark_symmetry"):
        FlatParams(landmark_symmetry=1.5)


def test_identity_prior_sets_the_layout_of_a_face_of_the_model(prototype):
    """A 30-mode ICT identity with few landmarks: the identity prior's rest shape carries the model's
    layout, so the fit lands closer to the truth than from the warped mean face; the report says so."""
    truth = _subject(prototype, n_modes=30, seed=4)
    faces = _face_faces(prototype)
    names = ["pronasale", "endocanthion_R", "endocanthion_L", "cheilion_R", "cheilion_L"]
    lm = _landmarks(prototype, truth, noise=0.5, names=names)
    errs = {}
    for modes in (0, 30):
        r = reconstruct((truth, faces), lm, params=FAST.replace(identity_modes=modes), adapt_layers=False)
        face = prototype.skin.face_region & (r.status == 1)
        errs[modes] = float(np.linalg.norm(r.vertices - truth, axis=1)[face].mean())
        assert ("identity" in r.report["alignment"]) is (modes > 0)
    info = r.report["alignment"]["identity"]
    assert info["modes"] == 30 and info["matched"] > 1000 and info["residual_mm"] < 1.0
    assert errs[30] < 0.8 * errs[0], errs


def test_identity_prior_parameters_are_checked():
    for bad in ({"identity_modes": 101}, {"identity_modes": -1}, {"identity_huber_mm": 0.0},
                {"identity_data_sigma_mm": -1.0}, {"identity_falloff_mm": 0.0}):
        with pytest.raises(InputError, match="identity"):
            FlatParams(**bad)


def test_identity_prior_on_a_sparse_point_cloud_and_without_landmarks(prototype):
    """The prior needs neither triangles nor normals (a cloud too sparse to thin) nor landmarks."""
    skin = prototype.skin
    params = FAST.replace(max_iterations=5, identity_modes=10)
    pts = skin.vertices[np.flatnonzero(skin.face_region)[::2]]
    r = reconstruct(pts, _landmarks(prototype, skin.vertices), params=params, adapt_layers=False)
    assert r.report["alignment"]["identity"]["matched"] > 1000
    r = reconstruct((skin.vertices, skin.faces), None, params=params, adapt_layers=False)
    assert r.report["alignment"]["identity"]["weights_rms"] < 0.1  # the prototype: the mean face


def test_a_template_of_the_subject_holds_its_layout(prototype):
    """Fitted from its own (moved, turned) true skin, a subject lands far closer to the truth than
    from the prototype; the layers and ``prototype_vertices`` stay the prototype's."""
    from anatoface.align import Similarity

    truth = _subject(prototype, n_modes=30, seed=4)
    faces = _face_faces(prototype)
    lm = _landmarks(prototype, truth, noise=0.5)
    c, s = np.cos(0.4), np.sin(0.4)
    moved = truth @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T + [30.0, -5.0, 200.0]  # any frame
    errs, recs = {}, {}
    for name, tmpl in (("prototype", None), ("own", moved)):
        r = reconstruct((truth, faces), lm, params=FAST, template=tmpl)
        face = prototype.skin.face_region & (r.status == 1)
        errs[name] = float(np.linalg.norm(r.vertices - truth, axis=1)[face].mean())
        recs[name] = r
    assert errs["own"] < 0.4 * errs["prototype"], errs
    info = recs["own"].report["template"]
    assert 2.0 < info["rms_from_prototype_mm"] < 10.0 and 0.9 < info["size_to_prototype"] < 1.1
    assert "template" not in recs["prototype"].report
    # prototype_vertices: the prototype (not the template) in the frame of the fit
    T = Similarity.from_matrix(recs["own"].transform)
    assert np.allclose(recs["own"].prototype_vertices, T.apply(prototype.skin.vertices))
    assert recs["own"].layers.get("muscles") is not None and recs["own"].layers.get("skull_vertices") is not None


def test_the_prototype_as_template_changes_nothing(prototype, subject, subject_fit):
    faces = _face_faces(prototype)
    lm = _landmarks(prototype, subject, noise=0.5)
    a = subject_fit
    b = reconstruct((subject, faces), lm, params=FAST, adapt_layers=False, template=prototype.skin.vertices + 50.0)
    assert np.abs(a.vertices - b.vertices).max() < 1e-4
    assert b.report["template"]["rms_from_prototype_mm"] < 1e-9


def test_a_template_without_landmarks(prototype, subject):
    """The landmark-free path (pose search, refit) takes the template in both fits."""
    faces = _face_faces(prototype)
    r = reconstruct((subject, faces), None, params=FAST, adapt_layers=False, template=subject)
    face = prototype.skin.face_region & (r.status == 1)
    assert float(np.linalg.norm(r.vertices - subject, axis=1)[face].mean()) < 0.5
    assert "template" in r.report


def test_bad_templates_are_refused(prototype, subject):
    from anatoface.reconstruct import validate_template

    faces = _face_faces(prototype)
    lm = _landmarks(prototype, subject)
    v = prototype.skin.vertices
    nan = v.copy()
    nan[5] = np.nan
    shuffled = v[np.random.default_rng(0).permutation(len(v))]
    for bad, match in ((v[:-1], "11248 vertices"), (nan, "NaN"), (v / 10.0, "in mm"),
                       (shuffled, "vertex order"), ("face", "not an array")):
        with pytest.raises(InputError, match=match):
            reconstruct((subject, faces), lm, params=FAST, adapt_layers=False, template=bad)
    with pytest.raises(InputError, match="identity prior"):
        reconstruct((subject, faces), lm, params=FAST.replace(identity_modes=5), adapt_layers=False, template=v)
    assert validate_template(subject)["size_to_prototype"] > 0.5


def test_with_template_moves_the_coarse_level_along(prototype):
    t = prototype.with_template(prototype.skin.vertices * 1.05 + [0.0, 3.0, 0.0])
    assert np.allclose(t.coarse.upsample(t.coarse.vertices), t.skin.vertices, atol=1e-9)
    assert t.slide_level is prototype.slide_level and t.nostril_lining is prototype.nostril_lining
    assert t.landmarks == prototype.landmarks and t.skin.faces is prototype.skin.faces
    near = prototype.coarse_nearest
    assert np.allclose(t.coarse.vertices - prototype.coarse.vertices,
                       (t.skin.vertices - prototype.skin.vertices)[near])


def test_a_folded_template_still_gives_a_fold_free_model(prototype, subject):
    """Folds are judged against the prototype, so the fold of a template is turned back too."""
    skin = prototype.skin
    folded = subject.copy()
    i = int(np.flatnonzero(skin.face_region & ~skin.boundary)[500])
    j = int(adjacency(skin.faces, len(folded))[i].indices[0])
    folded[i] = folded[j] + 0.6 * (folded[j] - folded[i])  # past its neighbour: its triangles turn over
    assert flipped_faces(skin.vertices, folded, skin.faces).any()
    faces = _face_faces(prototype)
    r = reconstruct((subject, faces), _landmarks(prototype, subject), params=FAST, adapt_layers=False,
                    template=folded)
    assert r.report["flipped_triangles"] == 0 and r.report["unfolded_triangles"] > 0
    assert not flipped_faces(r.prototype_vertices, r.vertices, skin.faces).any()
