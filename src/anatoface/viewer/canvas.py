"""The figure around the rasterised meshes, drawn with PIL: panels, text, ticks, colour bar, legend.

The static pictures are drawn without matplotlib: the meshes and thick lines are
rasterised with :mod:`anatoface.viewer.raster` into an 8-bit image (optionally
supersampled, then box-filtered); markers, thin lines and text are drawn on the final
image with ``PIL.ImageDraw`` (PIL antialiases glyphs itself). Fonts are DejaVu Sans
(matplotlib's default face) when the system has it, else PIL's default font. The functions
here take sizes in pixels; the figures state theirs in points and convert them with their
``dpi`` (``dpi / 72`` pixels a point), as matplotlib does.

Examples
--------
>>> nice_ticks(0.0, 2.0)
[0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0]
>>> tick_labels([-100.0, 0.0, 100.0])
['−100', '0', '100']
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .png import write_png
from .raster import composite, face_buffer, line_quads

#: named colours the figures use, besides ``#rrggbb``
_NAMED = {"k": "#000000", "black": "#000000", "white": "#ffffff", "w": "#ffffff"}
#: matplotlib's MaxNLocator steps (its AutoLocator) and at most this many intervals
_STEPS = (1.0, 2.0, 2.5, 5.0, 10.0)
_MAX_BINS = 9


def rgb(colour: str | Sequence[float]) -> np.ndarray:
    """(3,) float64 RGB in [0, 1] of ``#rrggbb``, a few names (``k``, ``white``) or an RGB triple.

    Examples
    --------
    >>> rgb("#ff8000").round(3).tolist()
    [1.0, 0.502, 0.0]
    """
    if isinstance(colour, str):
        h = _NAMED.get(colour, colour).lstrip("#")
        return np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)], dtype=np.float64) / 255.0
    return np.asarray(colour, dtype=np.float64)[:3]


def rgb8(colour: str | Sequence[float]) -> tuple[int, int, int]:
    """0-255 RGB tuple of a colour (:func:`rgb`), for PIL."""
    c = np.clip(rgb(colour) * 255 + 0.5, 0, 255).astype(int)
    return int(c[0]), int(c[1]), int(c[2])


@functools.lru_cache(maxsize=32)
def font(size_px: float) -> Any:
    """DejaVu Sans at ``size_px`` pixels (PIL's default font where DejaVu is missing)."""
    from PIL import ImageFont

    px = max(int(round(size_px)), 1)
    for name in ("DejaVuSans.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(name, px)
        except OSError:
            continue
    try:
        return ImageFont.load_default(size=px)
    except TypeError:  # Pillow < 10.1: a bitmap font of one size
        return ImageFont.load_default()


def nice_ticks(lo: float, hi: float, *, max_bins: int = _MAX_BINS) -> list[float]:
    """Tick values in ``[lo, hi]`` at a step of 1, 2, 2.5 or 5 times a power of ten (matplotlib's AutoLocator).

    Examples
    --------
    >>> nice_ticks(-225.0, 210.0)
    [-200.0, -150.0, -100.0, -50.0, 0.0, 50.0, 100.0, 150.0, 200.0]
    """
    span = hi - lo
    if not (np.isfinite(span) and span > 0):
        return [float(lo)]
    raw = span / max(max_bins, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(s * mag for s in _STEPS if s * mag >= raw * (1 - 1e-9))
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return [round(k * step, 12) + 0.0 for k in range(first, last + 1)]


def tick_labels(values: Sequence[float]) -> list[str]:
    """Labels with the decimals the finest tick needs, all alike, and a minus sign (U+2212)."""
    dec = 0
    for v in values:
        s = f"{v:.6f}".rstrip("0").rstrip(".")
        dec = max(dec, len(s.split(".")[1]) if "." in s else 0)
    return [f"{v:.{dec}f}".replace("-", "\u2212") for v in values]


@dataclass(frozen=True)
class View:
    """An equal-aspect map from screen millimetres (x right, y up) to figure pixels (x right, y down).

    Attributes
    ----------
    box : (x0, y0, x1, y1) float
        The panel's pixel rectangle (what the data limits fill).
    lo, hi : (2,) float64
        Data limits, mm, at the box's lower-left and upper-right corners.
    """

    box: tuple[float, float, float, float]
    lo: np.ndarray
    hi: np.ndarray

    @property
    def scale(self) -> float:
        """Pixels per mm."""
        return (self.box[2] - self.box[0]) / float(self.hi[0] - self.lo[0])

    def px(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates of (N, 2) screen points, mm."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        s = self.scale
        return np.column_stack([self.box[0] + (xy[:, 0] - self.lo[0]) * s, self.box[3] - (xy[:, 1] - self.lo[1]) * s])


def fit_view(lo: np.ndarray, hi: np.ndarray, cell: tuple[float, float, float, float]) -> View:
    """The largest equal-aspect box for the limits ``lo``..``hi`` (mm) in a pixel cell, centred in it.

    Examples
    --------
    >>> v = fit_view(np.array([0.0, 0]), np.array([2.0, 1]), (0, 0, 100, 100))
    >>> v.box, v.scale
    ((0.0, 25.0, 100.0, 75.0), 50.0)
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    span = np.maximum(hi - lo, 1e-9)
    cw, ch = cell[2] - cell[0], cell[3] - cell[1]
    s = min(cw / span[0], ch / span[1])
    w, h = span[0] * s, span[1] * s
    x0 = cell[0] + (cw - w) / 2
    y0 = cell[1] + (ch - h) / 2
    return View((float(x0), float(y0), float(x0 + w), float(y0 + h)), lo, lo + span)


class Canvas:
    """A figure being drawn: an 8-bit RGB image of the meshes and lines, supersampled ``ss`` times until
    :meth:`finish` reduces it and hands it to PIL for the markers and text.

    Parameters
    ----------
    size_px : (width, height)
        Final size, pixels.
    background : str
        Figure colour.
    ss : int
        Supersampling factor of the meshes, lines and markers (1: none).
    """

    def __init__(self, size_px: tuple[int, int], background: str, *, ss: int = 1) -> None:
        self.w, self.h = int(size_px[0]), int(size_px[1])
        self.ss = int(ss)
        from PIL import Image

        # PIL fills an image faster than numpy broadcasts a colour over (H, W, 3)
        self.image = np.array(Image.new("RGB", (self.w * self.ss, self.h * self.ss), rgb8(background)))
        self._final: Any = None

    def mesh(self, view: View, cam: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray, *,
             alpha: float = 1.0) -> None:
        """Rasterise triangles (nearest wins) inside the view's box and lay them over the image.

        Parameters
        ----------
        view : View
        cam : (V, 3) float64, mm
            Screen x, screen y and depth towards the viewer (larger is nearer).
        faces : (F, 3) int64
            Triangles to draw (already culled).
        face_rgb : (F, 3) float
            Colours in [0, 1].
        alpha : float
            Opacity of the layer.
        """
        self._layer(view, view.px(cam[:, :2]), cam[:, 2], faces, face_rgb, alpha)

    def lines(self, view: View, polylines: list[np.ndarray], colour: str, width_px: float) -> None:
        """Opaque polylines (screen mm) ``width_px`` final-size pixels wide, over the image, inside the view's box."""
        self.line_groups(view, [(polylines, colour)], width_px)

    def line_groups(self, view: View, groups: Sequence[tuple[list[np.ndarray], str]], width_px: float) -> None:
        """Groups of opaque polylines (screen mm), each ``(polylines, colour)``, drawn as one layer.

        The same pixels as one :meth:`lines` call per group in order: where lines cross, the later one
        shows (the z-buffer keeps the highest triangle index at equal depth).
        """
        polys = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for g in groups for p in g[0]]
        if not polys:
            return
        # every point through one View.px, then back into its polyline
        lens = np.array([len(p) for p in polys])
        px = np.split(view.px(np.concatenate(polys)), np.cumsum(lens)[:-1])
        xy, faces = line_quads(px, width_px)
        # 2 triangles per segment, of the lines of two or more points, in order
        per_group = [2 * sum(max(len(np.asarray(p).reshape(-1, 2)) - 1, 0) for p in g[0]) for g in groups]
        colours = np.repeat(np.array([rgb(g[1]) for g in groups]).reshape(-1, 3), per_group, axis=0)
        self._layer(view, xy, np.zeros(len(xy)), faces, colours, 1.0)

    def _layer(self, view: View, xy: np.ndarray, depth: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray,
               alpha: float) -> None:
        """Triangles at final-size pixel coordinates, rasterised in the view's box (clipped to it)."""
        s = self.ss
        bx0 = max(int(math.floor(view.box[0] * s)), 0)
        by0 = max(int(math.floor(view.box[1] * s)), 0)
        bx1 = min(int(math.ceil(view.box[2] * s)), self.image.shape[1])
        by1 = min(int(math.ceil(view.box[3] * s)), self.image.shape[0])
        if bx1 <= bx0 or by1 <= by0 or not len(faces):
            return
        ids = face_buffer(xy * s - [bx0, by0], depth, faces, (by1 - by0, bx1 - bx0))
        composite(self.image[by0:by1, bx0:bx1], ids, np.asarray(face_rgb) * 255.0, alpha)

    def finish(self) -> Any:
        """Reduce to the final size (box filter); returns ``(PIL image, ImageDraw)`` to put the text on."""
        from PIL import Image, ImageDraw

        im = Image.fromarray(self.image)
        self._final = im.reduce(self.ss) if self.ss > 1 else im
        return self._final, ImageDraw.Draw(self._final)

    def save(self, path: str | Path) -> Path:
        """Write the finished figure as a PNG, atomically (:func:`anatoface.viewer.png.write_png`)."""
        return write_png(path, np.asarray(self._final))


def markers(draw: Any, xy: np.ndarray, diameter: float, fill: str, edge: str, edge_width: float) -> None:
    """Filled round markers with an outline, at pixel points (the size of matplotlib's ``scatter(s=d**2)``)."""
    r = diameter / 2
    fc, ec = rgb8(fill), rgb8(edge)
    ew = max(int(round(edge_width)), 1)
    for x, y in xy:
        draw.ellipse([x - r, y - r, x + r, y + r], fill=fc, outline=ec, width=ew)


def text(draw: Any, xy: tuple[float, float], s: str, *, size_px: float, colour: str, anchor: str = "mm") -> None:
    """Text at a pixel point, PIL's ``anchor`` (``'mm'`` centre, ``'lm'`` left-middle, ``'ma'`` top-centre...)."""
    f = font(size_px)
    try:
        draw.text(xy, s, fill=rgb8(colour), font=f, anchor=anchor)
    except (ValueError, TypeError):  # a bitmap font takes no anchor: place its top-left corner
        draw.text(xy, s, fill=rgb8(colour), font=f)


def text_width(s: str, size_px: float) -> float:
    """Width of a text line, pixels."""
    f = font(size_px)
    try:
        return float(f.getlength(s))
    except AttributeError:
        box = f.getbbox(s)
        return float(box[2] - box[0])


def vertical_text(image: Any, xy: tuple[float, float], s: str, *, size_px: float, colour: str) -> None:
    """Text turned 90° anticlockwise (read bottom to top), centred on a pixel point."""
    from PIL import Image, ImageDraw

    f = font(size_px)
    w = int(text_width(s, size_px)) + 4
    h = int(size_px * 1.4) + 4
    layer = Image.new("L", (w, h), 0)
    try:
        ImageDraw.Draw(layer).text((w / 2, h / 2), s, fill=255, font=f, anchor="mm")
    except (ValueError, TypeError):  # a bitmap font takes no anchor
        ImageDraw.Draw(layer).text((2, 2), s, fill=255, font=f)
    layer = layer.rotate(90, expand=True)
    solid = Image.new("RGB", layer.size, rgb8(colour))
    image.paste(solid, (int(round(xy[0] - layer.width / 2)), int(round(xy[1] - layer.height / 2))), layer)


def colour_bar(canvas_image: Any, draw: Any, box: tuple[float, float, float, float], table: np.ndarray, vmax: float,
               *, size_px: float, colour: str, label: str, extend_max: bool = True) -> None:
    """A vertical colour bar from 0 to ``vmax``: colours bottom to top, ticks and labels on the right.

    Parameters
    ----------
    canvas_image, draw : PIL image of the finished figure, and its ImageDraw
    box : (x0, y0, x1, y1)
        The bar's pixel cell (the triangle of ``extend_max`` included, at the top).
    table : (N, 3) float64
        Colour map (:func:`anatoface.viewer.colormap.colormap_table`).
    vmax : float
    size_px : float
        Tick label size, pixels.
    colour : str
        Ticks and text.
    label : str
        Drawn along the bar, right of the tick labels.
    extend_max : bool
        A triangle of the top colour above the bar: values beyond ``vmax`` get it.
    """
    from PIL import Image

    x0, y0, x1, y1 = (float(c) for c in box)
    tri = 0.05 * (y1 - y0) / 1.05 if extend_max else 0.0
    top = y0 + tri
    hgt = max(int(round(y1 - top)), 1)
    wid = max(int(round(x1 - x0)), 1)
    ramp = table[np.clip(((np.arange(hgt)[::-1] + 0.5) / hgt * len(table)).astype(int), 0, len(table) - 1)]
    bar = np.repeat((np.clip(ramp, 0, 1) * 255 + 0.5).astype(np.uint8)[:, None, :], wid, axis=1)
    canvas_image.paste(Image.fromarray(bar), (int(round(x0)), int(round(top))))
    outline = [(x0, y1), (x0, top), ((x0 + x1) / 2, y0), (x1, top), (x1, y1)] if extend_max \
        else [(x0, y1), (x0, top), (x1, top), (x1, y1)]
    if extend_max:
        draw.polygon(outline[1:4], fill=rgb8(tuple(table[-1])))
    draw.line([*outline, outline[0]], fill=(0, 0, 0), width=1)  # matplotlib's black outline
    ticks = nice_ticks(0.0, vmax, max_bins=min(_MAX_BINS, max(int((y1 - top) / (size_px * 2)), 1)))
    labels = tick_labels(ticks)
    tick_len = size_px * 0.35
    widest = 0.0
    for v, s in zip(ticks, labels, strict=True):
        y = top + (1 - v / vmax) * (y1 - top)
        draw.line([(x1, y), (x1 + tick_len, y)], fill=rgb8(colour), width=1)
        text(draw, (x1 + tick_len + 3, y), s, size_px=size_px, colour=colour, anchor="lm")
        widest = max(widest, text_width(s, size_px))
    vertical_text(canvas_image, (x1 + tick_len + 6 + widest + size_px * 0.8, (top + y1) / 2), label,
                  size_px=size_px, colour=colour)


@dataclass(frozen=True)
class LegendEntry:
    """One legend item: a ``kind`` of handle (``'marker'``, ``'line'`` or ``'patch'``), its colour, a label."""

    kind: str
    colour: str | tuple[float, float, float]
    label: str
    size_px: float = 5.0


def legend(draw: Any, centre_x: float, y: float, entries: Sequence[LegendEntry], *, size_px: float,
           colour: str) -> None:
    """One row of legend entries centred on ``centre_x``, at height ``y`` (pixel centre line)."""
    handle = 2.0 * size_px
    gap = 0.8 * size_px
    sep = 2.0 * size_px
    widths = [handle + gap + text_width(e.label, size_px) for e in entries]
    x = centre_x - (sum(widths) + sep * (len(entries) - 1)) / 2
    for e, wdt in zip(entries, widths, strict=True):
        c = rgb8(e.colour)
        if e.kind == "marker":
            r = e.size_px / 2
            cx = x + handle / 2
            draw.ellipse([cx - r, y - r, cx + r, y + r], fill=c)
        elif e.kind == "line":
            draw.line([(x, y), (x + handle, y)], fill=c, width=max(int(round(e.size_px)), 1))
        else:
            draw.rectangle([x, y - size_px * 0.35, x + handle, y + size_px * 0.35], fill=c)
        text(draw, (x + handle + gap, y), e.label, size_px=size_px, colour=colour, anchor="lm")
        x += wdt + sep


def axes_frame(draw: Any, view: View, *, size_px: float, colour: str = "#000000") -> None:
    """A black frame around a panel's box with outward ticks and labels in mm (bottom and left)."""
    x0, y0, x1, y1 = view.box
    c = rgb8(colour)
    draw.rectangle([x0 - 1, y0 - 1, x1, y1], outline=c, width=1)
    tick = size_px * 0.35
    nx = min(_MAX_BINS, max(int((x1 - x0) / (size_px * 3)), 1))
    ny = min(_MAX_BINS, max(int((y1 - y0) / (size_px * 2)), 1))
    xt = nice_ticks(float(view.lo[0]), float(view.hi[0]), max_bins=nx)
    yt = nice_ticks(float(view.lo[1]), float(view.hi[1]), max_bins=ny)
    for v, s in zip(xt, tick_labels(xt), strict=True):
        px = float(view.px(np.array([[v, view.lo[1]]]))[0, 0])
        draw.line([(px, y1), (px, y1 + tick)], fill=c, width=1)
        text(draw, (px, y1 + tick + 2), s, size_px=size_px, colour=colour, anchor="ma")
    for v, s in zip(yt, tick_labels(yt), strict=True):
        py = float(view.px(np.array([[view.lo[0], v]]))[0, 1])
        draw.line([(x0 - 1 - tick, py), (x0 - 1, py)], fill=c, width=1)
        text(draw, (x0 - tick - 3, py), s, size_px=size_px, colour=colour, anchor="rm")
