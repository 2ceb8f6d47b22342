"""anatoface.skin.layout: the tangential layout keeps each one-ring rigid (or similar) to the template's."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from test_skin_model import grid  # noqa: E402  (same folder)

from anatoface.errors import InputError
from anatoface.params import CorrespondenceParams, FinishParams
from anatoface.skin.correspond import ScanIndex
from anatoface.skin.layout import layout
from anatoface.skin.model import SkinModel
from anatoface.skin.slide import coarse_basis

N = 11
H = 2.0
PAIRS = CorrespondenceParams(max_distance_mm=10.0, max_angle_deg=60.0, huber_mm=1.0, reject_boundary=False)


def _plane_scan() -> ScanIndex:
    """A finer plane z = 0 that covers the sheet and more."""
    pts, faces = grid(6 * N, h=0.5)
    return ScanIndex.build(pts - [5.0, 5.0, 0.0], faces)


def _corners(n: int = N) -> list[int]:
    return [0, n - 1, n * (n - 1), n * n - 1]


def _anchor(index: list[int], nv: int) -> sp.csr_matrix:
    return sp.csr_matrix((np.ones(len(index)), (np.arange(len(index)), index)), shape=(len(index), nv))


def _stretched(v: np.ndarray) -> np.ndarray:
    """The sheet's vertices slid within its plane by a smooth non-uniform stretch (the corners kept)."""
    side = (N - 1) * H
    u = v[:, :2] / side
    out = v.copy()
    out[:, 0] = side * u[:, 0] ** 1.6
    out[:, 1] = side * (u[:, 1] + 0.15 * np.sin(np.pi * u[:, 1]) * np.sin(np.pi * u[:, 0]))
    return out


def test_a_stretched_sheet_on_its_plane_recovers_the_uniform_grid():
    v, f = grid(N, h=H)
    model = SkinModel.from_mesh(v, f)
    x = _stretched(v)
    assert np.abs(x - v).max() > 2.0
    lm = _corners()
    y, rep = layout(model, x, _plane_scan(), mode="rigid", iterations=30, anchor=_anchor(lm, len(v)),
                    targets=v[lm], landmark_weight=1e6, correspondence=PAIRS)
    assert rep.iterations == 30 and rep.max_move_mm > 2.0
    assert np.abs(y - v).max() < 0.02  # the uniform grid
    assert np.abs(y[:, 2]).max() < 1e-6  # on the scan's plane all along
    assert np.abs(y[lm] - v[lm]).max() < 1e-4  # the landmarks exact


def test_the_similar_layout_is_scale_free_and_the_rigid_one_is_not():
    v, f = grid(N, h=H)
    model = SkinModel.from_mesh(v, f)
    big = 1.3 * v  # the face larger than the template: landmarks 1.3× as far apart (still on the scan's plane)
    lm = _corners()
    kw = dict(iterations=30, anchor=_anchor(lm, len(v)), targets=big[lm], landmark_weight=1e6, correspondence=PAIRS)
    sim, _ = layout(model, 1.3 * _stretched(v), _plane_scan(), mode="similar", **kw)
    rig, _ = layout(model, sim, _plane_scan(), mode="rigid", **kw)
    assert np.abs(sim - big).max() < 0.2  # the uniformly scaled grid (local/global converges slowly)
    assert np.abs(rig - big).max() > 5 * np.abs(sim - big).max()  # rigid one-rings cannot be 1.3× their size: the layout bunches


def test_a_coarse_basis_carries_the_smooth_part_of_the_layout():
    v, f = grid(N, h=H)
    model = SkinModel.from_mesh(v, f)
    cv, cf = grid(6, h=H * (N - 1) / 5)
    # barycentric coordinates of the fine vertices in the coarse triangles (the grids are nested at this ratio)
    from anatoface.mesh import MeshClosestPoint

    _, _, face, bary = MeshClosestPoint(cv, cf).query(v)
    u = coarse_basis(cf, face, bary, len(cv))
    x = _stretched(v)
    lm = _corners()
    kw = dict(mode="rigid", iterations=20, anchor=_anchor(lm, len(v)), targets=v[lm], landmark_weight=1e6,
              correspondence=PAIRS)
    y, _ = layout(model, x, _plane_scan(), basis=u, **kw)
    assert np.abs(y - v).mean() < 0.5 * np.abs(x - v).mean()
    assert np.abs(y[:, 2]).max() < 1e-6


def test_without_a_scan_it_is_a_plain_arap_deformation():
    v, f = grid(N, h=H)
    model = SkinModel.from_mesh(v, f)
    lm = _corners()
    theta = 0.4
    rot = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    y, _ = layout(model, _stretched(v), None, iterations=40, anchor=_anchor(lm, len(v)), targets=v[lm] @ rot.T,
                  landmark_weight=1e6)
    assert np.abs(y - v @ rot.T).max() < 0.05  # the grid turned with its handles, undistorted


def test_the_symmetric_layout_mirrors_one_side_onto_the_other():
    v, f = grid(N, h=H)
    v = v - v.mean(axis=0)  # symmetric about x = 0, vertex for vertex
    model = SkinModel.from_mesh(v, f)
    from scipy.spatial import cKDTree

    _, mirror = cKDTree(v).query(v * [-1.0, 1.0, 1.0])
    x = v.copy()
    x[:, 0] += 1.5 * np.sin(np.pi * (v[:, 1] / (N - 1) / H + 0.5)) * (v[:, 0] > 0)  # one side slid
    pts, sf = grid(6 * N, h=0.5)
    scan = ScanIndex.build(pts - [15.0, 15.0, 0.0], sf)

    def asymmetry(y):
        q = np.eye(3) - 2 * np.outer([1.0, 0, 0], [1.0, 0, 0])
        t = np.array([np.mean(y[mirror, 0] + y[:, 0]), 0.0, 0.0])  # about the layout's own mid-plane x = c
        return np.abs(y[mirror] - (y @ q.T + t)).max()

    free, _ = layout(model, x, scan, iterations=10, correspondence=PAIRS)
    sym, _ = layout(model, x, scan, iterations=10, correspondence=PAIRS, mirror=mirror, symmetry_weight=10.0)
    assert asymmetry(sym) < 0.01 < asymmetry(free)
    assert np.abs(sym[:, 2]).max() < 1e-6


def test_invalid_input():
    v, f = grid(5)
    model = SkinModel.from_mesh(v, f)
    with pytest.raises(InputError, match="shape"):
        layout(model, v[:-1], None)
    with pytest.raises(InputError, match="mode"):
        layout(model, v, None, mode="affine")
    with pytest.raises(InputError, match="together"):
        layout(model, v, None, anchor=_anchor([0], len(v)))
    with pytest.raises(InputError, match="anchor"):
        layout(model, v, None, anchor=_anchor([0], len(v)), targets=np.zeros((2, 3)))
    with pytest.raises(InputError, match="mirror"):
        layout(model, v, None, mirror=np.zeros(3, dtype=np.int64), symmetry_weight=1.0)
    with pytest.raises(InputError):
        FinishParams(layout="affine")
    with pytest.raises(InputError):
        FinishParams(layout_iterations=0)
    with pytest.raises(InputError):
        FinishParams(layout_normal_weight=0.0)
