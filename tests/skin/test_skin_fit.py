"""Tests of anatoface.skin.fit (FitParams, the schedule) and anatoface.skin.correspond."""

from __future__ import annotations

import numpy as np
import pytest
from test_skin_model import grid  # noqa: E402

from anatoface.errors import FitError, InputError
from anatoface.mesh import boundary_edges, boundary_vertices
from anatoface.params import CorrespondenceParams, FlatParams
from anatoface.skin.correspond import (
    ScanIndex,
    model_to_scan,
    scan_to_model,
)
from anatoface.skin.fit import Level, fit_skin
from anatoface.skin.model import SkinModel


def test_params_defaults_valid_and_roundtrip(tmp_path):
    p = FlatParams()
    assert p.integrator in ("implicit", "verlet")
    cfg = tmp_path / "fit.toml"
    cfg.write_text('integrator = "verlet"\nalpha = 2\ncoarse_schedule = [4, 1]\nicp = false\n')
    q = FlatParams.from_toml(cfg)
    assert (q.integrator, q.alpha, q.coarse_schedule, q.icp) == ("verlet", 2.0, (4.0, 1.0), False)
    assert FlatParams.from_dict(q.to_dict()) == q
    cfg.write_text('[fit]\nq_ref = 5\n')
    assert FlatParams.from_toml(cfg).q_ref == 5


@pytest.mark.parametrize("changes", [
    {"integrator": "rk4"}, {"levels": "fine"}, {"alpha": 0.0}, {"alpha": float("nan")}, {"beta": -1.0},
    {"q_ref": -1}, {"q_ref": 1.5}, {"coarse_schedule": ()}, {"fine_schedule": (1.0, -2.0)},
    {"dt_safety": 1.0}, {"max_angle_deg": 0.0}, {"icp_trim": 0.0}, {"max_iterations": 0}, {"snap_landmarks_mm": -1.0},
    {"spring_stiffness": 0.0, "shape_stiffness": 0.0, "bending_stiffness": 0.0},
])
def test_invalid_params(changes):
    with pytest.raises(InputError):
        FlatParams(**changes)


def test_invalid_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("alpha = = 1")
    with pytest.raises(InputError, match="TOML"):
        FlatParams.from_toml(bad)
    bad.write_text("alhpa = 1")
    with pytest.raises(InputError, match="alhpa"):
        FlatParams.from_toml(bad)
    with pytest.raises(InputError, match="does not exist"):
        FlatParams.from_toml(tmp_path / "nope.toml")


def test_fast_boundary_matches_reference():
    v, f = grid(7)
    f = f[np.arange(len(f)) % 5 != 0]  # punch holes
    reference = np.zeros(len(v), dtype=bool)
    reference[boundary_edges(f).ravel()] = True  # endpoints of the edges used by one face
    assert np.array_equal(boundary_vertices(f, len(v)), reference)


def _sheet_scan(n=30, h=1.0, hole=True):
    v, f = grid(n, h)
    v = v - v.mean(axis=0)
    if hole:
        c = v[f].mean(axis=1)
        f = f[np.linalg.norm(c[:, :2], axis=1) > 4.0]
    return v, f


def test_correspondence_rejection():
    v, f = _sheet_scan()
    scan = ScanIndex.build(v, f)
    x = np.array([[0.0, 0, 1.0],     # above the hole: closest point on its rim -> rejected
                  [8.0, 8.0, 0.5],   # ordinary -> accepted, target on the plane
                  [8.0, -8.0, 30.0],  # too far -> rejected
                  [-8.0, 8.0, 0.3]])  # normal flipped -> rejected
    nx = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0], [0, 0, -1.0]])
    c = model_to_scan(scan, x, nx, params=CorrespondenceParams(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0))
    assert c.weight.tolist() == [0.0, 1.0, 0.0, 0.0]
    assert np.allclose(c.target[1], [8.0, 8.0, 0.0])
    # point clouds: no boundary, unoriented normals (the flipped one is accepted)
    cloud = ScanIndex.build(v[np.unique(f)])
    c2 = model_to_scan(cloud, x, nx, params=CorrespondenceParams(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0))
    assert c2.weight[1] == 1.0 and c2.weight[3] == 1.0 and c2.weight[2] == 0.0
    assert np.allclose(c2.target[1], [8.0, 8.0, 0.0], atol=1e-6)


