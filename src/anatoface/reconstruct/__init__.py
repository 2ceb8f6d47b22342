"""The reconstruction: scan + landmarks → the fitted prototype skin, and its muscle and skull layers.

The stages, each a function of its own module taking its own parameters
(:mod:`anatoface.params`) and returning a frozen dataclass:

=================  ====================================  ==========================
stage              function                              result
=================  ====================================  ==========================
landmarks          :func:`.scan.landmark_set`            :class:`LandmarkSet`
alignment          :func:`.align.align`                  :class:`Alignment`
rest shape         :func:`.rest_shape.rest_shape`        :class:`RestShape`
skin fit           :func:`anatoface.skin.fit_skin`       :class:`anatoface.skin.FitResult`
finish             :func:`.finish.relax`, :func:`.finish.finish`  :class:`Finished`
measure            :func:`.measure.measure`              :class:`FitReport`
layers             :func:`.layers.adapt_layers`          dict of layers
=================  ====================================  ==========================

:func:`reconstruct` runs them (:mod:`.runner`), timed by one :class:`StageTimer`. The package
itself is callable (``anatoface.reconstruct(scan, landmarks)``), as the function was before it.

References
----------
Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based human face reconstruction
using multi-layer deformation. WSCG 2005.
"""

from __future__ import annotations

import sys
import types

from .. import params as _params
from ..params import (
    AlignParams,
    CorrespondenceParams,
    FinishParams,
    FitParams,
    FlatParams,
    ReconstructParams,
    RestShapeParams,
)
from .align import Alignment, align
from .finish import Finished, biharmonic_fill, finish, relax
from .measure import FitReport, measure
from .rest_shape import RestShape, rest_shape
from .result import Reconstruction
from .runner import fit, reconstruct
from .scan import ContourSet, LandmarkSet, ScanIndexes, contour_set, landmark_set, snap_landmarks
from .template import validate_template
from .timer import StageTimer


class _CallableModule(types.ModuleType):
    """``anatoface.reconstruct`` is this package and, called, :func:`reconstruct`."""

    def __call__(self, *args, **kwargs) -> Reconstruction:
        return reconstruct(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule


def __getattr__(name: str):
    if name == "SpringParams":  # FitParams under its former name, ADR 011 (the warning comes from anatoface.params)
        return _params.SpringParams
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["AlignParams", "Alignment", "ContourSet", "CorrespondenceParams", "FinishParams", "Finished", "FitParams", "FitReport", "FlatParams",
           "LandmarkSet", "Reconstruction", "ReconstructParams", "RestShape", "RestShapeParams", "ScanIndexes",
           "StageTimer", "align", "biharmonic_fill", "contour_set", "finish", "fit", "landmark_set", "measure",
           "reconstruct", "relax", "rest_shape", "snap_landmarks", "validate_template"]
