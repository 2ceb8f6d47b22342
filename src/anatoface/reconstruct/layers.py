"""The layer stage: the muscle and skull layers adapted to the fitted skin."""

from __future__ import annotations

import logging

import numpy as np

from ..align import Similarity
from ..errors import AnatofaceError
from ..muscles import MuscleSet
from ..muscles.adapt import adapt_model
from .timer import StageTimer

log = logging.getLogger(__name__)


def adapt_layers(proto, fitted: np.ndarray, T: Similarity, timer: StageTimer) -> dict:
    """Adapt the muscle and skull layers to the fitted skin (:func:`anatoface.muscles.adapt.adapt_model`).

    The adaptation works in the prototype frame: the fitted skin is mapped back with
    ``T⁻¹``; the adapted skull and muscle layer are returned in the scan frame, like the
    skin (``MuscleSet.transformed`` applies the similarity to points, directions and lengths).
    Stage ``layers`` (recorded when the adaptation did not fail, which is a warning).
    """
    timer.start("layers")
    try:
        # the skull's clearance is held, and checked, in the scan's millimetres
        layers = adapt_model(proto, T.inverse().apply(fitted), scale=float(T.scale)).as_dict()
    except AnatofaceError as exc:
        log.warning("layer adaptation skipped: %s", exc)
        layers = {}
    _warn_if_skull_short(layers.get("skull_check"))
    if layers.get("skull_vertices") is not None:
        layers["skull_vertices"] = T.apply(layers["skull_vertices"])
    if layers.get("muscles") is not None:
        # every layer of the bundle lives in the scan frame, like the fitted skin
        layers["muscles"] = MuscleSet.from_dict(layers["muscles"]).transformed(T.matrix).to_dict()
    if layers:
        timer.stop("layers", shown=True)
    elif timer.progress is not None:
        timer.progress("layers", 1, 1, {})
    return layers


def _warn_if_skull_short(check: dict | None) -> None:
    """Log a warning when the adapted skull misses its clearance (``report.json``'s ``skull``)."""
    if not check or check.get("ok", True):
        return
    log.warning("the adapted skull comes within %.2f mm of the skin (%d skull vertices under %.1f mm, %d outside "
                "the skin, %d depth rays shorter or leaving through the bone, %d stretched triangles); see "
                "report.json 'skull'", check["clearance_mm"]["min"] or 0.0, check["below_min"],
                check["min_clearance_mm"], check["outside"], check["rays_below_min"] + check["rays_leaving"],
                check["stretched_triangles"])
