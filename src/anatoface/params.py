"""The reconstruction's parameters, one frozen dataclass per stage.

Each stage of :func:`anatoface.reconstruct` reads its own parameters:

- :class:`AlignParams`: landmark snapping and symmetry, the pose search, rigid ICP;
- :class:`RestShapeParams`: the rest shape (identity prior, landmark warp) and the levels;
- :class:`FitParams`: the skin's mass-spring-damper system, its schedule and convergence (what
  :func:`anatoface.skin.fit_skin` integrates; TOML table ``[spring]``);
- :class:`CorrespondenceParams`: how the skin finds the scan (distance, angle, robust weights);
- :class:`FinishParams`: tangential relaxation, filling the unobserved skin, unfolding.

:class:`ReconstructParams` composes them (one TOML table per stage). The command line's options
are flat: :class:`FlatParams` is every parameter in one flat frozen dataclass (it *is* each stage's
dataclass, by inheritance), the form the options, older configs and older callers use;
:meth:`ReconstructParams.from_flat` groups it (or a flat mapping) by stage and
:meth:`ReconstructParams.flat` flattens it again. Passing a :class:`FlatParams` to
:func:`anatoface.reconstruct` or :func:`anatoface.skin.fit_skin` still works, with a
``DeprecationWarning``. Units, ranges and help live in each field's metadata
(:func:`anatoface.paramspec.param`) and drive both the validation and the command-line options.
Units: mm, kg, s; forces in mN, stiffnesses in mN/mm.

Examples
--------
>>> p = ReconstructParams(align=AlignParams(icp=False))
>>> p.flat().icp, p.flat().alpha
(False, 1.0)
>>> g = ReconstructParams.from_flat({"alpha": 2.0, "icp": False})
>>> g.spring.alpha, g.align.icp, type(g.spring).__name__
(2.0, False, 'FitParams')
>>> ReconstructParams().replace(fine_feature_scale=0.0, icp=False).align.icp
False
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .errors import InputError
from .io.structured import load_toml
from .pairs import CorrespondenceParams
from .paramspec import help_text, param, param_label, validate
from .prototype.skin import N_IDENTITY_MODES

#: a fit from fewer landmarks than this (fewer than half the prototype's 23) counts as one from few: the default
#: of both the rest shape's affine ICP (``affine_icp_below``) and the finish's bending-dominated relaxation
#: (``slide_bending_below``), which ADR 027 and ADR 030 set at the same point
FEW_LANDMARKS = 12


@dataclass(frozen=True)
class AlignParams:
    """Alignment of the prototype to the scan: landmarks, pose search, rigid ICP."""

    snap_landmarks_mm: float = param(
        3.0, unit="mm", ge=0,
        help="Scan landmarks within this distance of the scan are first moved onto its surface (the tangent plane "
             "at the nearest scan point); farther ones (over holes) stay. 0 disables.")
    landmark_symmetry: float = param(
        0.0, ge=0, le=1,
        help="Share (0-1) of the landmark set's asymmetry removed before the fit (each landmark moves towards the "
             "mirror image of its partner through the face's midplane). Removes annotation noise and the face's "
             "own asymmetry with it: leave it at 0 for asymmetry studies.")
    max_landmark_distance_mm: float = param(
        20.0, unit="mm", gt=0,
        help="After alignment, scan landmarks farther than this from the scan are reported; most of them (or any "
             "beyond 5x this) that far is an input error.")
    icp: bool = param(True, help="Refine the landmark similarity by robust rigid ICP.")
    icp_iterations: int = param(20, ge=1, help="Iterations of the rigid ICP.")
    icp_trim: float = param(0.8, gt=0, le=1, help="Share of ICP pairs kept (0 < . <= 1).")
    icp_landmark_weight: float = param(0.3, ge=0, lt=1, help="Share (0-1) of the ICP solve given to the landmark "
                                                              "pairs.")
    pose_search: bool = param(
        True,
        help="Without landmarks: search the scan's pose first (24 orientations x 10 placements and the scan's own "
             "frame, multi-start ICP), so scans in any scanner frame work. Off: the scan must already be roughly in "
             "the prototype's frame (mm, y up, facing +z).")
    landmark_free_refit: bool = param(
        True,
        help="Without landmarks: after the first fit, fit again from its landmark vertices as if they had been "
             "given, so the elastic forces keep the layout the first fit found.")

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class RestShapeParams:
    """The rest shape of the skin's spring system and the levels it is fitted on."""

    levels: Literal["coarse+full", "full", "coarse"] = param(
        "coarse+full",
        help="Coarse-to-fine (the coarse prototype level, upsampled, then the full level), the full level only, or "
             "the coarse level only (upsampled; fast previews and tests).")
    landmark_warp: bool = param(
        True,
        help="After the alignment, warp the prototype skin smoothly so that its landmarks meet the scan's (needs "
             ">= 5 landmarks); the warped skin is the rest shape, so the elastic forces keep the layout the "
             "landmarks set.")
    landmark_warp_smoothing: float = param(0.1, ge=0, help="Regularisation of that warp (0 = exact; larger "
                                                             "tolerates noisier landmarks).")
    landmark_warp_falloff_mm: float = param(
        60.0, unit="mm", gt=0,
        help="The warp's displacement fades with the distance to the nearest landmark (Gaussian of this length), "
             "so landmarks on the middle of the face do not extrapolate over the ears and jaw.")
    affine_icp: bool = param(
        False,
        help="Before the warp, fit an affine map of the aligned skin's face region to the scan (robust "
             "point-to-plane ICP, the landmarks as constraints), so the face's proportions come from its whole "
             "surface and not from the landmarks alone. Helps neutral faces with few landmarks; off by default, "
             "since an expression (an open or smiling mouth) misleads it (ADR 018), but see affine_icp_below.")
    affine_icp_below: int = param(
        FEW_LANDMARKS, ge=0, note="0 = only with affine_icp",
        help="Run that affine ICP also when the fit has fewer landmarks than this and no identity prior (by default "
             "fewer than half the prototype's 23: five or eleven given points leave the face's proportions beyond "
             "them to the prototype; ADR 027).")
    affine_stiffness: float = param(0.001, ge=0, help="Affine map: weight holding it towards the alignment's "
                                                      "similarity (against the data's 1).")
    affine_landmark_weight: float = param(1.0, ge=0, help="Affine map: weight of the landmarks against the "
                                                          "data's 1.")
    identity_modes: int = param(
        0, ge=0, le=N_IDENTITY_MODES, note="0 = no identity prior",
        help="Identity prior: before the warp, morph the prototype by this many ICT identity modes fitted to the "
             "scan and the landmarks. 0 = off. Needs the modes file from ANATOFACE_DATA.")
    identity_data_sigma_mm: float = param(
        0.5, unit="mm", gt=0, help="Identity prior: standard deviation of a scan point's point-to-plane residual.")
    identity_landmark_sigma_mm: float = param(1.0, unit="mm", gt=0,
                                              help="Identity prior: standard deviation of a landmark's residual.")
    identity_huber_mm: float = param(0.5, unit="mm", gt=0,
                                     help="Identity prior: Huber threshold of the point-to-plane residuals.")
    identity_falloff_mm: float = param(
        30.0, unit="mm", gt=0,
        help="Identity prior: the morph fades with the distance from the face vertices that found the scan "
             "(Gaussian of this length); inf keeps all of it.")

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class FitParams:
    """The skin's mass-spring-damper system (Zhang et al. 2005, section 3): forces, schedule, solver.

    What :func:`anatoface.skin.fit_skin` integrates (with a :class:`CorrespondenceParams` for the data
    pairs); the ``[spring]`` table of a TOML config and :attr:`ReconstructParams.spring`. The flat
    union of every stage's parameters is :class:`FlatParams`; the old name ``SpringParams`` of this
    class is still importable, with a ``DeprecationWarning`` (ADR 011).
    """

    integrator: Literal["implicit", "verlet"] = param(
        "implicit", help="Quasi-static projective-dynamics solver (faster) or the paper's explicit Verlet-leapfrog "
                         "integrator.")
    alpha: float = param(1.0, unit="mN", gt=0, help="Data-force strength alpha (paper Eq. 2).")
    h_norm: float = param(1.0, unit="mm", gt=0, help="Data-force normalising length H; the data spring stiffness is "
                                                      "alpha/H per vertex of average area.")
    beta: float = param(2.0, unit="mN", ge=0, help="Feature-force strength beta (paper Eq. 3).")
    l_norm: float = param(1.0, unit="mm", gt=0, help="Feature-force normalising length L (stiffness beta/L).")
    q_ref: int = param(2, ge=0, help="Vertices within this many edge hops of a landmark's vertex are dragged with "
                                     "it on the full level (linear falloff).")
    fine_feature_scale: float = param(0.1, ge=0, help="Multiplier of beta on the full level (landmarks are noisy; "
                                                      "the data decide).")
    spring_stiffness: float = param(0.5, unit="mN/mm", ge=0, help="Edge-spring stiffness (rest lengths = the rest "
                                                                  "shape's edge lengths).")
    shape_stiffness: float = param(1.0, unit="mN/mm", ge=0, help="Stiffness of the displacement membrane (resists "
                                                                 "sliding and folding).")
    shape_local: Literal["linear", "rigid", "similar"] = param(
        "linear",
        help="Local frames of that membrane (anatoface.skin.asap): 'linear' keeps every edge vector as in the rest "
             "shape; 'rigid' / 'similar' keep every one-ring as-rigid / as-similar-as-possible to its rest shape (a "
             "rotation, or a rotation and scale, per vertex, re-estimated in every local/global sweep).")
    bending_stiffness: float = param(0.0, unit="mN/mm", ge=0, help="Stiffness of the displacement bending term "
                                                                   "|L(x - X)|^2.")
    coarse_schedule: tuple[float, ...] = param((8.0, 2.0, 0.5), items_gt=0,
                                               help="Stiffness multipliers of the coarse level's stages, stiff to "
                                                    "relaxed.")
    fine_schedule: tuple[float, ...] = param((0.5, 0.15, 0.05), items_gt=0,
                                             help="Stiffness multipliers of the full level's stages, stiff to relaxed.")
    density: float = param(1e-6, unit="kg/mm^2", gt=0, help="Areal skin density; vertex masses are density x vertex "
                                                            "area.")
    damping_ratio: float = param(1.0, ge=0, help="Explicit integrator: damping ratio of the data springs.")
    dt_safety: float = param(0.9, gt=0, lt=1, help="Explicit time step as a fraction of the stability limit.")
    verlet_steps: int = param(60, ge=1, help="Explicit steps between correspondence updates.")
    implicit_dt: float = param(0.03, unit="s", gt=0, help="Proximal time step of the implicit solver (inertia term "
                                                          "M/h^2).")
    implicit_sweeps: int = param(1, ge=1, help="Local/global sweeps per implicit step.")
    tol_mm: float = param(0.01, unit="mm", gt=0, help="Stage convergence: RMS vertex motion per iteration below "
                                                      "this.")
    residual_rtol: float = param(0.005, ge=0, help="Relative change of the RMS data residual per iteration counted "
                                                   "as settled.")
    stall_iterations: int = param(3, ge=1, help="Stage convergence at the noise floor: iterations in a row without "
                                                "the data residual improving while the skin has stopped.")
    kinetic_tol: float = param(1e-4, unit="mN mm", ge=0, help="Explicit stage convergence: kinetic energy.")
    max_iterations: int = param(20, ge=1, help="Iteration cap per stage (a safety net; stages normally converge).")

    def __post_init__(self) -> None:
        validate(self)
        _check_springs(self)


