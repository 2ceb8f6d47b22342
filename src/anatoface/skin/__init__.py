"""Skin-layer fitting: the prototype skin as a mass-spring-damper system pulled onto a scan.

Model/State/Integrator split: :mod:`.model` holds the fixed topology, rest lengths
and masses; :mod:`.forces` the elastic, data and feature forces (sparse, vectorised);
:mod:`.correspond` the scan index and correspondence search with rejection;
:mod:`.integrate` the explicit Verlet–leapfrog integrator and the implicit
(quasi-static, projective-dynamics) solver; :mod:`.fit` the schedule
(coarse-to-fine, stiffness schedule, convergence), which reads :class:`FitParams`
(defined with the other stages' parameters in :mod:`anatoface.params`);
:mod:`.slide` the tangential relaxation after the schedule (point-to-plane data with
the skin free to slide, solved over a coarse basis).

References
----------
Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based human face reconstruction
using multi-layer deformation. WSCG 2005, section 3.
"""

from .correspond import ScanIndex
from .fit import FitParams, FitResult, StageReport, fit_skin
from .model import SkinModel

__all__ = ["FitParams", "FitResult", "ScanIndex", "SkinModel", "StageReport", "fit_skin"]
