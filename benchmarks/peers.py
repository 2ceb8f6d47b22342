"""Fitting methods compared by ``bench_fit.py``, behind one signature.

Every method maps the same template (the prototype skin, in its own frame) and the
same scan landmarks to fitted template vertices in the scan frame::

    fit(scan: dict, template: (V, 3), faces: (F, 3), lm_index: (K,), lm_scan: (K, 3),
        **options) -> (fitted (V, 3) float64 mm, info dict)

``scan`` holds ``points`` (N, 3) mm, ``normals`` (N, 3), ``faces`` (M, 3).

Methods
-------
rigid     similarity from the landmarks only (Umeyama 1991), the baseline.
anatoface ``anatoface.reconstruct`` (MSD skin fit, this project).
anatoface_visible  the same, given only the landmarks within 5 mm of a scan point.
anatoface_exact_lm the same fit given the *true* landmark positions (``bench_fit.py``'s worker
          passes them): a diagnostic of how much of the error the landmark noise causes.
anatoface_true_rest the same fit from the subject's true skin as its template, landmark warp off (a
          diagnostic: what the fit costs once the tangential layout is right).
anatoface_identity the same fit with the identity prior on (``identity_modes=100``: the rest shape is
          the ICT identity modes' best explanation of the scan, then the landmark warp).
anatoface_verlet the same fit integrated with the paper's explicit Verlet–leapfrog integrator
          (``integrator="verlet"``) instead of the default implicit (projective-dynamics) solver.
anatoface_cloud the same fit given the scan's points only (no triangles, no normals): the point-cloud
          path (PCA normals, no hole-rim rejection).
anatoface_lmref the same fit after each landmark was moved along the scan by matching the prototype's
          patch around it (:func:`refine_landmarks`): tried as a cure for the landmark noise and not
          adopted (README).
meshmonk  MeshMonk ``pyramid_register`` (White et al. 2019), on the landmark-aligned template.
meshmonk_tuned  the same with MeshMonk's usual flags (scan boundary and template head/neck
          vertices flagged 0), MeshMonk defaults otherwise.
trimesh   ``trimesh.registration.nricp_amberg`` (Amberg et al. 2007), with the landmarks
          as ``source_landmarks`` / ``target_positions``.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)


def umeyama(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity ``(s, R, t)`` with ``target ≈ s R source + t`` (:func:`anatoface.align.umeyama`)."""
    from anatoface.align import umeyama as _u

    tr = _u(source, target, scale=True)
    return tr.scale, tr.rotation, tr.translation


def _aligned(template, lm_index, lm_scan):
    s, r, t = umeyama(template[lm_index], lm_scan)
    return s * template @ r.T + t


def fit_rigid(scan, template, faces, lm_index, lm_scan, **_):
    """Landmark similarity alignment only."""
    return _aligned(template, lm_index, lm_scan), {}


def fit_anatoface(scan, template, faces, lm_index, lm_scan, *, landmark_names=None, visible_only_mm=None,
                  template_skin=None, detect="off", **options):
    """``anatoface.reconstruct`` on the scan (points, normals, faces) and named landmarks.

    Skin layer only (``adapt_layers=False``: the muscle and skull adaptation that follows
    is not part of this comparison). ``options`` are :class:`anatoface.params.FlatParams` fields.
    ``visible_only_mm``: pass only the landmarks within this distance of a scan point (the
    ones an annotator could place on this scan); the others are left out. ``template_skin``: the
    fit's template (``reconstruct(template=...)``) instead of the prototype. ``detect``: ``reconstruct``'s (with
    landmarks, ``'on'`` complements them by the scan's own detection).
    """
    import anatoface

    reconstruct = getattr(anatoface, "reconstruct", None)
    if reconstruct is None:
        from anatoface.reconstruct import reconstruct
    landmarks = dict(zip(landmark_names, np.asarray(lm_scan, dtype=np.float64), strict=True))
    info = {}
    if visible_only_mm is not None:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(scan["points"]).query(np.asarray(lm_scan), workers=-1)
        landmarks = {n: p for (n, p), dd in zip(landmarks.items(), d, strict=True) if dd <= visible_only_mm}
        info["landmarks_left_out"] = [n for n, dd in zip(landmark_names, d, strict=True) if dd > visible_only_mm]
    v, out = _reconstruct_skin(scan, landmarks, options, reconstruct, template=template_skin, detect=detect)
    return v, {**info, **out}


