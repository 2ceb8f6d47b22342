"""Static pictures of the layered head (skin, skull, muscles, landmarks), front and side.

Rendered without matplotlib or OpenGL: triangles are projected orthographically, back
faces culled, rasterised with a z-buffer (:mod:`anatoface.viewer.raster`) and
Lambert-shaded per triangle; layers are composited skull → translucent skin → muscle
fibres → landmarks (the order matplotlib drew them in), and the axes, labels and legend
drawn with PIL (:mod:`anatoface.viewer.canvas`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mesh import face_normals
from .canvas import Canvas, LegendEntry, axes_frame, fit_view, legend, markers, rgb8, text

_VIEWS = {
    "front": np.eye(3),
    # subject's right side towards the viewer: rotate -90 degrees about y
    "side": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
}
_KIND_COLOURS = {"linear": "#d62728", "sheet": "#ff7f0e", "sphincter": "#9467bd"}
_LANDMARK_COLOUR = "#1f77b4"
#: the layers are rasterised this many times finer, then box-filtered (antialiasing); 1: none
SUPERSAMPLE = 1


def _shaded_faces(cam: np.ndarray, faces: np.ndarray, base_rgb, light=(0.3, 0.4, 1.0)):
    """Front-facing triangles of camera-space vertices and their Lambert-shaded colours."""
    n = face_normals(cam, faces)
    keep = np.flatnonzero(n[:, 2] > 0)
    lt = np.asarray(light, float)
    lt /= np.linalg.norm(lt)
    shade = 0.35 + 0.65 * np.clip(n[keep] @ lt, 0, 1)
    return faces[keep], np.clip(shade[:, None] * np.asarray(base_rgb, dtype=np.float64)[None], 0, 1)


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


def _label_landmarks(draw, view, names: list[str], pts: np.ndarray, extent: np.ndarray, *, color: str,
                     size_px: float, pt: float) -> None:
    """Labels in two columns beside the face (the subject's right on the left), leader lines to the points."""
    lo, hi = extent
    gap = 0.032 * (hi[1] - lo[1])
    line = (*rgb8(color), int(0.7 * 255 + 0.5))  # drawn at 70 % opacity (an RGBA ImageDraw blends it)
    width = max(int(round(0.4 * pt)), 1)
    for side in (-1, 1):
        sel = np.flatnonzero(pts[:, 0] < -1.0) if side < 0 else np.flatnonzero(pts[:, 0] >= -1.0)
        if not len(sel):
            continue
        ys = spread_labels(pts[sel, 1], gap)
        x_text = (lo[0] - 6) if side < 0 else (hi[0] + 6)
        anchors = view.px(np.column_stack([np.full(len(sel), x_text), ys]))
        targets = view.px(pts[sel, :2])
        for i, a, b in zip(sel, anchors, targets, strict=True):
            # from the text's edge to the point, 1 pt short of the text and 2 pt of the point (shrinkA, shrinkB)
            start = a - [side * 1.0 * pt, 0.0]
            d = b - start
            dn = float(np.hypot(*d))
            if dn > 3 * pt:
                draw.line([tuple(start), tuple(start + d * (1 - 2 * pt / dn))], fill=line, width=width)
            text(draw, tuple(a), names[i], size_px=size_px, colour=color, anchor="rm" if side < 0 else "lm")


def render_anatomy(path: str | Path, skin_vertices: np.ndarray, skin_faces: np.ndarray, *,
                   skull_vertices: np.ndarray | None = None, skull_faces: np.ndarray | None = None,
                   muscles: dict | None = None, landmarks: dict[str, np.ndarray] | None = None,
                   title: str | None = None, dpi: int = 110) -> Path:
    """Write a PNG with front and side views of all layers.

    The figure is 13 x 7.2 inches at ``dpi`` (1430 x 792 pixels by default): each view is a
    panel with its axes in mm; the skull is drawn opaque, the skin over it at 10 % opacity
    (opaque when it is the only layer), the muscles' fibres over both, then the landmarks,
    named on the front view.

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
    from .scene import muscle_lines

    skin_vertices = np.asarray(skin_vertices, dtype=np.float64)
    skin_faces = np.asarray(skin_faces, dtype=np.int64)
    lines = muscle_lines(muscles, skin_vertices, skin_faces)
    centre = skin_vertices.mean(axis=0)
    pt = dpi / 72.0
    w, h = int(round(13 * dpi)), int(round(7.2 * dpi))
    canvas = Canvas((w, h), "white", ss=SUPERSAMPLE)
    skull = skull_vertices is not None and skull_faces is not None
    skin_alpha = 0.10 if (skull or lines) else 1.0
    # the panels' cells (width ratios 1.5 : 1 with the landmark labels), room for the titles and tick labels
    ratios = np.array([1.5, 1.0] if landmarks else [1.0, 1.0])
    left, right, top, bottom, gap = 0.08 * w, 0.985 * w, 0.125 * h, 0.9 * h, 0.09 * w
    widths = ratios / ratios.sum() * (right - left - gap)
    cells = [(left, top, left + widths[0], bottom), (left + widths[0] + gap, top, right, bottom)]
    names = list(landmarks) if landmarks else []
    pts_all = np.array([landmarks[n] for n in names], dtype=np.float64).reshape(-1, 3) if landmarks else None
    panels = []
    for cell, (vname, rot) in zip(cells, _VIEWS.items(), strict=True):
        sv = (skin_vertices - centre) @ rot.T
        pad = 75 if (landmarks and vname == "front") else 8  # room for the label columns
        lo, hi = sv[:, :2].min(0), sv[:, :2].max(0)
        view = fit_view(lo - pad, hi + pad, cell)
        if skull:
            kv = (np.asarray(skull_vertices, dtype=np.float64) - centre) @ rot.T
            kf, krgb = _shaded_faces(kv, np.asarray(skull_faces, dtype=np.int64), (0.93, 0.89, 0.80))
            canvas.mesh(view, kv, kf, krgb)
        sf, srgb = _shaded_faces(sv, skin_faces, (0.96, 0.78, 0.68))
        canvas.mesh(view, sv, sf, srgb, alpha=skin_alpha)
        if lines:  # over the translucent skin, as matplotlib drew its line collections over the triangles
            # one layer, sheet then linear then sphincter fibres on top; the rotations' entries are 0 and ±1,
            # so projecting all segments at once gives the same floats as one at a time
            canvas.line_groups(view, [(list((lines[kind]["segments"] - centre) @ rot.T[:, :2]), _KIND_COLOURS[kind])
                                      for kind in ("sheet", "linear", "sphincter") if kind in lines], 2.2 * pt)
        pts = None if pts_all is None else (pts_all - centre) @ rot.T
        panels.append((vname, view, pts, np.stack([lo, hi])))
    image, _ = canvas.finish()
    from PIL import ImageDraw

    draw = ImageDraw.Draw(image, "RGBA")
    for vname, view, pts, extent in panels:
        if pts is not None:
            markers(draw, view.px(pts[:, :2]), np.sqrt(14) * pt, _LANDMARK_COLOUR, "white", 0.5 * pt)
        axes_frame(draw, view, size_px=7 * pt)
        text(draw, ((view.box[0] + view.box[2]) / 2, view.box[1] - 6 * pt), f"{vname} (mm)", size_px=12 * pt,
             colour="#000000", anchor="md")
        if pts is not None and vname == "front":
            _label_landmarks(draw, view, names, pts, extent, color="#0b3d66", size_px=7 * pt, pt=pt)
    entries = [LegendEntry("line", c, k, size_px=2.5 * pt) for k, c in _KIND_COLOURS.items()]
    entries.append(LegendEntry("marker", _LANDMARK_COLOUR, "landmarks", size_px=6 * pt))
    legend(draw, w / 2, h - 0.03 * h, entries, size_px=10 * pt, colour="#000000")
    if title:
        text(draw, (w / 2, 0.02 * h), title, size_px=12 * pt, colour="#000000", anchor="ma")
    return canvas.save(path)
