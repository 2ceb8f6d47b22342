"""The solver's parameters (:class:`AnimParams`), its result (:class:`PoseResult`) and constants."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..paramspec import param

#: a skin counts as mirror-symmetric when every vertex has a mirror partner this close (mm)
MIRROR_TOL_MM = 0.1
#: distance of a pull point that stands for a constant direction (mm): the muscle bulge, the fissure controls
_FAR_MM = 1e5
#: share of the volume term's rest stiffness ``2 c g gᵀ`` put on each coordinate of the isotropic preconditioner
_VOL_PRECOND = 1.0 / 3.0   # the share needing the fewest CG iterations on the presets
#: the cheek raiser's (AU6) region (:meth:`Animator._orbital_lower`), in units of the ring's half-axes: its
#: centre moved laterally by 0.4, its width 1.2, faded out medial of the ring's centre (0; -0.3 before ADR 028's
#: fifth pass: the orbital fibres end medially at the frontal process of the maxilla, and the skin over the side
#: of the nose, tethered there, does not rise) and 4 times as tall as the ring below it (the malar fat pad and the
#: cheek skin down to the nasolabial fold rise with the orbital fibres). Set against ICT-FaceKit's cheekSquint
#: (ADR 022, ``benchmarks/results_animation.md``)
_CHEEK_REGION = (0.4, 1.2, 0.0, 4.0)
#: the lip suck (AU28) acts on a lip's own skin: the vertices nearer its own margin than the other lip's in
#: edge hops, the share ``q = other / (own + other)`` of the two hop counts ramped from 0 at the corners (where
#: the lips meet, q = 0.5) to 1 over this much of q, so the roll fades out toward the modiolus instead of
#: ending at a seam of sliver triangles (ADR 023)
_LIP_SUCK_TAPER = 0.3
#: the lid tightener's (AU7) fibres: the ring's part below the fissure out to this elliptical radius (in units of
#: the ring's half-axes; full weight inside it, fading to 0 over 0.3 beyond), the pretarsal and the preseptal
#: palpebral fibres, which reach the orbital rim, so the skin below the lower lid rises with it (0.35, the
#: ring's inner part, before ADR 028's fifth pass)
_LID_TIGHTENER_RHO = 0.7
#: the cheek raiser's upper orbital fibres (AnimParams.orbital_upper_force_mN): their region's inner and outer
#: elliptical radii (in ring half-axes), its medial end (in ring half-widths lateral of the centre) and the
#: medial share of their downward pull
_ORBITAL_UPPER = (0.8, 1.6, 0.0, 0.5)
#: how far (mm) under the mandible's lower border the jaw's protrusion fades out (the rotations' reach is
#: AnimParams.jaw_neck_mm)
_JAW_NECK_MM = 20.0
#: the upper lid raiser (AU5) draws the lid up, back and this much laterally (relative to its lift): the levator
#: aponeurosis' lateral horn, stronger than the medial one, binds to the lateral orbital tubercle (Standring 2016,
#: ch. 30), so the lid's peak moves up and out (ADR 028's fifth pass; 0 before)
_LEVATOR_LATERAL = 0.2
#: how far the prototype's labiale superius / inferius (the lips' most prominent points) lie in front of its mouth
#: corners' midpoint along the jaw's forward direction (mm). The lip suck's (AU28) roll axis lies
#: ``AnimParams.lip_suck_pivot_forward_mm`` in front of that midpoint on a lip as prominent as the prototype's;
#: a lip whose labiale lies further ahead (a fuller, everted lip: the virtual subjects' lower lips, 2-3 mm)
#: moves its axis forward by the difference, since the incisal edges it rolls over lie about a lip's thickness
#: behind it, not a fixed distance in front of the corners (ADR 028's seventh pass)
_LIP_SUCK_LABIALE_AHEAD_MM = (16.3266, 13.7660)


@dataclass(frozen=True)
class AnimParams:
    """Physical and numerical parameters of the expression solver.

    Units: mm, mN (so stiffnesses in mN/mm, stresses in mN/mm²).

    Attributes
    ----------
    edge_stiffness : float
        Spring constant of every skin edge (mN/mm). A 2-D spring network's modulus
        does not depend on its resolution, so one constant serves the whole skin.
    pretension : float
        Linear isotropic spring on the relative displacement of the two ends of every
        edge (mN/mm): the in-vivo pre-tension of skin, which gives the membrane its
        transverse stiffness at rest (a slack spring network has none) and makes
        the equilibrium well-posed.
    tissue_stiffness : float
        Tissue spring per unit skin area and inverse tissue depth (mN/mm² per mm⁻¹):
        a vertex of lumped area ``A`` over tissue of depth ``d`` is held to its skull
        anchor with ``k = tissue_stiffness * A / d`` along the anchor direction.
    tissue_shear : float
        Ratio of the tangential (sliding) to the normal tissue stiffness, in (0, 1].
    bending_stiffness : float
        Weight of the bending term (mN·mm), resisting changes of the discrete
        Laplacian of the skin.
    linear_force_mN, sheet_force_mN, sphincter_force_mN : float
        Peak contractile force of a muscle of each kind at activation 1 (mN). It is
        spread over the muscle's field in proportion to weight × vertex area, so a
        muscle pulls as hard on a large face as on a small one.
    force_area_min_mm2 : float
        The force is spread over at least this much weighted area (mm²), so a muscle
        with a tiny field (mentalis) does not concentrate its whole force on a few
        vertices.
    muscle_normal_share : float
        Share, in [0, 1], of the component normal to the skin that the pull of a linear or sheet
        muscle keeps (1: straight toward the bony attachment, as in Waters 1987; 0: along the skin
        surface). The mimetic muscles lie in the superficial fascia, parallel to the skin, and
        reach their bony origin by wrapping around the curved face, so the force they apply to the
        skin lies in its tangent plane (Kähler, Haber & Seidel 2001 route every fibre along the
        skin for this reason); a straight line to the origin points deep into the face and draws
        the skin inward (the lip stretcher would pull the lip corner backward where ICT-FaceKit's
        mouthStretch moves it sideways). The pull point keeps its distance from the vertex
        and its direction is turned into the tangent plane by this share, so it still rotates
        as the skin moves.
    muscle_bulge : float
        Outward push of a contracting muscle on the skin over it, as a share of its pull, in
        [0, 1] (linear muscles and the lower orbicularis oculi controls). Muscle keeps its
        volume as it shortens, so its belly thickens and lifts the skin (the brows bunch
        forward under AU4, the chin boss rises under the mentalis); the push is along the rest
        normal of each vertex the muscle pulls. The sheets (frontalis, platysma) are thin
        (1-2 mm) and get none. 0 disables it.
    depth_min_mm, depth_max_mm : float
        Tissue depths are clamped to this range before they set stiffness (the neck
        and the back of the head have no bone close below).
    clearance_mm : float
        Skin may come no closer to its skull anchor than this (or its rest depth,
        if smaller).
    jaw_max_deg : float
        Jaw rotation about the condyle axis at ``jaw = 1`` (degrees of mouth opening; with the
        condylar slide, 35° moves the prototype's lower-lip anchor by 38 mm; adults open 40–60 mm
        between the incisors at most).
    jaw_rotation_only : float
        Share of the opening, in [0, 1), that is pure rotation; beyond it the condyles also
        slide forward and down the articular eminence (Posselt 1952: the first 20–25 mm of
        incisal opening are a hinge movement, the rest needs the condyles' translation).
    jaw_open_slide_mm : float
        Condylar translation at ``jaw = 1`` (mm along the eminence; 10–20 mm at maximal
        opening in adults).
    jaw_eminence_deg : float
        Slope of the eminence below the forward direction (degrees; 30–60° in adults), the
        direction of the opening slide and of protrusion.
    jaw_protrusion_mm : float
        Forward translation of the mandible at ``jaw_forward = 1`` (maximal protrusion, 8–11 mm).
    jaw_lateral_mm : float
        Sideways movement of the chin at ``jaw_left = 1`` or ``jaw_right = 1`` (maximal lateral
        excursion, 8–12 mm): a rotation about a vertical axis through the working-side condyle,
        which swings the other (balancing) condyle forward.
    jaw_lateral_pivot : float
        Where the vertical axis of a lateral excursion lies, from the midpoint between the
        condyles (0) to the working-side condyle (1, a rotation about the working condyle).
        The skin's hinge estimate lies closer to the lips than a real condyle, so a pivot at
        the condyle itself swings the chin forward more than sideways; 0.3 keeps the chin's
        path mostly lateral (set against ICT-FaceKit's jawLeft/Right).
    jaw_condyle_travel_mm : float
        The envelope: neither condyle may travel forward more than this along the eminence
        (opening slide + protrusion + the balancing swing of a lateral excursion). A pose
        beyond it is clamped: protrusion and lateral excursion are scaled down together until
        it fits, the opening is kept (:meth:`Animator.jaw_envelope`). With the defaults a full
        opening leaves 3 mm of protrusion, and a full protrusion allows 72 % of the opening:
        the narrowing of Posselt's envelope as the jaw protrudes.
    lid_force_mN, levator_force_mN : float
        Pull of the palpebral orbicularis oculi (closing the eye) and of levator palpebrae
        superioris (raising the upper lid) at activation 1, over one eye's lids (mN).
    lid_tightener_force_mN, cheek_raiser_force_mN : float
        Pull of the lower palpebral fibres of orbicularis oculi (the lower lid raised and drawn
        toward the medial canthus, AU7) and of its lower orbital fibres (the cheek lifted, AU6)
        at activation 1, over one eye (mN).
    lid_margin_force_mN : float
        Of the palpebral pull, the part that draws the margins together pair by pair
        (the pretarsal fibres), in mN over one eye's margins.
    lid_lower_share : float
        Weight of the lower lid in the palpebral pull, in [0, 1] (in a blink the upper lid
        travels most of the way).
    lid_rings : int
        The lid muscles act within this many edge hops of the lid margin.
    lip_pucker_force_mN, lip_funnel_force_mN : float
        Pull of orbicularis oris' pucker and funnel parts at activation 1 (mN).
    lip_pucker_inward, lip_funnel_outward : float
        Inward (toward the mouth's centre) and outward (away from the fissure) component of
        the pucker and funnel directions, relative to their forward component.
    lip_press_force_mN : float
        Pull of orbicularis oris' press part (pars marginalis pressing the red lips together,
        AU24) at activation 1 (mN), over both lips.
    lip_press_upper_share : float
        Weight of the upper lip in the press, in [0, 1], the lower lip's being 1 (the upper lip
        is tethered to the maxilla; the lower one, on the mobile soft tissue over the mandible,
        travels most: ICT-FaceKit's mouthPress raises the lower lip by 2-3 mm and lowers the upper
        one by about 1 mm). The lips are told apart by their nearer margin
        (``benchmarks/results_animation.md``).
    lip_suck_force_mN : float
        Pull of orbicularis oris' lip-suck parts (AU28) at activation 1, per lip (mN).
    lip_suck_rings : int
        The lip suck acts within this many edge hops of the lip's margin: the lip rolls in about
        a transverse axis behind it (the margin back into the mouth, the skin beyond it toward
        the fissure and forward), the pull fading toward the last ring.
    margin_stiffness : float
        Contact between the lip margins and between the eyelid margins (mN/mm per margin
        pair): a one-sided spring on the gap of every pair (:mod:`anatoface.prototype.margins`)
        below ``margin_clearance_mm``; what is left of a crossing after the solve is projected
        out, so the margins never pass each other. 0 disables it.
    margin_clearance_mm : float
        Gap the margin contact keeps (mm).
    max_iterations : int
        Newton iterations per pose (or per frame of a sequence).
    tol_mm : float
        Convergence: largest vertex update below this.
    cg_rtol, cg_max_iterations : float, int
        Relative residual and iteration cap of the preconditioned conjugate-gradient
        solve inside each Newton iteration.
    sequence_keyframes : int
        Equilibria solved per sequence (evenly spaced in activation, including neutral
        and the final pose; frames between are interpolated); 0 solves every frame.
    precond_bending : bool
        Include the bending term in the factorised preconditioner. Its 2-ring stencil
        doubles the factor's fill and the cost of a solve, but without it the
        conjugate gradients need several times as many iterations.
    muscle_jacobian : bool
        Include the lateral stiffness of the muscle pull in the Newton matrix.
    mirror_anchors : bool
        On a mirror-symmetric skin (every vertex within :data:`MIRROR_TOL_MM` of the
        mirror image x → −x of another, as on the prototype), make the tissue anchors
        mirror-consistent: each vertex and its partner get the mean (mirrored) anchor
        direction and the smaller of their two depths. The closest point on a coarse,
        faceted and slightly asymmetric skull slides by a millimetre or more between
        mirror partners, which would make symmetric activations visibly
        asymmetric. With the smaller depth the anchor stays
        outside the skull (it lies within the empty ball of radius the closest-skull
        distance around the vertex). Skins that are not symmetric are not changed.
    contact_stiffness : float
        Skull contact inside the energy: a vertex closer to its anchor than the
        clearance is pushed out by a one-sided spring of ``contact_stiffness × k_normal``
        (quadratic penalty, part of the energy the Newton solve minimises). 0 falls
        back to projecting vertices out of the skull after every step, which crumples
        the skin where muscles pull toward bone under thin tissue (upper lip, nose
        wings: flipped triangles under AU9). The small residual
        penetration of the penalty is projected out
        after the solve, so the skin never passes through its anchor.
    contact_ramp, contact_ramp_steps : float, int
        The contact spring starts at ``contact_ramp ** -contact_ramp_steps`` of its
        stiffness and grows by ``contact_ramp`` per Newton iteration (continuation: the
        first steps from rest, where no vertex is in contact yet, overshoot less);
        convergence is only declared at full stiffness. One step suffices with the
        local preconditioner correction (``precond_local``); two cost a Newton
        iteration more on most presets.
    area_stiffness : float
        Resistance to strong area compression and inversion of skin triangles (mN/mm):
        a triangle of rest area ``A`` whose signed area ratio ``s`` (area of the posed
        triangle projected on its rest normal, over ``A``; negative when inverted)
        falls below ``area_min`` adds ``area_stiffness × A × (area_min − s)²`` to the
        energy. 0 disables it.
    area_min : float
        Signed area ratio below which the area term acts, in (0, 1).
    precond_edge : float
        Scale of the edge term in the isotropic preconditioner (edge springs resist
        along their direction only, about half of an isotropic spring on average).
    volume_stiffness : float
        Incompressibility of the soft-tissue volume layer (mN/mm², i.e. kPa; 0 = off; range [0, ∞)):
        one prism per skin face whose corners all lie over bone (tissue depth at most
        ``depth_max_mm``), from the skin triangle down to its corners' skull anchors, or where
        that prism would be inverted to their inward offsets by the tissue depth along the skin
        normals (:func:`volume_layer`, :func:`prism_volumes`; the bottoms move with the jaw). An element of rest volume ``V0``
        posed to ``V`` adds ``volume_stiffness × V0 × (V / V0 − 1)²`` to the energy (a penalty on
        the volume change, half a bulk modulus), so where a muscle shortens the skin over it the
        tissue thickens, and where the skin is stretched it thins. The default 0.05 was chosen on
        the prototype against ICT-FaceKit's expressions, for a modest extra CPU time per pose
        (``benchmarks/results_volume.md``). With a larger stiffness the volumes are kept more
        closely, the amplitudes shrink and the Gauss–Newton solve needs more iterations.
    precond_local : bool
        Correct the factorised preconditioner exactly on the vertices where the stiff
        terms act (skull contact, compressed triangles): a symmetric two-level
        preconditioner with a sparse LU solve of the Newton matrix restricted to those
        vertices before and after the factorised solve. The contact and area springs
        are anisotropic and change with every iterate, so they cannot go into the
        isotropic factor; without the correction the conjugate gradients need several
        times as many iterations once contact sets in.
    canthal_tether, canthal_radius_mm : float
        The palpebral ligaments' hold on the eyes' corners (see their field help; ADR 028).
    blink_lower_medial, lid_tightener_medial, cheek_raiser_bulge : float
        Shares shaping the blink's (AU43/45) lower lid, the lid tightener's (AU7) and the cheek raiser's (AU6)
        pulls (see their field help); set against ICT-FaceKit's eyeBlink / eyeSquint / cheekSquint (ADR 022, 028).
    lip_suck_pivot_height, lip_suck_pivot_mm, lip_suck_pivot_forward_mm, lip_suck_lift, lip_suck_reach : float
        The lip suck's (AU28) roll of each lip about a transverse axis behind it (see their field
        help); set against ICT-FaceKit's mouthRollLower / Upper (ADR 022).
    """

    edge_stiffness: float = 1.0
    pretension: float = 0.5
    tissue_stiffness: float = 0.05
    tissue_shear: float = 0.3
    bending_stiffness: float = 5.0
    linear_force_mN: float = 190.0
    sheet_force_mN: float = 180.0
    sphincter_force_mN: float = 250.0
    force_area_min_mm2: float = 400.0
    muscle_normal_share: float = 0.0
    muscle_bulge: float = 0.3
    depth_min_mm: float = 2.0
    depth_max_mm: float = 20.0
    clearance_mm: float = 1.0
    jaw_max_deg: float = 35.0
    jaw_rotation_only: float = 0.4
    jaw_open_slide_mm: float = 15.0
    jaw_eminence_deg: float = 25.0
    jaw_protrusion_mm: float = 10.0
    jaw_lateral_mm: float = 10.0
    jaw_lateral_pivot: float = 0.3
    jaw_condyle_travel_mm: float = 18.0
    lid_force_mN: float = 60.0
    lid_margin_force_mN: float = 80.0
    levator_force_mN: float = 30.0
    lid_tightener_force_mN: float = 40.0
    cheek_raiser_force_mN: float = 150.0
    orbital_upper_force_mN: float = param(
        45.0, unit="mN", ge=0, le=1000,
        help="Pull of orbicularis oculi's upper orbital fibres in the cheek raiser (AU6): the orbital part "
             "closes as a ring, so above the eye its fibres draw the lateral brow's skin down and a little "
             "medially (Ekman, Friesen & Hager 2002: AU6 may lower the brow's lateral part; ADR 028, sixth "
             "pass).")
    lid_lower_share: float = 0.6
    lid_rings: int = 5
    lip_pucker_force_mN: float = 360.0
    lip_funnel_force_mN: float = 200.0
    lip_pucker_inward: float = 0.6
    lip_funnel_outward: float = 0.5
    lip_press_force_mN: float = 40.0
    lip_press_upper_share: float = 0.6
    lip_suck_force_mN: float = 200.0
    lip_suck_rings: int = 14
    margin_stiffness: float = 50.0
    margin_clearance_mm: float = 0.2
    max_iterations: int = 12
    tol_mm: float = 0.1
    cg_rtol: float = 0.02
    cg_max_iterations: int = 40
    precond_edge: float = 0.5
    sequence_keyframes: int = 3
    precond_bending: bool = True
    muscle_jacobian: bool = True
    mirror_anchors: bool = True
    contact_stiffness: float = 1000.0
    contact_ramp: float = 4.0
    contact_ramp_steps: int = 1
    area_stiffness: float = 30.0
    area_min: float = 0.3
    volume_stiffness: float = param(0.05, unit="mN/mm²", ge=0, note="0 = off",
                                    help="Incompressibility of the soft-tissue prisms between the skin and "
                                         "the skull (a penalty on each prism's volume change).")
    precond_local: bool = True
    lid_tightener_medial: float = param(
        0.8, unit="share", ge=0, le=2,
        help="The lid tightener's (AU7) draw of the lower lid toward the medial canthus, relative to its lift: the "
             "lower lid's palpebral fibres run in an arc between the palpebral ligaments, and shortening mostly "
             "straightens and lifts the lid (ADR 022).")
    cheek_raiser_bulge: float = param(
        0.6, unit="share", ge=0, le=2,
        help="Outward share of the cheek raiser's (AU6) pull: the malar tissue bunched by the orbital fibres "
             "bulges forward (muscle_bulge for the other muscles; ADR 022).")
    canthal_tether: float = param(
        30.0, unit="factor", ge=1, le=1000, note="1 = off",
        help="The tissue springs at the eyes' corners are this many times stiffer, falling to 1 at "
             "canthal_radius_mm: the palpebral ligaments bind the canthi to the orbital rims, so a lid "
             "drawn up or down does not drag the corners and the other lid along (ADR 028).")
    canthal_radius_mm: float = param(
        6.0, unit="mm", gt=0, le=20,
        help="Reach of canthal_tether from each canthus (endocanthion, exocanthion landmarks; ADR 028).")
    jaw_neck_mm: float = param(
        60.0, unit="mm", ge=0, le=100,
        help="How far under the mandible's lower border (the gnathion-gonion line) the jaw's rotations (the "
             "opening and the lateral swing) reach into the neck before they have faded out: the floor of the "
             "mouth (mylohyoid, geniohyoid, the digastrics' anterior bellies) hangs from the mandible and the "
             "hyoid descends as the mouth opens, so the submental skin goes with the chin. The protrusion fades "
             "out over the 20 mm under the border (ADR 028, sixth pass; 20 mm for every motion before).")
    blink_lower_medial: float = param(
        2.0, unit="share", ge=0, le=5,
        help="The blink's (AU43/45) draw of the lower lid toward the medial canthus, relative to its lift: in a "
             "blink the lower lid moves mostly nasally, little up (Doane 1980), drawn by the palpebral fibres "
             "toward the medial palpebral ligament they arise from (ADR 028).")
    lip_suck_pivot_height: float = param(
        0.43, unit="share", gt=0, le=1,
        help="The lip suck (AU28) rolls each lip about a transverse axis this share of the lip's own height "
             "(its red margin to subnasale / sublabiale) from its red margin: each lip turns in a little "
             "above its middle (ADR 022; from the margin, not the mouth's centre, since ADR 028).")
    lip_suck_pivot_mm: float = param(
        10.0, unit="mm", gt=0,
        help="The lip suck's pivot distance from the mouth's centre where the skin lacks the subnasale / "
             "sublabiale landmarks (ADR 022).")
    lip_suck_pivot_forward_mm: float = param(
        8.0, unit="mm", ge=0, le=30,
        help="How far forward of the mouth's centre the lip suck's roll axis lies, about at the incisal edges "
             "behind the red lip, on a lip as prominent as the prototype's (a lip whose labiale lies further "
             "ahead moves it forward by the difference; ADR 022, 028).")
    lip_suck_lift: float = param(
        0.2, unit="share", ge=0, le=1,
        help="The lip suck's lift of the rolled lip toward the fissure, relative to the roll (ADR 022).")
    lip_suck_reach: float = param(
        2.0, unit="pivot distances", gt=0,
        help="The lip suck's pull grows with the distance from its axis, as a roll's does, up to this many "
             "pivot distances (ADR 022).")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            m, v = f.metadata, getattr(self, f.name)
            if not m or isinstance(v, bool):
                continue
            ok = (np.isfinite(v) and (m["gt"] is None or v > m["gt"]) and (m["ge"] is None or v >= m["ge"])
                  and (m["lt"] is None or v < m["lt"]) and (m["le"] is None or v <= m["le"]))
            if not ok:
                lo = f"> {m['gt']}" if m["gt"] is not None else f">= {m['ge']}" if m["ge"] is not None else ""
                hi = f"< {m['lt']}" if m["lt"] is not None else f"<= {m['le']}" if m["le"] is not None else ""
                raise InputError(f"AnimParams.{f.name} should be a number {' and '.join(x for x in (lo, hi) if x)}, "
                                 f"got {v!r}")
        for k in ("edge_stiffness", "pretension", "tissue_stiffness", "linear_force_mN", "sheet_force_mN",
                  "sphincter_force_mN", "force_area_min_mm2", "depth_min_mm", "depth_max_mm", "tol_mm"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"AnimParams.{k} should be a positive number, got {v!r}")
        if not 0 < self.tissue_shear <= 1:
            raise InputError(f"AnimParams.tissue_shear should be in (0, 1], got {self.tissue_shear!r}")
        if not (np.isfinite(self.muscle_bulge) and 0 <= self.muscle_bulge <= 1):
            raise InputError(f"AnimParams.muscle_bulge should be in [0, 1], got {self.muscle_bulge!r}")
        if not (np.isfinite(self.muscle_normal_share) and 0 <= self.muscle_normal_share <= 1):
            raise InputError(f"AnimParams.muscle_normal_share should be in [0, 1], got {self.muscle_normal_share!r}")
        if not self.bending_stiffness >= 0:
            raise InputError(f"AnimParams.bending_stiffness should be >= 0, got {self.bending_stiffness!r}")
        if self.depth_min_mm >= self.depth_max_mm:
            raise InputError("AnimParams.depth_min_mm should be below depth_max_mm")
        if not 0 <= self.clearance_mm:
            raise InputError("AnimParams.clearance_mm should be >= 0")
        if not 0 < self.jaw_max_deg <= 45:
            raise InputError(f"AnimParams.jaw_max_deg should be in (0, 45], got {self.jaw_max_deg!r}")
        if not 0 <= self.jaw_rotation_only < 1:
            raise InputError(f"AnimParams.jaw_rotation_only should be in [0, 1), got {self.jaw_rotation_only!r}")
        if not 0 <= self.jaw_lateral_pivot <= 1:
            raise InputError(f"AnimParams.jaw_lateral_pivot should be in [0, 1], got {self.jaw_lateral_pivot!r}")
        if not 0 <= self.jaw_eminence_deg <= 80:
            raise InputError(f"AnimParams.jaw_eminence_deg should be in [0, 80], got {self.jaw_eminence_deg!r}")
        for k in ("jaw_open_slide_mm", "jaw_protrusion_mm", "jaw_lateral_mm"):
            v = getattr(self, k)
            if not (np.isfinite(v) and 0 <= v <= 30):
                raise InputError(f"AnimParams.{k} should be in [0, 30] mm, got {v!r}")
        if not self.jaw_condyle_travel_mm >= self.jaw_open_slide_mm:
            raise InputError("AnimParams.jaw_condyle_travel_mm should be at least jaw_open_slide_mm "
                             "(a full opening must fit the envelope)")
        if self.sequence_keyframes != 0 and self.sequence_keyframes < 2:
            raise InputError("AnimParams.sequence_keyframes should be 0 or >= 2")
        if self.max_iterations < 1 or self.cg_max_iterations < 1:
            raise InputError("AnimParams.max_iterations and cg_max_iterations should be >= 1")
        if not (self.contact_stiffness >= 0 and self.area_stiffness >= 0 and 0 < self.area_min < 1):
            raise InputError("AnimParams.contact_stiffness and area_stiffness should be >= 0, area_min in (0, 1)")
        if not (self.contact_ramp >= 1 and self.contact_ramp_steps >= 0):
            raise InputError("AnimParams.contact_ramp should be >= 1 and contact_ramp_steps >= 0")
        for k in ("lid_force_mN", "lid_margin_force_mN", "levator_force_mN", "lid_tightener_force_mN",
                  "cheek_raiser_force_mN", "orbital_upper_force_mN", "lip_pucker_force_mN", "lip_funnel_force_mN", "lip_pucker_inward", "lip_funnel_outward",
                  "lip_press_force_mN", "lip_suck_force_mN",
                  "margin_stiffness", "margin_clearance_mm"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"AnimParams.{k} should be a number >= 0, got {v!r}")
        if not 1 <= self.lip_suck_rings <= 20:
            raise InputError(f"AnimParams.lip_suck_rings should be in 1..20, got {self.lip_suck_rings!r}")
        if not 0 <= self.lip_press_upper_share <= 1:
            raise InputError(f"AnimParams.lip_press_upper_share should be in [0, 1], got {self.lip_press_upper_share!r}")
        if not 0 <= self.lid_lower_share <= 1 or not 1 <= self.lid_rings <= 20:
            raise InputError("AnimParams.lid_lower_share should be in [0, 1] and lid_rings in 1..20")
        if not (0 < self.cg_rtol < 1 and 0 < self.precond_edge <= 1):
            raise InputError("AnimParams.cg_rtol should be in (0, 1) and precond_edge in (0, 1]")


@dataclass(frozen=True, eq=False)
class PoseResult:
    """One solved pose.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
    iterations : int
    converged : bool
    update_mm : float
        Largest vertex update of the last iteration.
    jaw_clamped : dict of str to float or None
        The jaw controls actually posed when the requested jaw pose lay outside the
        envelope (``AnimParams.jaw_condyle_travel_mm``) and was clamped; None otherwise.
    """

    vertices: np.ndarray
    iterations: int
    converged: bool
    update_mm: float
    jaw_clamped: dict | None = None
