"""Skin-fitting benchmark: anatoface vs MeshMonk vs trimesh on virtual scans with ground truth.

Cases: random ICT identities (some with an expression), each scanned by the virtual
range scanner (:mod:`anatoface.synth.scanner`, 640×480, VIVID-900-like wide lens at
600 mm, noise 0.1–0.3 mm along the ray, grazing dropout 70–80°, 4 random holes) from
one view (front) and from three views (front, ±45° yaw, concatenated). Landmarks: the
true positions of the 23 prototype landmarks plus Gaussian noise (default σ = 1 mm per
coordinate). Every method gets the same template (the prototype skin, 11,248 vertices)
and the same landmarks, and returns the template's vertices in the scan frame.

Metrics per case and method
---------------------------
correspondence error
    ``|fitted_i - true_i|`` over the *observed* face-region vertices: face-region
    prototype vertices (ICT 0–9408) whose true position lies within ``--observed-mm``
    (default 1.5 mm) of a scan point that the scanner took from the skin.
    Mean / median / 95th percentile, mm; also the mean of its component along the true
    surface normal and of the part along the surface (tangential sliding), printed per run.
scan-to-model distance
    Distance from skin scan points (a fixed random subset of ≤ 100k) to the fitted
    surface, over the overlap: points whose nearest fitted vertex is within 10 mm and
    whose closest fitted point is not on the fitted mesh's boundary. Median, mm.
wall time
    Of the fitting call only, in a fresh subprocess per (case, method), with the
    template, the scan and the method's modules loaded beforehand.
flipped triangles
    Face-region triangles whose fitted normal points away from their normal in the
    prototype (similarity-aligned to the subject): the fold-overs a fit made, over holes and
    unobserved parts too. Counted against the prototype, not the true skin, because the ICT
    identity modes fold a few tiny triangles of the truth itself (mouth corners, eyelids).
error by landmark distance
    Mean correspondence error of the observed vertices binned by the distance from their
    prototype position to the nearest landmark (0–10, 10–20, 20–30, 30–50, ≥ 50 mm):
    where the landmarks fix the tangential layout and where only the surface shape does.
face above the jaw, neck below it
    The same errors split by the plane through gonion_R, gonion_L and gnathion, the
    mandible's lower border (:func:`anatoface.prototype.regions.below_mandible`): mean and
    95th percentile on each side, and the neck's share of the vertices and of each case's
    errors above its 95th percentile. The targets are judged on the whole region above.
error map
    ``--error-map FILE.npz``: each method's per-vertex errors summed over the cases that
    observed the vertex; ``benchmarks/error_map.py FILE.npz -o map.png`` draws their means
    on the prototype.
peak memory
    Peak RSS of that subprocess during the fit (``VmHWM`` after resetting it through
    ``/proc/self/clear_refs`` just before the call), and its growth over the RSS at the
    start of the call (includes C++ allocations, which tracemalloc would miss).

Method ``anatoface_exact_lm`` is the anatoface fit given the true landmark positions (no
noise): not a peer, a measure of what the landmark noise costs. Method ``anatoface_identity`` is
the anatoface fit with its identity prior on (``identity_modes=100``); the subjects here are drawn
from those same modes, so on this benchmark it is fitted with the model that made the data (its
honest test is ``bench_simpop.py``). Method ``anatoface_true_rest``
is the anatoface fit from the subject's true skin as its template (``reconstruct(template=...)``,
in place of the prototype, landmark warp off): not a method either, a measure of what is left
once the tangential layout is right.

Usage::

    ANATOFACE_DATA=../shared/data python benchmarks/bench_fit.py            # 8 cases
    python benchmarks/bench_fit.py --quick --methods rigid,anatoface         # 2 cases
    python benchmarks/bench_fit.py --methods anatoface --out - --error-map /tmp/e.npz   # + per-vertex map
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import _commit, load_average  # noqa: E402

ALL_METHODS = ("rigid", "anatoface", "anatoface_visible", "anatoface_exact_lm", "anatoface_true_rest",
               "anatoface_identity", "anatoface_verlet", "anatoface_cloud", "anatoface_lmref",
               "anatoface_no_landmarks", "anatoface_no_landmarks_turned", "anatoface_no_landmarks_cloud_turned",
               "meshmonk", "meshmonk_tuned", "trimesh")
#: methods given the true landmark positions instead of the noisy ones (a diagnostic, not a peer)
EXACT_LANDMARKS = ("anatoface_exact_lm",)
#: diagnostics given the subject's true skin (``anatoface_true_rest``: as the fit's template)
TRUE_SKIN = ("anatoface_true_rest",)
#: bands of the distance from a vertex to its nearest landmark (prototype rest frame, mm)
LANDMARK_BANDS = (0.0, 10.0, 20.0, 30.0, 50.0, np.inf)
#: expression per subject (cycled): neutral, smile, neutral, open jaw with raised brows
EXPRESSIONS = (
    {},
    {"mouthSmile_L": 0.6, "mouthSmile_R": 0.6, "cheekSquint_L": 0.3, "cheekSquint_R": 0.3},
    {},
    {"jawOpen": 0.35, "browInnerUp_L": 0.5, "browInnerUp_R": 0.5},
)
SCAN = dict(resolution=(640, 480), fov_deg=31.0, distance_mm=600.0, noise_mm=(0.1, 0.3),
            grazing_dropout_deg=(70.0, 80.0), holes=4, hole_radius_mm=(3.0, 10.0))
#: ``--scanner ideal``: a diagnostic, not a scanner: five views (yaw 0, ±45°, ±90°) without noise,
#: dropout or holes, so the scan covers the whole face and neck exactly and only the tangential layout
#: (where along the surface each vertex goes) is left to the method
IDEAL_SCAN = dict(resolution=(640, 480), fov_deg=31.0, distance_mm=600.0, noise_mm=0.0,
                  grazing_dropout_deg=None, holes=0, hole_radius_mm=(3.0, 10.0))
IDEAL_YAWS = (-90.0, -45.0, 0.0, 45.0, 90.0)


# --------------------------------------------------------------------------- cases

def make_case(k: int, *, seed: int, landmark_noise_mm: float, scanner: str = "vivid") -> dict:
    """Case ``k``: subject ``k // 2`` (with its expression), 1 view if ``k`` is even, else 3.

    ``scanner="ideal"``: the same subjects and landmarks, scanned by :data:`IDEAL_SCAN` from
    :data:`IDEAL_YAWS` (even and odd ``k`` then differ only in the scan's sampling).
    """
    from anatoface.prototype import LANDMARK_NAMES, load_prototype
    from anatoface.synth import ict_subject, scan_mesh

    proto = load_prototype()
    subj_i, views = k // 2, (1 if k % 2 == 0 else 3)
    expr = EXPRESSIONS[subj_i % len(EXPRESSIONS)]
    subject = ict_subject(np.random.default_rng([seed, subj_i]), expression=expr)
    rng = np.random.default_rng([seed, subj_i, views])
    t0 = time.perf_counter()
    if scanner == "ideal":
        scan = scan_mesh(subject.vertices, subject.faces, views=[y + 9.0 * (k % 2) for y in IDEAL_YAWS], rng=rng,
                         **IDEAL_SCAN)
    else:
        scan = scan_mesh(subject.vertices, subject.faces, views=views, rng=rng, **SCAN)
    scan_s = time.perf_counter() - t0
    names = list(LANDMARK_NAMES)
    lm_index = np.array([proto.landmarks[n] for n in names])
    lm_true = subject.skin_vertices[lm_index]
    lm = lm_true + landmark_noise_mm * rng.standard_normal(lm_true.shape)
    return dict(
        name=f"s{subj_i}{'+expr' if expr else ''}-{'ideal' + 'ab'[k % 2] if scanner == 'ideal' else f'{views}v'}",
        subject=subj_i, views=views,
        expression=expr, points=scan.points, normals=scan.normals, faces=scan.faces,
        skin_point=subject.skin_faces[scan.source_face], lm=lm, lm_index=lm_index, lm_names=names,
        skin_true=subject.skin_vertices.copy(), scan_seconds=scan_s)


def _save_case(case: dict, path: Path) -> None:
    np.savez(path, points=case["points"], normals=case["normals"], faces=case["faces"],
             lm=case["lm"], lm_true=case["skin_true"][case["lm_index"]], lm_index=case["lm_index"],
             skin_true=case["skin_true"],
             lm_names=np.array(case["lm_names"]))


# --------------------------------------------------------------------------- worker

def _status_mb(field: str) -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return float(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return None


def _reset_peak() -> bool:
    """Reset the kernel's peak-RSS mark (Linux ≥ 4.0: write 5 to /proc/self/clear_refs)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _rss_mb() -> float:
    """Current RSS (MB) — or the lifetime peak where /proc is unavailable."""
    cur = _status_mb("VmRSS")
    if cur is not None:
        return cur
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _peak_mb() -> float:
    """Peak RSS (MB) since the last :func:`_reset_peak` (VmHWM), else the lifetime peak."""
    hwm = _status_mb("VmHWM")
    if hwm is not None:
        return hwm
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _worker(method: str, case_path: str, out_path: str, options_json: str) -> None:
    import gc

    import peers

    from anatoface.prototype import load_prototype

    options = json.loads(options_json)
    d = np.load(case_path)
    scan = {"points": d["points"].astype(np.float64), "normals": d["normals"].astype(np.float64),
            "faces": d["faces"].astype(np.int64)}
    proto = load_prototype()
    skin = proto.skin
    template, faces = skin.vertices, skin.faces
    _ = skin.edges, skin.adjacency, skin.boundary  # template preprocessing is not timed
    if method.startswith("anatoface"):
        _ = proto.coarse, proto.coarse_nearest, proto.slide_level, proto.nostril_lining  # the prototype's, like the skin's above
        try:
            import anatoface.reconstruct  # noqa: F401
        except ImportError:
            pass
        if method == "anatoface_identity":  # the modes file is read once per process, like the prototype
            from anatoface.identity import identity_modes

            identity_modes()
    elif method.startswith("meshmonk"):
        import meshmonk  # noqa: F401
    elif method == "trimesh":
        import trimesh.registration  # noqa: F401
    kw = dict(options)
    if method.startswith("anatoface"):
        kw["landmark_names"] = [str(n) for n in d["lm_names"]]
    if method in TRUE_SKIN:
        kw["true_skin"] = d["skin_true"].astype(np.float64)
    gc.collect()
    _reset_peak()
    rss0 = _rss_mb()
    c0 = time.process_time()
    t0 = time.perf_counter()
    lm = d["lm_true" if method in EXACT_LANDMARKS else "lm"].astype(np.float64)
    fitted, info = peers.METHODS[method](scan, template, faces, d["lm_index"], lm, **kw)
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    rss1 = _peak_mb()
    np.savez(out_path, fitted=np.asarray(fitted, dtype=np.float64), seconds=seconds, cpu=cpu, rss0=rss0, rss1=rss1,
             info=json.dumps(info, default=str))


def run_method(method: str, case_path: Path, options: dict, timeout_s: float) -> dict:
    out = case_path.with_name(f"{case_path.stem}-{method}.npz")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--_worker", method, str(case_path), str(out),
           json.dumps(options)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=os.environ.copy())
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout_s:.0f} s"}
    if p.returncode != 0 or not out.exists():
        tail = (p.stderr or p.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"error": f"exit {p.returncode}: {tail[0][:200]}"}
    r = np.load(out)
    return {"fitted": r["fitted"], "seconds": float(r["seconds"]), "cpu": float(r["cpu"]), "rss_mb": float(r["rss1"]),
            "rss_growth_mb": float(r["rss1"] - r["rss0"]), "info": json.loads(str(r["info"]))}


