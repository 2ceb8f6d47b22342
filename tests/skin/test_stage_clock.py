"""Tests of anatoface.skin.fit.StageClock, the fitting stages' convergence test."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anatoface.skin.fit import StageClock


def _clock(x, **kw):
    return StageClock(x, **{"tol_mm": 0.01, "residual_rtol": 0.005, "stall_iterations": 3, **kw})


def _first_converged(clock, xs, residuals):
    for k, (x, r) in enumerate(zip(xs, residuals, strict=True), start=1):
        if clock.step(x, r):
            return k
    return None


def test_still_skin_converges_at_the_second_iteration():
    x = np.random.default_rng(0).normal(size=(50, 3))
    assert _first_converged(_clock(x), [x, x, x], [1.0, 1.0, 1.0]) == 2


def test_steady_progress_runs_on():
    """The skin moving 0.1 mm per iteration while the residual falls: not converged."""
    x0 = np.zeros((200, 3))
    xs = [x0 + [0.1 * k, 0, 0] for k in range(1, 30)]
    assert _first_converged(_clock(x0), xs, [1.0 / k for k in range(1, 30)]) is None


def test_a_stalled_residual_with_the_skin_still_moving_on_runs_on():
    """A residual that stopped improving is not enough while the skin as a whole keeps moving one way."""
    x0 = np.zeros((200, 3))
    xs = [x0 + [0.1 * k, 0, 0] for k in range(1, 20)]
    assert _first_converged(_clock(x0), xs, [0.5] * 19) is None


def test_rim_vertices_swinging_with_the_rest_still_converge_after_the_stall():
    """A few vertices swinging by 2 mm between two states (data gained, data lost) while the rest stay put:
    converged once the residual has not improved for stall_iterations iterations, although the RMS motion per
    iteration stays far above the tolerance."""
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(1000, 3))
    swing = np.zeros_like(x0)
    swing[rng.choice(1000, 12, replace=False)] = [2.0, 0.0, 0.0]
    xs = [x0 + swing * (k % 2) for k in range(1, 20)]
    res = [0.30, 0.25] + [0.22 + 0.005 * (k % 2) for k in range(17)]  # improving, then jittering
    clock = _clock(x0)
    k = _first_converged(clock, xs, res)
    assert k == 3 + 3  # the best residual at iteration 3 (0.22 mm), then three without improving on it
    assert clock.move_mm > 10 * clock.tol


def test_stall_iterations_counts():
    x0 = np.zeros((10, 3))
    xs = [x0 + [2.0 * (k % 2), 0, 0] for k in range(1, 20)]
    res = [0.2] * 19
    assert _first_converged(_clock(x0, stall_iterations=1), xs, res) == 2
    assert _first_converged(_clock(x0, stall_iterations=6), xs, res) == 7


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 40), st.floats(0.06, 5.0), st.integers(0, 2**32 - 1))
def test_never_converges_while_every_vertex_drifts(n, speed_mm, seed):
    """However the residual behaves, a skin whose every vertex moves on by more than 5 tol per iteration in a
    fixed direction never counts as converged."""
    rng = np.random.default_rng(seed)
    x0 = rng.normal(size=(n, 3))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    xs = [x0 + speed_mm * k * direction for k in range(1, 15)]
    res = rng.uniform(0.1, 1.0, size=14)
    assert _first_converged(_clock(x0), xs, res) is None


def test_an_array_updated_in_place_is_not_mistaken_for_a_still_skin():
    x = np.zeros((20, 3))
    clock = _clock(x)
    results = []
    for k in range(1, 6):
        x += 1.0  # the caller's own array, moved on in place
        results.append(clock.step(x, 1.0 / k))
    assert not any(results) and clock.move_mm == pytest.approx(np.sqrt(3))
