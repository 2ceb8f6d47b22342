"""The quasi-static expression solver (:class:`Animator`) and the measures of one iterate."""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..errors import FitError, InputError
from ..mesh import (
    adjacency,
    hop_distance,
    lumped_areas,
    unfold,
    vertex_normals,
)
from ..muscles.types import MuscleSet, SheetMuscle, SphincterMuscle
from ..muscles.waters import MuscleField, muscle_field
from ..prototype import load_prototype
from ..prototype.margins import find_fissures
from ..sides import sided_partner
from .facs import JAW, JAW_ALIASES, JAW_FORWARD, JAW_LEFT, JAW_RIGHT, _check_level
from .fields import mobile_origin, tangential_pull
from .geometry import (
    _closest_on_mesh,
    _dot,
    _rotation,
    _smoothstep,
    _spring_pairs,
    _symmetric_partners,
)
from .params import (
    _CHEEK_REGION,
    _FAR_MM,
    _JAW_NECK_MM,
    _LEVATOR_LATERAL,
    _LID_TIGHTENER_RHO,
    _LIP_SUCK_LABIALE_AHEAD_MM,
    _LIP_SUCK_TAPER,
    _ORBITAL_UPPER,
    _VOL_PRECOND,
    AnimParams,
    PoseResult,
)
from .volume import _prism_volumes_over, _PrismBottoms, prism_volumes, volume_layer

log = logging.getLogger(__name__)