# --------------------------------------------------------------------------- metrics

def _boundary_edge_flags(faces: np.ndarray) -> np.ndarray:
    """(F, 3) bool: edge opposite corner k of face f is a boundary edge."""
    e = np.stack([faces[:, [1, 2]], faces[:, [2, 0]], faces[:, [0, 1]]], axis=1)  # (F, 3, 2)
    key = np.sort(e, axis=2).reshape(-1, 2)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return (cnt[inv.ravel()] == 1).reshape(-1, 3)


def flipped_triangles(fitted: np.ndarray, reference: np.ndarray, faces: np.ndarray, region: np.ndarray) -> int:
    """Triangles of ``region`` (all three vertices in it) that the fit turned over.

    A triangle counts when its normal in ``fitted`` points away from its normal in
    ``reference`` (negative dot product): a fold-over, or a triangle squashed through its
    neighbours. A degenerate (zero-area) fitted triangle does not count.

    Parameters
    ----------
    fitted, reference : (V, 3) float64, mm
        The same mesh twice; ``reference`` in roughly the same orientation (e.g. the
        template, similarity-aligned to the fit's frame).
    faces : (F, 3) int64
    region : (V,) bool

    Returns
    -------
    int
    """
    return len(flipped_cosines(fitted, reference, faces, region))


