"""Self-contained HTML page for one reconstruction (three.js, inlined, works offline).

The page shows the textured scan and the fitted skin overlaid (toggles, opacity),
the skin coloured by scan-to-model distance with a colour bar in mm, the scan and
model landmarks with residual lines, the skull and the muscle layers (linear, sheet,
sphincter), the interpolated (hole) regions, the ``report`` figures and, when the
model has morph targets, sliders that blend them.

Mesh data travels as base64 typed arrays (Float32 positions, Uint16/Uint32 indices)
inside one JSON block; three.js r187 and OrbitControls (MIT) are inlined from
``static/three.iife.min.js`` (built by ``tools/fetch_threejs.sh``); ``static/common.js`` holds what the
viewer and the landmark picker (:mod:`anatoface.viewer.picker`) share.

For tests and scripting the page defines ``window.__anatoface`` with ``ready``,
``layers()``, ``toggle(name, on)``, ``setOpacity(name, value)``, ``setMorph(name, w)``,
``view(name)``, ``render()`` and ``errors``.
"""

from __future__ import annotations

import base64
import hashlib
import html as _html
import io
import json
import logging
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..fsutil import atomic_write_text
from ..io.scans import estimate_normals
from ..mesh import vertex_normals
from ..model import ModelBundle
from ..prototype.ibug68 import ibug68_indices
from ..prototype.skin import N_SKIN
from .scene import (
    MUSCLE_KINDS,
    ScanMesh,
    bundle_scan,
    distance_range,
    load_morph_targets,
    muscle_lines,
    skin_distance,
    view_frame,
)

log = logging.getLogger(__name__)

#: scans with more vertices than this are shown as a random point subset
MAX_SCAN_POINTS = 300_000
#: longest side of the embedded scan texture, pixels
MAX_TEXTURE_PX = 2048
#: colour map of the distance colouring (matplotlib name)
COLORMAP = "viridis"


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _f32(a: np.ndarray) -> str:
    return _b64(np.asarray(a, dtype="<f4"))


def _indices(faces: np.ndarray, n_vertices: int) -> dict[str, str]:
    f = np.asarray(faces, dtype=np.int64).reshape(-1)
    if n_vertices <= 65535:
        return {"indices": _b64(f.astype("<u2")), "index_type": "u16"}
    return {"indices": _b64(f.astype("<u4")), "index_type": "u32"}


def colormap_lut(name: str = COLORMAP, n: int = 256) -> np.ndarray:
    """RGB look-up table of a matplotlib colour map, (n, 3) uint8 (viridis without importing matplotlib)."""
    from .colormap import colormap_rgb

    return (colormap_rgb(name, np.linspace(0, 1, n)) * 255 + 0.5).astype(np.uint8)


def _texture_pixels(tex: Path | np.ndarray) -> np.ndarray | None:
    """RGB pixels (H, W, 3) uint8 of a texture file or array; None if unreadable."""
    if isinstance(tex, np.ndarray):
        a = np.asarray(tex)
        if a.ndim == 3 and a.shape[2] >= 3:
            a = a[:, :, :3]
            return a if a.dtype == np.uint8 else (np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)
        return None
    from PIL import Image

    try:
        with Image.open(tex) as im:
            im.load()
            return np.asarray(im if im.mode == "RGB" else im.convert("RGB"))  # no copy of an RGB file's pixels
    except (OSError, ValueError) as exc:
        log.warning("cannot read the texture %s: %s", tex, exc)
        return None


def _texture_data_uri(tex: Path | np.ndarray) -> str | None:
    from PIL import Image

    px = _texture_pixels(tex)
    if px is None:
        return None
    im = Image.fromarray(px)
    scale = MAX_TEXTURE_PX / max(im.size)
    if scale < 1:
        im = im.resize((max(1, round(im.width * scale)), max(1, round(im.height * scale))),
                       Image.Resampling.LANCZOS)
    buf = io.BytesIO()
    im.save(buf, format="JPEG", quality=85, optimize=True)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _sample_texture(tex: Path | np.ndarray, uv: np.ndarray) -> np.ndarray | None:
    img = _texture_pixels(tex)
    if img is None:
        return None
    h, w = img.shape[:2]
    x = np.clip((uv[:, 0] % 1.0) * (w - 1), 0, w - 1).round().astype(int)
    y = np.clip((1.0 - uv[:, 1] % 1.0) * (h - 1), 0, h - 1).round().astype(int)
    return img[y, x].astype(np.float64) / 255.0