class Animator:
    """Factorised quasi-static solver for muscle-driven expressions on one head.

    Built once per head (it computes the muscle fields, the tissue anchors on the
    skull and factorises the rest stiffness), then :meth:`pose` and :meth:`sequence`
    are cheap.

    Parameters
    ----------
    skin_vertices : (V, 3) float64, mm
        Rest (neutral) skin.
    faces : (F, 3) int64
    muscles : MuscleSet
        Muscles adapted to this skin (insertions as skin anchors on ``faces``).
    skull_vertices : (S, 3) float64, mm
    skull_faces : (G, 3) int64
    params : AnimParams
    landmarks : dict of str to int, optional
        Skin vertex index of landmarks (cheilion_R/L, gonion_R/L, zygion_R/L,
        gnathion, nasion) used to place the jaw hinge and the mandible's skin.
        Default: the prototype's indices when the skin has the prototype's vertex
        count; without them the ``jaw`` control is not available.

    Attributes
    ----------
    controls : list of str
        Names accepted by :meth:`pose` (muscles, muscle parts, the lid and lip controls of
        :meth:`_fissure_controls` where the skin has eye and mouth openings, and the jaw's
        ``jaw``, ``jaw_forward``, ``jaw_left``, ``jaw_right``); an array activation follows
        this order.
    fissures : dict of str to Fissure
        The lip and eyelid margins (:func:`anatoface.prototype.margins.find_fissures`) that
        the margin contact acts on; empty without landmarks or openings.
    mirror : (V,) int64 or None
        Mirror partner of each skin vertex when the skin is mirror-symmetric and the
        tissue anchors were made mirror-consistent (``AnimParams.mirror_anchors``).
    volume_faces : (K,) int64
        The skin faces that carry a prism of the soft-tissue volume layer (:func:`volume_layer`;
        built whatever ``AnimParams.volume_stiffness``, which switches its term on).

    Examples
    --------
    >>> anim = Animator(skin_v, faces, muscles, skull_v, skull_f)  # doctest: +SKIP
    >>> smile = anim.pose({"zygomaticus_major_R": 0.8, "zygomaticus_major_L": 0.8})  # doctest: +SKIP
    """

    def __init__(self, skin_vertices: np.ndarray, faces: np.ndarray, muscles: MuscleSet,
                 skull_vertices: np.ndarray, skull_faces: np.ndarray, *,
                 params: AnimParams = AnimParams(), landmarks: Mapping[str, int] | None = None) -> None:
        t0 = time.perf_counter()
        x0 = np.asarray(skin_vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        if x0.ndim != 2 or x0.shape[1] != 3 or len(x0) < 3:
            raise InputError(f"skin_vertices should have shape (V, 3), shape is {x0.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or (len(f) and (f.min() < 0 or f.max() >= len(x0))):
            raise InputError("faces should be (F, 3) indices into skin_vertices")
        if not np.isfinite(x0).all():
            raise InputError("skin_vertices contain NaN or infinite values")
        sv = np.asarray(skull_vertices, dtype=np.float64)
        sf = np.asarray(skull_faces, dtype=np.int64)
        if sv.ndim != 2 or sv.shape[1] != 3 or len(sv) < 3 or sf.ndim != 2 or sf.shape[1] != 3:
            raise InputError("skull_vertices/skull_faces should be (S, 3) points and (G, 3) triangles")
        if not isinstance(muscles, MuscleSet):
            raise InputError(f"muscles should be a MuscleSet, got {type(muscles).__name__}")
        self.params = params
        self.rest = x0
        self.faces = f
        self.muscles = muscles
        self.skull_vertices = sv
        self.skull_faces = sf
        n = len(x0)
        self.n_vertices = n
        self.areas = np.maximum(lumped_areas(x0, f), 1e-9)
        self.edges = _spring_pairs(x0, f)
        d = x0[self.edges[:, 1]] - x0[self.edges[:, 0]]
        self.rest_lengths = np.linalg.norm(d, axis=1)
        if (self.rest_lengths < 1e-9).any():
            raise InputError("the skin has zero-length edges")

        # tissue springs: anchor = closest skull point below each skin vertex
        q, dist = _closest_on_mesh(sv, sf, x0)
        self.anchors = q
        nrm = vertex_normals(x0, f)
        dirn = x0 - q
        ln = np.linalg.norm(dirn, axis=1, keepdims=True)
        self.anchor_dir = np.where(ln > 1e-6, dirn / np.maximum(ln, 1e-12), nrm)
        self.depth = dist
        self.mirror = _symmetric_partners(x0) if params.mirror_anchors else None
        if self.mirror is not None:
            self._mirror_anchors(self.mirror)
        dc = np.clip(self.depth, params.depth_min_mm, params.depth_max_mm)
        lms = self._landmarks(landmarks)
        self.k_normal = params.tissue_stiffness * self.areas / dc * self._canthal_tether(lms)
        self.k_shear = params.tissue_shear * self.k_normal
        self._kc = params.contact_stiffness * self.k_normal
        fa = np.cross(x0[f[:, 1]] - x0[f[:, 0]], x0[f[:, 2]] - x0[f[:, 0]])
        self._fa0 = 0.5 * np.linalg.norm(fa, axis=1)
        self._fn0 = fa / np.maximum(2 * self._fa0, 1e-12)[:, None]

        # bending: uniform Laplacian, scaled so the term is resolution-independent
        adj = adjacency(f, n).astype(np.float64)
        deg = np.asarray(adj.sum(axis=1)).ravel()
        deg[deg == 0] = 1
        lap = sp.identity(n, format="csr") - sp.diags(1.0 / deg) @ adj
        mean_len = np.bincount(self.edges.ravel(), weights=np.repeat(self.rest_lengths, 2),
                               minlength=n) / np.maximum(np.bincount(self.edges.ravel(), minlength=n), 1)
        wb = params.bending_stiffness * self.areas / np.maximum(mean_len, 1e-6) ** 4
        self._bend = (lap.T @ sp.diags(wb) @ lap).tocsr()

        # the soft-tissue volume layer: one prism per face over bone (AnimParams.volume_stiffness)
        vf, self._vol_bottom, self._vol0 = volume_layer(x0, f, self.anchors, self.depth, params.depth_max_mm,
                                                        normals=nrm)
        self.volume_faces = vf
        self._vol_verts = f[vf]
        self._vol_corner = tuple(np.ascontiguousarray(self._vol_verts[:, i]) for i in range(3))
        self._vol_rest_base = _PrismBottoms(self._vol_bottom)
        self._vol_base: tuple[np.ndarray, _PrismBottoms] | None = None   # (target, its bottoms)
        # the sparsity of ∂(V/V0)/∂x (K, 3V), the same at every iterate: 9 columns per prism row
        # (scipy's index type, so that no iterate's matrix converts them)
        itype = np.int32 if max(3 * n, 9 * len(vf)) < np.iinfo(np.int32).max else np.int64
        self._vol_cols = (3 * self._vol_verts[:, :, None] + np.arange(3)).reshape(-1).astype(itype)
        self._vol_indptr = np.arange(0, 9 * len(vf) + 1, 9, dtype=itype)
        # its transpose (3V, K) has a fixed sparsity too: the order of its entries in the matrix's, once
        probe = sp.csr_matrix((np.arange(9 * len(vf), dtype=np.float64), self._vol_cols, self._vol_indptr),
                              shape=(len(vf), 3 * n)).T.tocsr()
        self._vol_t = (probe.data.astype(np.int64), probe.indices, probe.indptr)
        self._vol_coef = params.volume_stiffness * self._vol0
        self._iterate: _Iterate | None = None
        vol_iso = sp.csr_matrix((n, n))
        if params.volume_stiffness > 0 and len(vf):
            # the rest Gauss-Newton term 2 c g gᵀ, averaged over the coordinates
            _, g0 = prism_volumes(x0[self._vol_verts], self._vol_bottom, gradient=True)
            g0 /= self._vol0[:, None, None]
            w = 2.0 * _VOL_PRECOND * self._vol_coef[:, None, None] * np.einsum("kij,klj->kil", g0, g0)
            vv = self._vol_verts
            vol_iso = sp.coo_matrix((w.ravel(), (np.repeat(vv, 3, axis=1).ravel(), np.tile(vv, (1, 3)).ravel())),
                                    shape=(n, n)).tocsr()

        # isotropic rest stiffness (upper bound of the true tangent): preconditioner
        e0, e1 = self.edges[:, 0], self.edges[:, 1]
        ke = np.full(len(self.edges), params.edge_stiffness)
        lg = sp.coo_matrix((np.r_[ke, ke, -ke, -ke], (np.r_[e0, e1, e0, e1], np.r_[e0, e1, e1, e0])),
                           shape=(n, n)).tocsr()
        self._pre = (params.pretension / params.edge_stiffness) * lg
        k_iso = ((params.precond_edge + params.pretension / params.edge_stiffness) * lg
                 + (self._bend if params.precond_bending else 0 * lg)
                 + sp.diags(self.k_normal * (1 + 2 * params.tissue_shear) / 3) + vol_iso).tocsc()
        try:
            # symmetric mode with a minimum-degree ordering of A + Aᵀ: the matrix is SPD, so no pivoting is
            # needed, and the factor has 28 % less fill than COLAMD's (its solves, most of a pose's CPU, 40 % faster)
            lu = sla.splu(k_iso, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
            # SuperLU returns Fortran-ordered arrays, which make every later (V, 3) operation slow
            self._solve = lambda r: np.ascontiguousarray(lu.solve(np.asfortranarray(r)))
        except RuntimeError as exc:  # singular factor
            raise FitError(f"skin stiffness could not be factorised ({exc})", "DEGENERATE_INPUT") from None
        self._bend_pre = (self._bend + self._pre).tocsr()
        self._bend_pre_csc = self._bend_pre.tocsc()       # its columns, for the local preconditioner
        self._ke = ke
        ne = len(self.edges)
        rows = np.r_[np.arange(ne), np.arange(ne)]
        self._inc = sp.csr_matrix((np.r_[-np.ones(ne), np.ones(ne)], (rows, np.r_[e0, e1])), shape=(ne, n))
        self._inc_t = self._inc.T.tocsr()

        # muscle fields and controls
        self.fields: list[MuscleField] = []
        self.stress: list[float] = []
        self._force: list[np.ndarray] = []
        self.controls: list[str] = []
        force_of = {"linear": params.linear_force_mN, "sheet": params.sheet_force_mN,
                    "sphincter": params.sphincter_force_mN}
        for m in muscles:
            fld = muscle_field(m, x0, f)
            if m.kind in ("linear", "sheet"):
                # the muscle's own share (a deep muscle's straight pull) or the mimetic muscles' default
                share = params.muscle_normal_share if m.normal_share is None else m.normal_share
                fld = tangential_pull(fld, x0, nrm, share)
                if isinstance(m, SheetMuscle) and m.mobile_origin > 0:
                    fld = mobile_origin(fld, m, x0, f, m.mobile_origin)
            total = float((fld.weight * self.areas[fld.index]).sum())
            if total <= 0:
                log.warning("muscle %s acts on no skin vertex", m.name)
            stress = force_of[m.kind] / max(total, params.force_area_min_mm2)   # mN/mm²
            if params.muscle_bulge > 0 and len(fld.index) and m.kind == "linear":
                fld = MuscleField(fld.name, fld.kind, np.r_[fld.index, fld.index],
                                  np.r_[fld.weight, params.muscle_bulge * fld.weight],
                                  np.r_[fld.pull, x0[fld.index] + _FAR_MM * nrm[fld.index]])
            self._add_control(m.name, fld, stress)
            for part, w in self._parts(m, fld, x0).items():
                self._add_control(f"{m.name}:{part}", MuscleField(
                    fld.name, fld.kind, fld.index, fld.weight * w, fld.pull), stress)
        self._jaw = self._jaw_setup(lms)
        # lip and eyelid margins: their contact, the lid muscles and the lips' protrusion
        self.fissures = find_fissures(x0, f, lms) if lms is not None else {}
        if self.fissures:
            st = [fs.stencil() for fs in self.fissures.values()]
            self._margin_verts = np.concatenate([v for v, _ in st])
            self._margin_coef = np.concatenate([c for _, c in st])
        else:
            self._margin_verts, self._margin_coef = np.zeros((0, 3), np.int64), np.zeros((0, 3, 3))
        for name, fld, stress, force in self._fissure_controls(adj, nrm, lms):
            self._add_control(name, fld, stress, force)
        if self._jaw is not None:
            self.controls += [JAW, JAW_FORWARD, JAW_LEFT, JAW_RIGHT]
        self._index = {c: i for i, c in enumerate(self.controls)}
        self.setup_seconds = time.perf_counter() - t0
        log.debug("Animator: %d vertices, %d controls, set up in %.2f s", n, len(self.controls),
                  self.setup_seconds)

    # ---------------------------------------------------------------- construction helpers

    def _mirror_anchors(self, mir: np.ndarray) -> None:
        """Mirror-consistent tissue anchors (see ``AnimParams.mirror_anchors``)."""
        flip = np.array([-1.0, 1.0, 1.0])
        dirn = self.anchor_dir + self.anchor_dir[mir] * flip
        ln = np.linalg.norm(dirn, axis=1, keepdims=True)
        # opposite directions (never on a real head): keep the vertex's own
        dirn = np.where(ln > 1e-6, dirn / np.maximum(ln, 1e-12), self.anchor_dir)
        depth = np.minimum(self.depth, self.depth[mir])
        self.anchor_dir = dirn
        self.depth = depth
        self.anchors = self.rest - depth[:, None] * dirn

    def _add_control(self, name: str, fld: MuscleField, stress: float, force: np.ndarray | None = None) -> None:
        """A muscle control: its field, its stress (mN/mm²) and the pull per field entry at activation 1
        (mN; default stress × weight × vertex area)."""
        if name in self.controls:
            raise InputError(f"duplicate muscle name {name!r}")
        self.controls.append(name)
        self.fields.append(fld)
        self.stress.append(stress)
        self._force.append(stress * fld.weight * self.areas[fld.index] if force is None else force)

    def _parts(self, m, fld: MuscleField, x0: np.ndarray) -> dict[str, np.ndarray]:
        """Part weights of a muscle: medial/lateral fibres, inner/outer rings."""
        if isinstance(m, SheetMuscle) and len(m.fibres) >= 2:
            a = np.array([fb.attachment for fb in m.fibres])
            partner = sided_partner(m.name)
            if partner is not None and partner in self.muscles.names:
                other = self.muscles[partner]
                oa = (np.array([fb.attachment for fb in other.fibres]) if isinstance(other, SheetMuscle)
                      else other.fibre.attachment[None] if hasattr(other, "fibre") else other.centre[None])
                ref = 0.5 * (a.mean(axis=0) + oa.mean(axis=0))
            else:
                ref = self.rest.mean(axis=0)
            # across-sheet coordinate of each vertex: projection on the direction from
            # the sheet's centre away from the reference (midline), normalised to [0, 1]
            ca = a.mean(axis=0)
            out = ca - ref
            t = np.array([fb.insertion.position(x0, self.faces) for fb in m.fibres]).mean(0) - ca
            t /= max(np.linalg.norm(t), 1e-12)
            out = out - (out @ t) * t
            if np.linalg.norm(out) < 1e-9:
                return {}
            out /= np.linalg.norm(out)
            pa = a @ out
            pv = x0[fld.index] @ out
            s = np.clip((pv - pa.min()) / max(pa.max() - pa.min(), 1e-9), 0.0, 1.0)
            lat = np.sin(s * np.pi / 2) ** 2
            return {"medial": 1.0 - lat, "lateral": lat}
        if isinstance(m, SphincterMuscle):
            rel = x0[fld.index] - m.centre
            au, av, _ = m.frame()
            rho = np.sqrt((rel @ au / m.semi_u_mm) ** 2 + (rel @ av / m.semi_v_mm) ** 2)
            inner = 1.0 - _smoothstep((rho - 0.35) / 0.3)
            return {"inner": inner, "outer": 1.0 - inner}
        return {}

    def _landmarks(self, landmarks: Mapping[str, int] | None) -> Mapping[str, int] | None:
        """The landmarks given, else the prototype's when the skin has its vertex count."""
        if landmarks is not None:
            return landmarks
        try:
            proto = load_prototype()
        except Exception:  # noqa: BLE001 - assets unavailable: no jaw, no margins
            return None
        return proto.landmarks if len(proto.skin.vertices) == self.n_vertices else None

    def _canthal_tether(self, landmarks: Mapping[str, int] | None) -> np.ndarray:
        """Factor (V,) on the tissue springs: ``AnimParams.canthal_tether`` at the eyes' corners, falling
        linearly to 1 at ``canthal_radius_mm`` from them.

        The medial and lateral palpebral ligaments (canthal tendons) bind the corners of the lids to
        the orbital rims, the medial one to the frontal process of the maxilla, the lateral one to the
        orbital tubercle of the zygoma (Standring 2016, ch. 30): a lid drawn up or down moves, the
        corners stay, and the other lid with them. Without landmarks (``endocanthion_*``,
        ``exocanthion_*``) every factor is 1.
        """
        p = self.params
        out = np.ones(self.n_vertices)
        if landmarks is None or p.canthal_tether == 1.0:
            return out
        x0 = self.rest
        w = np.zeros(self.n_vertices)
        for name in ("endocanthion_R", "exocanthion_R", "endocanthion_L", "exocanthion_L"):
            if name in landmarks:
                d = np.linalg.norm(x0 - x0[int(landmarks[name])], axis=1)
                w = np.maximum(w, np.clip(1.0 - d / p.canthal_radius_mm, 0.0, 1.0))
        return out + (p.canthal_tether - 1.0) * w

    def _fissure_controls(self, adj: sp.spmatrix, nrm: np.ndarray,
                          landmarks: Mapping[str, int] | None = None) -> list[tuple[str, MuscleField, float]]:
        """Controls that act on the lip and eyelid margins, as fields of a constant-direction pull.

        * ``orbicularis_oculi_<S>:palpebral`` (blink, AU45/43; the pretarsal and preseptal fibres):
          the upper lid drawn down toward the lower one, the lower lid a little up and, more, toward the
          medial canthus (``blink_lower_medial``);
        * ``levator_palpebrae_<S>`` (upper lid raiser, AU5): the upper lid drawn up, back and a little
          laterally (:data:`_LEVATOR_LATERAL`);
        * ``orbicularis_oculi_<S>:palpebral_lower`` (lid tightener, AU7): the palpebral fibres of the
          lower lid (the ring below the fissure out to :data:`_LID_TIGHTENER_RHO`, pretarsal and
          preseptal) drawn up and toward the medial canthus, where they arise from the medial
          palpebral ligament;
        * ``orbicularis_oculi_<S>:orbital_lower`` (cheek raiser, AU6, with the ring's outer part): the
          lower orbital fibres and the cheek tissue bound to them (:meth:`_orbital_lower`) drawn up;
        * ``orbicularis_oculi_<S>:orbital_upper`` (cheek raiser, AU6): the upper orbital fibres over the
          lateral brow (:meth:`_orbital_upper`) drawn down and a little medially, along the skin
          (``orbital_upper_force_mN``);
        * ``orbicularis_oris:pucker`` and ``:funnel`` (AU18, AU22; the incisivi and the marginal
          part of orbicularis oris): the lips pushed forward, toward the mouth's centre (pucker) or
          turned out, away from the fissure (funnel);
        * ``orbicularis_oris:press`` (AU24; pars marginalis): the lips pressed toward the fissure,
          the lower lip most (``lip_press_upper_share``);
        * ``orbicularis_oris:suck_upper`` and ``:suck_lower`` (AU28 lip suck; pars marginalis): the
          lip rolled in over the teeth about a transverse axis behind it (at ``lip_suck_pivot_height`` of
          the lip's height from ``landmarks``, measured from the lip's own red margin, not the fissure's
          centre, so lips parted at rest roll as closed ones do; ``lip_suck_pivot_forward_mm`` in front
          of the fissure's centre, moved forward as far as the lip's most prominent point lies further
          ahead than the prototype's, :data:`_LIP_SUCK_LABIALE_AHEAD_MM`), its red
          margin back into the mouth, the skin beyond it toward the fissure and forward
          (``lip_suck_rings``); only the lip's own skin, nearer its margin than the other lip's
          (:data:`_LIP_SUCK_TAPER`), so the other lip stays where it is.

        Each pulls with a fixed direction per vertex (a pull point far along it), over the lid
        (within ``lid_rings`` edge hops of its margin, weight falling linearly) or the lips (the
        inner ring of orbicularis oris). The margin contact stops what the pull closes.
        ``adj`` is the skin's vertex adjacency, ``nrm`` its unit rest vertex normals (V, 3).
        """
        p = self.params
        out = []
        x0 = self.rest

        def field(name, idx, w, dirs, force, extra=None):
            """A constant-direction field spreading ``force`` (mN) by weight × area, plus ``extra``
            entries (index, direction, pull mN) that pull with a fixed force each."""
            keep = w > 1e-6
            idx, w, dirs = idx[keep], w[keep], dirs[keep]
            total = float((w * self.areas[idx]).sum())
            stress = force / max(total, 1e-9)
            f = stress * w * self.areas[idx]
            if extra is not None:
                idx, w, dirs, f = np.r_[idx, extra[0]], np.r_[w, np.ones(len(extra[0]))], np.r_[dirs, extra[1]], \
                    np.r_[f, extra[2]]
            dirs = dirs / np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-12)
            return name, MuscleField(name, "sphincter", idx, w, x0[idx] + _FAR_MM * dirs), stress, f

        fwd = self._jaw["fwd"] if self._jaw is not None else None
        eye_centres = [fs.centre for k, fs in self.fissures.items() if k.startswith("eye")]
        mid = np.mean(eye_centres, axis=0) if eye_centres else None
        for key, fs in self.fissures.items():
            if not key.startswith("eye"):
                continue
            side = key[-1]
            up = fs.up[fs.upper][0] if fs.upper.any() else None
            if up is None:
                continue
            rel_up = (x0 - fs.centre) @ up
            lids = {}
            for upper in (True, False):
                margin = np.unique(np.r_[fs.vertex[fs.upper == upper], fs.opposite[fs.upper != upper].ravel()])
                hops = hop_distance(adj, margin, limit=p.lid_rings)
                sgn = 1.0 if upper else -1.0
                idx = np.flatnonzero(np.isfinite(hops) & (sgn * rel_up > -0.5))
                lids[upper] = (idx, 1.0 - hops[idx] / (p.lid_rings + 1.0))
            (iu, wu), (il, wl) = lids[True], lids[False]
            medial = np.zeros(3)
            if len(eye_centres) == 2:
                medial = mid - fs.centre
                medial -= (medial @ up) * up
                medial /= max(np.linalg.norm(medial), 1e-12)
            # the upper lid drawn down; the lower lid drawn toward the medial canthus more than up (Doane 1980)
            d = np.r_[np.tile(-up, (len(iu), 1)), np.tile(up + p.blink_lower_medial * medial, (len(il), 1))]
            # the pretarsal fibres along the margins: every margin pair drawn closed with the same force
            # (the gap's gradient), so the fissure closes out to the canthi, where the lid pull is weak
            verts, coef = fs.stencil()
            n_pairs = len(verts)
            cn = np.linalg.norm(coef, axis=2)
            extra = (verts.ravel(), -coef.reshape(-1, 3), (p.lid_margin_force_mN / n_pairs * cn).ravel())
            out.append(field(f"orbicularis_oculi_{side}:palpebral", np.r_[iu, il], np.r_[wu, p.lid_lower_share * wl],
                             d, p.lid_force_mN, extra))
            back = -fwd if fwd is not None else np.zeros(3)
            out.append(field(f"levator_palpebrae_{side}", iu, wu, np.tile(up + 0.4 * back - _LEVATOR_LATERAL * medial, (len(iu), 1)),
                             p.levator_force_mN))
            # the lower fibres of the ring, below the fissure, drawn up: the palpebral ones also toward the
            # medial palpebral ligament they arise from (AU7), the orbital ones lift the cheek (AU6)
            ring = f"orbicularis_oculi_{side}"
            if f"{ring}:inner" in self.controls and len(eye_centres) == 2:
                m = self.muscles[ring]
                fl = self.fields[self.controls.index(f"{ring}:inner")]
                wl = fl.weight
                if isinstance(m, SphincterMuscle):
                    full = self.fields[self.controls.index(ring)]
                    rel = x0[full.index] - m.centre
                    au_, av_, _ = m.frame()
                    rho = np.sqrt((rel @ au_ / m.semi_u_mm) ** 2 + (rel @ av_ / m.semi_v_mm) ** 2)
                    fl = full
                    wl = full.weight * (1.0 - _smoothstep((rho - _LID_TIGHTENER_RHO) / 0.3))
                below = (x0[fl.index] - fs.centre) @ up < 0
                # each part: name, vertices, weights, force, pull (before the medial share), medial share, bulge
                lower = [("palpebral_lower", fl.index[below], wl[below], p.lid_tightener_force_mN, up,
                          p.lid_tightener_medial, p.muscle_bulge)]
                if isinstance(m, SphincterMuscle):
                    lower.append(("orbital_lower", *self._orbital_lower(m, up), p.cheek_raiser_force_mN, up, 0.0,
                                  p.cheek_raiser_bulge))
                    # the upper orbital fibres: drawn down and medially, along the skin (an outward share pushed
                    # the happiness preset's tissue volume past 1 %: muscle_bulge 0.3 gave +1.11 %)
                    lower.append(("orbital_upper", *self._orbital_upper(m, up), p.orbital_upper_force_mN, -up,
                                  _ORBITAL_UPPER[3], 0.0))
                for name, ib, wb, force, pull, med, bulge in lower:
                    dirs = np.tile(pull + med * medial, (len(ib), 1))
                    dirs -= np.einsum("ij,ij->i", dirs, nrm[ib])[:, None] * nrm[ib]
                    dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-12)
                    out.append(field(f"{ring}:{name}", ib, wb, dirs + bulge * nrm[ib], force))
        lips = self.fissures.get("lips")
        if lips is not None and fwd is not None and "orbicularis_oris:inner" in self.controls:
            fld = self.fields[self.controls.index("orbicularis_oris:inner")]
            idx, w = fld.index, fld.weight
            up = lips.up[lips.upper][0]
            rel = x0[idx] - lips.centre
            radial = rel - np.outer(rel @ fwd, fwd)
            radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
            out.append(field("orbicularis_oris:pucker", idx, w, fwd - p.lip_pucker_inward * radial,
                             p.lip_pucker_force_mN))
            # which lip a vertex belongs to: the nearer margin in edge hops (the side of a plane through the
            # mouth's centre, set back at the corners, put the front of the lower lip with the upper one)
            hop_up, hop_low = (hop_distance(adj, np.unique(lips.vertex[lips.upper == u]))[idx] for u in (True, False))
            on_up = np.where(np.isfinite(hop_up) | np.isfinite(hop_low), hop_up <= hop_low, (rel @ up) >= 0)
            turn = np.where(on_up, 1.0, -1.0)[:, None] * up
            out.append(field("orbicularis_oris:funnel", idx, w, fwd + p.lip_funnel_outward * turn,
                             p.lip_funnel_force_mN))
            lower = ~on_up
            out.append(field("orbicularis_oris:press", idx, w * np.where(lower, 1.0, p.lip_press_upper_share), -turn,
                             p.lip_press_force_mN))
            # lip suck: each lip rolled in over the incisors' edges, about a transverse axis through a pivot
            # behind it (``lip_suck_pivot_*``): the red margin goes back into the mouth, the lip's skin surface
            # turns toward the fissure and the skin beyond it (the chin's for the lower lip) follows forward,
            # with a little lift toward the fissure (``lip_suck_lift``); the pull grows with the distance from
            # the axis as a roll's does (capped at ``lip_suck_reach`` pivot distances) and fades with the edge
            # hops from the margin (``lip_suck_rings``). A pull of the margin toward the fissure would push
            # the other lip away through the margin contact.
            rel_up = (x0 - lips.centre) @ up
            side = np.cross(fwd, up)
            pu0, pf = p.lip_suck_pivot_mm, p.lip_suck_pivot_forward_mm
            for upper, name in ((True, "suck_upper"), (False, "suck_lower")):
                edge = "subnasale" if upper else "sublabiale"
                margins = [np.unique(np.r_[lips.vertex[lips.upper == u], lips.opposite[lips.upper != u].ravel()])
                           for u in (upper, not upper)]
                # heights from the lip's own red margin (the incisors' edge lies behind it), not the fissure's
                # centre, which sits between the margins of lips parted at rest
                base = lips.centre + float((x0[margins[0]] - lips.centre).mean(axis=0) @ up) * up
                pu = pu0
                if landmarks is not None and edge in landmarks:
                    height = abs(float((x0[int(landmarks[edge])] - base) @ up))
                    if height > 1.0:
                        pu = p.lip_suck_pivot_height * height
                hops, other = (hop_distance(adj, mg, limit=p.lip_suck_rings) for mg in margins)
                sgn = 1.0 if upper else -1.0
                # the lip's own skin: nearer its own margin than the other lip's in edge hops (as the funnel's
                # and the press's sides), and not beyond the mouth's centre (the corners' skin)
                with np.errstate(invalid="ignore"):
                    q = np.where(np.isfinite(other), other / np.maximum(hops + other, 1e-9), 1.0)
                own = _smoothstep((q - 0.5) / _LIP_SUCK_TAPER)
                ib = np.flatnonzero(np.isfinite(hops) & (own > 0) & (sgn * rel_up > -0.5))
                sh = hops[ib] / (p.lip_suck_rings + 1.0)
                pivot = base + sgn * pu * up + pf * fwd
                lab = "labiale_superius" if upper else "labiale_inferius"
                if landmarks is not None and lab in landmarks:
                    # the incisal edge lies a lip's thickness behind the lip's most prominent point, not a fixed
                    # distance in front of the corners: a fuller, everted lip rolls about an axis further forward
                    ahead = float((x0[int(landmarks[lab])] - lips.centre) @ fwd)
                    pivot += (ahead - _LIP_SUCK_LABIALE_AHEAD_MM[0 if upper else 1]) * fwd
                tang = np.cross(side, x0[ib] - pivot)
                if np.cross(side, -sgn * up) @ fwd > 0:     # the margin, on the fissure's side of the pivot, goes back
                    tang = -tang
                arm = np.linalg.norm(tang, axis=1)
                dirs = tang / np.maximum(arm, 1e-9)[:, None] - p.lip_suck_lift * sgn * up
                w = np.sqrt(1.0 - sh) * np.clip(arm / pu, 0.0, p.lip_suck_reach) * own[ib]
                out.append(field(f"orbicularis_oris:{name}", ib, w, dirs, p.lip_suck_force_mN))
        return out

    def _orbital_lower(self, m: SphincterMuscle, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lower orbital fibres of orbicularis oculi with the cheek tissue they lift: vertices and weights.

        Below the ring's centre, outside its palpebral part (elliptical radius over 0.5 of the
        ring), on an ellipse below the ring (:data:`_CHEEK_REGION`: centred lateral of the eye, 4
        times as tall as the ring, faded out over the nose): the orbital part spreads over the
        zygoma and the maxilla, and the suborbicularis and malar fat pads bound to its deep
        surface, with the cheek skin down to the nasolabial fold, rise with it (Ekman, Friesen &
        Hager 2002: AU6 lifts the infraorbital triangle and the cheek; the region was set against
        ICT-FaceKit's cheekSquint, ``benchmarks/results_animation.md``).
        """
        x0 = self.rest
        au, av, nrm = m.frame()
        if av @ up < 0:
            av = -av
        rel = x0 - m.centre
        u, v, h = rel @ au, rel @ av, rel @ nrm
        rho = np.sqrt((u / m.semi_u_mm) ** 2 + (v / m.semi_v_mm) ** 2)
        shift, wide, medial, tall_v = _CHEEK_REGION
        tall = np.sqrt(((u - shift * m.semi_u_mm) / (wide * m.semi_u_mm)) ** 2 + (v / (tall_v * m.semi_v_mm)) ** 2)
        w = (np.cos(np.minimum(tall, 1.0) * np.pi / 2) * _smoothstep((rho - 0.8) / 0.4)
             * np.exp(-0.5 * (h / max(m.semi_u_mm, m.semi_v_mm)) ** 2) * (v < 0) * (tall < 1)
             * _smoothstep((u / m.semi_u_mm - medial) / 0.5))
        idx = np.flatnonzero(w > 1e-6)
        return idx, w[idx]

    def _orbital_upper(self, m: SphincterMuscle, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The upper orbital fibres of orbicularis oculi over the lateral brow: vertices and weights.

        Above the ring's centre, on the orbital part (elliptical radius from :data:`_ORBITAL_UPPER`'s
        inner to its outer end, each faded over 0.3), lateral of the ring's centre (faded over half the
        ring's width) and near the ring's surface (a Gaussian of the ring's larger half-axis in depth):
        the fibres that arch over the orbit from the medial palpebral ligament and lie on the lateral
        brow's dermis, so that the ring closing draws the brow's tail down (Ekman, Friesen & Hager 2002).
        """
        au, av, nrm = m.frame()
        if av @ up < 0:
            av = -av
        rel = self.rest - m.centre
        u, v, h = rel @ au, rel @ av, rel @ nrm
        rho = np.sqrt((u / m.semi_u_mm) ** 2 + (v / m.semi_v_mm) ** 2)
        r0, r1, lat, _ = _ORBITAL_UPPER
        w = (_smoothstep((rho - r0) / 0.3) * (1.0 - _smoothstep((rho - r1) / 0.3))
             * np.exp(-0.5 * (h / max(m.semi_u_mm, m.semi_v_mm)) ** 2)
             * _smoothstep((u / m.semi_u_mm - lat) / 0.5) * _smoothstep(v / m.semi_v_mm / 0.3))
        idx = np.flatnonzero(w > 1e-6)
        return idx, w[idx]

    def _jaw_setup(self, landmarks: Mapping[str, int] | None) -> dict | None:
        """Hinge axis and per-vertex jaw weight of the mandible's skin, from landmarks."""
        if landmarks is None:
            return None
        need = ("cheilion_R", "cheilion_L", "gonion_R", "gonion_L", "zygion_R", "zygion_L",
                "gnathion", "nasion")
        if any(k not in landmarks for k in need):
            return None
        p = {k: self.rest[int(landmarks[k])] for k in need}
        lr = p["gonion_L"] - p["gonion_R"]
        lr /= np.linalg.norm(lr)
        up = p["nasion"] - p["gnathion"]
        up = up - (up @ lr) * lr
        up /= np.linalg.norm(up)
        fwd = np.cross(lr, up)                        # +z on the prototype (x right-to-left, y up)
        gon = 0.5 * (p["gonion_R"] + p["gonion_L"])
        zyg = 0.5 * (p["zygion_R"] + p["zygion_L"])
        # condyle axis: about 60 % of the way from gonion up to the zygion level, a bit
        # behind the gonion (the temporomandibular joint sits in front of the ear)
        hinge = gon + 0.6 * ((zyg - gon) @ up) * up - 0.15 * ((zyg - gon) @ up) * fwd
        mouth = 0.5 * (p["cheilion_R"] + p["cheilion_L"])
        rel = self.rest - mouth
        h = rel @ up
        # the mandible's skin: below the mouth line ...
        w = _smoothstep((2.0 - h) / 8.0)
        # ... and above the lower border of the mandible (gnathion–gonion line), fading
        # into the neck over 20 mm
        gn = p["gnathion"]
        border_dir = gon - gn
        border_dir = border_dir - (border_dir @ lr) * lr
        border_dir /= np.linalg.norm(border_dir)
        border_n = np.cross(lr, border_dir)
        if border_n @ up < 0:
            border_n = -border_n
        below = (self.rest - gn) @ border_n
        front = _smoothstep(((self.rest - gon) @ fwd + 5.0) / 15.0)   # ... and in front of the ramus
        # the rotations' reach under the border: the floor of the mouth and the submental skin go with them
        neck = self.params.jaw_neck_mm
        w_swing = w * front * (_smoothstep((below + neck) / neck) if neck > 0 else (below >= 0).astype(float))
        w = w * _smoothstep((below + _JAW_NECK_MM) / _JAW_NECK_MM) * front
        # the condyles: on the hinge axis, 80 % of the skin's bigonial half-width apart from the
        # midline (about 100 mm apart on an adult, medial to the skin over the ramus)
        half = 0.4 * (p["gonion_L"] - p["gonion_R"]) @ lr
        return {"axis": lr, "hinge": hinge, "weight": w, "swing_weight": w_swing, "up": up, "fwd": fwd,
                "condyle_R": hinge - half * lr, "condyle_L": hinge + half * lr, "incisal": mouth}

    # ---------------------------------------------------------------- public API

    def activation_vector(self, activations: Mapping[str, float] | np.ndarray | Sequence[float]
                          ) -> np.ndarray:
        """Activation per control, (C,) float64 in [0, 1].

        Parameters
        ----------
        activations : mapping of str to float, or (C,) array in :attr:`controls` order

        Raises
        ------
        InputError
            Unknown control name, wrong length, or a value outside [0, 1].
        """
        c = len(self.controls)
        if isinstance(activations, Mapping):
            a = np.zeros(c)
            for k, v in activations.items():
                k = JAW_ALIASES.get(k, k)
                if k not in self._index:
                    raise InputError(f"unknown muscle or control {k!r} for this model (known: {', '.join(self.controls)})")
                a[self._index[k]] = _check_level("control", k, v)
            return a
        a = np.asarray(activations, dtype=np.float64)
        if a.shape != (c,):
            raise InputError(f"activations should have shape ({c},), shape is {a.shape}")
        if not (np.isfinite(a).all() and (a >= 0).all() and (a <= 1).all()):
            raise InputError("activations should be in [0, 1]")
        return a

    def pose(self, activations: Mapping[str, float] | np.ndarray) -> np.ndarray:
        """Skin at equilibrium under the given activations.

        Parameters
        ----------
        activations : mapping of str to float, or (C,) array
            See :attr:`controls`; absent controls are 0.

        Returns
        -------
        (V, 3) float64, mm
        """
        return self.solve(activations).vertices

    def solve(self, activations: Mapping[str, float] | np.ndarray, *,
              start: np.ndarray | None = None) -> PoseResult:
        """Like :meth:`pose`, with convergence information and an optional warm start."""
        a, clamped = self._enveloped(activations)
        x = self.rest.copy() if start is None else np.array(start, dtype=np.float64)
        target = self._anchor_targets(a)
        if not a.any():
            return PoseResult(self.rest.copy(), 0, True, 0.0, clamped)
        r = self._equilibrium(a, target, x)
        return r if clamped is None else dataclasses.replace(r, jaw_clamped=clamped)

    def sequence(self, activations: Mapping[str, float] | np.ndarray, frames: int, *,
                 start: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        """An animation from ``start`` (default neutral) to ``activations``.

        The activations follow a smooth ramp (smoothstep in time). Quasi-static
        equilibria are solved at ``params.sequence_keyframes`` evenly spaced activation
        levels (each warm-started from the previous one) and the frames in between are
        interpolated linearly in the activation level; with ``sequence_keyframes=0``
        every frame is solved.

        Parameters
        ----------
        activations : mapping or (C,) array
            Final activations.
        frames : int
            Number of frames T >= 2 (the first is ``start``, the last the full pose).
        start : mapping or (C,) array, optional

        Returns
        -------
        (T, V, 3) float64, mm
        """
        ramp, levels, keys = self._keyframes(activations, frames, start)
        if levels is ramp:
            return keys
        # frames between keyframe equilibria: piecewise-linear in the activation level
        j = np.clip(np.searchsorted(levels, ramp, side="right") - 1, 0, len(levels) - 2)
        w = ((ramp - levels[j]) / (levels[j + 1] - levels[j]))[:, None, None]
        return (1 - w) * keys[j] + w * keys[j + 1]

    def sequence_weights(self, activations: Mapping[str, float] | np.ndarray, frames: int
                         ) -> tuple[np.ndarray, np.ndarray]:
        """The animation of :meth:`sequence` from neutral as one morph target and its weight per frame.

        Each frame's weight is the least-squares projection of its displacement onto the final
        pose's. Only the keyframe equilibria are held in memory (``params.sequence_keyframes``
        of them; every frame when that is 0), not the frames.

        Parameters
        ----------
        activations : mapping or (C,) array
            Final activations.
        frames : int
            Number of frames T >= 2.

        Returns
        -------
        final : (V, 3) float64, mm
            The full pose (the morph target is ``final - rest``).
        weights : (T,) float64
            0 at the first frame, 1 at the last.
        """
        ramp, levels, keys = self._keyframes(activations, frames, None)
        disp = keys[-1] - self.rest
        dd = float(np.einsum("ij,ij->", disp, disp))
        if dd == 0:
            return keys[-1], np.zeros(len(ramp))
        key_w = np.einsum("tvk,vk->t", keys - self.rest, disp) / dd
        # frames between keyframes are linear in the level, so their projections are too
        return keys[-1], key_w if levels is ramp else np.interp(ramp, levels, key_w)

    def _keyframes(self, activations, frames: int, start) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ramp (T,), levels (K,), keys (K, V, 3)): the activation ramp, the solved levels, their poses.

        ``levels is ramp`` when every frame is solved.
        """
        if not isinstance(frames, (int, np.integer)) or frames < 2:
            raise InputError(f"frames should be an integer >= 2, got {frames!r}")
        a1 = self._enveloped(activations)[0]
        a0 = np.zeros_like(a1) if start is None else self._enveloped(start)[0]
        ramp = _smoothstep(np.linspace(0.0, 1.0, frames))
        k = self.params.sequence_keyframes
        levels = ramp if (k == 0 or k >= frames) else np.linspace(0.0, 1.0, k)
        keys = np.empty((len(levels), self.n_vertices, 3))
        x = self.rest.copy() if not a0.any() else self.solve(a0).vertices
        for i, r in enumerate(levels):
            a = a0 + r * (a1 - a0)
            if not a.any():
                x = self.rest.copy()
            else:
                x = self._equilibrium(a, self._anchor_targets(a), x).vertices
            keys[i] = x
        return ramp, levels, keys

    def displacement(self, activations: Mapping[str, float] | np.ndarray) -> np.ndarray:
        """``pose(activations) - rest``, (V, 3) mm."""
        return self.pose(activations) - self.rest

    # ---------------------------------------------------------------- internals

    def _jaw_dofs(self, a: np.ndarray) -> tuple[float, float, float, float] | None:
        """(opening, protrusion, left, right) controls of ``a``, or None without a jaw."""
        if self._jaw is None or JAW not in self._index:
            return None
        return tuple(float(a[self._index[k]]) for k in (JAW, JAW_FORWARD, JAW_LEFT, JAW_RIGHT))

    def _jaw_move(self, dofs: tuple[float, float, float, float], points: np.ndarray, weight: np.ndarray,
                  swing_weight: np.ndarray | None = None) -> np.ndarray:
        """Moved ``points`` (N, 3) mm of the mandible, each by ``weight`` (N,) of the jaw's motion.

        ``swing_weight`` (N,), default ``weight``: the share of the rotations (the opening with its slide,
        the lateral swing; ``AnimParams.jaw_neck_mm``); ``weight`` is the protrusion's.

        Opening about the condyle axis, a yaw about a vertical axis near each working condyle for
        each side's lateral excursion (both sides together swing the chin forward, as the two
        lateral pterygoids do), then the slide along the eminence (opening past the hinge phase,
        protrusion).
        """
        o, pr, left, right = dofs
        p = self.params
        jw = self._jaw
        wo = weight if swing_weight is None else swing_weight
        slide = p.jaw_open_slide_mm * min(1.0, max(0.0, (o - p.jaw_rotation_only) / (1 - p.jaw_rotation_only)))
        rel = points - jw["hinge"]
        y = jw["hinge"] + np.einsum("nij,nj->ni", _rotation(jw["axis"], np.deg2rad(p.jaw_max_deg) * o * wo), rel)
        for side, level in ((1.0, left), (-1.0, right)):
            if level > 0:
                pivot = self._jaw_pivot(side)
                # the yaw that moves the incisal point sideways by jaw_lateral_mm
                arm = max(float((jw["incisal"] - pivot) @ jw["fwd"]), 1.0)
                phi = side * p.jaw_lateral_mm * level / arm
                y = pivot + np.einsum("nij,nj->ni", _rotation(jw["up"], phi * wo), y - pivot)
        em = np.deg2rad(p.jaw_eminence_deg)
        slope = np.cos(em) * jw["fwd"] - np.sin(em) * jw["up"]
        return y + (wo * slide + weight * p.jaw_protrusion_mm * pr)[:, None] * slope

    def _jaw_pivot(self, side: float) -> np.ndarray:
        """Vertical axis point of a lateral excursion to the left (``side > 0``) or right: the working
        condyle, moved toward the midline by ``1 - jaw_lateral_pivot``."""
        jw = self._jaw
        work = jw["condyle_L"] if side > 0 else jw["condyle_R"]
        return jw["hinge"] + self.params.jaw_lateral_pivot * (work - jw["hinge"])

    def _condyle_travel(self, dofs: tuple[float, float, float, float]) -> float:
        """Largest forward travel (mm) of the two condyles, projected on the eminence."""
        jw = self._jaw
        c = np.array([jw["condyle_R"], jw["condyle_L"]])
        d = self._jaw_move(dofs, c, np.ones(2)) - c
        return float((d @ jw["fwd"]).max() / np.cos(np.deg2rad(self.params.jaw_eminence_deg)))

    def jaw_envelope(self, activations: Mapping[str, float] | np.ndarray) -> tuple[np.ndarray, dict | None]:
        """Clamp the jaw controls of an activation into the jaw's envelope.

        The envelope (after Posselt's border movements; Zoss et al. 2018 build their jaw rig on
        it): each condyle travels forward along the articular eminence by the opening slide,
        the protrusion and, for the balancing condyle of a lateral excursion, the swing about
        the working side; neither may travel more than ``AnimParams.jaw_condyle_travel_mm``.
        Outside it, protrusion and lateral excursion are scaled down together until the pose
        fits (the opening is always reachable).

        Parameters
        ----------
        activations : mapping of str to float, or (C,) array

        Returns
        -------
        a : (C,) float64
            The activations, jaw controls clamped.
        clamped : dict of str to float or None
            The clamped jaw controls (``jaw``, ``jaw_forward``, ``jaw_left``, ``jaw_right``)
            when the pose was outside the envelope, else None.

        References
        ----------
        Posselt, U. (1952). Studies in the mobility of the human mandible. Acta Odontologica
        Scandinavica 10, suppl. 10.

        Zoss, G., Bradley, D., Bérard, P. & Beeler, T. (2018). An empirical rig for jaw
        animation. ACM Transactions on Graphics 37(4), 59. https://doi.org/10.1145/3197517.3201382
        """
        a = self.activation_vector(activations).copy()
        dofs = self._jaw_dofs(a)
        if dofs is None:
            return a, None
        o, pr, le, ri = dofs
        lim = self.params.jaw_condyle_travel_mm
        if self._condyle_travel(dofs) <= lim + 1e-9:
            return a, None
        lo, hi = 0.0, 1.0      # the largest common scale of protrusion and lateral excursion that fits
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self._condyle_travel((o, mid * pr, mid * le, mid * ri)) <= lim else (lo, mid)
        for k in (JAW_FORWARD, JAW_LEFT, JAW_RIGHT):
            a[self._index[k]] *= lo
        return a, {k: float(a[self._index[k]]) for k in (JAW, JAW_FORWARD, JAW_LEFT, JAW_RIGHT)}

    def _enveloped(self, activations) -> tuple[np.ndarray, dict | None]:
        """:meth:`jaw_envelope`, with a warning when it clamped."""
        a, clamped = self.jaw_envelope(activations)
        if clamped is not None:
            log.warning("jaw pose outside its envelope (condyle travel over %.1f mm): clamped to %s",
                        self.params.jaw_condyle_travel_mm, ", ".join(f"{k} {v:.2f}" for k, v in clamped.items()))
        return a, clamped

    def _anchor_targets(self, a: np.ndarray) -> np.ndarray:
        """Skull anchor displacement per vertex (the jaw's rotation and translation), (V, 3) mm.

        The mandible's anchors (weighted by the mandible's skin weight, so the motion fades into
        the cheeks and the neck) open about the condyle axis, swing about a vertical axis through
        the working condyle (lateral excursion) and translate along the eminence (opening slide and
        protrusion).
        """
        t = np.zeros_like(self.rest)
        dofs = self._jaw_dofs(a)
        if dofs is None or not any(dofs):
            return t
        jw = self._jaw
        idx = np.flatnonzero(np.maximum(jw["weight"], jw["swing_weight"]) > 1e-4)
        anc = self.anchors[idx]
        y = self._jaw_move(dofs, anc, jw["weight"][idx], jw["swing_weight"][idx])
        t[idx] = y - anc
        return t

    def _internal(self, x: np.ndarray, target: np.ndarray, kc_scale: float = 1.0) -> np.ndarray:
        """Spring forces at positions x (edge, tissue, bending, contact, area), (V, 3) mN.

        ``kc_scale`` scales the contact stiffness (the continuation of ``contact_ramp``).
        """
        m = self._measures(x, target)
        d, ln = m.edges                                      # (E, 3) = x[e1] - x[e0]
        fe = (self._ke * (ln - self.rest_lengths) / np.maximum(ln, 1e-12))[:, None] * d
        out = -(self._inc_t @ fe)                              # +fe on e0, -fe on e1
        out -= m.tissue[1]
        out -= m.bending[1]
        if self.params.contact_stiffness > 0:
            i, gap, n = m.penetration
            out[i] += (kc_scale * self._kc[i] * gap)[:, None] * n
        rv, short, g, coef = m.rank_one
        if len(rv):
            np.add.at(out, rv, (2 * coef * short)[:, None, None] * g)
        if self.params.volume_stiffness > 0:
            short, gs = m.volume_terms
            out += (gs.T @ (2 * self._vol_coef * short)).reshape(-1, 3)
        return out

    def _measures(self, x: np.ndarray, target: np.ndarray) -> _Iterate:
        """The measures of the solver's iterate ``x`` under the anchor motion ``target``, each computed once.

        A Newton iteration needs the same edge vectors, spring forces, contact set, compressed
        triangles and prism volumes for its energy, its force and its stiffness, and the energy of
        the accepted trial point is the next iteration's: they are kept for the last ``x`` and
        ``target`` objects asked for (the solver never changes an iterate in place;
        :meth:`_equilibrium` drops them when it returns).
        """
        hit = self._iterate
        if hit is None or hit.x is not x or hit.target is not target:
            hit = self._iterate = _Iterate(self, x, target)
        return hit

    def _volumes(self, x: np.ndarray, target: np.ndarray, gradient: bool = False):
        """Volumes (K,) mm³ of the layer's prisms at skin positions ``x`` (bottoms moved by ``target``).

        The bottoms' share of the computation is kept for the last ``target`` object (a pose's).
        """
        hit = self._vol_base
        if hit is None or hit[0] is not target:
            moved = target[self._vol_verts]
            base = _PrismBottoms(self._vol_bottom + moved) if moved.any() else self._vol_rest_base
            hit = self._vol_base = (target, base)
        return _prism_volumes_over(tuple(x[i] for i in self._vol_corner), hit[1], gradient=gradient)

    def _volume_terms(self, x: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """The volume penalty's measure: ``1 - V/V0`` per prism (K,) and ``∂(V/V0)/∂x`` as a sparse (K, 3V) matrix.

        Kept with the iterate's other measures (:meth:`_measures`).
        """
        return self._measures(x, target).volume_terms

    def _volume_terms_at(self, x: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        vol, g = self._volumes(x, target, gradient=True)
        g /= self._vol0[:, None, None]
        gs = sp.csr_matrix((g.reshape(-1), self._vol_cols, self._vol_indptr), shape=(len(vol), 3 * self.n_vertices))
        return 1.0 - vol / self._vol0, gs

    def layer_volumes(self, vertices: np.ndarray, activations: Mapping[str, float] | np.ndarray | None = None
                      ) -> np.ndarray:
        """Volumes of the soft-tissue layer's prisms (:attr:`volume_faces`) under a posed skin.

        Parameters
        ----------
        vertices : (V, 3) float64, mm
            A posed skin (e.g. :meth:`pose`'s result).
        activations : mapping or (C,) array, optional
            The pose's activations: the jaw controls move the prisms' bottoms with the mandible.

        Returns
        -------
        (K,) float64, mm³
            The rest volumes for the rest skin.
        """
        x = np.asarray(vertices, dtype=np.float64)
        if x.shape != self.rest.shape:
            raise InputError(f"vertices should have shape {self.rest.shape}, shape is {x.shape}")
        target = (np.zeros_like(self.rest) if activations is None
                  else self._anchor_targets(self._enveloped(activations)[0]))
        return self._volumes(x, target)

    def _rank_one(self, x: np.ndarray):
        """The one-sided quadratic terms of a scalar linear-ish measure: area compression and margin contact.

        Returns
        -------
        verts : (K, 3) int64
            The three vertices of each term (a triangle's corners; a margin vertex and the
            opposite segment's ends).
        short : (K,) float64
            How far the measure fell below its threshold (``> 0``).
        grad : (K, 3, 3) float64
            The measure's gradient at the three vertices.
        coef : (K,) float64
            Energy ``coef × short²`` of each term (mN/mm).
        """
        parts = []
        if self.params.area_stiffness > 0:
            fi, short, g = self._compression(x)
            parts.append((self.faces[fi], short, g, self.params.area_stiffness * self._fa0[fi]))
        if self.params.margin_stiffness > 0 and len(self._margin_verts):
            gap = np.einsum("pkj,pkj->p", self._margin_coef, x[self._margin_verts])
            i = np.flatnonzero(gap < self.params.margin_clearance_mm)
            parts.append((self._margin_verts[i], self.params.margin_clearance_mm - gap[i], self._margin_coef[i],
                          np.full(len(i), 0.5 * self.params.margin_stiffness)))
        if not parts:
            return np.zeros((0, 3), np.int64), np.zeros(0), np.zeros((0, 3, 3)), np.zeros(0)
        return tuple(np.concatenate(c) for c in zip(*parts, strict=True))

    def _clear_margins(self, x: np.ndarray, rounds: int = 20) -> np.ndarray:
        """Project out what is left of a margin crossing after the solve (the gap of every pair ≥ 0)."""
        if not len(self._margin_verts) or self.params.margin_stiffness <= 0:
            return x
        x = x.copy()
        for _ in range(rounds):
            gap = np.einsum("pkj,pkj->p", self._margin_coef, x[self._margin_verts])
            i = np.flatnonzero(gap < 0)
            if not len(i):
                break
            c = self._margin_coef[i]
            # the smallest move of the three vertices that opens the pair's gap to +1 µm
            lam = (1e-3 - gap[i]) / np.einsum("pkj,pkj->p", c, c)
            dx = np.zeros_like(x)
            np.add.at(dx, self._margin_verts[i], lam[:, None, None] * c)
            cnt = np.bincount(self._margin_verts[i].ravel(), minlength=len(x))
            x += dx / np.maximum(cnt, 1)[:, None]
        return x

    def _compression(self, x: np.ndarray):
        """Triangles whose signed area (in their rest normal) fell below ``area_min`` of the rest area.

        Returns
        -------
        index : (K,) int64
        short : (K,) float64
            ``area_min - s`` with ``s`` the signed area ratio (negative: inverted).
        grad : (K, 3, 3) float64, 1/mm
            ``∂s/∂x`` of the three corners.
        """
        s = self._signed_area_ratio(x)
        fi = np.flatnonzero(s < self.params.area_min)
        n0 = self._fn0[fi]
        a, b, c = (x[self.faces[fi, i]] for i in range(3))
        k = (0.5 / np.maximum(self._fa0[fi], 1e-12))[:, None]
        g = np.stack([k * np.cross(n0, c - b), k * np.cross(n0, a - c), k * np.cross(n0, b - a)], axis=1)
        return fi, self.params.area_min - s[fi], g

    def _penetration(self, x: np.ndarray, target: np.ndarray):
        """Vertices closer to their skull anchor than the clearance: (index, depth below it mm, anchor dir)."""
        h = np.einsum("ij,ij->i", x - self.anchors - target, self.anchor_dir)
        gap = np.minimum(self.depth, self.params.clearance_mm) - h
        i = np.flatnonzero(gap > 0)
        return i, gap[i], self.anchor_dir[i]

    def _tissue(self, u: np.ndarray) -> np.ndarray:
        """Anisotropic tissue spring force magnitude K_t u, (V, 3)."""
        un = np.einsum("ij,ij->i", u, self.anchor_dir)
        return (self.k_shear[:, None] * u
                + ((self.k_normal - self.k_shear) * un)[:, None] * self.anchor_dir)

    def _newton_system(self, x: np.ndarray, terms, target: np.ndarray, kc_scale: float = 1.0):
        """Gauss–Newton stiffness at x and its preconditioner, as functions (V, 3) -> (V, 3).

        The stiffness: edge springs (compressive transverse terms dropped), tissue,
        bending and pre-tension, the muscle pull's lateral stiffness
        ``m/r (I - u uᵀ)``, the skull-contact springs and the area penalty.

        The preconditioner is the factorised isotropic rest stiffness ``P``, corrected
        (``AnimParams.precond_local``) on the set ``S`` of vertices where the stiff
        contact and area terms act: with ``C = R_S H_SS⁻¹ R_Sᵀ`` the exact solve on
        ``S``, the symmetric two-level preconditioner
        ``M⁻¹ = C + (I - C H) P⁻¹ (I - H C)`` (``I - M⁻¹H = (I - CH)(I - P⁻¹H)(I - CH)``),
        symmetric positive definite because ``I - CH`` is an H-orthogonal projector.
        It needs the columns ``H[:, S]`` only, assembled here.

        Returns
        -------
        op, precond : callable
        """
        m = self._measures(x, target)
        d, ln = m.edges
        ln = np.maximum(ln, 1e-12)
        e = d / ln[:, None]
        c = np.maximum(0.0, 1.0 - self.rest_lengths / ln) * self._ke
        kp = self._ke - c
        n = self.n_vertices
        # per-vertex 3x3 blocks: tissue, muscle pull, contact
        blk_i: list[np.ndarray] = []
        blk: list[np.ndarray] = []
        if terms is not None:
            idx, mag, _ = terms
            dm, rm = m.muscle(terms)
            rm = np.maximum(rm, 1e-6)
            u = dm / rm[:, None]
            blk_i.append(idx)
            blk.append((mag / rm)[:, None, None] * (np.eye(3) - u[:, :, None] * u[:, None, :]))
        if self.params.contact_stiffness > 0:
            pi_, _, pn = m.penetration
            blk_i.append(pi_)
            blk.append((kc_scale * self._kc[pi_])[:, None, None] * (pn[:, :, None] * pn[:, None, :]))
        else:
            pi_ = np.zeros(0, dtype=np.int64)
        if blk_i:
            bi = np.concatenate(blk_i)
            bv = np.concatenate(blk)
            ub, inv = np.unique(bi, return_inverse=True)
            bsum = np.zeros((len(ub), 3, 3))
            np.add.at(bsum, inv, bv)
        else:
            ub, bsum = np.zeros(0, dtype=np.int64), np.zeros((0, 3, 3))
        avf, _, ag, aw = m.rank_one
        aw = 2 * aw
        af = np.arange(len(avf))

        def op(v: np.ndarray) -> np.ndarray:
            dv = self._inc @ v
            y = c[:, None] * dv + (kp * np.einsum("ij,ij->i", dv, e))[:, None] * e
            out = self._inc_t @ y + self._tissue(v) + self._bend_pre @ v
            if len(ub):
                out[ub] += np.einsum("nij,nj->ni", bsum, v[ub])
            if len(af):
                gv = aw * np.einsum("ncj,ncj->n", ag, v[avf])
                np.add.at(out, avf, gv[:, None, None] * ag)
            return out

        if self.params.volume_stiffness > 0 and len(self._vol0):
            _, gs = m.volume_terms
            vw = 2 * self._vol_coef
            order, t_ind, t_ptr = self._vol_t
            gst = sp.csr_matrix((gs.data[order], t_ind, t_ptr), shape=gs.shape[::-1])   # gs.T.tocsr()
            op_nv = op

            def op(v: np.ndarray) -> np.ndarray:
                return op_nv(v) + (gst @ (vw * (gs @ v.ravel()))).reshape(-1, 3)
        else:
            gs = None
        sv = np.unique(np.r_[pi_, avf.ravel()]) if len(af) else pi_
        log.debug("local preconditioner on %d vertices (%d in contact, %d compressed triangles)",
                  len(sv), len(pi_), len(af))
        if not self.params.precond_local or len(sv) == 0:
            return op, self._solve
        hs = self._hessian_columns(sv, c, kp, e, ub, bsum, avf if len(af) else None,
                                   aw if len(af) else None, ag if len(af) else None)
        dof = (3 * sv[:, None] + np.arange(3)).ravel()
        if gs is not None:
            # the volume term's columns (gsᵀ W gs)[:, S] as ((W gs[:, S])ᵀ gs)ᵀ: the product runs over the few
            # prisms at S, not over all of gsᵀ
            gsw = gs[:, dof]
            gsw.data *= np.repeat(vw, np.diff(gsw.indptr))
            hs = (hs + (gsw.T.tocsr() @ gs).T).tocsr()
        try:
            # sparse: S holds up to a few thousand vertices early in a solve
            lu = sla.splu(hs[dof].tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                          options={"SymmetricMode": True})
        except RuntimeError:
            return op, self._solve
        hst = hs.T.tocsr()

        def precond(r: np.ndarray) -> np.ndarray:
            rf = r.ravel()
            z1 = lu.solve(rf[dof])
            r1 = rf - hs @ z1
            z = self._solve(r1.reshape(n, 3))
            zf = z.ravel()
            zf[dof] += z1
            zf[dof] += lu.solve(rf[dof] - hst @ zf)
            return z

        return op, precond

    def _hessian_columns(self, sv: np.ndarray, c, kp, e, ub, bsum, avf, aw, ag) -> sp.csr_matrix:
        """Columns ``H[:, S]`` of the Gauss–Newton stiffness, (3V, 3|S|) sparse, interleaved x, y, z.

        Same terms as the operator of :meth:`_newton_system`, assembled only for the
        degrees of freedom of the vertices ``sv``.
        """
        n = self.n_vertices
        loc = np.full(n, -1, dtype=np.int64)
        loc[sv] = np.arange(len(sv))
        rows, cols, vals = [], [], []
        eye = np.eye(3)

        def put(rv: np.ndarray, cl: np.ndarray, b: np.ndarray) -> None:
            # 3x3 blocks b[k] at vertex row rv[k], local column cl[k]
            rows.append(np.broadcast_to((3 * rv)[:, None, None] + np.arange(3)[None, :, None], b.shape).ravel())
            cols.append(np.broadcast_to((3 * cl)[:, None, None] + np.arange(3)[None, None, :], b.shape).ravel())
            vals.append(b.ravel())

        e0, e1 = self.edges[:, 0], self.edges[:, 1]
        for a_, b_ in ((e0, e1), (e1, e0)):
            k = np.flatnonzero(loc[a_] >= 0)
            if len(k):
                bl = c[k, None, None] * eye + kp[k, None, None] * (e[k, :, None] * e[k, None, :])
                put(a_[k], loc[a_[k]], bl)
                put(b_[k], loc[a_[k]], -bl)
        # tissue
        dn = self.anchor_dir[sv]
        put(sv, np.arange(len(sv)), self.k_shear[sv, None, None] * eye
            + (self.k_normal - self.k_shear)[sv, None, None] * (dn[:, :, None] * dn[:, None, :]))
        # bending and pre-tension (scalar, the same on every coordinate)
        bc = self._bend_pre_csc[:, sv].tocsr().tocoo()    # self._bend_pre[:, sv], faster
        for k in range(3):
            rows.append(3 * bc.row + k)
            cols.append(3 * bc.col + k)
            vals.append(bc.data)
        # muscle pull and contact blocks
        k = np.flatnonzero(loc[ub] >= 0)
        if len(k):
            put(ub[k], loc[ub[k]], bsum[k])
        # area penalty: rank-one 9x9 per face, every corner in S
        if avf is not None:
            for ia in range(3):
                for ib in range(3):
                    put(avf[:, ia], loc[avf[:, ib]], aw[:, None, None] * (ag[:, ia, :, None] * ag[:, ib, None, :]))
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(3 * n, 3 * len(sv)))

    def _pcg(self, op, b: np.ndarray, rtol: float, maxiter: int, precond=None) -> tuple[np.ndarray, int]:
        """Preconditioned conjugate gradients on (V, 3) arrays (3 coupled right-hand sides).

        :func:`scipy.sparse.linalg.cg` on the flattened system, stopping when
        ``|r| < rtol |b|``; returns the solution and the number of iterations (``maxiter``
        when it did not converge). ``precond`` (default: the factorised rest stiffness) maps
        a residual to a step.
        """
        solve = self._solve if precond is None else precond
        shape = b.shape
        n = b.size
        a_op = sla.LinearOperator((n, n), matvec=lambda v: op(v.reshape(shape)).ravel(), dtype=np.float64)
        m_op = sla.LinearOperator((n, n), matvec=lambda v: solve(v.reshape(shape)).ravel(), dtype=np.float64)
        steps = [0]

        def count(_x) -> None:
            steps[0] += 1

        x, info = sla.cg(a_op, b.ravel(), rtol=rtol, atol=0.0, maxiter=maxiter, M=m_op, callback=count)
        return x.reshape(shape), (maxiter if info > 0 else steps[0])

    def _muscle_terms(self, a: np.ndarray):
        """Concatenated (index, magnitude, pull) of the active muscle controls."""
        am = a[: len(self.fields)]
        sel = [i for i in np.flatnonzero(am > 0) if len(self.fields[i].index)]
        if not sel:
            return None
        idx = np.concatenate([self.fields[i].index for i in sel])
        mag = np.concatenate([am[i] * self._force[i] for i in sel])
        pull = np.concatenate([self.fields[i].pull for i in sel])
        return idx, mag, pull

    def _muscle_force(self, terms, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        out = np.zeros_like(x)
        if terms is None:
            return out
        idx, mag, _ = terms
        d, ln = self._measures(x, target).muscle(terms)
        w = np.where(ln > 1e-9, mag / np.maximum(ln, 1e-12), 0.0)
        for k in range(3):
            out[:, k] = np.bincount(idx, weights=w * d[:, k], minlength=self.n_vertices)
        return out

    def _energy(self, terms, x: np.ndarray, target: np.ndarray, kc_scale: float = 1.0) -> float:
        """Total potential energy (mN·mm) whose negative gradient is the force."""
        m = self._measures(x, target)
        e = m.spring_energy()
        if self.params.contact_stiffness > 0:
            i, gap, _ = m.penetration
            e += 0.5 * float((kc_scale * self._kc[i] * gap ** 2).sum())
        _, short, _, coef = m.rank_one
        e += float((coef * short ** 2).sum())
        if self.params.volume_stiffness > 0:
            short = m.volume_terms[0]
            e += float((self._vol_coef * short ** 2).sum())
        if terms is not None:
            e += float((terms[1] * m.muscle(terms)[1]).sum())
        return e

    def _contact_scale(self, iteration: int) -> float:
        """Contact stiffness factor of Newton iteration ``iteration`` (1-based): the continuation."""
        p = self.params
        return min(1.0, p.contact_ramp ** (iteration - 1 - p.contact_ramp_steps))

    def _equilibrium(self, a: np.ndarray, target: np.ndarray, x: np.ndarray) -> PoseResult:
        p = self.params
        self._iterate = None
        terms = self._muscle_terms(a)
        jac_terms = terms if p.muscle_jacobian else None
        upd = np.inf
        it = 0
        kc = 1.0
        for it in range(1, p.max_iterations + 1):
            kc = self._contact_scale(it)
            e_cur = self._energy(terms, x, target, kc)
            r = self._muscle_force(terms, x, target) + self._internal(x, target, kc)
            op, precond = self._newton_system(x, jac_terms, target, kc)
            step, n_cg = self._pcg(op, r, p.cg_rtol, p.cg_max_iterations, precond)
            if not np.isfinite(step).all():
                raise FitError("expression solve diverged", "NON_CONVERGENCE")
            full = float(np.sqrt((step ** 2).sum(axis=1)).max())
            # backtracking on the energy (the skin may buckle under compression)
            t = 1.0
            for _ in range(6):
                xt = x + t * step
                e_new = self._energy(terms, xt, target, kc)
                if e_new <= e_cur + 1e-4 * t * _dot(-r, step):
                    break
                t *= 0.5
            else:
                xt = x + t * step
            # the accepted trial point itself (its measures are the next iteration's)
            xn = xt if p.contact_stiffness > 0 else self._clear_skull(xt, target)
            upd = float(np.sqrt(((xn - x) ** 2).sum(axis=1)).max())
            log.debug("Newton %d: %d CG iterations, step %.2f, update %.4f mm (full step %.4f mm)",
                      it, n_cg, t, upd, full)
            x = xn
            if upd < p.tol_mm and kc == 1.0:
                break
        # the contact penalty leaves a small residual penetration: remove it (with
        # contact_stiffness = 0 every step was already projected)
        x = self._clear_margins(self._clear_skull(x, target))
        # a sliver triangle (a fitted skin's mouth corner, 0.01-0.05 mm²) can be left turned over by the solve:
        # its corners take the smoothest displacement the skin around them allows (mesh.unfold, as the skin fit)
        x, n_turned, _ = unfold(x, self.rest, self.faces)
        if n_turned:
            x = self._clear_margins(x)
        self._iterate = None
        conv = upd < p.tol_mm and kc == 1.0
        if not conv:
            log.info("expression solve stopped after %d iterations (update %.3g mm)", it, upd)
        return PoseResult(x, it, conv, upd)

    def _clear_skull(self, x: np.ndarray, target: np.ndarray, rounds: int = 6) -> np.ndarray:
        """Push vertices that came too close to (or into) their skull anchor back out.

        The push moves each vertex alone, along its anchor direction; where that would turn a
        triangle over (a crease of thin tissue, the lips' inner surface against the teeth) the pushes
        of its corners are halved, up to ``rounds`` times, then dropped: a sub-millimetre
        penetration is left there rather than a folded triangle.
        """
        anc = self.anchors + target
        h = np.einsum("ij,ij->i", x - anc, self.anchor_dir)
        lim = np.minimum(self.depth, self.params.clearance_mm)
        bad = h < lim
        if not bad.any():
            return x
        push = np.where(bad, lim - h, 0.0)[:, None] * self.anchor_dir
        ok0 = self._signed_area_ratio(x) > 0
        for r in range(rounds + 1):
            xn = x + push
            turned = ok0 & (self._signed_area_ratio(xn) <= 0)
            if not turned.any():
                return xn
            corners = np.unique(self.faces[turned])
            push[corners] *= 0.5 if r < rounds else 0.0
        return x + push

    def _signed_area_ratio(self, x: np.ndarray) -> np.ndarray:
        """Each triangle's area projected on its rest normal over its rest area, (F,) (negative: turned over)."""
        f = self.faces
        a = x[f[:, 0]]
        return 0.5 * np.einsum("ij,ij->i", np.cross(x[f[:, 1]] - a, x[f[:, 2]] - a), self._fn0) / np.maximum(
            self._fa0, 1e-12)


class _Iterate:
    """The measures of one iterate ``x`` of the pose solve under the anchor motion ``target``,
    each computed on first use (:meth:`Animator._measures`).

    Every result is what the solver's functions computed themselves before (the same operations in
    the same order), so a pose does not depend on which function asked first.
    """

    def __init__(self, anim: Animator, x: np.ndarray, target: np.ndarray) -> None:
        self.anim, self.x, self.target = anim, x, target
        self._muscle: tuple | None = None

    @functools.cached_property
    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Edge vectors ``x[e1] - x[e0]`` (E, 3) mm and their lengths (E,) mm."""
        d = self.anim._inc @ self.x
        return d, np.linalg.norm(d, axis=1)

    @functools.cached_property
    def tissue(self) -> tuple[np.ndarray, np.ndarray]:
        """The tissue springs' stretch ``x - rest - target`` and their force magnitude, (V, 3) each."""
        ut = self.x - self.anim.rest - self.target
        return ut, self.anim._tissue(ut)

    @functools.cached_property
    def bending(self) -> tuple[np.ndarray, np.ndarray]:
        """The displacement ``x - rest`` and the bending and pre-tension force magnitude on it, (V, 3) each."""
        u = self.x - self.anim.rest
        return u, self.anim._bend_pre @ u

    def spring_energy(self) -> float:
        """Energy of the edge, tissue, bending and pre-tension springs, mN·mm."""
        a = self.anim
        _, ln = self.edges
        e = 0.5 * float((a._ke * (ln - a.rest_lengths) ** 2).sum())
        ut, ft = self.tissue
        e += 0.5 * _dot(ut, ft)
        u, fb = self.bending
        e += 0.5 * _dot(u, fb)
        return e

    @functools.cached_property
    def penetration(self):
        """:meth:`Animator._penetration` of the iterate."""
        return self.anim._penetration(self.x, self.target)

    @functools.cached_property
    def rank_one(self):
        """:meth:`Animator._rank_one` of the iterate (the compressed triangles and the margin contact)."""
        return self.anim._rank_one(self.x)

    @functools.cached_property
    def volume_terms(self):
        """:meth:`Animator._volume_terms_at` of the iterate."""
        return self.anim._volume_terms_at(self.x, self.target)

    def muscle(self, terms) -> tuple[np.ndarray, np.ndarray]:
        """Vectors from the muscle terms' skin vertices to their pull points (N, 3) mm and their lengths (N,)."""
        got = self._muscle
        if got is None or got[0] is not terms:
            idx, _, pull = terms
            d = pull - self.x[idx]
            got = self._muscle = (terms, d, np.linalg.norm(d, axis=1))
        return got[1], got[2]
