"""Pictures of a shape model (``anatoface stats``): the scree plot and the first modes at mean ± k SD.

Rendered with matplotlib like ``preview.png`` (no OpenGL). The modes are drawn from the
front in the prototype's frame (the model's mean is brought onto the prototype skin by
a similarity first), each mode's row coloured by the displacement along the mean's
normals, on one symmetric scale per mode, so the two extremes can be compared.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..align import umeyama
from ..errors import InputError
from ..mesh import vertex_normals
from .preview import check_theme, draw_panel, save_png, view_basis


def render_scree(path: str | Path, variances: np.ndarray, *, n_kept: int, theme: str = "print",
                 max_components: int = 20, dpi: int = 120) -> Path:
    """Write a scree plot: the share of shape variance per principal component, and its running total.

    Parameters
    ----------
    path : str or Path
        Output PNG (written atomically).
    variances : (M,) float64, mm²
        Variance along every component (:attr:`anatoface.apps.stats.ShapeModel.variances`).
    n_kept : int
        Number of modes the model keeps (marked).
    theme : {'print', 'dark'}
    max_components : int
        Components shown at most.
    dpi : int

    Returns
    -------
    Path

    Raises
    ------
    InputError
        No positive variance, or an unknown theme.
    """
    from matplotlib.figure import Figure

    colours = check_theme(theme)
    var = np.asarray(variances, dtype=np.float64).ravel()
    total = var.sum()
    if not (np.isfinite(total) and total > 0):
        raise InputError("`variances` should hold some positive variance")
    share = 100 * var[:max_components] / total
    k = np.arange(1, len(share) + 1)
    fig = Figure(figsize=(6.4, 4.0), dpi=dpi, facecolor=colours["background"])
    ax = fig.add_subplot(1, 1, 1)
    ax.set_facecolor(colours["background"])
    bars = ax.bar(k, share, color=["#1f77b4" if i < n_kept else "#9ecae1" for i in range(len(k))])
    line = ax.plot(k, np.cumsum(share), "o-", color="#d62728", ms=3.5)[0]
    ax.set_xlabel("principal component", color=colours["text"])
    ax.set_ylabel("share of shape variance (%)", color=colours["text"])
    ax.set_xticks(k)
    ax.set_ylim(0, 100)
    ax.tick_params(colors=colours["text"], labelsize=8)
    for sp in ax.spines.values():
        sp.set_color(colours["text"])
    kept = bars[0] if n_kept else bars[-1]
    ax.legend([kept, line], [f"per component ({n_kept} kept, dark)", "cumulative"], loc="center right",
              frameon=False, labelcolor=colours["text"], fontsize=8)
    ax.set_title(f"scree plot: {n_kept} of {len(var)} components kept", color=colours["title"], fontsize=10)
    fig.tight_layout()
    return save_png(fig, path, dpi=dpi)


def render_modes(path: str | Path, model, *, reference: np.ndarray, n_modes: int = 3, sd: float = 2.0,
                 theme: str = "print", dpi: int = 100) -> Path:
    """Write the first modes of a shape model at mean − sd·SD, mean and mean + sd·SD, front view.

    Parameters
    ----------
    path : str or Path
        Output PNG (written atomically).
    model : anatoface.apps.stats.ShapeModel
    reference : (V, 3) float64, mm
        The prototype skin: the pictures are drawn in its frame (y up, z out of the face).
    n_modes : int
        Modes drawn (at most the model's).
    sd : float
        How many standard deviations each extreme lies from the mean.
    theme : {'print', 'dark'}
    dpi : int

    Returns
    -------
    Path

    Raises
    ------
    InputError
        A model without faces, a reference of another shape, ``sd`` not positive.
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    colours = check_theme(theme)
    if model.faces is None:
        raise InputError("the shape model has no faces to draw")
    ref = np.asarray(reference, dtype=np.float64)
    if ref.shape != model.mean.shape:
        raise InputError(f"`reference` should have shape {model.mean.shape}, shape is {ref.shape}")
    if not (np.isfinite(sd) and sd > 0):
        raise InputError(f"`sd` should be a positive number, got {sd!r}")
    region = np.ones(len(ref), bool) if model.region is None else np.asarray(model.region, bool)
    faces = np.asarray(model.faces, dtype=np.int64)
    faces = faces[region[faces].all(axis=1)]
    t = umeyama(model.mean, ref, scale=False, weights=region.astype(np.float64))
    rot = t.rotation

    def place(x: np.ndarray) -> np.ndarray:
        return x @ rot.T

    mean = place(model.mean)
    centre = 0.5 * (mean[region].min(0) + mean[region].max(0))
    normals = vertex_normals(mean, faces)
    basis = view_basis(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    n = min(int(n_modes), len(model.modes))
    cmap = colormaps["RdBu_r"]
    fig = Figure(figsize=(9.6, 3.4 * n + 0.4), dpi=dpi, facecolor=colours["background"])
    grid = fig.add_gridspec(n, 4, width_ratios=[1, 1, 1, 0.05], left=0.02, right=0.92, top=1 - 0.5 / (3.4 * n + 0.4),
                            bottom=0.02, wspace=0.04, hspace=0.12)
    plain = np.tile([0.85, 0.72, 0.63], (len(faces), 1))
    for i in range(n):
        step = sd * model.stdev[i] * place(model.modes[i])
        signed = (step * normals).sum(axis=1)  # mm along the mean's outward normal at +sd
        lim = float(np.abs(signed[region]).max()) or 1.0
        for j, (sign, label) in enumerate(((-1, f"−{sd:g} SD"), (0, "mean"), (1, f"+{sd:g} SD"))):
            ax = fig.add_subplot(grid[i, j])
            shape = mean + sign * step
            if sign:
                fd = (sign * signed)[faces].mean(axis=1)
                rgb = np.asarray(cmap(Normalize(-lim, lim)(fd)))[:, :3]
            else:
                rgb = plain
            draw_panel(ax, shape - centre, faces, rgb, basis, theme=theme,
                       title=f"mode {i + 1} ({100 * model.explained[i]:.1f}%): {label}")
        cax = fig.add_subplot(grid[i, 3])
        cb = fig.colorbar(ScalarMappable(Normalize(-lim, lim), cmap), cax=cax)
        cb.set_label("outward (+) / inward (−) from the mean, mm", color=colours["text"], fontsize=8)
        cb.ax.tick_params(colors=colours["text"], labelsize=7)
    return save_png(fig, path, dpi=dpi)