def _reconstruct_skin(scan, landmarks, options, reconstruct=None, template=None, detect="off"):
    """``reconstruct`` (skin layer only) with ``options`` (flat parameter names); fitted vertices and the report/stages."""
    if reconstruct is None:
        from anatoface.reconstruct import reconstruct
    kw = {} if template is None else {"template": np.asarray(template, dtype=np.float64)}
    if detect != "off":
        kw["detect"] = detect
    if options:
        from anatoface.params import ReconstructParams

        kw["params"] = ReconstructParams.from_flat(options)
    rec = reconstruct(_anatoface_scan(scan), landmarks, adapt_layers=False, **kw)
    info = {name: _jsonable(getattr(rec, name)) for name in ("report", "stages") if hasattr(rec, name)}
    return _fitted_vertices(rec), info


def _anatoface_scan(scan):
    """The scan as ``anatoface.reconstruct`` takes it: an object with vertices, faces, normals."""
    from types import SimpleNamespace

    return SimpleNamespace(vertices=scan["points"], faces=scan["faces"], normals=scan["normals"])


def _fitted_vertices(rec) -> np.ndarray:
    for name in ("skin_vertices", "vertices", "fitted"):
        if hasattr(rec, name):
            return np.asarray(getattr(rec, name), dtype=np.float64)
    if hasattr(rec, "skin"):
        return np.asarray(rec.skin.vertices, dtype=np.float64)
    if hasattr(rec, "bundle"):
        return np.asarray(rec.bundle.skin_vertices, dtype=np.float64)
    raise AttributeError(f"cannot find fitted vertices on {type(rec).__name__}")


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist() if x.size <= 64 else f"array{x.shape}"
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    if hasattr(x, "__dataclass_fields__"):
        return {k: _jsonable(getattr(x, k)) for k in x.__dataclass_fields__}
    return repr(x)


def _template_normals(v, f):
    from anatoface.mesh import vertex_normals

    return vertex_normals(v, f)


def fit_meshmonk(scan, template, faces, lm_index, lm_scan, *, flag_scan_boundary=False,
                 flag_template_face_only=False, **options):
    """MeshMonk pyramid registration of the landmark-aligned template onto the scan.

    ``options`` are ``pyramid_register`` keyword arguments (MeshMonk defaults otherwise:
    90 iterations over 3 pyramid layers, ``transform_sigma`` 3, inlier kappa 12, symmetric
    correspondences with 3 neighbours). Tuning switches (MeshMonk's usual practice):
    ``flag_scan_boundary`` gives the scan's boundary vertices flag 0 (they attract nothing),
    ``flag_template_face_only`` gives the template's head and neck vertices flag 0.
    """
    import meshmonk

    meshmonk.set_log_level("error")
    start = _aligned(template, lm_index, lm_scan)
    fflags = np.ones(len(start), dtype=np.float32)
    tflags = np.ones(len(scan["points"]), dtype=np.float32)
    if flag_scan_boundary:
        from anatoface.mesh import boundary_vertices

        tflags[boundary_vertices(scan["faces"], len(tflags))] = 0
    if flag_template_face_only:
        from anatoface.prototype import load_prototype

        fflags[~load_prototype().skin.face_region] = 0
    ff = np.empty((len(start), 6), dtype=np.float32)
    ff[:, :3] = start
    ff[:, 3:] = _template_normals(start, faces)
    tf = np.empty((len(scan["points"]), 6), dtype=np.float32)
    tf[:, :3] = scan["points"]
    tf[:, 3:] = scan["normals"]
    res = meshmonk.pyramid_register(
        floating_features=ff, target_features=tf,
        floating_faces=np.asarray(faces, dtype=np.int32),
        target_faces=np.asarray(scan["faces"], dtype=np.int32),
        floating_flags=fflags, target_flags=tflags,
        **options)
    return np.asarray(res.aligned_vertices, dtype=np.float64), {
        "per_layer_iterations": list(res.per_layer_iterations)}


def fit_trimesh(scan, template, faces, lm_index, lm_scan, **options):
    """``trimesh.registration.nricp_amberg`` of the landmark-aligned template onto the scan mesh.

    ``options`` are ``nricp_amberg`` keyword arguments (trimesh defaults otherwise: four
    steps of decreasing stiffness and landmark weight, ≤ 10 iterations each, closest points
    on the target faces, ``distance_threshold`` 0.1 in the normalised frame).
    """
    import trimesh
    from trimesh.registration import nricp_amberg

    start = _aligned(template, lm_index, lm_scan)
    src = trimesh.Trimesh(start, faces, process=False)
    tgt = trimesh.Trimesh(scan["points"], scan["faces"], process=False)
    out = nricp_amberg(src, tgt, source_landmarks=np.asarray(lm_index), target_positions=lm_scan, **options)
    return np.asarray(out, dtype=np.float64), {}