@dataclass(frozen=True)
class FinishParams:
    """After the fit: tangential relaxation, the unobserved skin, fold-overs."""

    slide_iterations: int = param(
        2, ge=0, note="0 = off",
        help="Tangential relaxations after the full-level stages: the point-to-plane data term solved with the skin "
             "free to slide along the scan over smooth corrections. 0 = off.")
    slide_stiffness: float = param(0.02, unit="mN/mm", gt=0, help="Tangential relaxation: stiffness of the membrane "
                                                                  "on the displacement from the rest shape.")
    slide_bending: float = param(1.0, ge=0, help="Tangential relaxation: weight of the bending term against the "
                                                 "membrane (0: membrane alone), for fits without landmarks or from "
                                                 "at least slide_bending_below of them (fewer use "
                                                 "slide_bending_few; set slide_bending_below to 0 for this one "
                                                 "always).")
    slide_bending_few: float = param(
        30.0, ge=0,
        help="Tangential relaxation of a fit from few landmarks (see slide_bending_below): the bending weight used in "
             "place of slide_bending, the skin then projected onto the scan's tangent planes (as slide_project). "
             "Bending-dominated, so a displacement linear along the surface (the face's own proportions) costs "
             "little and the layout between and beyond the landmarks follows what the data pin.")
    slide_bending_below: int = param(
        FEW_LANDMARKS, ge=0, note="0 = never",
        help="Use slide_bending_few when the fit has at least one landmark and fewer than this (as the affine ICP's "
             "affine_icp_below): with five or eleven points the layout away from them is the regulariser's; with "
             "the full set the landmark warp sets it and the membrane keeps it (ADR 030).")
    slide_basis: Literal["slide", "coarse"] = param(
        "slide",
        help="Tangential relaxation: the corrections it solves for, on the prototype's slide level (about 850 "
             "vertices) or on its coarse level (about 3,100: a little more of the sliding freed, about twice the fit "
             "time).")
    slide_project: bool = param(False, help="Tangential relaxation: last, move the skin along the scan normal onto "
                                            "the scan's tangent planes (the layout kept).")
    layout: Literal["off", "rigid", "similar"] = param(
        "off",
        help="Tangential layout after the relaxation: re-lay the skin along the scan's tangent planes so that every "
             "one-ring is as rigid ('rigid') or as similar, scale free ('similar') as possible to the aligned "
             "prototype's, the landmarks held (ADR 025). 'off' = none.")
    layout_iterations: int = param(5, ge=1, help="Tangential layout: local/global iterations (each one sparse solve).")
    layout_normal_weight: float = param(10.0, gt=0, help="Tangential layout: weight of the skin's offset from the "
                                                         "scan's tangent planes against the unit edge weights.")
    layout_landmark_weight: float = param(10.0, ge=0, help="Tangential layout: weight of the landmarks against the "
                                                           "unit edge weights (0: not held).")
    layout_template: Literal["aligned", "rest"] = param(
        "aligned", help="Tangential layout: the one-rings it keeps, the similarity-aligned prototype's ('aligned') or "
                        "the rest shape's (aligned, warped to the landmarks: 'rest').")
    layout_basis: Literal["full", "coarse", "slide"] = param(
        "full", help="Tangential layout: the corrections it solves for, on the full level or restricted to the "
                     "prototype's coarse (about 3,100 vertices) or slide level (about 850).")
    layout_symmetry: float = param(0.0, ge=0, help="Tangential layout: weight of the symmetric layout (mirrored "
                                                   "prototype vertices on mirrored points about the skin's plane of "
                                                   "symmetry, face region) against the unit edge weights; 0 = off.")
    fill_unobserved: bool = param(True, help="Re-solve the skin without scan data as the smoothest extension of the "
                                             "data-attached displacement, so holes join the surface without a ridge.")
    unfold: bool = param(True, help="Last, turn back any triangle the fit turned over, by smoothing the "
                                    "displacement around it.")

    def __post_init__(self) -> None:
        validate(self)


