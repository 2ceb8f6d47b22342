"""anatoface.skin.slide: the tangential relaxation frees what the isotropic data springs pin."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from test_skin_model import grid  # noqa: E402  (same folder)

from anatoface.errors import InputError
from anatoface.params import CorrespondenceParams, FlatParams
from anatoface.skin.correspond import ScanIndex, model_to_scan
from anatoface.skin.integrate import Loads, implicit
from anatoface.skin.model import SkinModel
from anatoface.skin.slide import SlideOperators, coarse_basis, slide

N = 15


def _sheet_slid_along_its_plane():
    """A flat skin on a flat scan, its vertices slid sideways by a smooth field: the data cannot see it."""
    rest, faces = grid(N, h=2.0)
    model = SkinModel.from_mesh(rest, faces)
    scan_pts, scan_faces = grid(4 * N, h=0.5)  # a finer plane under the same square, larger than it
    scan = ScanIndex.build(scan_pts - [0.5 * N, 0.5 * N, 0.0], scan_faces)
    c = rest[:, :2] - rest[:, :2].mean(axis=0)
    shift = np.c_[1.5 * np.sin(c[:, 1] / 9.0), 1.0 * np.cos(c[:, 0] / 11.0), np.zeros(len(rest))]
    return model, scan, rest + shift, rest


def _off_rest(x, rest):
    """Mean distance from the rest shape once the mean shift goes (the membrane cannot see a translation)."""
    d = x - rest
    return np.linalg.norm(d - d.mean(axis=0), axis=1).mean()


def _identity_basis(n: int) -> sp.csr_matrix:
    return sp.identity(n, format="csr")


def _slide(model, scan, x, basis, *, bending=0.0, **kw):
    args = dict(stiffness=0.05, data_weight=np.ones(model.n_vertices), features=None,
                feature_strength=0.0, iterations=2,
                correspondence=CorrespondenceParams(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0,
                                                    reject_boundary=False))
    args.update(kw)
    return slide(model, x, scan, SlideOperators(model, basis, bending), **args)


def test_the_isotropic_data_springs_pin_the_sliding_and_the_relaxation_frees_it():
    model, scan, x, rest = _sheet_slid_along_its_plane()
    before = _off_rest(x, rest)
    # the fit's own step: isotropic springs to the tangent-plane projections hold the layout
    y = x
    for _ in range(5):
        corr = model_to_scan(scan, y, model.normals(y),
                             params=CorrespondenceParams(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0,
                                                         reject_boundary=False))
        y, _ = implicit(model, y, Loads(0.0, 0.05, 0.0, corr.weight, corr.target), proximal=1e-6)
    assert _off_rest(y, rest) > 0.8 * before
    z, rep = _slide(model, scan, x, _identity_basis(model.n_vertices))
    assert rep.iterations == 2 and rep.max_move_mm > 0.5
    assert _off_rest(z, rest) < 0.05 * before
    assert np.abs(z[:, 2]).max() < 1e-6  # still on the scan plane


def test_a_coarse_basis_carries_the_smooth_sliding():
    model, scan, x, rest = _sheet_slid_along_its_plane()
    # coarse level: every other grid line, each fine vertex in a coarse triangle by barycentric weights
    cv, cf = grid((N + 1) // 2, h=4.0)
    from anatoface.mesh import closest_points

    _, _, face, bary = closest_points(cv, cf, rest)
    basis = coarse_basis(cf, face, bary, len(cv))
    assert np.allclose(basis @ cv, rest)
    z, _ = _slide(model, scan, x, basis, iterations=3)
    assert _off_rest(z, rest) < 0.3 * _off_rest(x, rest)
    assert np.abs(z[:, 2]).max() < 1e-6


def test_vertices_without_data_follow_the_membrane_only():
    model, scan, x, rest = _sheet_slid_along_its_plane()
    lifted = x + [0.0, 0.0, 3.0]  # everything 3 mm above the plane
    off = np.zeros(model.n_vertices, dtype=bool)  # no vertex may take data: nothing pulls them down
    z, _ = _slide(model, scan, lifted, _identity_basis(model.n_vertices), eligible=off, stiffness=1.0)
    assert np.allclose(z[:, 2], 3.0, atol=1e-3)  # nothing pulled it down to the scan
    assert _off_rest(z, rest) < 1e-3 * _off_rest(x, rest)  # and the membrane alone restored the shape


def test_landmark_springs_enter_the_relaxation():
    from anatoface.skin.forces import build_features

    model, scan, x, rest = _sheet_slid_along_its_plane()
    k = model.n_vertices // 2
    goal = rest[k] + [2.0, 0.0, 0.0]
    feat = build_features(model, np.array([[k, k, k]]), np.array([[1.0, 0.0, 0.0]]), goal[None], ("pronasale",),
                          q_ref=0)
    z, _ = _slide(model, scan, x, _identity_basis(model.n_vertices), features=feat, feature_strength=10.0)
    z0, _ = _slide(model, scan, x, _identity_basis(model.n_vertices))
    assert np.linalg.norm(z[k] - goal) < 0.5 * np.linalg.norm(z0[k] - goal)


def test_slide_parameters_are_validated():
    with pytest.raises(InputError, match="slide_iterations"):
        FlatParams(slide_iterations=-1)
    with pytest.raises(InputError, match="slide_stiffness"):
        FlatParams(slide_stiffness=0.0)
    with pytest.raises(InputError, match="slide_bending"):
        FlatParams(slide_bending=-1.0)


def test_the_projection_puts_a_stiffly_held_skin_back_on_the_scan_without_moving_its_layout():
    model, scan, x, rest = _sheet_slid_along_its_plane()
    c = rest[:, :2] - rest[:, :2].mean(axis=0)
    bump = 0.8 * np.cos(c[:, 0] / 8.0) * np.cos(c[:, 1] / 8.0)
    bumpy = SkinModel.from_mesh(rest + np.c_[0 * bump, 0 * bump, bump], model.faces)  # a rest shape off the plane
    lifted = x + np.c_[0 * bump, 0 * bump, bump]
    kw = dict(stiffness=50.0, iterations=1)  # a regulariser far stiffer than the data: it holds the bump
    held, _ = _slide(bumpy, scan, lifted, _identity_basis(model.n_vertices), **kw)
    put, _ = _slide(bumpy, scan, lifted, _identity_basis(model.n_vertices), project=True, **kw)
    assert np.abs(held[:, 2]).max() > 0.5
    assert np.abs(put[:, 2]).max() < 1e-9
    assert np.abs(put[:, :2] - held[:, :2]).max() < 1e-9  # along the plane, nothing moved