def _seam_colours(v: np.ndarray, faces: np.ndarray, uv: np.ndarray, seam: np.ndarray,
                  tex: Path | np.ndarray) -> np.ndarray | None:
    """Per-corner colours of the seam triangles, (3 S, 3) in [0, 1].

    Each corner takes the texture colour its position has in the regular (non-seam)
    triangles, averaged over the split copies of that position; corners whose position
    occurs only in seam triangles are sampled at their own texture coordinate.
    """
    col = _sample_texture(tex, uv)
    if col is None:
        return None
    corners = faces[seam].reshape(-1)
    ok = np.zeros(len(v), dtype=bool)
    ok[faces[~seam].reshape(-1)] = True
    _, pos_id = np.unique(v, axis=0, return_inverse=True)
    pos_id = pos_id.reshape(-1)
    n = int(pos_id.max()) + 1
    sums = np.zeros((n, 3))
    cnt = np.zeros(n)
    np.add.at(sums, pos_id[ok], col[ok])
    np.add.at(cnt, pos_id[ok], 1.0)
    g = pos_id[corners]
    return np.where((cnt[g] > 0)[:, None], sums[g] / np.maximum(cnt[g], 1)[:, None], col[corners])


def point_shading(normals: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Grey Lambert shading of points, baked into colours (three.js draws points unlit).

    Parameters
    ----------
    normals : (N, 3) float64
        Unit normals; their orientation is ignored (PCA normals of a cloud may point either way).
    light : (3,) float64
        Direction towards the light.

    Returns
    -------
    (N, 3) float64 in [0, 1]
    """
    lt = np.asarray(light, dtype=np.float64)
    lt = lt / (np.linalg.norm(lt) or 1.0)
    n = np.nan_to_num(np.asarray(normals, dtype=np.float64))
    shade = 0.22 + 0.78 * np.abs(n @ lt)
    return np.clip(shade[:, None] * np.array([0.80, 0.82, 0.88]), 0.0, 1.0)


def _point_normals(scan: ScanMesh, keep: np.ndarray) -> np.ndarray:
    """Normals of the shown points: as read with the scan, else from the triangles of a mesh, else PCA
    over the shown points."""
    if scan.normals is not None:
        return scan.normals[keep]
    if len(scan.faces):
        return vertex_normals(scan.vertices, scan.faces)[keep]
    return estimate_normals(scan.vertices[keep])


def _scan_payload(scan: ScanMesh, rng: np.random.Generator, max_mesh_vertices: int | None = None,
                  light: np.ndarray | None = None) -> dict[str, Any]:
    """The scan block of a page: a mesh (textured or coloured), or a point subset of at most
    :data:`MAX_SCAN_POINTS` for point clouds and meshes of more than ``max_mesh_vertices`` vertices
    (default :data:`MAX_SCAN_POINTS`). Points without colours get :func:`point_shading` from ``light``
    (default: from the front, +z, a little above)."""
    v = scan.vertices
    if max_mesh_vertices is None:
        max_mesh_vertices = MAX_SCAN_POINTS
    tex: Path | np.ndarray | None = scan.texture if (scan.texture is not None and scan.texture.is_file()) \
        else scan.texture_image
    if len(v) > max_mesh_vertices or len(scan.faces) == 0:
        keep = np.sort(rng.choice(len(v), MAX_SCAN_POINTS, replace=False)) if len(v) > MAX_SCAN_POINTS \
            else np.arange(len(v))
        colors = None
        if scan.colors is not None:
            colors = scan.colors[keep]
        elif scan.uv is not None and tex is not None:
            colors = _sample_texture(tex, scan.uv[keep])
        if colors is None and len(keep) >= 3:
            colors = point_shading(_point_normals(scan, keep),
                                   np.array([0.0, 0.45, 1.0]) if light is None else light)
        out: dict[str, Any] = {"points": True, "positions": _f32(v[keep]), "n": int(len(keep))}
        if colors is not None:
            out["colors"] = _b64((np.clip(colors, 0, 1) * 255 + 0.5).astype(np.uint8))
        return out
    faces = scan.faces
    out = {"points": False, "positions": _f32(v), "n": int(len(v))}
    if scan.uv is not None and isinstance(tex, Path):
        tex = _texture_pixels(tex)  # decoded once, for the page's texture and the seam colours
    if scan.uv is not None and tex is not None:
        uri = _texture_data_uri(tex)
        if uri is not None:
            out["uv"] = _f32(scan.uv)
            out["texture"] = uri
            seam = texture_seam_faces(v, faces, scan.uv)
            if seam.any():
                # corners of these triangles lie in different texture islands: colour them per corner
                corners = faces[seam].reshape(-1)
                rgb = _seam_colours(v, faces, scan.uv, seam, tex)
                if rgb is not None:
                    out["seam"] = {"positions": _f32(v[corners]), "n": int(len(corners)),
                                   "colors": _b64((np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8))}
                    faces = faces[~seam]
    out.update(_indices(faces, len(v)))
    if "texture" not in out and scan.colors is not None:
        out["colors"] = _b64((np.clip(scan.colors, 0, 1) * 255 + 0.5).astype(np.uint8))
    return out


def texture_seam_faces(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, *, factor: float = 20.0
                       ) -> np.ndarray:
    """Triangles whose texture triangle spans texture islands (UV far larger than the 3-D size).

    Parameters
    ----------
    vertices : (N, 3) float64, mm
    faces : (F, 3) int64
    uv : (N, 2) float64
    factor : float
        A triangle is a seam triangle when its UV/3-D perimeter ratio exceeds ``factor`` times the median.

    Returns
    -------
    (F,) bool
    """
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)

    def perimeter(p: np.ndarray) -> np.ndarray:
        t = p[faces]
        return sum(np.linalg.norm(t[:, i] - t[:, (i + 1) % 3], axis=1) for i in range(3))

    p3 = perimeter(vertices)
    ratio = perimeter(uv) / np.maximum(p3, 1e-12)
    med = np.median(ratio[p3 > 0]) if np.any(p3 > 0) else 0.0
    return (ratio > factor * med) & (p3 > 0) if med > 0 else np.zeros(len(faces), dtype=bool)


def _fmt(x: Any) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:,}"
    if isinstance(x, float):
        if not math.isfinite(x):
            return str(x)
        if x != 0 and (abs(x) >= 1e5 or abs(x) < 1e-3):
            return f"{x:.3g}"
        return f"{x:.3f}".rstrip("0").rstrip(".") if abs(x) < 100 else f"{x:.1f}"
    if isinstance(x, (list, tuple)):
        if len(x) > 6 or any(isinstance(e, (list, dict)) for e in x):
            return f"[{len(x)} values]"
        return ", ".join(_fmt(e) for e in x)
    return str(x)


#: how the viewer's report panel names the report's groups and figures (others: their key, spaced)
REPORT_LABELS = {
    "scan_to_model_mm": "scan→skin distance", "skin_to_scan_mm": "skin→scan distance",
    "landmark_residuals_mm": "landmark residual", "landmark_residual_mean_mm": "mean landmark residual",
    "landmarks_snapped_mm": "landmark snapped by", "tissue_depth": "tissue depth", "stages": "stage",
    "median": "median", "rms": "RMS", "p95": "95th percentile", "p05": "5th percentile", "n": "count",
    "min": "minimum", "overlap_fraction": "share of scan points near the skin", "n_scan_points": "scan points",
    "unfolded_triangles": "unfolded triangles", "flipped_triangles": "flipped triangles",
    "stages_at_cap": "stages stopped at their iteration cap", "seconds": "time", "landmark_rms_mm": "landmark RMS",
    "icp_iterations": "ICP iterations", "icp_rms_mm": "ICP RMS", "icp_inliers": "ICP inliers",
    "landmark_warp_max_mm": "largest landmark warp", "skin": "whole skin", "inside_hits": "rays inside the skull",
    "scan_units": "scan file", "overlap": "overlap",
}


def report_label(keys: list[str]) -> str:
    """A report figure's name for people, from its nested keys, with its unit.

    Examples
    --------
    >>> report_label(["scan_to_model_mm", "overlap_fraction"])
    'scan→skin distance · share of scan points near the skin'
    >>> report_label(["stages", "coarse-1", "seconds"])
    'stage coarse-1 · time (s)'
    >>> report_label(["landmark_residuals_mm", "alare_R"])
    'landmark residual · alare_R (mm)'
    """
    words, unit = [], ""
    for i, k in enumerate(keys):
        key = str(k)
        if key.endswith("_mm") or key == "tissue_depth":
            unit = "mm"
        name = REPORT_LABELS.get(key)
        if name is None:  # a landmark or stage name stays as it is; other keys are spaced
            name = key if (i and keys[i - 1] in ("landmark_residuals_mm", "landmarks_snapped_mm", "stages")) \
                else key.removesuffix("_mm").replace("_", " ")
        words.append(name)
    if keys and keys[-1] == "seconds":
        unit = "s"
    elif keys and keys[-1] in ("n", "overlap_fraction", "iterations", "steps", "icp_iterations", "icp_inliers",
                               "inside_hits", "converged"):
        unit = ""
    text = words[0] + (f" {words[1]}" if keys[0] == "stages" and len(words) > 1 else "")
    rest = words[2:] if keys[0] == "stages" else words[1:]
    if rest:
        text += " · " + " · ".join(rest)
    return text + (f" ({unit})" if unit else "")


def report_rows(report: dict | None, prefix: tuple[str, ...] = ()) -> list[list[str]]:
    """Flatten a nested report into ``[label, formatted value]`` rows (:func:`report_label`)."""
    rows: list[list[str]] = []
    for k, v in (report or {}).items():
        keys = (*prefix, str(k))
        if isinstance(v, dict):
            if len(rows) < 400:
                rows.extend(report_rows(v, keys))
        else:
            rows.append([report_label(list(keys)), _fmt(v)])
    return rows


def _landmarks_payload(bundle: Any) -> dict[str, Any] | None:
    names = list(bundle.landmark_names or [])
    a = bundle.landmarks_scan
    b = bundle.landmarks_model
    if a is None and b is None:
        return None
    out: dict[str, Any] = {"names": names}
    for key, arr in (("scan", a), ("model", b)):
        if arr is not None:
            arr = np.asarray(arr, dtype=np.float64).reshape(-1, 3)
            out[key] = np.round(arr, 3).tolist()
    if a is not None and b is not None and len(a) == len(b):
        res = np.linalg.norm(np.asarray(a, float) - np.asarray(b, float), axis=1)
        out["residual_mm"] = np.round(res, 3).tolist()
    if len(names) != max(len(out.get("scan", [])), len(out.get("model", []))):
        out["names"] = [f"L{i}" for i in range(max(len(out.get("scan", [])), len(out.get("model", []))))]
    # landmarks detected on the scan's image (report.json's landmark_sources): drawn in their own colour
    sources = (getattr(bundle, "report", None) or {}).get("landmark_sources") or {}
    conf = [(sources.get(n) or {}).get("confidence") if (sources.get(n) or {}).get("source") == "detected"
            else None for n in out["names"]]
    if any(c is not None for c in conf):
        out["detected"] = [c is not None for c in conf]
        out["confidence"] = conf
    return out


def page_data(bundle: Any, *, scan: ScanMesh | None = None, model_dir: str | Path | None = None,
              title: str | None = None, seed: int = 0) -> dict[str, Any]:
    """Everything the page draws, as a JSON-serialisable dict (meshes as base64 typed arrays).

    Parameters
    ----------
    bundle : ModelBundle
    scan : ScanMesh, optional
        The scan to overlay; when None it is read from ``bundle.meta['scan_path']`` if that names a
        file inside ``model_dir`` (a model folder is not trusted with other paths).
    model_dir : path, optional
        Folder of the bundle (for relative scan paths and ``expressions.npz``).
    title : str, optional
    seed : int
        Seed of the point subsampling of very large scans.
    """
    from .scene import as_scan_mesh

    skin_v = np.asarray(bundle.skin_vertices, dtype=np.float64)
    skin_f = np.asarray(bundle.skin_faces, dtype=np.int64)
    if skin_v.ndim != 2 or skin_v.shape[1] != 3 or len(skin_v) == 0:
        raise InputError(f"skin_vertices should have shape (V, 3), shape is {skin_v.shape}")
    status = np.asarray(bundle.status).reshape(-1)
    if len(status) != len(skin_v):
        status = np.ones(len(skin_v), dtype=np.int8)
    if scan is None:
        scan = bundle_scan(bundle, model_dir=model_dir)
    elif not isinstance(scan, ScanMesh):
        scan = as_scan_mesh(scan)
    dist = skin_distance(bundle, scan)
    vmax = distance_range(dist, status)
    centre, fwd, up = view_frame(bundle)
    radius = float(np.linalg.norm(skin_v - centre, axis=1).max())
    rng = np.random.default_rng(seed)

    skin: dict[str, Any] = {"positions": _f32(skin_v), "n": int(len(skin_v)),
                            **_indices(skin_f, len(skin_v)),
                            "status": _b64((status > 0).astype(np.uint8))}
    if dist is not None:
        finite = np.isfinite(dist)
        skin["distance"] = _f32(np.where(finite, dist, -1.0))  # -1: unknown, drawn uncoloured
        att = dist[finite & (status > 0)] if np.any(finite & (status > 0)) else dist[finite]
        if len(att):
            skin["distance_stats"] = {"median": float(np.median(att)), "p95": float(np.percentile(att, 95)),
                                      "max": float(att.max())}
    morph = load_morph_targets(bundle, model_dir)
    if morph is not None:
        skin["morph"] = [{"name": n, "group": g, "delta": _f32(d)}
                         for n, g, d in zip(morph.names, morph.groups, morph.deltas, strict=True)]

    data: dict[str, Any] = {
        "title": title or str((bundle.meta or {}).get("name") or "anatoface model"),
        "frame": {"centre": centre.tolist(), "forward": fwd.tolist(), "up": up.tolist(), "radius": radius},
        "skin": skin,
        "scan": _scan_payload(scan, rng, light=fwd + 0.45 * up) if scan is not None else None,
        "landmarks": _landmarks_payload(bundle),
        "skull": None,
        "muscles": {},
        "colormap": {"name": COLORMAP, "lut": _b64(colormap_lut()), "max_mm": vmax},
        "report": report_rows(bundle.report),
        "meta": report_rows({k: v for k, v in (bundle.meta or {}).items() if not isinstance(v, dict)}),
    }
    if bundle.skull_vertices is not None and bundle.skull_faces is not None and len(bundle.skull_faces):
        sv = np.asarray(bundle.skull_vertices, dtype=np.float64)
        data["skull"] = {"positions": _f32(sv), "n": int(len(sv)), **_indices(bundle.skull_faces, len(sv))}
    for kind, m in muscle_lines(bundle.muscles, skin_v, skin_f).items():
        data["muscles"][kind] = {"positions": _f32(m["segments"].reshape(-1, 3)),
                                 "owner": m["owner"].tolist(), "names": m["names"]}
    data["muscle_kinds"] = [k for k in MUSCLE_KINDS if k in data["muscles"]]
    data["ibug68"] = _ibug68_payload(skin_v, skin_f)
    return data


def _ibug68_payload(skin_v: np.ndarray, skin_f: np.ndarray) -> list | None:
    """The fitted skin's iBUG-68 points (mm), for a skin in the prototype's topology; else None."""
    if len(skin_v) != N_SKIN or len(skin_f) == 0 or int(skin_f.max()) >= N_SKIN:
        return None
    return np.round(skin_v[ibug68_indices()], 3).tolist()


def _static(name: str) -> str:
    return resources.files("anatoface.viewer").joinpath("static", name).read_text(encoding="utf-8")


def _script_safe(js: str) -> str:
    return js.replace("</script", "<\\/script").replace("</SCRIPT", "<\\/SCRIPT")


#: characters of the JSON data block written as ``\\uXXXX`` escapes, so that no text in the data
#: (a file name such as ``<!--<script>``) can end the block or change how the HTML parser reads it
_JSON_ESCAPES = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}


def json_block(data: Any) -> str:
    """``data`` as JSON safe inside ``<script type="application/json">``: ``<``, ``>``, ``&``, U+2028/9 escaped.

    The escapes are JSON's own (``\\u003c``), so ``JSON.parse`` of the block's ``textContent``
    gives back exactly the data.

    Examples
    --------
    >>> json_block({"name": "<!--<script>&"})
    '{"name":"\\\\u003c!--\\\\u003cscript\\\\u003e\\\\u0026"}'
    """
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)  # ensure_ascii: U+2028/9 already escaped
    for c, esc in _JSON_ESCAPES.items():
        text = text.replace(c, esc)
    return text


def _csp(scripts: list[str]) -> str:
    """The Content-Security-Policy of a page: only its own inline scripts (by SHA-256) may run.

    No network access at all (``default-src 'none'``), images only from ``data:``/``blob:`` URLs
    (the texture atlas), inline styles (the side panel's layout; they cannot run code), no
    ``<base>``, no form submission.
    """
    hashes = " ".join(f"'sha256-{base64.b64encode(hashlib.sha256(js.encode('utf-8')).digest()).decode()}'"
                      for js in scripts)
    return (f"default-src 'none'; script-src {hashes}; style-src 'unsafe-inline'; img-src data: blob:; "
            "base-uri 'none'; form-action 'none'")


def build_page(bundle: Any, *, scan: ScanMesh | None = None, model_dir: str | Path | None = None,
               title: str | None = None) -> str:
    """The viewer page for a bundle, as one HTML string (no external resources).

    Parameters
    ----------
    bundle : ModelBundle
    scan : ScanMesh or Scan, optional
        Scan to overlay (default: ``bundle.meta['scan_path']`` when it names a file inside ``model_dir``).
    model_dir : path, optional
        The bundle's folder (relative scan paths, ``expressions.npz``).
    title : str, optional

    Returns
    -------
    str
    """
    data = page_data(bundle, scan=scan, model_dir=model_dir, title=title)
    return html_page(data, title=data["title"], script="viewer.js", overlay='<div id="colorbar"></div>',
                     hint="drag: rotate · right-drag: pan · wheel: zoom")


def html_page(data: dict[str, Any], *, title: str, script: str, hint: str, overlay: str = "") -> str:
    """One self-contained page: the 3-D view and side panel, ``data`` as JSON, three.js and ``script`` inlined.

    Parameters
    ----------
    data : dict
        The page's data block (``<script id="anatoface-data">``), JSON-serialisable, no NaN.
    title : str
        Window title (escaped here).
    script : str
        File name in ``static/`` of the page's own script (``viewer.js``, ``picker.js``).
    hint : str
        The usage line at the view's lower right.
    overlay : str, optional
        Extra HTML inside the view (e.g. the colour bar).

    Returns
    -------
    str
    """
    payload = json_block(data)
    scripts = [f"\n{_script_safe(_static(name))}\n" for name in ("three.iife.min.js", "common.js", script)]
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<meta http-equiv=\"Content-Security-Policy\" content=\"{_csp(scripts)}\">\n"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
        f"<title>{_html.escape(title)} · anatoface</title>\n"
        f"<style>\n{_static('viewer.css')}\n</style>\n</head>\n<body>\n"
        f"<div id=\"app\"><div id=\"view\"><canvas id=\"canvas\"></canvas>{overlay}"
        f"<div id=\"hint\">{_html.escape(hint)}</div></div>"
        "<aside id=\"panel\"></aside></div>\n"
        f"<script type=\"application/json\" id=\"anatoface-data\">{payload}</script>\n"
        + "".join(f"<script>{js}</script>\n" for js in scripts) +
        "</body>\n</html>\n"
    )


def write_page(model_dir: str | Path, out: str | Path | None = None, *, scan: ScanMesh | None = None,
               title: str | None = None, bundle: ModelBundle | None = None) -> Path:
    """Write the viewer page of the model in ``model_dir`` (atomically).

    Parameters
    ----------
    model_dir : path
        Folder with ``model.npz`` (or the ``.npz`` file itself).
    out : path, optional
        Output HTML file (default ``model_dir/view.html``).
    scan : ScanMesh or Scan, optional
    title : str, optional
        Defaults to ``meta['name']``, else the folder name.
    bundle : ModelBundle, optional
        The model of ``model_dir`` already in memory, as :meth:`ModelBundle.load` would read it back
        (:func:`anatoface.outputs.write_model_dir` passes the bundle it has just saved there); read
        from ``model_dir`` when None.

    Returns
    -------
    Path
        The written page.

    Raises
    ------
    InputError
        No readable model bundle at ``model_dir``.
    """
    model_dir = Path(model_dir)
    if not model_dir.exists():
        raise InputError(f"model folder not found: {model_dir}")
    if bundle is None:
        bundle = ModelBundle.load(model_dir)
    folder = model_dir if model_dir.is_dir() else model_dir.parent
    out = Path(out) if out is not None else folder / "view.html"
    meta = bundle.meta or {}
    title = title or str(meta.get("name") or folder.resolve().name)
    text = build_page(bundle, scan=scan, model_dir=folder, title=title)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    log.info("wrote %s (%.1f MB)", out, out.stat().st_size / 1e6)
    return out
