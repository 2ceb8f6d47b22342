"""``preview.png``: front and side views of a fitted skin, shaded and coloured by error.

:func:`render_preview` draws without matplotlib, display or OpenGL: triangles are
projected orthographically, back faces culled, the rest rasterised with a numpy z-buffer
(:mod:`anatoface.viewer.raster`) and Lambert-shaded per triangle (:func:`shade_faces`);
the titles, colour bar and legend are drawn with PIL (:mod:`anatoface.viewer.canvas`).
Importing matplotlib and drawing an 11k-triangle ``PolyCollection`` cost more than the
rest of the picture (``benchmarks/results_pictures.md``); OpenGL renderers (pyrender,
pyvista/VTK) need a GL context (EGL/OSMesa or a display) that headless machines often lack.

:func:`shaded_polygons` and :func:`draw_panel` draw the same views on a matplotlib axis,
for the figures that are laid out with matplotlib (statistics, capture, expression strip).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_path
from ..mesh import vertex_normals
from .canvas import Canvas, LegendEntry, colour_bar, fit_view, legend, markers, rgb8, text
from .colormap import colormap_rgb, colormap_table
from .scene import ScanMesh, as_scan_mesh, bundle_scan, distance_range, skin_distance, view_frame
from .theme import THEMES, check_theme, check_vmax  # noqa: F401 - also importable from here, as before

log = logging.getLogger(__name__)

#: resolution of the figures' pixels (a ``size_px`` figure is ``size_px / DPI`` inches): sets point sizes
DPI = 100
#: the meshes are rasterised this many times finer, then box-filtered (antialiasing); 1: as matplotlib drew
#: them, without (2 costs about 1.5 times the CPU and makes preview.png over 300 kB: results_pictures.md)
SUPERSAMPLE = 1

HOLE_RGB = np.array([0.85, 0.56, 0.78])  # #d88fc8
PLAIN_RGB = np.array([0.85, 0.72, 0.63])


def save_png(fig: Any, path: str | Path, *, dpi: int) -> Path:
    """Save a matplotlib figure as a PNG atomically, on its own background colour."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, facecolor=fig.get_facecolor())
    return path


