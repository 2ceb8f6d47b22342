"""Tests of anatoface.identity: the ICT identity modes fitted to a scan (the identity prior)."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.align import Similarity
from anatoface.errors import InputError
from anatoface.identity import N_MODES, fade_from_data, fit_identity, identity_modes
from anatoface.skin.correspond import ScanIndex


def _rotation(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


@pytest.fixture(scope="module")
def case(prototype):
    """A known 10-mode identity, moved by a similarity, scanned as its face-region mesh."""
    skin = prototype.skin
    modes = identity_modes(10)
    w = np.random.default_rng(3).normal(size=10)
    truth = skin.vertices + np.tensordot(w, modes, axes=1)
    T = Similarity(1.05, _rotation(12.0), np.array([4.0, -3.0, 20.0]))
    faces = skin.faces[skin.face_region[skin.faces].all(axis=1)]
    scan = ScanIndex.build(T.apply(truth), faces)
    sample = np.flatnonzero(skin.face_region)[::3]
    return dict(skin=skin, modes=modes, w=w, truth=T.apply(truth), T=T, scan=scan, sample=sample)


def test_identity_modes_are_the_skin_part_in_mm(prototype):
    m = identity_modes(5)
    assert m.shape == (5, len(prototype.skin.vertices), 3) and m.dtype == np.float64
    assert not m.flags.writeable
    assert 1.0 < np.abs(m[0]).max() < 100.0  # mm, not cm
    assert identity_modes().shape[0] == N_MODES
    for bad in (0, N_MODES + 1):
        with pytest.raises(InputError, match="identity modes"):
            identity_modes(bad)


def test_a_face_of_the_model_is_recovered(case):
    c = case
    lm = np.array([10, 500, 3000])
    fit = fit_identity(c["skin"].vertices, c["skin"].faces, c["modes"], c["T"], c["scan"], c["sample"],
                       landmark_index=lm, landmarks=c["truth"][lm])
    err = np.linalg.norm(fit.vertices - c["truth"], axis=1)[c["skin"].face_region]
    start = np.linalg.norm(c["T"].apply(c["skin"].vertices) - c["truth"], axis=1)[c["skin"].face_region]
    assert err.mean() < 0.1 * start.mean(), (err.mean(), start.mean())
    assert np.abs(fit.weights - c["w"]).max() < 0.15
    assert fit.residual_mm < 0.2 and fit.matched > 0.9 * len(c["sample"])
    assert 1 <= fit.rounds


def test_the_prior_keeps_weights_small_without_data(case):
    """No scan point within reach and no landmarks: the MAP weights are the prior's mean, 0."""
    c = case
    far = ScanIndex.build(c["scan"].points + 500.0, None, c["scan"].normals)
    fit = fit_identity(c["skin"].vertices, c["skin"].faces, c["modes"], c["T"], far, c["sample"])
    assert fit.matched == 0
    assert np.allclose(fit.weights, 0.0)
    assert np.allclose(fit.vertices, c["T"].apply(c["skin"].vertices))


def test_huber_keeps_a_bump_from_bending_the_face(case):
    """A 6 mm bump on the cheek (no identity makes it) moves the fit less with the Huber weights."""
    c = case
    pts = c["scan"].points.copy()
    centre = c["truth"][c["sample"][len(c["sample"]) // 3]]
    d = np.linalg.norm(pts - centre, axis=1)
    pts += (6.0 * np.exp(-(d / 12.0) ** 2))[:, None] * c["scan"].normals
    bumped = ScanIndex.build(pts, None, c["scan"].normals)
    errs = {}
    for huber in (0.5, 1e6):
        fit = fit_identity(c["skin"].vertices, c["skin"].faces, c["modes"], c["T"], bumped, c["sample"],
                           huber_mm=huber)
        away = c["skin"].face_region & (np.linalg.norm(c["truth"] - centre, axis=1) > 40.0)
        errs[huber] = float(np.linalg.norm(fit.vertices - c["truth"], axis=1)[away].mean())
    assert errs[0.5] < errs[1e6], errs


def test_bad_input(case):
    c = case
    args = (c["skin"].vertices, c["skin"].faces)
    with pytest.raises(InputError, match="modes should have shape"):
        fit_identity(*args, c["modes"][:, :100], c["T"], c["scan"], c["sample"])
    with pytest.raises(InputError, match="huber_mm should be positive"):
        fit_identity(*args, c["modes"], c["T"], c["scan"], c["sample"], huber_mm=0.0)
    with pytest.raises(InputError, match="landmarks should have shape"):
        fit_identity(*args, c["modes"], c["T"], c["scan"], c["sample"], landmark_index=np.array([1, 2]),
                     landmarks=np.zeros((3, 3)))


def test_the_morph_fades_away_from_the_matched_vertices():
    rest = np.array([[0.0, 0, 0], [10.0, 0, 0], [30.0, 0, 0], [100.0, 0, 0]])
    disp = np.ones((4, 3))
    out = fade_from_data(disp, rest, np.array([0]), 30.0)
    assert np.allclose(out[0], 1.0)
    assert np.allclose(out[:, 0], np.exp(-(rest[:, 0] / 30.0) ** 2))
    assert out[3, 0] < 1e-4
    assert np.allclose(fade_from_data(disp, rest, np.array([0]), np.inf), disp)
    assert np.allclose(fade_from_data(disp, rest, np.array([], dtype=np.int64), 30.0), 0.0)


def test_a_point_cloud_without_normals_works(case):
    """A bare cloud (no triangles, no normals): normals by local PCA, sign-blind angle test."""
    c = case
    cloud = ScanIndex.build(c["scan"].points, None, None)
    assert cloud.normals is None and not cloud.oriented
    fit = fit_identity(c["skin"].vertices, c["skin"].faces, c["modes"], c["T"], cloud, c["sample"])
    err = np.linalg.norm(fit.vertices - c["truth"], axis=1)[c["skin"].face_region]
    assert err.mean() < 0.5 and fit.matched > 0.8 * len(c["sample"])