def flipped_cosines(fitted: np.ndarray, reference: np.ndarray, faces: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Cosines between the fitted and the reference normal of the triangles :func:`flipped_triangles`
    counts, ascending, (N,): near −1 a triangle folded flat over its neighbours, near 0 one that
    stands at 90° (turned over by one reference frame and not by a slightly different one)."""
    from anatoface.mesh import normal_cosines

    cos = normal_cosines(reference, fitted, np.asarray(faces)[np.asarray(region)[faces].all(axis=1)])
    return np.sort(cos[cos < 0.0])


def pose_free_error(fitted: np.ndarray, true: np.ndarray, where: np.ndarray) -> np.ndarray:
    """Per-vertex error left once the best similarity carries the truth onto the fit, (N,) mm.

    The least-squares similarity (rotation, translation, uniform scale; Umeyama) from
    ``true[where]`` to ``fitted[where]`` is the part of the error that is the fit's global
    pose and size; what it leaves is the error in the fit's shape and layout.

    Parameters
    ----------
    fitted, true : (V, 3) float64, mm
    where : (V,) bool
        The vertices compared (at least 3, not collinear).
    """
    from anatoface.align import umeyama

    t = umeyama(true[where], fitted[where], scale=True)
    return np.linalg.norm(fitted[where] - t.apply(true[where]), axis=1)


def _prototype_in_subject_frame(case: dict) -> np.ndarray:
    """The prototype skin, similarity-aligned by its landmark vertices to the subject's true ones."""
    from anatoface.align import umeyama
    from anatoface.prototype import load_prototype

    v = load_prototype().skin.vertices
    return umeyama(v[case["lm_index"]], case["skin_true"][case["lm_index"]], scale=True).apply(v)


def evaluate(case: dict, fitted: np.ndarray, *, observed_mm: float, groups: np.ndarray,
             landmark_distance: np.ndarray | None = None, below_jaw: np.ndarray | None = None, error_map=None,
             method: str | None = None) -> dict:
    """Correspondence and scan-to-model metrics of one fit (see the module docstring).

    ``below_jaw`` ((V,) bool, :func:`anatoface.prototype.regions.below_mandible`), if given, splits
    the errors into the face above the mandible's lower border and the neck below it (``by_part``).
    ``error_map`` (an :class:`error_map.ErrorMap`), if given, also takes this fit's per-vertex
    errors over the observed vertices, under ``method``.
    """
    from anatoface.prototype import load_prototype

    skin = load_prototype().skin
    true = case["skin_true"]
    face = skin.face_region
    pts = case["points"][case["skin_point"]]
    tree = cKDTree(pts)
    d_obs, _ = tree.query(true, distance_upper_bound=observed_mm, workers=-1)
    observed = face & np.isfinite(d_obs)
    err = np.linalg.norm(fitted - true, axis=1)
    e = err[observed]
    flip_cos = flipped_cosines(fitted, _prototype_in_subject_frame(case), skin.faces, face)
    out = {"observed": int(observed.sum()), "mean": float(e.mean()), "median": float(np.median(e)),
           "p95": float(np.percentile(e, 95)), "max": float(e.max()),
           "mean_all_face": float(err[face].mean()),
           # the error left once a global similarity (the fit's pose and size) is taken out of it
           "mean_pose_free": float(pose_free_error(fitted, true, observed).mean()),
           # fold-overs the fit made anywhere in the face region, over holes and unobserved parts included:
           # triangles turned over from their orientation in the prototype (carried into the subject's frame).
           # Not against the true skin: the identity modes fold a few tiny triangles of the truth itself
           # (mouth corners, eyelids), which no fit should copy
           "flipped": len(flip_cos),
           "flipped_min_cos": float(flip_cos[0]) if len(flip_cos) else None}
    # split into the part along the true surface normal and the part sliding along the surface
    from anatoface.mesh import local_closest_points, vertex_normals

    nrm = vertex_normals(true, skin.faces)[observed]
    along = np.abs(np.einsum("ij,ij->i", fitted[observed] - true[observed], nrm))
    out["normal_mean"] = float(along.mean())
    sliding = np.sqrt(np.maximum(e ** 2 - along ** 2, 0.0))
    out["tangential_mean"] = float(sliding.mean())
    if error_map is not None:
        tang = np.zeros(len(err))
        tang[observed] = sliding
        error_map.add(method, err, tang, observed)
    # error per landmark neighbourhood (face-region vertices grouped by nearest landmark)
    out["by_group"] = {int(g): float(err[observed & (groups == g)].mean())
                       for g in np.unique(groups[observed])}
    worst = observed & (err > out["p95"])  # the case's largest 5 % of errors
    if landmark_distance is not None:
        # error against the distance to the nearest landmark: the fit's tangential layout is
        # fixed by the landmarks near them and only by the surface's shape farther away
        # [mean error, vertex count, count among the case's largest 5 % of errors (above its p95)]
        band = np.digitize(landmark_distance, LANDMARK_BANDS[1:-1])
        out["by_band"] = {int(b): [float(err[observed & (band == b)].mean()), int((observed & (band == b)).sum()),
                                   int((worst & (band == b)).sum())]
                          for b in np.unique(band[observed])}
    if below_jaw is not None:
        # [mean, p95, vertex count, count among the case's largest 5 % of errors] above / below the jaw
        out["by_part"] = {}
        for part, where in (("face", observed & ~below_jaw), ("neck", observed & below_jaw)):
            ep = err[where]
            out["by_part"][part] = ([float(ep.mean()), float(np.percentile(ep, 95)), int(where.sum()),
                                     int((worst & where).sum())] if len(ep) else [None, None, 0, 0])
    # the fitted landmark vertices against their true positions: with landmarks, how far the fit
    # carries the landmark noise; without, how good the fit's landmark vertices are as guesses
    lm_err = np.linalg.norm(fitted[case["lm_index"]] - true[case["lm_index"]], axis=1)
    out["landmark_errors"] = {str(n): float(v) for n, v in zip(case["lm_names"], lm_err, strict=True)}
    # scan-to-model over the overlap
    rng = np.random.default_rng(0)
    sub = pts if len(pts) <= 100_000 else pts[rng.choice(len(pts), 100_000, replace=False)]
    dv, _ = cKDTree(fitted).query(sub, distance_upper_bound=10.0, workers=-1)
    near = sub[np.isfinite(dv)]
    # the triangles around the 6 nearest vertices: local candidate sets keep memory bounded even when a
    # fit produced huge triangles; near the surface (the overlap, within 10 mm) this is the exact closest point
    dist, fi, bary = local_closest_points(fitted, skin.faces, near, k=6)
    on_b = (_boundary_edge_flags(skin.faces)[fi] & (bary < 1e-6)).any(axis=1)
    dd = dist[~on_b]
    out.update(s2m_median=float(np.median(dd)), s2m_rms=float(np.sqrt(np.mean(dd ** 2))),
               s2m_p95=float(np.percentile(dd, 95)), overlap=float(len(dd) / len(sub)))
    if not np.isfinite(fitted).all():
        out["nan"] = True
    return out


def landmark_groups() -> tuple[np.ndarray, list[str], np.ndarray]:
    """Nearest prototype landmark (index into LANDMARK_NAMES) of each skin vertex and its distance (mm), rest frame."""
    from anatoface.prototype import LANDMARK_NAMES, load_prototype

    proto = load_prototype()
    pos = proto.landmark_positions(LANDMARK_NAMES)
    dist, g = cKDTree(pos).query(proto.skin.vertices)
    return g, list(LANDMARK_NAMES), dist


def jaw_split() -> np.ndarray:
    """(V,) bool: the prototype skin vertices below the mandible's lower border (neck, under the chin)."""
    from anatoface.prototype import load_prototype
    from anatoface.prototype.regions import below_mandible

    proto = load_prototype()
    return below_mandible(proto.skin.vertices, proto.landmarks)


def part_table(rows: list[dict], methods: list[str]) -> list[str]:
    """Markdown lines: each method's error on the face above the jaw and on the neck below it (``by_part``)."""
    per = [(m, [r["by_part"] for r in rows if r["method"] == m and "by_part" in r]) for m in methods]
    per = [(m, pp) for m, pp in per if pp]
    if not per:
        return []
    L = ["\n## Face above the jaw and neck below it (mm, mean over cases)\n",
         "The observed face vertices split by the plane through gonion_R, gonion_L and gnathion, the mandible's "
         "lower border (`anatoface.prototype.regions.below_mandible`): above it the face, below it the neck and the "
         "underside of the chin, where no landmark lies. Share: of the observed vertices; p95 share: of each case's "
         "errors above its 95th percentile (all cases together). The targets are judged on the whole observed face "
         "region (the tables above), not on either part.\n",
         "| method | face: mean | face: p95 | neck: mean | neck: p95 | neck share | neck's p95 share |",
         "|---|---:|---:|---:|---:|---:|---:|"]

    def avg(pp: list[dict], part: str, i: int) -> str:
        v = [p[part][i] for p in pp if p[part][i] is not None]
        return f"{np.mean(v):.2f}" if v else "—"

    for m, pp in per:
        n_face, n_neck = (sum(p[k][2] for p in pp) for k in ("face", "neck"))
        w_face, w_neck = (sum(p[k][3] for p in pp) for k in ("face", "neck"))
        L.append(f"| {m} | {avg(pp, 'face', 0)} | {avg(pp, 'face', 1)} | {avg(pp, 'neck', 0)} | {avg(pp, 'neck', 1)} | "
                 f"{100 * n_neck / max(n_face + n_neck, 1):.0f} % | {100 * w_neck / max(w_face + w_neck, 1):.0f} % |")
    return L


# --------------------------------------------------------------------------- report

def _flipped_cell(r: dict) -> str:
    """A row's flipped count, with the most turned one's cosine when there are any."""
    if "flipped" not in r:
        return "—"
    c = r.get("flipped_min_cos")
    return f"{r['flipped']} (cos ≥ {c:.3f})" if r["flipped"] and c is not None else str(r["flipped"])


def _fmt(x, nd=2):
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def summarise(rows: list[dict], methods: list[str]) -> dict:
    s = {}
    for m in methods:
        ok = [r for r in rows if r["method"] == m and "error" not in r]
        if not ok:
            continue
        s[m] = {k: float(np.mean([r[k] for r in ok])) for k in
                ("mean", "median", "p95", "s2m_median", "seconds", "cpu", "rss_mb", "rss_growth_mb", "mean_all_face")}
        for k in ("normal_mean", "tangential_mean", "flipped", "mean_pose_free"):
            vals = [r[k] for r in ok if k in r]
            s[m][k] = float(np.mean(vals)) if len(vals) == len(ok) else float("nan")
        s[m]["n"] = len(ok)
        s[m]["seconds_max"] = float(np.max([r["seconds"] for r in ok]))
    return s


def _common_cases(rows: list[dict], m1: str, m2: str) -> list[str]:
    ok = lambda m: {r["case"] for r in rows if r["method"] == m and "error" not in r}  # noqa: E731
    return sorted(ok(m1) & ok(m2))


def _means(rows: list[dict], m: str, cases: list[str]) -> dict:
    rr = [r for r in rows if r["method"] == m and r["case"] in cases]
    return {k: float(np.mean([r[k] for r in rr])) for k in ("mean", "p95", "seconds", "cpu")}


def stage_table(rows: list[dict], methods: list[str]) -> list[str]:
    """Markdown lines of the per-stage time table: one row per anatoface method (in ``methods`` order)
    that recorded stages, its wall seconds and iterations per stage averaged over its cases; the
    columns are the stages in the order they first appear (methods may run different stages: a
    landmark-free fit runs two fits: the first one's stages, ``first-…``, make a row of their own, before the
    method's). Empty when no row has stages."""
    per: dict[str, list[dict]] = {}
    for r in rows:
        st = r.get("info", {}).get("stages") if isinstance(r.get("info"), dict) and "error" not in r else None
        if r["method"].startswith("anatoface") and isinstance(st, dict):
            # a landmark-free fit runs twice: its first fit's stages ("first-…") get a row of their own
            first = {nm[len("first-"):]: v for nm, v in st.items() if nm.startswith("first-")}
            if first:
                per.setdefault(f"{r['method']}, first fit", []).append(first)
            per.setdefault(r["method"], []).append({nm: v for nm, v in st.items() if not nm.startswith("first-")})
    rank = {m: i for i, m in enumerate(methods)}
    order = sorted(per, key=lambda m: (rank.get(m.split(", ")[0], len(rank)), not m.endswith("first fit")))
    if not order:
        return []
    names: list[str] = []
    for m in order:
        for st in per[m]:
            names.extend(nm for nm in st if nm not in names)
    L = ["\n## anatoface time per stage (wall s, mean over cases; iterations)\n",
         "| method | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for m in order:
        cells = []
        for nm in names:
            got = [st[nm] for st in per[m] if isinstance(st.get(nm), dict)]
            sec = [g.get("seconds", np.nan) for g in got]
            it = [g.get("iterations", 0) for g in got]
            cells.append(f"{np.mean(sec):.2f} ({np.mean(it):.0f})" if sec else "—")
        L.append(f"| {m} | " + " | ".join(cells) + " |")
    return L


def render(cases: list[dict], rows: list[dict], methods: list[str], args, group_names, meta) -> str:
    L = []
    L.append("# Skin-fitting benchmark (virtual range scans with ground truth)\n")
    L.append(f"Command: `{meta['command']}`  ")
    load = (f"1-min load average {meta['load'][0]:.1f} at the start and {meta['load'][1]:.1f} at the end, on "
            "2 cores, the benchmark's own processes included"
            if meta.get("load") else "merged runs: their conditions are in the notes")
    commit = f"; commit {meta['commit']}" if meta.get("commit") else ""
    L.append(f"Machine: {meta['machine']}; {meta['date']}{commit}; {load}. Wall times are noisy when other jobs share "
             "the machine; CPU times are the steadier comparison.  ")
    if meta.get("limits"):
        L.append("Slow peers ran on the first cases only: " +
                 ", ".join(f"{m} on {n}" for m, n in meta["limits"].items()) + ".  ")
    opts = json.loads(args.options)
    if opts:
        L.append(f"Method options: `{json.dumps(opts)}` (otherwise each method's defaults).  ")
    if args.scanner == "ideal":
        L.append(f"Scanner: **ideal** (a diagnostic): {IDEAL_SCAN['resolution'][0]}×{IDEAL_SCAN['resolution'][1]} px, "
                 f"fov {IDEAL_SCAN['fov_deg']}°, {IDEAL_SCAN['distance_mm']:.0f} mm, no noise, no grazing dropout, "
                 f"no holes; five views at yaw {', '.join(f'{y:g}' for y in IDEAL_YAWS)}° (case a) or 9° further "
                 "(case b), concatenated: the whole face and neck, exactly.  ")
    else:
        L.append(f"Scanner: {SCAN['resolution'][0]}×{SCAN['resolution'][1]} px, fov {SCAN['fov_deg']}°, "
                 f"{SCAN['distance_mm']:.0f} mm, noise {SCAN['noise_mm']} mm along the ray, grazing dropout "
                 f"{SCAN['grazing_dropout_deg']}°, {SCAN['holes']} holes of r {SCAN['hole_radius_mm']} mm; "
                 f"views: 1 = front, 3 = front and ±45° yaw (concatenated).  ")
    L.append(f"Landmarks: 23 true positions + N(0, {args.landmark_noise} mm) per coordinate. Observed vertex: "
             f"face-region vertex within {args.observed_mm} mm of a skin scan point. Correspondence errors in "
             "mm over the observed face vertices; s2m = median scan-to-model distance over the overlap (mm); "
             "time = wall time of the fit call (s); CPU = its process CPU time, all threads (s); mem = subprocess peak RSS during the fit (MB) / its growth over the RSS before the fit.\n")
    L.append("## Cases\n")
    from anatoface.prototype import load_prototype

    skin = load_prototype().skin
    L.append("`true skin flipped`: triangles of the true skin itself turned over against the prototype, by the "
             "`flipped` count below (the ICT identity modes and expression shapes fold a few tiny triangles, in neutral faces too).\n")
    L.append("| case | expression | scan points | triangles | observed face vertices | true skin flipped | "
             "scan time (s) |")
    L.append("|---|---|---:|---:|---:|---:|---:|")
    for c in cases:
        obs = next((r["observed"] for r in rows if r["case"] == c["name"] and "observed" in r), None)
        expr = ", ".join(f"{k} {v}" for k, v in c["expression"].items()) or "neutral"
        true_flips = flipped_triangles(c["skin_true"], _prototype_in_subject_frame(c), skin.faces, skin.face_region)
        L.append(f"| {c['name']} | {expr} | {len(c['points']):,} | {len(c['faces']):,} | "
                 f"{obs if obs is not None else '—'} | {true_flips} | {c['scan_seconds']:.1f} |")
    L.append("\n## Per case\n")
    L.append("| case | method | mean | median | p95 | max | mean (all face) | flipped | s2m | time (s) | CPU (s) | "
             "mem (MB) |")
    L.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        if "error" in r:
            L.append(f"| {r['case']} | {r['method']} | failed: {r['error']} | | | | | | | | | |")
            continue
        L.append(f"| {r['case']} | {r['method']} | {_fmt(r['mean'])} | {_fmt(r['median'])} | {_fmt(r['p95'])} | "
                 f"{_fmt(r['max'], 1)} | {_fmt(r['mean_all_face'])} | {_flipped_cell(r)} | "
                 f"{_fmt(r['s2m_median'], 3)} | "
                 f"{_fmt(r['seconds'], 1)} | {_fmt(r['cpu'], 1)} | {r['rss_mb']:.0f} / {r['rss_growth_mb']:.0f} |")
    s = summarise(rows, methods)
    L.append("\n## Summary (mean over cases)\n")
    L.append("normal / tangential: mean of the error's component along the true surface normal / of its part "
             "along the surface (sliding). flipped: face-region triangles the fit turned over (its normal points "
             "away from the triangle's normal in the prototype): fold-overs, over holes and unobserved parts "
             "too, mean per case (per case: the count, and the cosine of the most turned one: near 0 a "
             "triangle at 90°, near −1 a fold). pose-free: the mean error left once the least-squares similarity from the "
             "true to the fitted observed vertices (the fit's global pose and size) is taken out.\n")
    L.append("| method | cases | mean | median | p95 | pose-free mean | normal / tangential | flipped | s2m | time (s) | "
             "max time (s) | CPU (s) | mem (MB) |")
    L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for m, v in s.items():
        L.append(f"| {m} | {v['n']} | {_fmt(v['mean'])} | {_fmt(v['median'])} | {_fmt(v['p95'])} | "
                 f"{_fmt(v['mean_pose_free'])} | "
                 f"{_fmt(v['normal_mean'])} / {_fmt(v['tangential_mean'])} | {_fmt(v['flipped'], 1)} | "
                 f"{_fmt(v['s2m_median'], 3)} | {_fmt(v['seconds'], 1)} | {_fmt(v['seconds_max'], 1)} | "
                 f"{_fmt(v['cpu'], 1)} | {v['rss_mb']:.0f} / {v['rss_growth_mb']:.0f} |")
    peers_ = ("rigid", "meshmonk", "meshmonk_tuned", "trimesh")
    for prim in ("anatoface", "anatoface_visible"):
        if prim not in s:
            continue
        L.append(f"\n## Ratios ({prim} vs peer, on the cases both completed; error ratio < 1 and "
                 "speed-up > 1 favour anatoface)\n")
        L.append("| peer | cases | mean-error ratio | p95 ratio | speed-up, wall (peer / anatoface) | "
                 "speed-up, CPU |")
        L.append("|---|---:|---:|---:|---:|---:|")
        common = {}
        for m in peers_:
            if m not in s:
                continue
            cs = _common_cases(rows, prim, m)
            if not cs:
                continue
            a_, p_ = _means(rows, prim, cs), _means(rows, m, cs)
            common[m] = (a_, p_)
            speed = ("— | —" if m == "rigid" else
                     f"{p_['seconds'] / a_['seconds']:.1f}× | {p_['cpu'] / a_['cpu']:.1f}×")
            L.append(f"| {m} | {len(cs)} | {a_['mean'] / p_['mean']:.2f} | {a_['p95'] / p_['p95']:.2f} | {speed} |")
        a = s[prim]
        if args.scanner == "ideal":
            continue  # a diagnostic: the targets are for the scanner's scans
        L.append(f"\n## Targets (issue 3), {prim}\n")
        L.append("| target | measured (worst case / mean over cases) | met |")
        L.append("|---|---|---|")
        ar = [r for r in rows if r["method"] == prim and "error" not in r]
        failed = [r["case"] for r in rows if r["method"] == prim and "error" in r]
        worst = lambda k, ar=ar: max(r[k] for r in ar)  # noqa: E731
        if failed:
            L.append(f"| completes every case | failed on {', '.join(failed)} | no |")
        L.append(f"| mean correspondence error ≤ 1.0 mm | {worst('mean'):.2f} / {a['mean']:.2f} | "
                 f"{'yes' if worst('mean') <= 1.0 else 'no'} |")
        L.append(f"| p95 ≤ 2.5 mm | {worst('p95'):.2f} / {a['p95']:.2f} | {'yes' if worst('p95') <= 2.5 else 'no'} |")
        L.append(f"| median scan-to-model ≤ 0.2 mm | {worst('s2m_median'):.3f} / {a['s2m_median']:.3f} | "
                 f"{'yes' if worst('s2m_median') <= 0.2 else 'no'} |")
        L.append(f"| ≤ 3 s per scan (2 cores) | wall {worst('seconds'):.1f} / {a['seconds']:.1f}; "
                 f"CPU {worst('cpu'):.1f} / {a['cpu']:.1f} | {'yes' if worst('seconds') <= 3.0 else 'no'} |")
        for m, (a_, p_) in common.items():
            if m == "rigid":
                continue
            L.append(f"| more accurate than {m} (common cases) | mean {a_['mean']:.2f} vs {p_['mean']:.2f}, "
                     f"p95 {a_['p95']:.2f} vs {p_['p95']:.2f} | {'yes' if a_['mean'] < p_['mean'] else 'no'} |")
        for m in ("meshmonk", "meshmonk_tuned"):
            if m in common:
                a_, p_ = common[m]
                sp, sc = p_["seconds"] / a_["seconds"], p_["cpu"] / a_["cpu"]
                L.append(f"| ≥ 5× faster than MeshMonk pyramid ({m}) | wall {sp:.1f}×, CPU {sc:.1f}× | "
                         f"{'yes' if min(sp, sc) >= 5 else 'no'} |")
    L.extend(stage_table(rows, methods))
    L.append("\n## Where the error is (mean error per landmark neighbourhood, mm, mean over cases)\n")
    L.append("Face-region vertices grouped by their nearest prototype landmark (rest frame); worst 8 per method.\n")
    L.append("| method | worst neighbourhoods |")
    L.append("|---|---|")
    for m in s:
        acc: dict[int, list[float]] = {}
        for r in rows:
            if r["method"] == m and "error" not in r:
                for g, v in r["by_group"].items():
                    acc.setdefault(int(g), []).append(v)
        worst8 = sorted(((np.mean(v), g) for g, v in acc.items()), reverse=True)[:8]
        L.append(f"| {m} | " + ", ".join(f"{group_names[g]} {v:.2f}" for v, g in worst8) + " |")
    # merged JSON rows have string keys
    band_rows = [(m, [{int(k): val for k, val in r["by_band"].items()} for r in rows
                      if r["method"] == m and "by_band" in r]) for m in s]
    band_rows = [(m, bb) for m, bb in band_rows if bb]
    if band_rows:
        edges = LANDMARK_BANDS
        heads = [f"{edges[b]:.0f}–{edges[b + 1]:.0f} mm" if np.isfinite(edges[b + 1]) else f"≥ {edges[b]:.0f} mm"
                 for b in range(len(edges) - 1)]
        L.append("\n## Error by distance to the nearest landmark (mean error, mm, mean over cases)\n")
        L.append("Observed face vertices binned by the distance from their prototype (rest) position to the nearest "
                 "of the 23 landmarks; the share of the observed vertices in each band is in brackets.\n")
        L.append("| method | " + " | ".join(heads) + " |")
        L.append("|---|" + "---:|" * len(heads))
        for m, bb in band_rows:
            total = sum(val[1] for v in bb for val in v.values())
            cells = []
            for b in range(len(heads)):
                e = [v[b][0] for v in bb if b in v]
                n = sum(v[b][1] for v in bb if b in v)
                cells.append(f"{np.mean(e):.2f} ({100 * n / total:.0f} %)" if e else "—")
            L.append(f"| {m} | " + " | ".join(cells) + " |")
        worst_rows = []
        for m, bb in band_rows:
            if any(len(val) < 3 for v in bb for val in v.values()):
                continue  # rows merged from runs before this column existed
            total = sum(val[2] for v in bb for val in v.values())
            worst_rows.append(f"| {m} | " + " | ".join(
                f"{100 * sum(v[b][2] for v in bb if b in v) / max(total, 1):.0f} %" for b in range(len(heads))) + " |")
        if worst_rows:
            L.append("\nWhere the largest errors lie: of each case's observed vertices with an error above that "
                     "case's 95th percentile, the share in each band (all cases together).\n")
            L.append("| method | " + " | ".join(heads) + " |")
            L.append("|---|" + "---:|" * len(heads))
            L.extend(worst_rows)
    L.extend(part_table(rows, list(s)))
    lm_rows = [(m, [r["landmark_errors"] for r in rows if r["method"] == m and "landmark_errors" in r]) for m in s]
    lm_rows = [(m, ll) for m, ll in lm_rows if ll]
    if lm_rows:
        names = list(lm_rows[0][1][0])
        noisy = [float(np.linalg.norm(c["lm"] - c["skin_true"][c["lm_index"]], axis=1).mean()) for c in cases]
        L.append("\n## Landmark vertices (distance of the fitted landmark vertex to its true position, mm, mean "
                 "over cases)\n")
        L.append(f"With landmarks this is how much of their noise the fit keeps (the noisy landmarks themselves lie "
                 f"{np.mean(noisy):.2f} mm from the truth on average); without, how well the fit finds them, e.g. as "
                 "the first guesses of `anatoface landmarks --guess`.\n")
        L.append("| method | mean | median | max | worst 5 |")
        L.append("|---|---:|---:|---:|---|")
        for m, ll in lm_rows:
            per = {n: float(np.mean([d[n] for d in ll if n in d])) for n in names}
            allv = [v for d in ll for v in d.values()]
            worst5 = sorted(per.items(), key=lambda t: -t[1])[:5]
            L.append(f"| {m} | {np.mean(allv):.2f} | {np.median(allv):.2f} | {np.max(allv):.1f} | "
                     + ", ".join(f"{n} {v:.1f}" for n, v in worst5) + " |")
    if meta.get("notes"):
        L.append("\n## Notes\n")
        L.extend(meta["notes"])
    return "\n".join(L) + "\n"


# --------------------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--_worker":
        _worker(*argv[1:5])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=8, help="number of cases (subject k//2, 1 view if k even else 3)")
    ap.add_argument("--quick", action="store_true", help="2 cases (one 1-view, one 3-view)")
    ap.add_argument("--methods", default=",".join(ALL_METHODS), help=f"comma list of {ALL_METHODS}")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--landmark-noise", type=float, default=1.0, help="landmark noise σ per coordinate, mm")
    ap.add_argument("--scanner", choices=("vivid", "ideal"), default="vivid",
                    help="vivid: the VIVID-900-like virtual scanner (default); ideal: a diagnostic, five noise-free "
                         "views without holes or dropout (only the tangential layout is left to the methods)")
    ap.add_argument("--observed-mm", type=float, default=1.5)
    ap.add_argument("--timeout", type=float, default=1200.0, help="seconds per (case, method)")
    ap.add_argument("--options", default="{}",
                    help='JSON {method: {kwarg: value}} passed to the methods, e.g. \'{"meshmonk": {"num_iterations": 60}}\'')
    ap.add_argument("--out", default=None, help="markdown results ('-' for none; default results_fit_idle.md, or "
                                                "results_fit_ideal.md with --scanner ideal)")
    ap.add_argument("--limit", action="append", default=[], metavar="METHOD=N",
                    help="run METHOD on the first N cases only (slow peers), e.g. --limit trimesh=2")
    ap.add_argument("--merge", action="append", default=[], metavar="JSON",
                    help="add the rows of an earlier run (its --json file; same --cases/--seed) to the report")
    ap.add_argument("--json", default=None, help="also write the raw rows as JSON to this path")
    ap.add_argument("--note", action="append", default=[], help="free-text note line for the results file")
    ap.add_argument("--error-map", default=None, metavar="NPZ",
                    help="also write each method's per-vertex errors summed over the cases (draw them with "
                         "benchmarks/error_map.py)")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip() and m.strip() != "none"]
    bad = sorted(set(methods) - set(ALL_METHODS))
    if bad:
        ap.error(f"unknown methods {bad}; choose from {ALL_METHODS}")
    if args.out is None:
        args.out = str(HERE / ("results_fit_ideal.md" if args.scanner == "ideal" else "results_fit_idle.md"))
    for opt, path in (("--out", args.out), ("--json", args.json), ("--error-map", args.error_map)):
        if path and path != "-" and not Path(path).resolve().parent.is_dir():
            ap.error(f"{opt} {path}: its folder does not exist (the results are written at the end of the run)")
    n_cases = 2 if args.quick else args.cases
    options = json.loads(args.options)
    limits = {}
    for item in args.limit:
        m, _, n = item.partition("=")
        if m not in ALL_METHODS or not n.isdigit():
            ap.error(f"--limit wants METHOD=N with METHOD in {ALL_METHODS}, got {item!r}")
        limits[m] = int(n)
    load_start = load_average()
    commit = _commit()  # at the start: the code the workers run
    os.environ.setdefault("ANATOFACE_DATA", str(HERE.parent.parent / "shared" / "data"))

    groups, group_names, lm_dist = landmark_groups()
    below_jaw = jaw_split()
    emap = None
    if args.error_map:
        from error_map import ErrorMap

        from anatoface.prototype import load_prototype

        emap = ErrorMap(len(load_prototype().skin.vertices))
    cases, rows = [], []
    with tempfile.TemporaryDirectory(prefix="bench_fit_") as tmp:
        for k in range(n_cases):
            case = make_case(k, seed=args.seed, landmark_noise_mm=args.landmark_noise, scanner=args.scanner)
            cases.append(case)
            path = Path(tmp) / f"case{k}.npz"
            _save_case(case, path)
            print(f"{case['name']}: {len(case['points']):,} points, {len(case['faces']):,} triangles "
                  f"(scan {case['scan_seconds']:.1f} s)", flush=True)
            for m in methods:
                if k >= limits.get(m, n_cases):
                    continue
                r = run_method(m, path, options.get(m, {}), args.timeout)
                row = {"case": case["name"], "method": m}
                if "error" in r:
                    row["error"] = r["error"]
                    print(f"  {m:10s} FAILED {r['error']}", flush=True)
                else:
                    row.update(evaluate(case, r["fitted"], observed_mm=args.observed_mm, groups=groups,
                                        landmark_distance=lm_dist, below_jaw=below_jaw, error_map=emap,
                                        method=m))
                    row.update(seconds=r["seconds"], cpu=r["cpu"], rss_mb=r["rss_mb"], rss_growth_mb=r["rss_growth_mb"],
                               info=r["info"])
                    print(f"  {m:10s} mean {row['mean']:.2f} (normal {row['normal_mean']:.2f}, tangential "
                          f"{row['tangential_mean']:.2f})  median {row['median']:.2f}  p95 {row['p95']:.2f}  "
                          f"s2m {row['s2m_median']:.3f}  {row['seconds']:.1f} s  {row['rss_mb']:.0f} MB", flush=True)
                rows.append(row)
    for path in args.merge:
        have = {(r["case"], r["method"]) for r in rows}
        names = {c["name"] for c in cases}
        for r in json.loads(Path(path).read_text()):
            if r["case"] in names and (r["case"], r["method"]) not in have:
                rows.append(r)
                if r["method"] not in methods:
                    methods.append(r["method"])
    order = {c["name"]: i for i, c in enumerate(cases)}
    methods = [m for m in ALL_METHODS if m in methods]
    rows.sort(key=lambda r: (order[r["case"]], methods.index(r["method"])))
    s = summarise(rows, methods)
    print("\nsummary (mean over cases)")
    for m, v in s.items():
        print(f"  {m:10s} mean {v['mean']:.2f}  median {v['median']:.2f}  p95 {v['p95']:.2f}  "
              f"s2m {v['s2m_median']:.3f}  {v['seconds']:.1f} s")
    if "anatoface" in s:
        for m in ("meshmonk", "meshmonk_tuned", "trimesh", "rigid"):
            if m in s:
                print(f"  anatoface/{m}: error ratio {s['anatoface']['mean'] / s[m]['mean']:.2f}, "
                      f"speed-up {s[m]['seconds'] / s['anatoface']['seconds']:.1f}x")
    if args.out != "-":
        meta = {"command": "ANATOFACE_DATA=../shared/data python benchmarks/bench_fit.py " + shlex.join(argv),
                "machine": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
                           f"Python {platform.python_version()}, numpy {np.__version__}",
                "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                "commit": commit,
                "load": None if args.merge else
                (load_start, load_average()),
                "limits": limits,
                "notes": [f"- {n}" for n in args.note]}
        text = render(cases, rows, methods, args, group_names, meta)
        out = Path(args.out)
        tmp_out = out.with_suffix(out.suffix + ".tmp")
        tmp_out.write_text(text)
        os.replace(tmp_out, out)
        print(f"wrote {out}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=str))
    if emap is not None:
        if args.merge:
            print("note: the error map holds this run's fits only, not the --merge rows")
        emap.save(args.error_map)
        print(f"wrote {args.error_map} (draw it: python benchmarks/error_map.py {args.error_map} -o error_map.png)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