def view_basis(view: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Screen axes of an orthographic view.

    Parameters
    ----------
    view : (3,) float64
        Direction from the object towards the camera (any length).
    up : (3,) float64
        Direction that should point up on the screen (need not be orthogonal to ``view``).

    Returns
    -------
    (3, 3) float64
        Rows: screen x, screen y, towards the camera (orthonormal, right-handed).

    Examples
    --------
    >>> view_basis(np.array([0, 0, 2.0]), np.array([0, 1.0, 0.3])).round(6).tolist()
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    d = view / np.linalg.norm(view)
    u = up - d * (up @ d)
    u /= np.linalg.norm(u)
    x = np.cross(u, d)
    return np.stack([x, u, d])


def shaded_polygons(vertices: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray, basis: np.ndarray, *,
                    light: tuple[float, float, float] = (-0.35, 0.45, 1.0), ambient: float = 0.28
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Project, cull, depth-sort and shade triangles for a 2-D painter's-algorithm render.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    face_rgb : (F, 3) float64 in [0, 1]
        Base colour per triangle.
    basis : (3, 3) float64
        Rows: screen x, screen y and the direction towards the camera (orthonormal).
    light : 3 floats
        Light direction in camera coordinates (towards the light).
    ambient : float
        Ambient share of the shading.

    Returns
    -------
    polygons : (G, 3, 2) float64
        Screen triangles, far to near (front-facing ones only).
    rgb : (G, 3) float64
        Shaded colours.

    Examples
    --------
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]); f = np.array([[0, 1, 2], [0, 2, 1]])
    >>> p, c = shaded_polygons(v, f, np.ones((2, 3)), np.eye(3))
    >>> p.shape, bool(c.max() <= 1)
    ((1, 3, 2), True)
    """
    cam, keep, out = shade_faces(vertices, faces, face_rgb, basis, light=light, ambient=ambient)
    tri = cam[np.asarray(faces, dtype=np.int64)[keep]]
    order = np.argsort(tri[:, :, 2].mean(axis=1), kind="stable")
    return tri[order][:, :, :2], out[order]


def shade_faces(vertices: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray, basis: np.ndarray, *,
                light: tuple[float, float, float] = (-0.35, 0.45, 1.0), ambient: float = 0.28
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera coordinates, front-facing triangles and their shaded colours (Lambert plus a faint highlight).

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
    face_rgb : (F, 3) float64 in [0, 1]
    basis : (3, 3) float64
        Rows: screen x, screen y and the direction towards the camera (orthonormal).
    light : 3 floats
        Light direction in camera coordinates (towards the light).
    ambient : float
        Ambient share of the shading.

    Returns
    -------
    cam : (V, 3) float64, mm
        Vertices in camera coordinates (screen x, screen y, towards the camera).
    keep : (G,) int64
        Indices of the triangles that face the camera (the others are culled).
    rgb : (G, 3) float64
        Their shaded colours, in [0, 1].

    Examples
    --------
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]); f = np.array([[0, 1, 2], [0, 2, 1]])
    >>> cam, keep, c = shade_faces(v, f, np.ones((2, 3)), np.eye(3))
    >>> keep.tolist(), bool(c.max() <= 1)
    ([0], True)
    """
    cam = np.asarray(vertices, dtype=np.float64) @ basis.T
    f = np.asarray(faces, dtype=np.int64)
    tri = cam[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    keep = np.flatnonzero((n[:, 2] > 0) & (norm > 0))
    n = n[keep] / norm[keep, None]
    rgb = np.asarray(face_rgb, dtype=np.float64)[keep]
    lv = np.asarray(light, dtype=np.float64)
    lv /= np.linalg.norm(lv)
    lam = np.clip(n @ lv, 0.0, 1.0)
    shade = ambient + (1 - ambient) * lam
    spec = 0.12 * np.clip(n @ (lv + [0, 0, 1]) / np.linalg.norm(lv + [0, 0, 1]), 0, 1) ** 24
    return cam, keep, np.clip(rgb * shade[:, None] + spec[:, None], 0, 1)


def draw_panel(ax, vertices: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray, basis: np.ndarray, *,
               title: str, frame: np.ndarray | None = None, pad: float = 0.03, theme: str = "dark") -> None:
    """Draw one shaded view of a mesh on a matplotlib axis (themed background, no axes, equal aspect).

    Parameters
    ----------
    ax : matplotlib Axes
    vertices : (V, 3) float64, mm
        Already centred on the view's centre.
    faces : (F, 3) int64
    face_rgb : (F, 3) float64
    basis : (3, 3) float64
        Screen axes (:func:`shaded_polygons`).
    title : str
    frame : (N, 3) float64, optional
        Points the view must show (default: every vertex).
    pad : float
        Margin as a share of the larger extent.
    theme : {'dark', 'print'}
        Colours (:data:`THEMES`).
    """
    from matplotlib.collections import PolyCollection

    colours = check_theme(theme)
    ax.set_facecolor(colours["background"])
    polys, col = shaded_polygons(vertices, faces, face_rgb, basis)
    # autolim=False: the limits are set below, so matplotlib need not measure the triangles' extent
    ax.add_collection(PolyCollection(polys, facecolors=col, edgecolors=col, linewidths=0.3,
                                     antialiaseds=False, rasterized=True), autolim=False)
    xy = (vertices if frame is None else frame) @ basis[:2].T
    lo, hi = xy.min(0), xy.max(0)
    margin = pad * (hi - lo).max()
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(lo[1] - margin, hi[1] + margin)
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.set_title(title, color=colours["text"], fontsize=11)


def _face_colours(bundle: Any, dist: np.ndarray | None, vmax: float, cmap_name: str) -> np.ndarray:
    faces = np.asarray(bundle.skin_faces, dtype=np.int64)
    status = np.asarray(bundle.status).reshape(-1)
    if dist is not None:
        fd = dist[faces].mean(axis=1)
        rgb = colormap_rgb(cmap_name, np.clip(np.nan_to_num(fd) / vmax, 0, 1))
        rgb[~np.isfinite(fd)] = PLAIN_RGB
    else:
        rgb = np.tile(PLAIN_RGB, (len(faces), 1))
    if len(status) == len(bundle.skin_vertices):
        hole = (status[faces] == 0).all(axis=1)
        rgb[hole] = HOLE_RGB
    return rgb


def render_preview(bundle: Any, path: str | Path, *, scan: Any | None = None, model_dir: str | Path | None = None,
                   size_px: tuple[int, int] = (1400, 760), title: str | None = None,
                   cmap: str = "viridis", theme: str = "dark", vmax: float | None = None) -> Path:
    """Write a PNG with the fitted skin from the front and the side, error-coloured.

    Parameters
    ----------
    bundle : ModelBundle
    path : str or Path
        Output ``.png`` (written atomically).
    scan : Scan or ScanMesh, optional
        Scan for the distance colouring when the bundle carries no ``skin_distance``
        (default: the file named by ``bundle.meta['scan_path']``, if it exists).
    model_dir : path, optional
        Folder for relative scan paths.
    size_px : (width, height)
    title : str, optional
    cmap : str
        matplotlib colour map of the distance scale (``viridis`` is built in; another name
        imports matplotlib for its colours).
    theme : {'dark', 'print'}
        Screen colours, or a light figure for papers (:data:`THEMES`).
    vmax : float, optional
        Top of the distance colour scale, mm (the same for every subject, so their pictures
        compare); default: chosen per model from its distances.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Malformed bundle (skin arrays of the wrong shape), an unknown theme, a ``vmax`` that
        is not a positive number.
    """
    colours = check_theme(theme)
    fixed = check_vmax(vmax)
    v = np.asarray(bundle.skin_vertices, dtype=np.float64)
    f = np.asarray(bundle.skin_faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"skin should be (V, 3) vertices and (F, 3) faces, got {v.shape} and {f.shape}")
    if scan is not None and not isinstance(scan, ScanMesh):
        scan = as_scan_mesh(scan)
    if scan is None and "skin_distance" not in (bundle.extra or {}):
        scan = bundle_scan(bundle, model_dir=model_dir)
    dist = skin_distance(bundle, scan)
    status = np.asarray(bundle.status).reshape(-1)
    vmax = fixed if fixed is not None else distance_range(dist, status)
    rgb = _face_colours(bundle, dist, vmax, cmap)
    centre, fwd, up = view_frame(bundle)
    side = -np.cross(up, fwd)  # towards the subject's right (-x): a profile view
    vn = vertex_normals(v, f)

    w, h = (int(c) for c in size_px)
    pt = DPI / 72.0  # pixels per point
    canvas = Canvas((w, h), colours["background"], ss=SUPERSAMPLE)
    # the cells of matplotlib's gridspec(1, 3, width_ratios=[1, 1, 0.05], left=0.02, right=0.94,
    # top=0.9, bottom=0.1, wspace=0.05): two square-ish panels and the colour bar
    ratios = np.array([1.0, 1.0, 0.05])
    left, right, top, bottom = 0.02 * w, 0.94 * w, 0.1 * h, 0.9 * h
    avg = (right - left) / (len(ratios) + 0.05 * (len(ratios) - 1))
    widths = ratios / ratios.sum() * avg * len(ratios)
    x_cells = left + np.concatenate([[0.0], np.cumsum(widths + 0.05 * avg)])
    cells = [(float(x_cells[k]), top, float(x_cells[k] + widths[k]), bottom) for k in range(3)]
    lm_s = None if bundle.landmarks_scan is None else np.asarray(bundle.landmarks_scan, dtype=np.float64)
    lm_m = None if bundle.landmarks_model is None else np.asarray(bundle.landmarks_model, dtype=np.float64)
    marks: set[str] = set()  # legend entries of what was drawn
    panels = []
    marked = []  # (model, scan) landmark pixels of each panel, drawn over both panels at the end
    near = None
    if lm_m is not None and len(lm_m):
        # landmarks are drawn where their nearest skin vertex faces the camera
        near = np.argmin(((lm_m[:, None, :] - v[None, :, :]) ** 2).sum(-1), axis=1) if len(v) * len(lm_m) < 5e6 \
            else np.zeros(len(lm_m), dtype=int)
    for k, (name, d) in enumerate((("front", fwd), ("side", side))):
        basis = view_basis(d, up)
        cam, keep, col = shade_faces(v - centre, f, rgb, basis)
        xy = cam[:, :2]
        lo, hi = xy.min(0), xy.max(0)
        margin = 0.03 * (hi - lo).max()
        view = fit_view(lo - margin, hi + margin, cells[k])
        canvas.mesh(view, cam, f[keep], col)
        panels.append((name, view))
        if near is not None:
            vis = vn[near] @ d > 0.1
            pm = view.px((lm_m - centre) @ basis[:2].T)[vis]
            ps = view.px((lm_s - centre) @ basis[:2].T)[vis] if lm_s is not None and len(lm_s) == len(lm_m) else None
            marked.append((pm, ps))
    image, draw = canvas.finish()
    for pm, ps in marked:
        if ps is not None:
            lw = max(int(round(0.8 * pt)), 1)
            for a, b in zip(ps, pm, strict=True):
                draw.line([tuple(a), tuple(b)], fill=rgb8(colours["offset"]), width=lw)
            markers(draw, ps, np.sqrt(14) * pt, colours["scan_mark"], colours["edge"], 0.4 * pt)
            marks.update(("offset", "scan"))
        markers(draw, pm, np.sqrt(10) * pt, colours["model_mark"], colours["edge"], 0.4 * pt)
        marks.add("model")
    for name, view in panels:
        text(draw, ((view.box[0] + view.box[2]) / 2, view.box[1] - 6 * pt), name, size_px=11 * pt,
             colour=colours["text"], anchor="md")
    if dist is not None:
        colour_bar(image, draw, cells[2], colormap_table(cmap), vmax, size_px=10 * pt, colour=colours["text"],
                   label="skin→scan distance (mm)" + (" · fixed scale" if fixed is not None else ""))
    head = title or str((bundle.meta or {}).get("name") or "anatoface model")
    if dist is not None:
        att = dist[status > 0] if len(status) == len(dist) and np.any(status > 0) else dist
        att = att[np.isfinite(att)]
        if len(att):
            head += f" · skin→scan median {np.median(att):.2f} mm · 95% {np.percentile(att, 95):.2f} mm"
    if np.any(status == 0):
        marks.add("hole")
    text(draw, (w / 2, 0.02 * h), head, size_px=12 * pt, colour=colours["title"], anchor="ma")
    entries = {
        "scan": LegendEntry("marker", colours["scan_mark"], "landmark on the scan", size_px=np.sqrt(14) * pt),
        "model": LegendEntry("marker", colours["model_mark"], "landmark on the fitted skin", size_px=np.sqrt(10) * pt),
        "offset": LegendEntry("line", colours["offset"], "landmark offset (scan → skin)", size_px=0.8 * pt),
        "hole": LegendEntry("patch", tuple(HOLE_RGB), f"interpolated: {int(np.sum(status == 0)):,} "
                            "vertices without scan data"),
    }
    if marks:
        legend(draw, w / 2, h - 1.9 * 9 * pt, [e for k, e in entries.items() if k in marks], size_px=9 * pt,
               colour=colours["text"])
    return canvas.save(path)
