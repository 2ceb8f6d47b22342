"""``expressions.png``: a strip of front views of one skin in several expressions.

Same renderer as ``preview.png`` (:func:`anatoface.viewer.preview.draw_panel`); each face is
coloured by how far it moved from neutral, on one colour scale for the whole strip, so the
panels compare.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_path


def render_expressions(path: str | Path, rest: np.ndarray, faces: np.ndarray, poses: Mapping[str, np.ndarray], *,
                       region: np.ndarray | None = None, forward: np.ndarray = (0.0, 0.0, 1.0),
                       up: np.ndarray = (0.0, 1.0, 0.0), panel_px: tuple[int, int] = (300, 380),
                       cmap: str = "magma") -> Path:
    """Write the strip PNG (atomically).

    Parameters
    ----------
    path : str or Path
    rest : (V, 3) float64, mm
        Neutral skin.
    faces : (F, 3) int64
    poses : mapping of str to (V, 3) float64, mm
        Panel title to posed skin, in order.
    region : (V,) bool, optional
        Vertices the view frames and colours (default: all); the others are drawn plain.
    forward, up : (3,) float64
        The face's forward and up directions (the prototype's +z and +y by default).
    panel_px : (width, height)
        Size of one panel.
    cmap : str

    Returns
    -------
    Path

    Raises
    ------
    InputError
        No poses, or a pose of another shape than ``rest``.
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure

    from .preview import PLAIN_RGB, draw_panel, view_basis

    rest = np.asarray(rest, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if not poses:
        raise InputError("render_expressions needs at least one pose")
    if rest.ndim != 2 or rest.shape[1] != 3 or any(np.shape(v) != rest.shape for v in poses.values()):
        raise InputError("rest and every pose should be (V, 3) arrays of one shape")
    reg = np.ones(len(rest), dtype=bool) if region is None else np.asarray(region, dtype=bool)
    moved = {k: np.linalg.norm(np.asarray(v, dtype=np.float64) - rest, axis=1) for k, v in poses.items()}
    vmax = max(0.5, max(float(np.percentile(m[reg], 99)) for m in moved.values()))
    face_in = reg[f].all(axis=1)
    centre = rest[reg].mean(axis=0)
    basis = view_basis(np.asarray(forward, dtype=np.float64), np.asarray(up, dtype=np.float64))
    n = len(poses)
    w, h = panel_px
    dpi = 100
    fig = Figure(figsize=(n * w / dpi, h / dpi), dpi=dpi, facecolor="#1b1d22")
    grid = fig.add_gridspec(1, n, left=0.005, right=0.995, top=0.92, bottom=0.01, wspace=0.02)
    for k, (name, v) in enumerate(poses.items()):
        rgb = np.asarray(colormaps[cmap](np.clip(moved[name][f].mean(axis=1) / vmax, 0, 1)))[:, :3]
        rgb = 0.35 + 0.65 * rgb
        rgb[~face_in] = PLAIN_RGB
        draw_panel(fig.add_subplot(grid[0, k]), np.asarray(v, dtype=np.float64) - centre, f, rgb, basis, title=name,
                   frame=rest[reg] - centre, pad=0.04)
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, facecolor=fig.get_facecolor())
    return Path(path)


__all__ = ["render_expressions"]
