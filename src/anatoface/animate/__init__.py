"""Muscle-driven expression animation: activations, the FACS table, presets, poses, sequences.

An expression is an equilibrium of forces on the skin: the Waters muscle fields
(:mod:`anatoface.muscles.waters`) pull the skin vertices they act on, and the skin's
mass-spring system resists — edge springs with the rest lengths of the skin, tissue
springs tying every skin vertex to its anchor on the skull below it (stiffer where the
tissue is thin, softer across it than along it so the skin can slide a little), and a
bending term; the skull pushes back through a stiff one-sided contact spring and a
penalty on strongly compressed or inverted triangles keeps the skin from folding. No
vertex is ever moved directly (except that the contact penalty's sub-millimetre
residual penetration is projected out after the solve, where that turns no triangle over,
and that a sliver triangle the solve left turned over is unfolded,
:func:`anatoface.mesh.unfold`). The jaw controls move the skull
anchors of the lower face (the mandible's skin) rigidly with the mandible: opening about
the condyle axis with the condyles sliding forward down the eminence, protrusion, and
lateral excursion about the working condyle, within an envelope after Posselt
(:meth:`Animator.jaw_envelope`); the skin follows through the same springs.

The pose solve is quasi-static: the stiffness at rest, approximated isotropically per
coordinate, is factorised once (:class:`Animator`), and a few preconditioned
Newton iterations (conjugate gradients preconditioned by that factor, corrected by an
exact sparse solve on the few hundred vertices where the stiff contact and area terms
act) resolve the nonlinear edge springs, the anisotropic tissue springs and the contact. A sequence is a ramp of activations: equilibria
at a few activation levels (warm-started one from the next), frames in between
interpolated in the activation level.

Controls are per muscle, in anatomical terms, so the same activations give the same
expression on every face the muscle layer was adapted to. Besides every muscle of the
:class:`~anatoface.muscles.MuscleSet` there are parts (``<sheet>:medial`` and
``<sheet>:lateral`` fibres of a sheet muscle; ``<sphincter>:inner`` and
``<sphincter>:outer`` rings of a sphincter, e.g. the palpebral and orbital parts of
orbicularis oculi), the controls that act on the lips, the lids and the cheek below the eye
(:meth:`Animator._fissure_controls`: blink, lid raiser, lid tightener, cheek raiser, pucker,
funnel, press, lip suck) and the jaw: ``jaw`` (0 closed … 1 fully open; ``jaw_open`` is accepted
for it), ``jaw_forward``, ``jaw_left`` and ``jaw_right`` (0 … 1 of the maximal protrusion and
lateral excursion).

A linear or sheet muscle pulls its skin along the skin surface (``AnimParams.muscle_normal_share``:
the mimetic muscles lie in the superficial fascia and wrap around the face to their origin), and a
linear one also pushes it outward as its belly thickens (``AnimParams.muscle_bulge``).

The soft tissue keeps its volume (``AnimParams.volume_stiffness``; 0 switches it off): a layer of
one prism per skin face over bone, from the skin triangle down to its corners' skull anchors
(or their inward offsets along the skin normals where those cross; :func:`volume_layer`, built
with the animator), each penalised for changing its volume
(:func:`prism_volumes`), so the skin a muscle shortens bulges and the skin it stretches thins. The
prisms' skull side is fixed, and moves with the mandible under the jaw controls.

References
----------
Waters, K. (1987). A muscle model for animating three-dimensional facial expression.
SIGGRAPH Computer Graphics 21(4), 17–24. https://doi.org/10.1145/37402.37405

Lee, Y., Terzopoulos, D. & Waters, K. (1995). Realistic modeling for facial animation.
SIGGRAPH '95, 55–62. https://doi.org/10.1145/218380.218407 (skin–muscle–skull springs)

Ekman, P. & Friesen, W. V. (1978). *Facial Action Coding System*. Consulting
Psychologists Press. (action units; prototypical emotion combinations after
Ekman, Friesen & Hager 2002, *FACS Investigator's Guide*.)

Doane, M. G. (1980). Interactions of eyelids and tears in corneal wetting and the dynamics of the
normal human eyeblink. American Journal of Ophthalmology 89(4), 507–516.
https://doi.org/10.1016/0002-9394(80)90058-6 (the lower lid moves nasally in a blink)

Zhang, Y., Sim, T. & Tan, C. L. / Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based
human face reconstruction using multi-layer deformation. WSCG 2005.

Examples
--------
>>> from anatoface.animate import activations_from_aus
>>> sorted(activations_from_aus({"AU12": 1.0}))
['zygomaticus_major_L', 'zygomaticus_major_R']
"""

from __future__ import annotations

from .animator import Animator
from .facs import (
    JAW,
    JAW_ALIASES,
    JAW_FORWARD,
    JAW_LEFT,
    JAW_RIGHT,
    PRESETS,
    activations_from_aus,
    au_names,
    facs_table,
    preset,
    preset_aus,
    resolve_controls,
)
from .fields import mobile_origin, tangential_pull
from .geometry import mirror_partners
from .params import MIRROR_TOL_MM as MIRROR_TOL_MM  # public before the split, outside __all__
from .params import AnimParams, PoseResult
from .volume import prism_volumes, volume_layer

__all__ = ["JAW", "JAW_ALIASES", "JAW_FORWARD", "JAW_LEFT", "JAW_RIGHT", "PRESETS", "AnimParams", "Animator", "PoseResult", "activations_from_aus",
           "au_names", "facs_table", "mirror_partners", "preset", "preset_aus", "prism_volumes", "resolve_controls",
           "mobile_origin", "tangential_pull", "volume_layer"]
