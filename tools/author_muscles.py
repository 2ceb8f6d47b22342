"""Check the authored prototype muscles (``src/anatoface/prototype/data/muscles.toml``).

The muscle definitions are authored by hand (skin locations by front-view
coordinates or landmark offsets, see the TOML header); this developer tool builds
them on the prototype skin and skull and prints, per muscle, the tissue depth at the
attachment(s), the fibre length, the left/right mirror error and the largest signed
distance of a fibre sample to the skin (negative = under the skin), so that an edit
of the TOML can be judged at once. With ``--png PATH`` it also draws the layer
(front and side views: skin points, skull, fibres, ellipses) for a visual check
against an anatomy atlas.

Run::

    ANATOFACE_DATA=../shared/data python tools/author_muscles.py [--png muscles.png]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("ANATOFACE_DATA", str(Path(__file__).resolve().parents[2] / "shared" / "data"))

from anatoface.mesh import MeshClosestPoint, vertex_normals  # noqa: E402
from anatoface.muscles.build import build_muscles  # noqa: E402
from anatoface.prototype import load_prototype  # noqa: E402

MIRROR = np.array([-1.0, 1.0, 1.0])


def _fibres(m):
    return [m.fibre] if m.kind == "linear" else list(m.fibres) if m.kind == "sheet" else []


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--png", type=Path, default=None, help="write a front/side picture here")
    args = ap.parse_args()
    proto = load_prototype()
    v, f = proto.skin.vertices, proto.skin.faces
    skull = proto.skull
    ms = build_muscles(v, f, proto.landmarks, skull.vertices, skull.faces)
    mcp = MeshClosestPoint(v, f)
    vn = vertex_normals(v, f)
    t = np.linspace(0.02, 0.98, 25)
    by = {m.name: m for m in ms}
    print(f"{'muscle':42s} {'kind':9s} {'depth mm':>9s} {'length':>7s} {'mirror':>7s} {'outside':>8s}")
    for m in ms:
        if m.kind == "sphincter":
            mir = ""
            if m.name.endswith(("_R", "_L")):
                o = by[m.name[:-2] + ("_L" if m.name.endswith("_R") else "_R")]
                mir = f"{np.linalg.norm(m.centre * MIRROR - o.centre):7.2f}"
            print(f"{m.name:42s} {m.kind:9s} {'':>9s} {2 * m.semi_u_mm:7.1f} {mir:>7s}")
            continue
        fs = _fibres(m)
        depth = np.mean([np.linalg.norm(fb.tissue_depth) for fb in fs])
        length = np.mean([np.linalg.norm(fb.insertion.position(v, f) - fb.attachment) for fb in fs])
        worst = -np.inf
        for fb in fs:
            a, b = fb.attachment, fb.insertion.position(v, f)
            p = a + t[:, None] * (b - a)
            q, d, fi, w = mcp.query(p)
            n = np.einsum("nk,nkj->nj", w, vn[f[fi]])
            worst = max(worst, float(np.max(np.where(np.einsum("nj,nj->n", p - q, n) >= 0, d, -d))))
        mir = ""
        if m.name.endswith(("_R", "_L")):
            o = by[m.name[:-2] + ("_L" if m.name.endswith("_R") else "_R")]
            mir = f"{max(np.linalg.norm(a.attachment * MIRROR - b.attachment) for a, b in zip(fs, _fibres(o), strict=True)):7.2f}"
        print(f"{m.name:42s} {m.kind:9s} {depth:9.1f} {length:7.1f} {mir:>7s} {worst:+8.2f}")
    if args.png is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(14, 8))
        for ax, (i, j), title in zip(axes, ((0, 1), (2, 1)), ("front (x, y)", "side (z, y)"), strict=True):
            front = v[:, 2] > -20 if i == 0 else np.ones(len(v), bool)
            ax.scatter(v[front, i], v[front, j], s=0.2, c="0.85")
            ax.scatter(skull.vertices[:, i], skull.vertices[:, j], s=0.2, c="wheat")
            for m in ms:
                if m.kind == "sphincter":
                    pl = m.polyline(64)
                    ax.plot(np.r_[pl[:, i], pl[0, i]], np.r_[pl[:, j], pl[0, j]], c="tab:purple", lw=1.5)
                    continue
                for fb in _fibres(m):
                    a, b = fb.attachment, fb.insertion.position(v, f)
                    ax.plot([a[i], b[i]], [a[j], b[j]], c="tab:red" if m.kind == "linear" else "tab:orange", lw=1.5)
                    ax.scatter([a[i]], [a[j]], s=8, c="k")
            for k in proto.landmarks.values():
                ax.scatter([v[k, i]], [v[k, j]], s=6, c="tab:blue")
            ax.set_aspect("equal")
            ax.set_title(title)
            ax.set_ylim(-100, 130)
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