def _check_springs(p: FitParams) -> None:
    if p.spring_stiffness + p.shape_stiffness + p.bending_stiffness <= 0:
        raise InputError("fit parameters spring_stiffness, shape_stiffness and bending_stiffness "
                         "(--spring-stiffness, --shape-stiffness, --bending-stiffness) cannot all be 0")


#: the stages' parameter classes, by their table name in a TOML config and field name in ReconstructParams
STAGES: dict[str, type] = {"align": AlignParams, "rest_shape": RestShapeParams, "spring": FitParams,
                           "correspondence": CorrespondenceParams, "finish": FinishParams}


@dataclass(frozen=True)
class FlatParams(FinishParams, AlignParams, CorrespondenceParams, RestShapeParams, FitParams):
    """Every parameter of the reconstruction in one flat dataclass (the command line's options).

    The compatibility form: the command line's flat options, flat TOML files and callers written
    for the flat parameter set (ADR 011). It is an instance of each stage's parameter class
    (:class:`AlignParams`, :class:`RestShapeParams`,
    :class:`FitParams`, :class:`CorrespondenceParams`, :class:`FinishParams`);
    :class:`ReconstructParams` is the same set grouped by stage (:meth:`grouped`), which is what
    :func:`anatoface.reconstruct` takes (given a ``FlatParams`` it warns, ``DeprecationWarning``, and
    groups it). Load from TOML with :meth:`from_toml`. Each field's unit, range and help:
    ``anatoface reconstruct --help``.
    """

    def __post_init__(self) -> None:
        validate(self)
        _check_springs(self)

    def replace(self, **changes) -> FlatParams:
        """A copy with some parameters changed (validated)."""
        return dataclasses.replace(self, **changes)

    def grouped(self) -> ReconstructParams:
        """The same parameters grouped by stage (:meth:`ReconstructParams.from_flat`)."""
        return ReconstructParams.from_flat(self)

    @classmethod
    def from_dict(cls, values: dict) -> FlatParams:
        """Parameters from a flat mapping; unknown keys or ill-typed values are an :class:`InputError`."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names, key=str)
        if unknown:
            raise InputError(f"unknown fit parameter(s): {', '.join(map(str, unknown))}")
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path) -> FlatParams:
        """Read parameters from a TOML file: one table per stage, or (older files) flat keys or a ``[fit]`` table.

        Raises
        ------
        InputError
            The file is missing, a folder, unreadable, too large, not UTF-8 text or not valid
            TOML (:func:`anatoface.io.structured.load_toml`); a key is not a fit parameter or a value has the wrong type or range.

        Examples
        --------
        A file ``fit.toml`` with::

            [spring]
            integrator = "verlet"
            coarse_schedule = [16, 4, 1]
        """
        return cls.from_dict(_config_values(Path(path)))

    def to_dict(self) -> dict:
        """Plain flat dict (JSON/TOML-friendly)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