def fit_anatoface_detect(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface given the landmarks complemented by the scan's own detection (``reconstruct(detect='on')``,
    :mod:`anatoface.reconstruct.complement`, ADR 027), as ``anatoface reconstruct -l --detect`` does: on a scan
    without texture or colours the detector sees its shaded geometry (``'auto'``, the default, leaves the given
    points alone there); where it finds no face, the given landmarks alone
    (``info['report']['detection']['status']`` says which). The time includes the detection."""
    from anatoface.errors import DetectionError

    try:
        return fit_anatoface(scan, template, faces, lm_index, lm_scan, detect="on", **options)
    except DetectionError:  # no face: the given landmarks alone, as 'auto' would fit them
        return fit_anatoface(scan, template, faces, lm_index, lm_scan, **options)


def fit_anatoface_visible(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface given only the landmarks within 5 mm of a scan point."""
    return fit_anatoface(scan, template, faces, lm_index, lm_scan, visible_only_mm=5.0, **options)


def fit_anatoface_identity(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface with the identity prior (:mod:`anatoface.identity`) over all 100 ICT identity modes."""
    return fit_anatoface(scan, template, faces, lm_index, lm_scan, **{"identity_modes": 100, **options})


def fit_anatoface_verlet(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface with the paper's explicit Verlet–leapfrog integrator (the default is the implicit solver)."""
    return fit_anatoface(scan, template, faces, lm_index, lm_scan, **{"integrator": "verlet", **options})


def fit_anatoface_cloud(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface given the scan as a bare point cloud: no triangles, no normals (estimated, unoriented)."""
    cloud = {"points": scan["points"], "normals": None, "faces": None}
    return fit_anatoface(cloud, template, faces, lm_index, lm_scan, **options)


#: the scanner frame ``anatoface_no_landmarks_turned`` writes the scans in: z up, facing −y, half a metre
#: from the origin (prototype y → z, prototype z → −y)
SCANNER_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
SCANNER_OFFSET = np.array([120.0, -340.0, 610.0])


def fit_anatoface_no_landmarks(scan, template, faces, lm_index, lm_scan, *, turned=False, cloud=False,
                               landmark_names=None, **options):
    """anatoface given no landmarks at all: the pose search and ICP align the prototype.

    ``lm_index``, ``lm_scan`` and ``landmark_names`` are ignored. ``turned``: the scan is first
    written in a scanner's frame (:data:`SCANNER_ROTATION`, :data:`SCANNER_OFFSET`) and the fit
    mapped back, so the pose search has to find the pose. ``cloud``: the scan is given as a bare
    point cloud (no triangles, no normals; anatoface estimates unoriented ones).
    """
    pts = np.asarray(scan["points"], dtype=np.float64)
    nrm = None if scan.get("normals") is None or cloud else np.asarray(scan["normals"], dtype=np.float64)
    if turned:
        pts = pts @ SCANNER_ROTATION.T + SCANNER_OFFSET
        nrm = None if nrm is None else nrm @ SCANNER_ROTATION.T
    tri = None if cloud else scan["faces"]
    v, info = _reconstruct_skin({"points": pts, "normals": nrm, "faces": tri}, None, options)
    if turned:
        v = (v - SCANNER_OFFSET) @ SCANNER_ROTATION
    return v, info


def fit_anatoface_no_landmarks_turned(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface without landmarks on the scan written in a scanner's frame (z up, facing −y, offset)."""
    return fit_anatoface_no_landmarks(scan, template, faces, lm_index, lm_scan, turned=True, **options)


def fit_anatoface_no_landmarks_cloud_turned(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface without landmarks on a bare point cloud (no triangles, no normals) in a scanner's frame."""
    return fit_anatoface_no_landmarks(scan, template, faces, lm_index, lm_scan, turned=True, cloud=True, **options)


def fit_anatoface_true_rest(scan, template, faces, lm_index, lm_scan, *, true_skin, **options):
    """A diagnostic, not a method: anatoface fitted from the subject's *true* skin as its template.

    ``reconstruct(template=true_skin)`` with the landmark warp off: the fit starts from, and its
    elastic forces hold, the true tangential layout, aligned to the scan like any template (landmark
    similarity, then ICP); what is left is what that alignment, the data and landmark forces, the
    integrator and the scan's noise cost. ``bench_fit.py``'s worker passes ``true_skin``.
    """
    return fit_anatoface(scan, template, faces, lm_index, lm_scan, template_skin=true_skin,
                         **{"landmark_warp": False, **options})


def fit_anatoface_cohort(scan, template, faces, lm_index, lm_scan, *, template_skin, **options):
    """anatoface fitted from a cohort's mean face: ``template_skin`` (a ``.npy`` path or an array) is the
    mean of the cohort's first anatoface fits (``bench_simpop.py`` computes it), the groupwise refit
    ``anatoface batch --template`` makes."""
    skin = np.load(template_skin) if isinstance(template_skin, str) else template_skin
    return fit_anatoface(scan, template, faces, lm_index, lm_scan, template_skin=skin, **options)


def refine_landmarks(scan, template, faces, lm_index, lm_scan, *, radius_mm: float = 6.0, prior_mm: float = 1.7,
                     iterations: int = 10) -> np.ndarray:
    """Landmarks moved onto the scan and along it by matching the template's patch around each one.

    Each landmark is first snapped onto the scan's tangent plane (``anatoface.reconstruct.snap_landmarks``,
    3 mm, as the fit does). Then the template's vertices within ``radius_mm`` of its landmark vertex,
    placed by the landmark similarity and shifted so that the landmark vertex sits on the given
    landmark, are matched to the scan by a translation ``t`` alone: point-to-plane residuals to the
    closest scan points (within 6 mm, normals within 60°, no hole-rim points, Huber 1 mm) taken
    together as one observation of variance 0.25 mm² (their mean: the patch's shape differs from
    the subject's as a whole, so its residuals are not independent), and a Gaussian prior of
    ``prior_mm`` per coordinate on ``t``, the landmark noise. Where at least 10 pairs remain, the
    landmark becomes the given one + ``t``.

    Returns
    -------
    (K, 3) float64, mm
    """
    from anatoface.mesh import vertex_normals
    from anatoface.reconstruct import snap_landmarks
    from anatoface.skin.correspond import ScanIndex

    index = ScanIndex.build(scan["points"], scan["faces"], scan["normals"])
    lm = np.asarray(lm_scan, dtype=np.float64)
    s, r, t0 = umeyama(template[lm_index], lm)
    placed = s * template @ r.T + t0
    normals = vertex_normals(template, faces) @ r.T
    out, _ = snap_landmarks(index, lm, 3.0)
    for k, q in enumerate(lm_index):
        near = np.flatnonzero(np.linalg.norm(template - template[q], axis=1) < radius_mm)
        patch = placed[near] + (lm[k] - placed[q])
        t = np.zeros(3)
        pairs = 0
        for _ in range(iterations):
            x = patch + t
            d, j = index.tree.query(x, distance_upper_bound=6.0, workers=-1)
            ok = np.isfinite(d)
            jj = np.where(ok, j, 0)
            n = index.normals[jj]
            ok &= (np.einsum("ij,ij->i", n, normals[near]) > 0.5) & ~index.boundary[jj]
            pairs = int(ok.sum())
            if pairs < 10:
                break
            n = n[ok]
            res = np.einsum("ij,ij->i", x[ok] - index.points[jj[ok]], n)
            w = 1.0 / np.maximum(np.abs(res), 1.0)  # Huber, 1 mm
            var = 0.25 * pairs
            step = -np.linalg.solve((n * w[:, None]).T @ n / var + np.eye(3) / prior_mm ** 2,
                                    (n * (w * res)[:, None]).sum(0) / var + t / prior_mm ** 2)
            t = t + step
            if np.linalg.norm(step) < 1e-3:
                break
        if pairs >= 10:
            out[k] = lm[k] + t
    return out


def fit_anatoface_lmref(scan, template, faces, lm_index, lm_scan, **options):
    """anatoface given the landmarks :func:`refine_landmarks` moved (a diagnostic of landmark refinement)."""
    refined = refine_landmarks(scan, template, faces, lm_index, lm_scan)
    v, info = fit_anatoface(scan, template, faces, lm_index, refined, **options)
    info["landmarks_moved_mm"] = np.linalg.norm(refined - np.asarray(lm_scan), axis=1).round(3).tolist()
    return v, info


def fit_meshmonk_tuned(scan, template, faces, lm_index, lm_scan, **options):
    """MeshMonk pyramid with the usual flags: scan boundary and template head/neck flagged 0."""
    return fit_meshmonk(scan, template, faces, lm_index, lm_scan, flag_scan_boundary=True,
                        flag_template_face_only=True, **options)


METHODS = {
    "rigid": fit_rigid,
    "anatoface": fit_anatoface,
    "anatoface_visible": fit_anatoface_visible,
    "anatoface_detect": fit_anatoface_detect,
    "anatoface_exact_lm": fit_anatoface,  # the worker passes the true landmark positions
    "anatoface_true_rest": fit_anatoface_true_rest,  # the worker passes the true skin
    "anatoface_identity": fit_anatoface_identity,
    "anatoface_cohort": fit_anatoface_cohort,
    "anatoface_verlet": fit_anatoface_verlet,
    "anatoface_cloud": fit_anatoface_cloud,
    "anatoface_lmref": fit_anatoface_lmref,
    "anatoface_no_landmarks": fit_anatoface_no_landmarks,
    "anatoface_no_landmarks_turned": fit_anatoface_no_landmarks_turned,
    "anatoface_no_landmarks_cloud_turned": fit_anatoface_no_landmarks_cloud_turned,
    "meshmonk": fit_meshmonk,
    "meshmonk_tuned": fit_meshmonk_tuned,
    "trimesh": fit_trimesh,
}