def test_thinned_view_keeps_rims_and_rejection():
    """One point per voxel plus every rim point; rejection answers as on the full scan."""
    v, f = _sheet_scan(n=60, h=0.25)
    scan = ScanIndex.build(v, f)
    thin = scan.thinned(0.8)
    assert len(thin.points) < len(scan.points) / 3
    rim = scan.points[scan.boundary]
    assert np.isin(rim.view([("", rim.dtype)] * 3), thin.points.view([("", rim.dtype)] * 3)).all()
    assert thin.boundary.sum() == scan.boundary.sum() and thin.normals.shape == thin.points.shape
    # voxels hold one interior point each: no two interior points share a voxel
    inner = thin.points[~thin.boundary]
    g = np.floor((inner - scan.points.min(axis=0)) / 0.8).astype(np.int64)
    assert len(np.unique(g, axis=0)) == len(inner)
    x = np.array([[0.0, 0, 1.0], [5.0, 5.0, 0.5]])
    nx = np.tile([0, 0, 1.0], (2, 1))
    for s in (scan, thin):
        c = model_to_scan(s, x, nx, params=CorrespondenceParams(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0))
        assert c.weight.tolist() == [0.0, 1.0]
        assert np.allclose(c.target[1], [5.0, 5.0, 0.0])
    assert scan.thinned(0.0) is scan and scan.thinned(0.1) is scan  # finer than the scan: unchanged


def test_thinned_cloud_carries_its_normals():
    """A point cloud's thinned view has PCA normals once (unoriented), the same as on demand."""
    rng = np.random.default_rng(3)
    xy = rng.uniform(-30, 30, size=(40_000, 2))
    pts = np.c_[xy, 0.05 * rng.standard_normal(len(xy)) + 0.002 * xy[:, 0] ** 2]  # a gently curved sheet
    cloud = ScanIndex.build(pts)
    assert cloud.normals is None and not cloud.oriented
    thin = cloud.thinned(0.8)
    assert thin is not cloud and thin.normals is not None and not thin.oriented
    expect = np.c_[-0.004 * thin.points[:, 0], np.zeros(len(thin.points)), np.ones(len(thin.points))]
    expect /= np.linalg.norm(expect, axis=1, keepdims=True)
    cos = np.abs(np.einsum("ij,ij->i", thin.normals, expect))
    assert np.median(cos) > 0.995
    # the cached normals are what an on-demand estimate on the view gives
    bare = ScanIndex(thin.points, None, None, thin.tree, thin.spacing, oriented=False)
    idx = np.arange(0, len(thin.points), 97)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", bare.normals_at(idx), thin.normals_at(idx))), 1.0)


def test_huber_weights():
    v, f = _sheet_scan(hole=False)
    scan = ScanIndex.build(v, f)
    x = np.array([[1.0, 1.0, 0.5], [1.0, 1.0, 4.0]])
    c = model_to_scan(scan, x, np.tile([0, 0, 1.0], (2, 1)),
                      params=CorrespondenceParams(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0))
    assert c.weight.tolist() == pytest.approx([1.0, 0.25])


def test_scan_to_model_pulls_vertices():
    v, f = _sheet_scan(hole=False)
    x = v[::7] + [0, 0, 0.5]
    nx = np.tile([0, 0, 1.0], (len(x), 1))
    c = scan_to_model(v, np.tile([0, 0, 1.0], (len(v), 1)), x, nx,
                      params=CorrespondenceParams(max_distance_mm=5.0, max_angle_deg=60.0))
    has = c.weight > 0
    assert has.mean() > 0.9
    assert np.allclose(c.target[has, 2], 0.0)


def test_invalid_scan():
    with pytest.raises(InputError):
        ScanIndex.build(np.zeros((0, 3)))
    with pytest.raises(InputError, match="only"):
        ScanIndex.build(np.random.default_rng(0).normal(size=(20, 3)))
    with pytest.raises(InputError, match="NaN"):
        ScanIndex.build(np.full((200, 3), np.nan))


def _bump_and_sheet() -> tuple[ScanIndex, np.ndarray, SkinModel]:
    """A bumped scan sheet and a flat, coarser skin sheet above it."""
    sv, sf = grid(41, 0.5)
    sv = sv - sv.mean(axis=0)
    sv[:, 2] = 1.5 * np.exp(-(sv[:, 0] ** 2 + sv[:, 1] ** 2) / 20.0)
    mv, mf = grid(13, 1.5)
    mv = mv - mv.mean(axis=0)
    return ScanIndex.build(sv, sf), mv, SkinModel.from_mesh(mv, mf)


