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
    fig, axes = plt.subplots(1, 2, figsize=(12, 7.2))
    for ax, (vname, rot) in zip(axes, _VIEWS.items(), strict=True):
        def proj(p, rot=rot):
            return (np.asarray(p) - centre) @ rot.T
        if skull_vertices is not None and skull_faces is not None:
            polys, rgba = _shaded_polys(skull_vertices - centre, skull_faces, rot, (0.93, 0.89, 0.80), 1.0)
            ax.add_collection(PolyCollection(polys, facecolors=rgba, edgecolors="none"))
        for kind in ("sheet", "linear", "sphincter"):
            segs = [proj(seg)[:, :2] for seg in lines[kind]["segments"]] if kind in lines else []
            if segs:
                ax.add_collection(LineCollection(segs, colors=_KIND_COLOURS[kind], linewidths=2.2,
                                                 label=kind))
        polys, rgba = _shaded_polys(skin_vertices - centre, skin_faces, rot, (0.96, 0.78, 0.68),
                                    0.10 if (skull_vertices is not None or lines) else 1.0)
        ax.add_collection(PolyCollection(polys, facecolors=rgba, edgecolors="none"))
        if landmarks:
            pts = np.array([proj(p) for p in landmarks.values()])
            ax.scatter(pts[:, 0], pts[:, 1], s=14, c="#1f77b4", zorder=5, edgecolors="white",
                       linewidths=0.5)
            if vname == "front":
                for name, p in zip(landmarks, pts, strict=True):
                    ax.annotate(name, p[:2], fontsize=5.5, color="#0b3d66", xytext=(3, 2),
                                textcoords="offset points")
        pv = proj(skin_vertices)
        pad = 8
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
