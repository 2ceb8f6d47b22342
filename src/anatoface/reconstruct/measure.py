"""The measuring stage: how well the fitted skin meets the scan, as a :class:`FitReport`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..mesh import MeshClosestPoint
from ..pairs import nearest_within
from ..params import CorrespondenceParams
from ..skin.correspond import ScanIndex


@dataclass(frozen=True, eq=False)
class FitReport:
    """What a reconstruction measured; :meth:`to_dict` is ``report.json`` (less its ``meta``).

    Attributes
    ----------
    scan_to_model_mm : dict
        ``median``, ``rms``, ``p95`` (mm, None without overlap), ``n`` and ``overlap_fraction`` of
        the distances from a sample of scan points to the fitted surface, over the overlap.
    landmark_residuals_mm : dict of str to float
        Per landmark, fitted landmark vertex to scan landmark, mm.
    landmark_residual_mean_mm : float or None
    coverage : dict
        Share of skin vertices with data: ``skin`` (all), ``face`` (the face region).
    n_scan_points : int
    contours : dict or None
        Per contour constraint (:func:`contour_residuals`): ``points`` and ``across_mm``, the mean
        distance of its scan points across the fitted skin's contour (None without contours).
    alignment : dict
        ``scale`` and the alignment's figures (:class:`anatoface.reconstruct.align.Alignment`).
    converged : bool
        The last fit stage converged before its iteration cap.
    stages_at_cap : list of str
    stages : dict
        Per stage: ``iterations``, ``seconds`` and its figures.
    seconds : float
    folds : dict or None
        ``unfolded_triangles``, ``flipped_triangles``.
    template : dict or None
        How far the fit's template lies from the prototype.
    tissue_depth : dict or None
        Soft-tissue depth statistics of the adapted layers.
    skull : dict or None
        How the adapted skull lies under the skin (:class:`anatoface.muscles.clearance.SkullCheck`):
        ``ok``, clearance of the skull vertices under the skin, vertices below the minimum or
        outside the skin, depth rays leaving through the bone, stretched triangles.
    landmark_sources : dict or None
        Per prototype landmark ``{"source": 'given' | 'detected' | 'guessed', "confidence": float or
        None}`` (:func:`anatoface.reconstruct.scan.landmark_sources`); None for a landmark-free fit
        that did not try detection.
    detection : dict or None
        The detect stage's record (:func:`anatoface.detect.landmarks_for_fit`): ``status``
        (``'detected'`` or ``'fell_back'``), ``reason``, and for a detection its points,
        confidences, source and time, and ``lip_point_residuals_mm`` (per iBUG-68 lip point the fit
        took, ``ibug_NN``: as ``landmark_residuals_mm``, which lists the prototype's landmarks only);
        None when detection was not tried.
    """

    scan_to_model_mm: dict
    landmark_residuals_mm: dict
    landmark_residual_mean_mm: float | None
    coverage: dict
    n_scan_points: int
    contours: dict | None = None
    alignment: dict = dataclasses.field(default_factory=dict)
    converged: bool = True
    stages_at_cap: list = dataclasses.field(default_factory=list)
    stages: dict = dataclasses.field(default_factory=dict)
    seconds: float = 0.0
    folds: dict | None = None
    template: dict | None = None
    tissue_depth: dict | None = None
    skull: dict | None = None
    landmark_sources: dict | None = None
    detection: dict | None = None

    def replace(self, **changes: Any) -> FitReport:
        """A copy with some entries changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The report as ``report.json`` writes it (keys in that file's order; absent parts left out)."""
        out = {"scan_to_model_mm": self.scan_to_model_mm, "landmark_residuals_mm": self.landmark_residuals_mm,
               "landmark_residual_mean_mm": self.landmark_residual_mean_mm, "coverage": self.coverage,
               "n_scan_points": self.n_scan_points}
        if self.contours is not None:
            out["contours"] = self.contours
        if self.folds is not None:
            out.update(self.folds)
        out["alignment"] = self.alignment
        if self.template is not None:
            out["template"] = self.template
        out.update(converged=self.converged, stages_at_cap=self.stages_at_cap)
        if self.tissue_depth is not None:
            out["tissue_depth"] = self.tissue_depth
        if self.skull is not None:
            out["skull"] = self.skull
        out.update(stages=self.stages, seconds=self.seconds)
        if self.landmark_sources is not None:
            out["landmark_sources"] = self.landmark_sources
        if self.detection is not None:
            out["detection"] = self.detection
        return out


def measure(index: ScanIndex, x: np.ndarray, skin, status: np.ndarray, names, pts, lm_idx,
            params: CorrespondenceParams, rng: np.random.Generator, **parts: Any) -> FitReport:
    """The fit's distances to the scan, landmark residuals and coverage; ``parts``: the other fields.

    Parameters
    ----------
    index : ScanIndex
        Every scan point.
    x : (V, 3) float64, mm
        The fitted skin.
    skin : Skin
        Its faces, boundary and face region.
    status : (V,) int8
    names : tuple of str
    pts : (K, 3) float64, mm
        The scan landmarks.
    lm_idx : (K,) int64
        Their skin vertices.
    params : CorrespondenceParams
        ``scan_samples``, and its distance limit: the overlap.
    rng : Generator
    """
    return FitReport(**scan_measures(index, x, skin, status, names, pts, lm_idx, params, rng), **parts)


def contour_residuals(contours, model, x: np.ndarray) -> dict | None:
    """How far each contour's scan points stay across the fitted skin's contour (None without contours).

    Parameters
    ----------
    contours : Contours or None
        The full level's contour constraints (:attr:`anatoface.reconstruct.rest_shape.RestShape.contours`).
    model : SkinModel
        The full level (its vertex normals at ``x``).
    x : (V, 3) float64, mm
        The fitted skin.

    Returns
    -------
    dict of str to dict or None
        Per contour: ``points`` (int) and ``across_mm`` (float, mm).
    """
    if contours is None:
        return None
    across = np.abs(contours.residual_mm(x, model.normals(x)))
    own = contours.point_contour
    return {nm: {"points": int((own == k).sum()), "across_mm": float(across[own == k].mean())}
            for k, nm in enumerate(contours.names)}


def scan_measures(index: ScanIndex, x: np.ndarray, skin, status: np.ndarray, names, pts, lm_idx,
                  params: CorrespondenceParams, rng: np.random.Generator) -> dict:
    """The measured entries of :class:`FitReport` as a dict (see :func:`measure`)."""
    m = len(index.points)
    pick = rng.choice(m, size=min(m, max(params.scan_samples, 20000)), replace=False)
    q = index.points[pick]
    # exact closest points: the one ring of the nearest vertex can miss the closest face. A sparse
    # sample of points on the surface: the per-point search beats the voxel clusters
    # the overlap: scan points closer to the skin than the correspondences' distance limit
    d, face = nearest_within(MeshClosestPoint(x, skin.faces), q, params, k=24, per_point=True)
    onb = skin.boundary[skin.faces[face]].any(axis=1)
    overlap = np.isfinite(d) & ~onb
    if index.boundary is not None:
        overlap &= ~index.boundary[pick]
    dd = d[overlap]
    s2m = {"median": float(np.median(dd)) if len(dd) else None,
           "rms": float(np.sqrt(np.mean(dd ** 2))) if len(dd) else None,
           "p95": float(np.percentile(dd, 95)) if len(dd) else None,
           "n": int(len(dd)), "overlap_fraction": float(overlap.mean())}
    lres = {nm: float(np.linalg.norm(x[i] - p)) for nm, i, p in zip(names, lm_idx, pts, strict=True)}
    return {
        "scan_to_model_mm": s2m,
        "landmark_residuals_mm": lres,
        "landmark_residual_mean_mm": float(np.mean(list(lres.values()))) if lres else None,
        "coverage": {"skin": float(status.mean()), "face": float(status[skin.face_region].mean())},
        "n_scan_points": int(m),
    }
