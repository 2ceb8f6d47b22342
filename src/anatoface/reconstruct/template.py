"""A fit template: a skin in the prototype's topology checked and moved onto the prototype."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..align import umeyama
from ..errors import InputError
from ..params import ReconstructParams, RestShapeParams
from ..prototype import load_prototype

#: a template further than this from the prototype (RMS over the skin, mm, after a similarity
#: alignment) is taken for another mesh in the same vertex count; the fit benchmark's 12 ICT identities lie
#: 3.5–6.1 mm from it
TEMPLATE_MAX_RMS_MM = 25.0
#: template size (centroid size) relative to the prototype's outside which it is taken for other units
TEMPLATE_SIZE_RANGE = (0.5, 2.0)


def validate_template(vertices: Any, params: ReconstructParams | RestShapeParams | None = None, *,
                      prototype=None) -> dict:
    """Check a fit template as :func:`anatoface.reconstruct` does; how far it lies from the prototype.

    Parameters
    ----------
    vertices : (V, 3) array_like, mm
    params : ReconstructParams or RestShapeParams, optional
        The fit's parameters, or its rest shape's (the identity prior does not combine with a template).
    prototype : Prototype, optional
        Default :func:`anatoface.prototype.load_prototype`.

    Returns
    -------
    dict
        ``rms_from_prototype_mm`` (after a similarity alignment), ``size_to_prototype``,
        ``max_from_prototype_mm`` (after a rigid one): ``report['template']`` of the fit.

    Raises
    ------
    InputError
        Wrong shape, NaN, other units, not a face in the prototype's vertex order.
    """
    if prototype is None:
        prototype = load_prototype()
    rest = params.rest_shape if isinstance(params, ReconstructParams) else params
    return dict(template_prototype(prototype, vertices, rest if rest is not None else RestShapeParams())[1])


def template_prototype(proto, vertices: Any, params: RestShapeParams) -> tuple[Any, dict]:
    """``proto`` with the template's skin (moved rigidly onto the prototype's) and ``report['template']``.

    Raises
    ------
    InputError
        As :func:`validate_template`.
    """
    ref = proto.skin.vertices
    try:
        t = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("template: not an array of vertex positions") from None
    if t.shape != ref.shape:
        raise InputError(f"template: should have the prototype's {len(ref)} vertices, in its order (shape "
                         f"{ref.shape}), shape is {t.shape}")
    if not np.isfinite(t).all():
        raise InputError(f"template: {int((~np.isfinite(t).all(axis=1)).sum())} vertices are NaN or infinite")
    if params.identity_modes > 0:
        raise InputError("template: the identity prior (identity_modes) models faces from the prototype's own "
                         "shape and does not combine with a template; set identity_modes = 0")
    size = float(np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean()) / np.sqrt(((ref - ref.mean(0)) ** 2).sum(1).mean()))
    if not TEMPLATE_SIZE_RANGE[0] < size < TEMPLATE_SIZE_RANGE[1]:
        raise InputError(f"template: {size:.3g} times the prototype's size; it should be in mm")
    rigid = umeyama(t, ref, scale=False)
    tp = rigid.apply(t)
    sim = umeyama(tp, ref, scale=True)
    rms = float(np.sqrt(np.mean(np.sum((sim.apply(tp) - ref) ** 2, axis=1))))
    if rms > TEMPLATE_MAX_RMS_MM:
        raise InputError(f"template: {rms:.0f} mm RMS from the prototype after alignment; it should be a face in "
                         "the prototype's topology and vertex order (an anatoface skin)")
    info = {"rms_from_prototype_mm": rms, "size_to_prototype": size,
            "max_from_prototype_mm": float(np.linalg.norm(tp - ref, axis=1).max())}
    return proto.with_template(tp), info