@pytest.mark.parametrize("integrator", ["implicit", "verlet"])
def test_fit_flat_sheet_onto_bump(integrator):
    """A flat skin sheet is pulled onto a bumped scan; both integrators agree with the data."""
    scan, mv, m = _bump_and_sheet()
    lvl = Level("full", m, None, m.masses / m.masses.mean())
    p = FlatParams(integrator=integrator, levels="full", fine_schedule=(1.0, 0.2), max_iterations=60, verlet_steps=200,
                  huber_mm=5.0)
    r = fit_skin([lvl], scan, mv, params=p)
    inner = np.linalg.norm(mv[:, :2], axis=1) < 6
    want = 1.5 * np.exp(-(r.vertices[:, 0] ** 2 + r.vertices[:, 1] ** 2) / 20.0)
    dev = np.abs(r.vertices[inner, 2] - want[inner])
    assert dev.max() < 0.25 and dev.mean() < 0.08
    assert r.status[inner].all()
    assert len(r.stages) == 2


def test_overflowing_parameters_are_a_clear_fit_error():
    """Parameters that overflow the solve stop the fit with an error naming them, not garbage or a data error."""
    scan, mv, m = _bump_and_sheet()
    p = FlatParams(levels="full", fine_schedule=(1.0,), huber_mm=5.0, implicit_dt=1e-300)
    with pytest.raises(FitError) as info:
        fit_skin([Level("full", m, None, m.masses / m.masses.mean())], scan, mv, params=p)
    assert info.value.code == "NON_CONVERGENCE"
    assert "diverged in stage full-1 (implicit step produced NaN)" in str(info.value)
    assert "implicit_dt=1e-300 (default 0.03)" in str(info.value)


def test_verlet_with_a_time_step_too_small_to_reach_the_scan_is_an_input_error():
    """Stiffnesses that shrink the stable Verlet step below what the stage budget can carry onto the scan
    are refused, naming them, instead of returning the start shape as a converged fit."""
    scan, mv, m = _bump_and_sheet()
    p = FlatParams(integrator="verlet", levels="full", fine_schedule=(1.0,), huber_mm=5.0, spring_stiffness=1e200)
    with pytest.raises(InputError, match=r"explicit \(Verlet\) integrator the stiffnesses \(spring_stiffness=1e\+200, fine_schedule=\(1\.0,\)\) "
                                         r"make stage full-1 need about .* time steps per relaxation time of the data "
                                         r"springs, more than its cap of 1200") as info:
        fit_skin([Level("full", m, None, m.masses / m.masses.mean())], scan, mv, params=p)
    assert "implicit integrator" in str(info.value)
    # the same stiffness ratio with a step budget large enough is fitted
    p = FlatParams(integrator="verlet", levels="full", fine_schedule=(1.0,), huber_mm=5.0, spring_stiffness=50.0,
                  max_iterations=60, verlet_steps=200)
    assert fit_skin([Level("full", m, None, m.masses / m.masses.mean())], scan, mv, params=p).stages


def test_a_step_beyond_the_scan_is_divergence(monkeypatch):
    """A step that throws the skin farther than the scan's size (a solve that lost its precision) is an error."""
    import anatoface.skin.fit as fit
    from anatoface.skin.integrate import StepInfo

    scan, mv, m = _bump_and_sheet()
    monkeypatch.setattr(fit, "implicit", lambda model, x, *a, **k: (x + 1e4, StepInfo(1, 0.0, 0.0, 0.0)))
    p = FlatParams(levels="full", fine_schedule=(1.0,), huber_mm=5.0, spring_stiffness=1e200)
    with pytest.raises(FitError, match=r"moved 1\.73e\+04 mm \(RMS\) in one iteration, more than the scan's size") as info:
        fit_skin([Level("full", m, None, m.masses / m.masses.mean())], scan, mv, params=p)
    assert "spring_stiffness=1e+200 (default 0.5)" in str(info.value)


def test_level_tol_scale_scales_the_motion_tolerance():
    """A level's ``tol_scale`` multiplies ``tol_mm``: a huge scale stops each stage at its second iteration."""
    scan, mv, m = _bump_and_sheet()
    p = FlatParams(levels="full", fine_schedule=(1.0,), max_iterations=60, huber_mm=5.0)
    plain = fit_skin([Level("full", m, None, m.masses / m.masses.mean())], scan, mv, params=p)
    loose = fit_skin([Level("full", m, None, m.masses / m.masses.mean(), tol_scale=1e4)], scan, mv, params=p)
    assert plain.stages[0].iterations > 2
    assert loose.stages[0].iterations == 2 and loose.converged
