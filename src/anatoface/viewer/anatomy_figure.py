"""Static pictures of the layered head (skin, skull, muscles, landmarks), front and side.

Rendered with matplotlib (always installed, no OpenGL needed): triangles are
projected orthographically, depth-sorted (painter's algorithm) and Lambert-shaded;
layers are composited skull → muscles → translucent skin → landmarks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fsutil import atomic_path
from ..mesh import face_normals

_VIEWS = {
    "front": np.eye(3),
    # subject's right side towards the viewer: rotate -90 degrees about y
    "side": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
}
_KIND_COLOURS = {"linear": "#d62728", "sheet": "#ff7f0e", "sphincter": "#9467bd"}


def _shaded_polys(vertices, faces, rot, base_rgb, alpha, light=(0.3, 0.4, 1.0)):
    v = vertices @ rot.T
    n = face_normals(v, faces)
    facing = n[:, 2] > 0
    f = faces[facing]
    n = n[facing]
    lt = np.asarray(light, float)
    lt /= np.linalg.norm(lt)
    shade = 0.35 + 0.65 * np.clip(n @ lt, 0, 1)
    depth = v[f].mean(axis=1)[:, 2]
    order = np.argsort(depth)
    polys = v[f[order]][:, :, :2]
    rgba = np.empty((len(order), 4))
    rgba[:, :3] = np.clip(shade[order, None] * np.asarray(base_rgb)[None], 0, 1)
    rgba[:, 3] = alpha
    return polys, rgba


def spread_labels(y: np.ndarray, gap: float) -> np.ndarray:
    """Label heights near ``y`` with at least ``gap`` between neighbours, in the same order.

    The labels keep their order from top to bottom; a run of crowded labels is centred on
    the points it labels.

    Examples
    --------
    >>> spread_labels(np.array([10.0, 10.5, 11.0, -40.0]), 4.0).round(2).tolist()
    [6.5, 10.5, 14.5, -40.0]
    """
    y = np.asarray(y, dtype=np.float64)
    order = np.argsort(-y, kind="stable")
    want = y[order]
    # clusters of labels closer than the gap are laid out evenly around their mean, merged until none overlap
    groups = [[float(t)] for t in want]
    centres = list(want)
    changed = True
    while changed:
        changed = False
        k = 0
        while k < len(groups) - 1:
            top = centres[k] - gap * (len(groups[k]) - 1) / 2  # lowest label of group k
            bottom = centres[k + 1] + gap * (len(groups[k + 1]) - 1) / 2  # highest label of group k + 1
            if top - bottom < gap:
                groups[k] += groups.pop(k + 1)
                centres.pop(k + 1)
                centres[k] = float(np.mean(groups[k]))
                changed = True
            else:
                k += 1
    out = np.concatenate([c + gap * ((len(g) - 1) / 2 - np.arange(len(g))) for g, c in zip(groups, centres,
                                                                                              strict=True)])
    res = np.empty_like(y)
    res[order] = out
    return res


def _label_landmarks(ax, names: list[str], pts: np.ndarray, extent: np.ndarray, *, color: str) -> None:
    """Labels in two columns beside the face (the subject's right on the left), leader lines to the points."""
    lo, hi = extent
    gap = 0.032 * (hi[1] - lo[1])
    for side in (-1, 1):
        sel = np.flatnonzero(pts[:, 0] < -1.0) if side < 0 else np.flatnonzero(pts[:, 0] >= -1.0)
        if not len(sel):
            continue
        ys = spread_labels(pts[sel, 1], gap)
        x_text = (lo[0] - 6) if side < 0 else (hi[0] + 6)
        for i, yt in zip(sel, ys, strict=True):
            ax.annotate(names[i], pts[i, :2], xytext=(x_text, yt), textcoords="data", fontsize=7, color=color,
                        ha="right" if side < 0 else "left", va="center",
                        arrowprops={"arrowstyle": "-", "color": color, "lw": 0.4, "alpha": 0.7,
                                    "shrinkA": 1, "shrinkB": 2})


def render_anatomy(path: str | Path, skin_vertices: np.ndarray, skin_faces: np.ndarray, *,
                   skull_vertices: np.ndarray | None = None, skull_faces: np.ndarray | None = None,
                   muscles: dict | None = None, landmarks: dict[str, np.ndarray] | None = None,
                   title: str | None = None, dpi: int = 110) -> Path:
    """Write a PNG with front and side views of all layers.

    Parameters
    ----------
    path : str or Path
        Output PNG (written atomically).
    skin_vertices : (V, 3) float64, mm
    skin_faces : (F, 3) int64
    skull_vertices, skull_faces : optional skull mesh (mm)
    muscles : dict, optional
        ``MuscleSet.to_dict()`` form; insertions are resolved on the given skin.
    landmarks : dict of str to (3,), optional
    title : str, optional
    dpi : int

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    from .scene import muscle_lines

    lines = muscle_lines(muscles, skin_vertices, skin_faces)
    centre = skin_vertices.mean(axis=0)
    fig, axes = plt.subplots(1, 2, figsize=(13, 7.2), width_ratios=[1.5, 1] if landmarks else [1, 1])
    for ax, (vname, rot) in zip(axes, _VIEWS.items(), strict=True):
        def proj(p, rot=rot):
            return (np.asarray(p) - centre) @ rot.T
        if skull_vertices is not None and skull_faces is not None:
            polys, rgba = _shaded_polys(skull_vertices - centre, skull_faces, rot, (0.93, 0.89, 0.80), 1.0)
            # autolim=False: the limits are set below (without measuring every triangle's extent)
            ax.add_collection(PolyCollection(polys, facecolors=rgba, edgecolors="none"), autolim=False)
        for kind in ("sheet", "linear", "sphincter"):
            segs = [proj(seg)[:, :2] for seg in lines[kind]["segments"]] if kind in lines else []
            if segs:
                ax.add_collection(LineCollection(segs, colors=_KIND_COLOURS[kind], linewidths=2.2,
                                                 label=kind))
        polys, rgba = _shaded_polys(skin_vertices - centre, skin_faces, rot, (0.96, 0.78, 0.68),
                                    0.10 if (skull_vertices is not None or lines) else 1.0)
        ax.add_collection(PolyCollection(polys, facecolors=rgba, edgecolors="none"), autolim=False)
        if landmarks:
            pts = np.array([proj(p) for p in landmarks.values()])
            ax.scatter(pts[:, 0], pts[:, 1], s=14, c="#1f77b4", zorder=5, edgecolors="white",
                       linewidths=0.5)
        pv = proj(skin_vertices)
        pad = 8
        if landmarks and vname == "front":
            _label_landmarks(ax, list(landmarks), pts, np.stack([pv.min(0), pv.max(0)]), color="#0b3d66")
            pad = 75  # room for the label columns
        ax.set_xlim(pv[:, 0].min() - pad, pv[:, 0].max() + pad)
        ax.set_ylim(pv[:, 1].min() - pad, pv[:, 1].max() + pad)
        ax.set_aspect("equal")
        ax.set_title(f"{vname} (mm)")
        ax.tick_params(labelsize=7)
    handles = [plt.Line2D([], [], color=c, lw=2.5, label=k) for k, c in _KIND_COLOURS.items()]
    handles.append(plt.Line2D([], [], marker="o", ls="", color="#1f77b4", label="landmarks"))
    fig.legend(handles=handles, loc="lower center", ncol=4, frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path
