"""``capture.png``: an expression and what the captured muscle activations reproduce of it.

Three front views of the neutral-model's skin (same renderer as ``preview.png``,
:func:`anatoface.viewer.preview.shaded_polygons`): the expressive skin coloured by how far
each vertex moved from neutral, the neutral model posed with the captured activations
coloured the same way, and that pose coloured by its distance to the expression.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_path


def render_capture(path: str | Path, rest: np.ndarray, faces: np.ndarray, target: np.ndarray, posed: np.ndarray,
                   *, region: np.ndarray | None = None, forward: np.ndarray = (0.0, 0.0, 1.0),
                   up: np.ndarray = (0.0, 1.0, 0.0), title: str = "expression capture",
                   size_px: tuple[int, int] = (1500, 640), cmap: str = "magma") -> Path:
    """Write the three-panel PNG (written atomically).

    Parameters
    ----------
    path : str or Path
    rest, target, posed : (V, 3) float64, mm
        Neutral skin, expressive skin aligned onto it, and the neutral skin posed with the
        captured activations.
    faces : (F, 3) int64
    region : (V,) bool, optional
        Vertices the activations were fitted to; the others are drawn plain.
    forward, up : (3,) float64
        The face's forward and up directions in the frame of ``rest`` (the prototype's
        +z and +y by default; for a reconstruction, those turned by its transform).
    title : str
    size_px : (width, height)
    cmap : str

    Returns
    -------
    Path
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    from .preview import PLAIN_RGB, draw_panel, view_basis

    rest = np.asarray(rest, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if rest.ndim != 2 or rest.shape[1] != 3 or np.shape(target) != rest.shape or np.shape(posed) != rest.shape:
        raise InputError("rest, target and posed should be (V, 3) arrays of one shape")
    reg = np.ones(len(rest), dtype=bool) if region is None else np.asarray(region, dtype=bool)
    moved = np.linalg.norm(np.asarray(target) - rest, axis=1)
    shown = (("expression (moved from neutral)", target, moved),
             ("captured by the muscles", posed, np.linalg.norm(np.asarray(posed) - rest, axis=1)),
             ("residual (captured − expression)", posed, np.linalg.norm(np.asarray(posed) - np.asarray(target), axis=1)))
    vmax = float(np.percentile(moved[reg], 99)) if reg.any() else 1.0
    vmax = max(vmax, 0.5)
    face_in = reg[f].all(axis=1)
    centre = rest[reg].mean(axis=0) if reg.any() else rest.mean(axis=0)
    basis = view_basis(np.asarray(forward, dtype=np.float64), np.asarray(up, dtype=np.float64))
    w, h = size_px
    dpi = 100
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor="#1b1d22")
    grid = fig.add_gridspec(1, 4, width_ratios=[1, 1, 1, 0.05], left=0.01, right=0.94, top=0.88, bottom=0.03,
                            wspace=0.04)
    for k, (name, v, d) in enumerate(shown):
        fd = d[f].mean(axis=1)
        rgb = np.asarray(colormaps[cmap](np.clip(fd / vmax, 0, 1)))[:, :3]
        rgb[~face_in] = PLAIN_RGB
        draw_panel(fig.add_subplot(grid[0, k]), np.asarray(v, dtype=np.float64) - centre, f, rgb, basis, title=name,
                   frame=(rest[reg] if reg.any() else rest) - centre, pad=0.06)
    cax = fig.add_subplot(grid[0, 3])
    cb = fig.colorbar(ScalarMappable(Normalize(0, vmax), cmap), cax=cax, extend="max")
    cb.set_label("mm", color="#c8ccd4")
    cb.ax.tick_params(colors="#c8ccd4")
    fig.suptitle(title, color="#e6e8ec", fontsize=12)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, facecolor=fig.get_facecolor())
    return path


__all__ = ["render_capture"]
