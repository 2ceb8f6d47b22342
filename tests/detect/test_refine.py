"""Screen-space cavity, cavity-darkened shading and the refinement of detected points to the surface's pit."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.detect.camera import Camera, frame
from anatoface.detect.raster import rasterize
from anatoface.detect.refine import crease_end, refine_to_pit, refine_to_tip
from anatoface.detect.shade import cavity, shade
from anatoface.errors import InputError


def _field(height, n: int = 61, half: float = 15.0):
    """A triangulated height field z = height(x, y) over a square, (V, 3) and (F, 3)."""
    xs = np.linspace(-half, half, n)
    x, y = np.meshgrid(xs, xs)
    v = np.column_stack([x.ravel(), y.ravel(), height(x, y).ravel()])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    return v, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]).astype(np.int64)


def _pit(cx: float, cy: float, depth: float = 1.5, width: float = 1.2):
    return lambda x, y: -depth * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * width ** 2))


def test_cavity_is_positive_in_a_pit_negative_on_a_bump_and_zero_on_a_plane():
    cam = Camera(np.eye(3), np.zeros(3), 4.0, 96)
    for sign in (1.0, -1.0):
        v, f = _field(lambda x, y, sign=sign: sign * _pit(0.0, 0.0)(x, y))
        c = cavity(rasterize(v, f, cam), 2.0)
        centre = c[46:50, 46:50].mean()
        assert sign * centre > 0.5
        assert abs(c[5, 5]) < 0.05                                  # far from the pit: flat
    v, f = _field(lambda x, y: 0.3 * x, n=41, half=40.0)  # a tilted plane: no cavity beyond 4 sigma of the image's rim
    c = cavity(rasterize(v, f, Camera(np.eye(3), np.zeros(3), 2.0, 96)), 3.0)
    assert np.abs(c[40:56, 40:56]).max() < 1e-6


def test_cavity_shading_darkens_the_pit_and_leaves_the_plane():
    v, f = _field(_pit(0.0, 0.0))
    buf = rasterize(v, f, Camera(np.eye(3), np.zeros(3), 4.0, 96))
    plain = shade(buf, v, f, cavities=()).astype(float)
    dark = shade(buf, v, f).astype(float)
    assert dark[48, 48, 0] < 0.8 * plain[48, 48, 0]
    assert abs(dark[5, 5, 0] - plain[5, 5, 0]) <= 1.0
    assert (dark[..., 0] == dark[..., 1]).all()                      # still grey


@pytest.mark.parametrize("start", [(1.5, 0.0), (-1.0, 1.5), (0.0, -2.0)])
def test_refine_finds_the_pit_near_the_detected_point(start):
    v, f = _field(_pit(2.0, -1.0))
    rot = frame(np.array([0.0, 0, 1]), np.array([0.0, 1, 0]))
    p0 = np.array([2.0 + start[0], -1.0 + start[1], 0.0])
    p = refine_to_pit(v, f, p0, rot, radius_mm=3.0)
    assert np.linalg.norm(p[:2] - [2.0, -1.0]) < 0.4
    assert np.isclose(p[2], _pit(2.0, -1.0)(p[0], p[1]), atol=0.05)  # on the surface


def test_refine_stays_within_its_radius_and_keeps_the_point_without_a_pit():
    rot = np.eye(3)
    v, f = _field(_pit(6.0, 0.0))
    p = refine_to_pit(v, f, np.array([0.0, 0.0, 0.0]), rot, radius_mm=2.0)   # the pit is 6 mm away
    assert np.linalg.norm(p[:2]) <= 2.0 + 0.2
    v, f = _field(lambda x, y: 0.0 * x)
    p0 = np.array([0.7, -0.4, 0.0])
    assert np.array_equal(refine_to_pit(v, f, p0, rot, radius_mm=3.0), p0)      # a plane has no pit


def test_refine_and_cavity_invalid_input():
    v, f = _field(_pit(0.0, 0.0), n=11)
    with pytest.raises(InputError, match="point"):
        refine_to_pit(v, f, np.array([np.nan, 0.0, 0.0]), np.eye(3), radius_mm=3.0)
    with pytest.raises(InputError, match="radius_mm"):
        refine_to_pit(v, f, np.zeros(3), np.eye(3), radius_mm=0.0)
    with pytest.raises(InputError, match="sigma_mm"):
        refine_to_pit(v, f, np.zeros(3), np.eye(3), radius_mm=3.0, sigma_mm=-1.0)
    with pytest.raises(InputError, match="sigma_mm"):
        cavity(rasterize(v, f, Camera(np.eye(3), np.zeros(3), 2.0, 32)), 0.0)


def test_refine_to_tip_finds_the_most_prominent_point_seen_from_the_front():
    bump = lambda x, y: 6.0 * np.exp(-((x + 2.0) ** 2 + (y - 1.0) ** 2) / 18.0)   # noqa: E731 - tip at (-2, 1)
    v, f = _field(bump)
    p = refine_to_tip(v, f, np.array([0.0, 0.0, bump(0.0, 0.0)]), np.eye(3), radius_mm=3.0)
    assert np.linalg.norm(p[:2] - [-2.0, 1.0]) < 0.3
    # seen from a view turned 30 degrees about the up axis the most prominent point moves along that view
    rot = frame(np.array([np.sin(np.radians(30)), 0.0, np.cos(np.radians(30))]), np.array([0.0, 1, 0]))
    q = refine_to_tip(v, f, np.array([-2.0, 1.0, 6.0]), rot, radius_mm=4.0)
    assert 0.6 < q[0] - p[0] < 1.5                                          # analytic: about 0.95 mm
    far = refine_to_tip(v, f, np.array([8.0, 0.0, bump(8.0, 0.0)]), np.eye(3), radius_mm=2.0)
    assert np.linalg.norm(far[:2] - [8.0, 0.0]) <= 2.0 + 0.2                 # never beyond its radius
    with pytest.raises(InputError, match="radius_mm"):
        refine_to_tip(v, f, np.zeros(3), np.eye(3), radius_mm=-1.0)


def _groove(x0: float, x1: float, y0: float = 0.0):
    """A lip-line-like groove along y = y0 from x0 to x1 (1 mm deep, ends tapered over 1 mm)."""
    def h(x, y):
        along = np.clip(np.minimum(x - x0, x1 - x), -1.0, 0.0) + 1.0       # 1 inside, 0 beyond 1 mm past an end
        return -1.0 * np.exp(-((y - y0) ** 2) / 0.5) * along
    return h


@pytest.mark.parametrize("side, start, end", [(1, 1.0, 7.0), (-1, -3.0, -4.0), (1, 6.5, 7.0)])
def test_crease_end_follows_the_groove_to_its_end_on_the_side_asked(side, start, end):
    v, f = _field(_groove(-4.0, 7.0, 0.8), n=121)
    p = crease_end(v, f, np.array([start, 0.0, 0.0]), np.eye(3), side, reach_mm=8.0)
    assert abs(p[0] - end) < 1.0                                           # the groove's end (its taper)
    assert abs(p[1] - 0.8) < 0.3                                           # on the groove, not where it started


def test_crease_end_keeps_a_point_without_a_crease_and_stops_at_its_reach():
    v, f = _field(lambda x, y: 0.0 * x, n=31)
    p0 = np.array([1.0, 2.0, 0.0])
    assert np.array_equal(crease_end(v, f, p0, np.eye(3), 1), p0)
    v, f = _field(_groove(-14.0, 14.0), n=121)
    p = crease_end(v, f, np.array([0.0, 0.0, 0.0]), np.eye(3), 1, reach_mm=3.0)
    assert abs(p[0] - 3.0) < 0.3
    for bad, match in (({"side": 0}, "side"), ({"keep": 1.5}, "keep"), ({"reach_mm": 0.0}, "reach_mm")):
        kw = {"side": 1, **bad}
        side = kw.pop("side")
        with pytest.raises(InputError, match=match):
            crease_end(v, f, p0, np.eye(3), side, **kw)
