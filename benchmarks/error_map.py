"""Where on the face the skin fit's correspondence error lies: per-vertex means over a benchmark's cases.

``bench_fit.py --error-map FILE.npz`` accumulates, for every method it runs, each prototype
vertex's correspondence error ``|fitted_i - true_i|`` (mm) over the cases whose scan observed
that vertex (the same observed face vertices as the benchmark's tables), and its part along
the surface (sliding). This script draws those means on the prototype skin::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_fit.py --cases 8 \\
        --methods anatoface,anatoface_exact_lm,anatoface_true_rest --out - --error-map /tmp/err.npz
    python benchmarks/error_map.py /tmp/err.npz -o error_map.png

One row per method, front and profile views, colour = mean error (mm) where at least
``--min-cases`` cases observed the vertex, grey elsewhere; the 23 landmarks as dots.
The picture is a render of the prototype (the ICT-FaceKit head), so, like the README's other
pictures, it is made, not committed (``tools/readme_images.sh``; ADR 003).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: what the ``bench_fit`` methods a map usually holds stand for, as row titles
TITLES = {
    "rigid": "landmark similarity only",
    "anatoface": "anatoface (landmarks with 1 mm noise)",
    "anatoface_exact_lm": "anatoface given the true landmarks",
    "anatoface_true_rest": "anatoface from the true skin (diagnostic)",
    "anatoface_identity": "anatoface with the identity prior",
}


@dataclass
class ErrorMap:
    """Running per-vertex sums of correspondence errors, per method.

    Attributes
    ----------
    n_vertices : int
        Prototype skin vertices (V).
    sums : dict of str to (V,) float64
        Per method, the sum over cases of each observed vertex's error (mm).
    sliding : dict of str to (V,) float64
        The same for the error's part along the true surface (mm).
    counts : dict of str to (V,) int64
        Per method, the number of cases that observed each vertex.
    cases : dict of str to int
        Per method, the number of cases added.
    """

    n_vertices: int
    sums: dict = field(default_factory=dict)
    sliding: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    cases: dict = field(default_factory=dict)

    def add(self, method: str, error: np.ndarray, tangential: np.ndarray, observed: np.ndarray) -> None:
        """Add one case of one method.

        Parameters
        ----------
        method : str
        error, tangential : (V,) float64, mm
            Each vertex's correspondence error and its part along the surface.
        observed : (V,) bool
            The vertices the case's scan observed (the others are not counted).
        """
        error, tangential, observed = (np.asarray(a) for a in (error, tangential, observed))
        if not (error.shape == tangential.shape == observed.shape == (self.n_vertices,)):
            raise ValueError(f"per-vertex arrays of {self.n_vertices} expected, got {error.shape}, "
                             f"{tangential.shape}, {observed.shape}")
        if method not in self.sums:
            self.sums[method] = np.zeros(self.n_vertices)
            self.sliding[method] = np.zeros(self.n_vertices)
            self.counts[method] = np.zeros(self.n_vertices, dtype=np.int64)
            self.cases[method] = 0
        self.sums[method] += np.where(observed, error, 0.0)
        self.sliding[method] += np.where(observed, tangential, 0.0)
        self.counts[method] += observed
        self.cases[method] += 1

    def mean(self, method: str, *, min_cases: int = 1, sliding: bool = False) -> np.ndarray:
        """(V,) mean error (mm) over the cases that observed each vertex; NaN where fewer than ``min_cases`` did."""
        c = self.counts[method]
        s = (self.sliding if sliding else self.sums)[method]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(c >= max(min_cases, 1), s / c, np.nan)

    def save(self, path: str | Path) -> None:
        """Write the sums to an ``.npz`` (arrays ``methods``, ``cases``, ``sums``, ``sliding``, ``counts``)."""
        methods = list(self.sums)
        np.savez(path, methods=np.array(methods), cases=np.array([self.cases[m] for m in methods]),
                 sums=np.array([self.sums[m] for m in methods]).reshape(len(methods), self.n_vertices),
                 sliding=np.array([self.sliding[m] for m in methods]).reshape(len(methods), self.n_vertices),
                 counts=np.array([self.counts[m] for m in methods]).reshape(len(methods), self.n_vertices))

    @classmethod
    def load(cls, path: str | Path) -> ErrorMap:
        """Read a file written by :meth:`save`."""
        with np.load(path) as d:
            methods = [str(m) for m in d["methods"]]
            out = cls(int(d["sums"].shape[1]))
            for i, m in enumerate(methods):
                out.sums[m] = d["sums"][i].astype(np.float64)
                out.sliding[m] = d["sliding"][i].astype(np.float64)
                out.counts[m] = d["counts"][i].astype(np.int64)
                out.cases[m] = int(d["cases"][i])
        return out


def render(emap: ErrorMap, path: str | Path, *, methods: list[str] | None = None, min_cases: int | None = None,
           vmax: float = 4.0, sliding: bool = False, cmap: str = "magma") -> Path:
    """Draw the per-vertex mean errors on the prototype skin (one row per method, front and profile).

    Parameters
    ----------
    emap : ErrorMap
    path : str or Path
        Output ``.png`` (written atomically).
    methods : list of str, optional
        Rows, in order (default: every method in the map).
    min_cases : int, optional
        Colour a vertex only where at least this many cases observed it (default: half the cases).
    vmax : float, mm
        Top of the colour scale.
    sliding : bool
        Show the part of the error along the surface instead of the whole error.
    cmap : str
        matplotlib colour map.

    Returns
    -------
    Path
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    from anatoface.fsutil import atomic_path
    from anatoface.mesh import vertex_normals
    from anatoface.prototype import LANDMARK_NAMES, load_prototype
    from anatoface.viewer.preview import PLAIN_RGB, draw_panel, view_basis

    proto = load_prototype()
    skin = proto.skin
    v, f = skin.vertices, skin.faces
    if emap.n_vertices != len(v):
        raise ValueError(f"the map has {emap.n_vertices} vertices, the prototype skin {len(v)}")
    methods = list(emap.sums) if methods is None else methods
    missing = [m for m in methods if m not in emap.sums]
    if missing or not methods:
        raise ValueError(f"methods {missing or methods} not in the map (it has {list(emap.sums)})")
    region = skin.face_region
    centre = 0.5 * (v[region].min(0) + v[region].max(0))
    up, fwd = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    views = (("front", fwd), ("profile (subject's right)", np.array([-1.0, 0.0, 0.3])))
    lm = proto.landmark_positions(LANDMARK_NAMES)
    lm_vn = vertex_normals(v, f)[[proto.landmarks[n] for n in LANDMARK_NAMES]]
    shown = f[region[f].all(axis=1)]  # the face region only: the back of the head never takes part

    dpi = 100
    rows = len(methods)
    height = 4.5 * rows + 0.5  # inches: 4.5 per row (its heading included), 0.5 for the figure's title
    fig = Figure(figsize=(10.0, height), dpi=dpi, facecolor="#1b1d22")
    grid = fig.add_gridspec(rows, 3, width_ratios=[1, 1, 0.05], left=0.02, right=0.92, top=1 - 0.9 / height,
                            bottom=0.02, wspace=0.04, hspace=0.2)
    colours = colormaps[cmap]
    for r, m in enumerate(methods):
        k = emap.cases[m]
        mc = max(1, (k + 1) // 2) if min_cases is None else min_cases
        e = emap.mean(m, min_cases=mc, sliding=sliding)
        fe = e[shown].mean(axis=1)
        rgb = np.asarray(colours(np.clip(np.nan_to_num(fe) / vmax, 0, 1)))[:, :3]
        rgb[~np.isfinite(fe)] = PLAIN_RGB * 0.6
        obs = np.isfinite(e) & region
        head = (f"{TITLES.get(m, m)}: mean {np.nanmean(e[obs]):.2f} mm over the vertices seen in ≥ {mc} of "
                f"{k} cases" if obs.any() else f"{TITLES.get(m, m)}: no vertex seen in ≥ {mc} cases")
        for c, (name, d) in enumerate(views):
            basis = view_basis(d, up)
            ax = fig.add_subplot(grid[r, c])
            draw_panel(ax, v - centre, shown, rgb, basis, title=name, frame=v[region] - centre, pad=0.04)
            vis = lm_vn @ (d / np.linalg.norm(d)) > 0.1
            p = (lm - centre) @ basis[:2].T
            ax.scatter(p[vis, 0], p[vis, 1], s=12, c="#00e5ff", edgecolors="k", linewidths=0.4, zorder=4)
            if c == 0:  # the row's heading, above both of its views
                box = ax.get_position()
                fig.text(box.x0, box.y1 + 0.3 / height, head, color="#e6e8ec", fontsize=11)
        cax = fig.add_subplot(grid[r, 2])
        cb = fig.colorbar(ScalarMappable(Normalize(0, vmax), cmap), cax=cax, extend="max")
        cb.set_label(("sliding part of the " if sliding else "") + "correspondence error (mm)", color="#c8ccd4")
        cb.ax.tick_params(colors="#c8ccd4")
    fig.suptitle("mean correspondence error per vertex over the benchmark's cases (grey: seen too rarely; "
                 "cyan: the 23 landmarks)", color="#e6e8ec", fontsize=11, y=1 - 0.15 / height)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, facecolor=fig.get_facecolor())
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("map", help="the .npz that bench_fit.py --error-map wrote")
    ap.add_argument("-o", "--out", default="error_map.png", help="output PNG")
    ap.add_argument("--methods", default=None, help="comma list of rows (default: every method in the map)")
    ap.add_argument("--min-cases", type=int, default=None,
                    help="colour vertices seen in at least this many cases (default: half of them)")
    ap.add_argument("--vmax", type=float, default=4.0, help="top of the colour scale, mm")
    ap.add_argument("--sliding", action="store_true", help="the error's part along the surface only")
    args = ap.parse_args(argv)
    os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    from anatoface.errors import AnatofaceError

    try:
        emap = ErrorMap.load(args.map)
        methods = None if args.methods is None else [m.strip() for m in args.methods.split(",") if m.strip()]
        out = render(emap, args.out, methods=methods, min_cases=args.min_cases, vmax=args.vmax, sliding=args.sliding)
    except (OSError, KeyError, ValueError, AnatofaceError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
