"""Tests of anatoface.skin.asap: the shape term with local rotations (and scales)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_skin_model import grid  # noqa: E402

from anatoface.errors import InputError
from anatoface.skin.asap import local_frames, local_shape_forces
from anatoface.skin.fit import FitParams
from anatoface.skin.forces import shape_forces
from anatoface.skin.integrate import Loads, implicit
from anatoface.skin.model import SkinModel


def _bumped(n=9):
    v, f = grid(n)
    v[:, 2] = 0.3 * np.sin(v[:, 0]) * np.cos(0.7 * v[:, 1])  # not flat: every one-ring spans 3D
    return SkinModel.from_mesh(v, f), v


def test_rigid_motion_costs_nothing_with_local_frames():
    """A rotated skin has no local-frame shape energy (the linear membrane resists the rotation); a scaled
    one none with 'similar' frames."""
    m, v = _bumped()
    rot = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix()
    x = v @ rot.T + [3.0, -1.0, 2.0]
    assert np.allclose(local_frames(m, x, "rigid"), rot, atol=1e-9)
    assert local_shape_forces(m, x, 1.0, "rigid")[1] < 1e-18
    assert shape_forces(m, x, 1.0)[1] > 1.0
    assert local_shape_forces(m, 1.3 * x, 1.0, "similar")[1] < 1e-18
    assert local_shape_forces(m, 1.3 * x, 1.0, "rigid")[1] > 1e-3


@pytest.mark.parametrize("mode", ["rigid", "similar"])
def test_implicit_step_keeps_a_rotated_pose(mode):
    """With no other loads, an implicit step from a rotated pose stays there under local frames and is
    pulled back towards the rest orientation by the linear membrane."""
    m, v = _bumped()
    x = v @ Rotation.from_euler("z", 30, degrees=True).as_matrix().T
    nv = len(v)
    moved = {}
    for local in ("linear", mode):
        loads = Loads(0.0, 1.0, 0.0, np.zeros(nv), x.copy(), local)
        y, _ = implicit(m, x, loads, proximal=np.full(nv, 1e-3), sweeps=3)
        moved[local] = float(np.abs(y - x).max())
    assert moved[mode] < 1e-6 < 0.1 < moved["linear"]


def test_invalid_input():
    with pytest.raises(InputError, match="shape_local"):
        FitParams(shape_local="affine")
