"""The expression strip (``expressions.png``)."""

from __future__ import annotations

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.viewer.expression_strip import render_expressions


def _sheet(n=12):
    g = np.linspace(-20.0, 20.0, n)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    v = np.c_[xx.ravel(), yy.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.r_[np.c_[a, b, c], np.c_[a, c, d]].astype(np.int64)


def test_strip_has_one_panel_per_pose(tmp_path):
    from matplotlib.image import imread

    v, f = _sheet()
    bump = v.copy()
    bump[:, 2] += 4.0 * np.exp(-(v[:, 0] ** 2 + v[:, 1] ** 2) / 50.0)
    out = render_expressions(tmp_path / "s.png", v, f, {"neutral": v, "bump": bump, "shifted": v + [0, 0, 1.0]},
                             panel_px=(120, 150))
    img = imread(out)
    assert img.shape[:2] == (150, 360)
    # the moved panels are coloured differently from the neutral one
    left, mid = img[20:140, 10:110, :3], img[20:140, 130:230, :3]
    assert np.abs(left.mean(axis=(0, 1)) - mid.mean(axis=(0, 1))).max() > 0.01
    assert out.stat().st_size < 300_000


def test_invalid_input(tmp_path):
    v, f = _sheet()
    with pytest.raises(InputError, match="at least one pose"):
        render_expressions(tmp_path / "s.png", v, f, {})
    with pytest.raises(InputError, match="one shape"):
        render_expressions(tmp_path / "s.png", v, f, {"x": v[:5]})
    assert not (tmp_path / "s.png").exists()
