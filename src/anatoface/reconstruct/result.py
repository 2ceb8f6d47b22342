"""The result of a reconstruction."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model import ModelBundle
from ..params import FlatParams
from .measure import FitReport


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """Result of :func:`anatoface.reconstruct`.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
        Fitted skin in the scan frame, prototype vertex order.
    faces : (F, 3) int64
        Prototype skin triangles.
    status : (V,) int8
        1 data-attached, 0 interpolated (followed the elastic skin only).
    transform : (4, 4) float64
        Similarity prototype → scan frame.
    prototype_vertices : (V, 3) float64, mm
        The similarity-aligned prototype skin (before the landmark warp and the fit).
    landmark_names : tuple of str
        Landmarks used, in order.
    landmarks_scan : (K, 3) float64, mm
        The scan landmarks the fit used: as given, or moved onto the scan surface where they lay
        within ``AlignParams.snap_landmarks_mm`` of it (``report["alignment"]["landmarks_snapped_mm"]``).
    landmarks_model : (K, 3) float64, mm
        Fitted skin's landmark vertices.
    stages : dict
        Per stage: ``{"iterations": int, "seconds": float, ...}``.
    report : dict
        :meth:`FitReport.to_dict` of :attr:`fit_report`: ``scan_to_model_mm`` (median, rms, p95, n
        over the overlap), ``landmark_residuals_mm`` (per name), ``coverage``, ``converged``,
        ``stages_at_cap``, ``seconds``, ...
    params : FlatParams
        Every parameter the fit used, flat (the bundle's ``meta['params']``; ``params.grouped()`` by stage).
    layers : dict
        Extra layers added by later pipeline steps (skull, muscles).
    fit_report : FitReport or None
        The report as a dataclass.
    prototype : Prototype or None
        The prototype the fit used (its skin's UVs and ICT indices go into the bundle).
    """

    vertices: np.ndarray
    faces: np.ndarray
    status: np.ndarray
    transform: np.ndarray
    prototype_vertices: np.ndarray
    landmark_names: tuple[str, ...]
    landmarks_scan: np.ndarray
    landmarks_model: np.ndarray
    stages: dict
    report: dict
    params: FlatParams
    layers: dict = field(default_factory=dict)
    fit_report: FitReport | None = None
    prototype: Any = None

    def to_bundle(self, *, meta: Mapping[str, Any] | None = None):
        """The result as a :class:`anatoface.model.ModelBundle` (:meth:`ModelBundle.from_reconstruction`)."""
        return ModelBundle.from_reconstruction(self, meta=meta)