def _stage_values(cls: type, flat: Any) -> Any:
    """The ``cls`` stage parameters taken from a flat FlatParams."""
    return cls(**{f.name: getattr(flat, f.name) for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class ReconstructParams:
    """The reconstruction's parameters grouped by stage (what :func:`anatoface.reconstruct` takes).

    :meth:`flat` gives them as one :class:`FlatParams`, :meth:`from_flat` groups a flat one (or a
    flat mapping: the command line's options), :meth:`replace` changes parameters by their (unique)
    names, whatever their stage.
    """

    align: AlignParams = field(default_factory=AlignParams)
    rest_shape: RestShapeParams = field(default_factory=RestShapeParams)
    spring: FitParams = field(default_factory=FitParams)
    correspondence: CorrespondenceParams = field(default_factory=CorrespondenceParams)
    finish: FinishParams = field(default_factory=FinishParams)

    def __post_init__(self) -> None:
        for name, cls in STAGES.items():
            value = getattr(self, name)
            if not isinstance(value, cls):
                raise InputError(f"ReconstructParams.{name} should be a {cls.__name__}, got {type(value).__name__}")
            if isinstance(value, FlatParams):  # a flat one is every stage's class: keep only this stage's fields
                object.__setattr__(self, name, _stage_values(cls, value))

    def flat(self) -> FlatParams:
        """The same parameters as one flat :class:`FlatParams`."""
        values: dict[str, Any] = {}
        for name in STAGES:
            values.update(dataclasses.asdict(getattr(self, name)))
        return FlatParams(**values)

    def replace(self, **changes) -> ReconstructParams:
        """A copy with some parameters changed, each in its own stage (validated).

        Raises
        ------
        InputError
            A name is no parameter of any stage.
        """
        by_stage: dict[str, dict[str, Any]] = {}
        for k, v in changes.items():
            if not _known(k):
                raise InputError(f"unknown fit parameter: {k}")
            by_stage.setdefault(stage_of(k), {})[k] = v
        return dataclasses.replace(self, **{s: dataclasses.replace(getattr(self, s), **v) for s, v in by_stage.items()})

    @classmethod
    def from_flat(cls, flat: FlatParams | Mapping[str, Any]) -> ReconstructParams:
        """Group flat parameters by stage: a :class:`FlatParams` or a flat mapping (unknown keys: :class:`InputError`)."""
        if not isinstance(flat, FlatParams):
            flat = FlatParams.from_dict(dict(flat))
        return cls(**{name: _stage_values(stage, flat) for name, stage in STAGES.items()})

    @classmethod
    def from_toml(cls, path: str | Path) -> ReconstructParams:
        """Read a TOML config (see :meth:`FlatParams.from_toml`)."""
        return cls.from_flat(FlatParams.from_toml(path))

    def to_dict(self) -> dict:
        """Nested plain dict, one table per stage (the TOML layout)."""
        flat = self.flat().to_dict()
        return {name: {f.name: flat[f.name] for f in dataclasses.fields(stage)} for name, stage in STAGES.items()}


def stage_of(name: str) -> str:
    """The stage table a parameter belongs to.

    Examples
    --------
    >>> stage_of("huber_mm")
    'correspondence'
    """
    for stage, cls in STAGES.items():
        if name in {f.name for f in dataclasses.fields(cls)}:
            return stage
    raise KeyError(name)


def _config_values(p: Path) -> dict:
    """The flat parameter values of a TOML config, from per-stage tables or (deprecated) flat keys."""
    data = load_toml(p, what="config")
    tables = [k for k in data if k in STAGES]
    if tables:
        others = sorted(k for k in data if k not in STAGES)
        if others:
            raise InputError(f"config {p}: besides its stage tables ({', '.join(tables)}) it has {', '.join(others)}; "
                             f"put every parameter in its stage's table ({', '.join(f'[{s}]' for s in STAGES)})")
        flat: dict[str, Any] = {}
        for stage in tables:
            values = data[stage]
            if not isinstance(values, dict):
                raise InputError(f"config {p}: '{stage}' should be a table of parameters ([{stage}])")
            fields = {f.name for f in dataclasses.fields(STAGES[stage])}
            for k in values:
                if k not in fields:
                    where = f"; it belongs in [{stage_of(k)}]" if _known(k) else ""
                    raise InputError(f"config {p}: [{stage}] has no parameter {k}{where}")
            flat.update(values)
        return flat
    if "fit" in data and isinstance(data["fit"], dict):
        others = sorted(k for k in data if k != "fit")
        if others:  # they would be ignored silently: a typo'd table, or keys meant for [fit]
            raise InputError(f"config {p}: besides its [fit] table it has {', '.join(others)}; put every "
                             "fit parameter in [fit] (or use no table at all)")
        data = data["fit"]
    elif "fit" in data:
        raise InputError(f"config {p}: 'fit' should be a table of fit parameters ([fit]), got {data['fit']!r:.40}")
    if data:
        warnings.warn(f"config {p}: flat fit parameters are deprecated; put each in its stage's table "
                      f"({', '.join(f'[{s}]' for s in STAGES)}; `anatoface reconstruct --help` groups them)",
                      DeprecationWarning, stacklevel=4)
    return data


def _known(name: str) -> bool:
    try:
        stage_of(name)
    except KeyError:
        return False
    return True


def __getattr__(name: str) -> Any:
    if name == "SpringParams":  # the spring system's class under its deprecated name (ADR 011)
        warnings.warn("anatoface.params.SpringParams is now called FitParams (the spring system only; the flat "
                      "union of every stage's parameters is FlatParams)", DeprecationWarning, stacklevel=2)
        return FitParams
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["STAGES", "AlignParams", "CorrespondenceParams", "FinishParams", "FitParams", "FlatParams",
           "ReconstructParams", "RestShapeParams", "help_text", "param_label", "stage_of"]
