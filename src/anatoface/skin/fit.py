"""The skin-fitting schedule and its parameters.

:func:`fit_skin` deforms the (aligned) prototype skin onto a scan: coarse level
first, upsampled to the full level, each level through a stiffness schedule
(stiff → relaxed). At each outer iteration the data correspondences (closest scan
point, rejected on scan boundaries, beyond a distance or with normals too far
apart, Huber-weighted) and the feature targets are recomputed, then the integrator
(implicit quasi-static or explicit Verlet–leapfrog) advances the mass-spring-damper
system. A stage ends when the RMS vertex motion per iteration falls below
``tol_mm`` (and, explicitly, the kinetic energy below ``kinetic_tol``), when the data
residual has stopped improving while the skin has stopped (:class:`StageClock`), or at
the iteration cap.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import numbers
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import FitError, InputError
from ..prototype.skin import N_IDENTITY_MODES
from .correspond import Correspondences, ScanIndex, model_to_scan, scan_to_model
from .forces import Features
from .integrate import ImplicitSolver, Loads, implicit, max_frequency, verlet
from .model import SkinModel

log = logging.getLogger(__name__)

#: progress callback: (stage name, iteration, iteration cap, info dict)
Progress = Callable[[str, int, int, dict], None]


@dataclass(frozen=True)
class FitParams:
    """Every parameter of the reconstruction (alignment and skin fit).

    Units: mm, kg, s; forces in mN, stiffnesses in mN/mm. Defaults work on
    millimetre face scans. Load from TOML with :meth:`from_toml`.

    Attributes
    ----------
    integrator : {'implicit', 'verlet'}
        Quasi-static projective-dynamics solver (default, faster) or the paper's
        explicit Verlet–leapfrog integrator.
    levels : {'coarse+full', 'full', 'coarse'}
        Coarse-to-fine (coarse prototype level, upsampled, then full level), full
        level only, or coarse level only (upsampled; fast previews and tests).
    alpha : float, mN
        Data-force strength α (paper Eq. 2).
    h_norm : float, mm
        Data-force normalising length H; the data spring stiffness is α/H per
        vertex of average area (scaled by vertex area, so levels agree).
    beta : float, mN
        Feature-force strength β (paper Eq. 3).
    l_norm : float, mm
        Feature-force normalising length L (stiffness β/L).
    q_ref : int, edge hops
        Q_ref on the full level: vertices within this many hops of a landmark's
        vertex are dragged with it (linear falloff to 0 at ``q_ref + 1``).
    fine_feature_scale : float
        Multiplier of β on the full level (landmarks are noisy; the data decide).
    spring_stiffness : float, mN/mm
        Edge-spring stiffness k_s (rest lengths = prototype edge lengths).
    shape_stiffness : float, mN/mm
        Stiffness of the displacement membrane (resists sliding and folding).
    bending_stiffness : float, mN/mm
        Stiffness of the displacement bending term ``|L(x − X)|²`` (carries smooth
        stretches and tilts into regions where data only fix the normal direction).
    coarse_schedule, fine_schedule : tuple of float
        Stiffness multipliers of the elastic terms, one stage each, stiff → relaxed. On the
        synthetic benchmark the tangential relaxation (``slide_iterations``) makes the full
        level's third stage (0.05) nearly redundant, but on the real sample scan (``anatoface
        demo``) the skin ends 0.07 mm farther from the scan without it, so it stays.
    density : float, kg/mm²
        Areal skin density; lumped vertex masses are density × vertex area.
    damping_ratio : float
        Explicit integrator: damping ``c = 2 ζ ω_d`` with ω_d the data-spring frequency.
    dt_safety : float
        Explicit time step as a fraction of the stability limit 2/ω_max (0 < . < 1).
    verlet_steps : int
        Explicit steps between correspondence updates. A stage may take
        ``verlet_steps × max_iterations`` steps; stiffnesses whose stable step is too small
        for the data springs to relax within that budget are refused (``InputError``).
    implicit_dt : float, s
        Proximal time step h of the implicit solver (inertia term M/h²).
    implicit_sweeps : int
        Local/global sweeps per implicit step. One suffices: the next step starts from
        this step's result with updated correspondences anyway.
    max_distance_mm : float, mm
        Data pairs farther apart are rejected.
    max_angle_deg : float, degrees
        Data pairs whose normals differ by more are rejected.
    huber_mm : float, mm
        Robust (Huber) threshold of the data residual.
    point_to_plane : bool
        Data force towards the scan's tangent plane (sliding allowed) instead of the point.
    reject_boundary : bool
        Reject data pairs on scan hole rims/borders (mesh scans only).
    rim_tolerance_mm : float, mm
        Keep a rim pair whose skin vertex lies within this distance of the rim point along the
        scan's tangent plane (it is at the data's edge, not out over the hole), its weight ramping
        from 1 to 0 over that distance. 0 (default) rejects every rim pair (Turk & Levoy). On the
        synthetic benchmark's clean range-image holes 2.0 gains a little (8 cases: 1.42 / 3.28 mm
        against 1.45 / 3.32 mm), but on the real sample scans, whose rims curl and fray, it costs
        (james: median scan-to-model 0.213 → 0.225 mm; DemoFace: p95 3.23 → 3.31 mm), so it is off.
    nostril_data : bool
        Let the nostril linings of the prototype (its ``nostril_lining``) take data forces.
        Off by default: no scanner sees into a nostril, so a lining vertex's closest scan point
        lies on the outside of the nose, and those pairs drag the lining out of the nostril in
        the relaxed last stages; without data the linings follow the elastic skin and the fill
        of unobserved regions. Off, the linings are also left out of the vertex samples that the
        alignment (rigid ICP, the pose search) and the identity prior match with the scan.
    bidirectional : float
        Weight (relative to α) of the scan→model data term; 0 disables it.
    scan_thinning_mm : float, mm
        The alignment and the fitting iterations query a voxel-thinned view of the scan (one point per voxel of
        this size, every hole-rim point kept; :meth:`ScanIndex.thinned`); the final
        correspondences and the report use every point. 0 disables.
    scan_samples : int
        Scan points used for the scan→model term and for the report.
    snap_landmarks_mm : float, mm
        Scan landmarks within this distance of the scan are first moved onto its surface (the
        tangent plane at the nearest scan point, :func:`anatoface.pipeline.snap_landmarks`):
        landmarks picked on the scan hardly move, noisy ones lose the error along the normal that
        would pull the skin off the scan. Farther ones (over holes) stay. 0 disables.
    icp : bool
        Refine the landmark similarity by robust rigid ICP.
    pose_search : bool
        Without landmarks: find the scan's pose first (:func:`anatoface.align.search_pose`: 24
        orientations × 10 placements and the scan's own frame, multi-start ICP), so scans in any
        scanner frame (z up, facing −y, offset) work. Off: the scan must already be roughly in the
        prototype's frame (mm, y up, facing +z).
    landmark_free_refit : bool
        Without landmarks: after the first fit, fit again from its landmark vertices as if they
        had been given (the rest shape warped to them, no landmark forces on the full level), so
        the elastic forces keep the layout the first fit found (about 0.15 mm more accurate on the
        landmark-free fit benchmark, for one more fit's time).
    landmark_warp : bool
        After the similarity (and ICP), warp the prototype skin smoothly so that its landmarks
        meet the scan's (:func:`anatoface.align.landmark_warp`; needs ≥ 5 landmarks). The warped
        skin is the rest shape of the mass-spring system, so the elastic forces keep the
        tangential layout the landmarks set instead of pulling back towards the prototype's
        proportions.
    landmark_warp_smoothing : float
        Regularisation λ of that warp (0 = exact; larger tolerates noisier landmarks).
    landmark_symmetry : float
        Share (0–1) by which the asymmetric part of the landmark set is removed before the fit:
        each landmark moves towards the mirror image of its partner (``_R``/``_L``) or, on the
        midline, of itself, through the face's midplane as the landmark alignment places the
        prototype's. Annotation noise is independent on the two sides while faces are nearly
        symmetric, so this removes noise; it removes the face's own landmark asymmetry with it,
        so it is off (0) by default: leave it off for asymmetry studies. The fit benchmark's
        table of variants measures it, on near-symmetric subjects.
    identity_modes : int
        Identity prior: before the warp, morph the prototype by this many ICT identity modes
        fitted to the scan and the landmarks (robust point-to-plane, Gaussian prior on the
        weights), so the rest shape carries the layout the morphable model gives a face of the
        scan's shape instead of the mean face's. 0 (default) = off, at most
        100. Needs the modes file from ``ANATOFACE_DATA`` (see ``anatoface.identity``). The
        benchmarks' identity-prior table measures it.
    identity_data_sigma_mm : float, mm
        Identity prior: standard deviation of a scan point's point-to-plane residual (its
        weight against the modes' unit prior).
    identity_landmark_sigma_mm : float, mm
        Identity prior: standard deviation of a landmark's residual.
    identity_huber_mm : float, mm
        Identity prior: Huber threshold of the point-to-plane residuals (larger residuals, such
        as an expression the identity modes cannot explain, count linearly).
    identity_falloff_mm : float, mm
        Identity prior: the morph fades with the distance from the face vertices that found the
        scan (Gaussian of this length), so what the modes do to the unscanned back of the head,
        neck rim and shoulders does not reach the rest shape. ``inf`` keeps all of it.
    landmark_warp_falloff_mm : float, mm
        The warp's displacement fades with the distance to the nearest landmark (Gaussian of
        this length), so a landmark set covering only the middle of the face (lateral points
        not visible on the scan) does not extrapolate its affine part over the ears and jaw.
    icp_iterations : int
    icp_trim : float
        Share of ICP pairs kept (0 < . ≤ 1).
    icp_landmark_weight : float
        Share (0–1) of the ICP solve given to the landmark pairs.
    tol_mm : float, mm
        Stage convergence: RMS vertex motion per iteration below this, or below
        ``5 tol_mm`` while the data residual changes by less than ``residual_rtol``.
    residual_rtol : float
        Relative change of the RMS data residual per iteration counted as settled.
    stall_iterations : int
        Stage convergence at the noise floor: this many iterations in a row without the RMS
        data residual improving on its best by ``residual_rtol``, while the RMS motion per
        iteration, taken over the last two, is below ``5 tol_mm``. Noisy scans keep the closest
        points changing, so the motion alone never falls below ``tol_mm`` there; at a scan's rim a
        few vertices gain and lose their data from one iteration to the next and swing by
        millimetres, which the motion over two iterations cancels (:class:`StageClock`).
    kinetic_tol : float, mN·mm
        Explicit stage convergence: kinetic energy.
    max_iterations : int
        Iteration cap per stage (a safety net; stages normally converge).
    max_landmark_distance_mm : float, mm
        After alignment, scan landmarks farther than this from the scan are reported; most of
        them (or any beyond 5× this) that far is an input error.
    slide_iterations : int
        After the full-level stages, this many tangential relaxations (0 = off): the
        point-to-plane data term solved with the skin free to slide along the scan, over the
        smooth corrections that the prototype's slide level (about 850 vertices) can express
        (:func:`anatoface.skin.slide.slide`). The stages' isotropic data springs hold each
        vertex where it is along the surface, so the skin's face-wide sliding settles far too
        slowly for their convergence test; each relaxation is one sparse solve.
    slide_stiffness : float, mN/mm
        Tangential relaxation: stiffness of the membrane (and bending) on the displacement
        from the rest shape, against data springs of about 1 (smaller: the data decide more
        of the normal offsets).
    slide_bending : float
        Tangential relaxation: weight of the bending term ``LᵀL`` against the membrane ``L``
        on that displacement (0: membrane alone).
    fill_unobserved : bool
        After the fit, re-solve the vertices without scan data (holes, missing regions) as the
        smoothest (biharmonic) extension of the displacement of the data-attached vertices and
        landmark vertices, so unobserved regions join the fitted surface without a ridge.
    unfold : bool
        Last, turn back any triangle the fit turned over (a fold at a mouth or eye corner or a
        nostril rim, where the triangles are small): the displacement of the vertices around it
        is smoothed until its orientation agrees with the prototype's again
        (:func:`anatoface.mesh.unfold`); the report counts them (``unfolded_triangles``).
    """

    integrator: Literal["implicit", "verlet"] = "implicit"
    levels: Literal["coarse+full", "full", "coarse"] = "coarse+full"
    alpha: float = 1.0
    h_norm: float = 1.0
    beta: float = 2.0
    l_norm: float = 1.0
    q_ref: int = 2
    fine_feature_scale: float = 0.1
    spring_stiffness: float = 0.5
    shape_stiffness: float = 1.0
    bending_stiffness: float = 0.0
    coarse_schedule: tuple[float, ...] = (8.0, 2.0, 0.5)
    fine_schedule: tuple[float, ...] = (0.5, 0.15, 0.05)
    density: float = 1e-6
    damping_ratio: float = 1.0
    dt_safety: float = 0.9
    verlet_steps: int = 60
    implicit_dt: float = 0.03
    implicit_sweeps: int = 1
    max_distance_mm: float = 10.0
    max_angle_deg: float = 60.0
    huber_mm: float = 1.0
    point_to_plane: bool = True
    reject_boundary: bool = True
    rim_tolerance_mm: float = 0.0
    nostril_data: bool = False
    bidirectional: float = 0.0
    scan_thinning_mm: float = 0.8
    scan_samples: int = 20000
    snap_landmarks_mm: float = 3.0
    icp: bool = True
    pose_search: bool = True
    landmark_free_refit: bool = True
    landmark_warp: bool = True
    landmark_warp_smoothing: float = 0.1
    landmark_warp_falloff_mm: float = 60.0
    landmark_symmetry: float = 0.0
    identity_modes: int = 0
    identity_data_sigma_mm: float = 0.5
    identity_landmark_sigma_mm: float = 1.0
    identity_huber_mm: float = 0.5
    identity_falloff_mm: float = 30.0
    icp_iterations: int = 20
    icp_trim: float = 0.8
    icp_landmark_weight: float = 0.3
    tol_mm: float = 0.01
    residual_rtol: float = 0.005
    stall_iterations: int = 3
    kinetic_tol: float = 1e-4
    max_iterations: int = 20
    max_landmark_distance_mm: float = 20.0
    slide_iterations: int = 2
    slide_stiffness: float = 0.02
    slide_bending: float = 1.0
    fill_unobserved: bool = True
    unfold: bool = True

    def __post_init__(self) -> None:
        hints = _field_hints()
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _coerce(f.name, hints[f.name], getattr(self, f.name)))
        _check_ranges(self)

    def replace(self, **changes) -> FitParams:
        """A copy with some parameters changed (validated)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, values: dict) -> FitParams:
        """Parameters from a mapping; unknown keys or ill-typed values are an :class:`InputError`."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names, key=str)
        if unknown:
            raise InputError(f"unknown fit parameter(s): {', '.join(map(str, unknown))}")
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path) -> FitParams:
        """Read parameters from a TOML file (top-level keys or a ``[fit]`` table).

        Raises
        ------
        InputError
            The file is missing, a folder, unreadable, not UTF-8 text or not valid TOML;
            a key is not a fit parameter or a value has the wrong type or range.

        Examples
        --------
        A file ``fit.toml`` with::

            integrator = "verlet"
            coarse_schedule = [16, 4, 1]
        """
        data = _read_toml(Path(path))
        if "fit" in data and isinstance(data["fit"], dict):
            others = sorted(k for k in data if k != "fit")
            if others:  # they would be ignored silently: a typo'd table, or keys meant for [fit]
                raise InputError(f"config {path}: besides its [fit] table it has {', '.join(others)}; put every "
                                 "fit parameter in [fit] (or use no table at all)")
            data = data["fit"]
        elif "fit" in data:
            raise InputError(f"config {path}: 'fit' should be a table of fit parameters ([fit]), got {data['fit']!r:.40}")
        return cls.from_dict(data)

    def to_dict(self) -> dict:
        """Plain dict (JSON/TOML-friendly)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


# --- validation of FitParams (pure helpers) -------------------------------------------------

_SHOW_MAX = 60


def param_label(name: str) -> str:
    """How an error message names a fit parameter: its TOML key and its command-line option.

    Examples
    --------
    >>> param_label("h_norm")
    'fit parameter h_norm (--h-norm)'
    """
    return f"fit parameter {name} (--{name.replace('_', '-')})"


def _show(value: Any) -> str:
    """A value as a short one-line ``repr`` for a message."""
    text = repr(value)
    return text if len(text) <= _SHOW_MAX else text[:_SHOW_MAX - 3] + "..."


def _is_bool(value: Any) -> bool:
    return isinstance(value, (bool, np.bool_))


def _as_float(name: str, value: Any, what: str = "a number") -> float:
    """``value`` as a finite float (ints accepted; bools, strings, NaN and inf are not)."""
    if _is_bool(value) or not isinstance(value, numbers.Real):
        raise InputError(f"{param_label(name)} must be {what}, got {_show(value)}")
    try:
        out = float(value)
    except (OverflowError, ValueError):
        out = float("inf")
    if not math.isfinite(out):
        raise InputError(f"{param_label(name)} must be a finite number, got {_show(value)}")
    return out


def _as_int(name: str, value: Any) -> int:
    """``value`` as an int (a float without fraction accepted; bools are not)."""
    if isinstance(value, numbers.Integral) and not _is_bool(value):
        return int(value)
    if (isinstance(value, numbers.Real) and not _is_bool(value) and math.isfinite(float(value))
            and float(value).is_integer()):
        return int(value)
    raise InputError(f"{param_label(name)} must be an integer, got {_show(value)}")


def _as_bool(name: str, value: Any) -> bool:
    if _is_bool(value):
        return bool(value)
    raise InputError(f"{param_label(name)} must be true or false, got {_show(value)}")


def _as_choice(name: str, choices: tuple, value: Any) -> Any:
    if any(type(value) is type(c) and value == c for c in choices):
        return value
    raise InputError(f"{param_label(name)} must be one of {', '.join(map(repr, choices))}, got {_show(value)}")


def _as_float_tuple(name: str, value: Any) -> tuple[float, ...]:
    """A non-empty list, tuple or 1-D array of finite numbers as a tuple of floats."""
    what = "a non-empty list of numbers"
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise InputError(f"{param_label(name)} must be {what}, got {_show(value)}")
    for v in value:
        if _is_bool(v) or not isinstance(v, numbers.Real):
            raise InputError(f"{param_label(name)} must be {what}, got {_show(value)}")
    return tuple(_as_float(name, v, what) for v in value)


def _coerce(name: str, hint: Any, value: Any) -> Any:
    """``value`` checked against the field annotation ``hint`` and normalised.

    Floats accept ints (stored as float), ints accept integral floats (stored as int),
    bools only bools, ``Literal`` its choices and ``tuple[float, ...]`` a non-empty
    sequence of numbers (stored as a tuple of floats).

    Raises
    ------
    InputError
        One line naming the parameter and the offending value.
    """
    origin = typing.get_origin(hint)
    if hint is bool:
        return _as_bool(name, value)
    if hint is float:
        return _as_float(name, value)
    if hint is int:
        return _as_int(name, value)
    if origin is Literal:
        return _as_choice(name, typing.get_args(hint), value)
    if origin is tuple and typing.get_args(hint) == (float, ...):
        return _as_float_tuple(name, value)
    if isinstance(hint, type) and not isinstance(value, hint):
        raise InputError(f"{param_label(name)} must be of type {hint.__name__}, got {_show(value)}")
    return value


def _check_ranges(p: FitParams) -> None:
    """Range checks of type-checked parameters; an :class:`InputError` on the first violation."""
    for name in ("alpha", "h_norm", "l_norm", "density", "implicit_dt", "max_distance_mm", "landmark_warp_falloff_mm",
                 "huber_mm", "tol_mm", "max_landmark_distance_mm", "identity_data_sigma_mm",
                 "identity_landmark_sigma_mm", "identity_huber_mm", "identity_falloff_mm", "slide_stiffness"):
        if not getattr(p, name) > 0:
            raise InputError(f"{param_label(name)} must be positive, got {getattr(p, name)!r}")
    for name in ("beta", "fine_feature_scale", "spring_stiffness", "shape_stiffness", "bending_stiffness",
                 "damping_ratio", "residual_rtol", "bidirectional", "kinetic_tol", "landmark_warp_smoothing",
                 "scan_thinning_mm", "snap_landmarks_mm", "slide_bending", "rim_tolerance_mm"):
        if not getattr(p, name) >= 0:
            raise InputError(f"{param_label(name)} must be non-negative, got {getattr(p, name)!r}")
    if p.spring_stiffness + p.shape_stiffness + p.bending_stiffness <= 0:
        raise InputError("fit parameters spring_stiffness, shape_stiffness and bending_stiffness "
                         "(--spring-stiffness, --shape-stiffness, --bending-stiffness) cannot all be 0")
    if not 0 <= p.identity_modes <= N_IDENTITY_MODES:
        raise InputError(f"{param_label('identity_modes')} must be an integer in 0..{N_IDENTITY_MODES} "
                         "(0 = no identity prior), "
                         f"got {p.identity_modes!r}")
    if not p.slide_iterations >= 0:
        raise InputError(f"{param_label('slide_iterations')} must be a non-negative integer (0 = off), "
                         f"got {p.slide_iterations!r}")
    if not p.q_ref >= 0:
        raise InputError(f"{param_label('q_ref')} must be a non-negative integer, got {p.q_ref!r}")
    for name in ("verlet_steps", "implicit_sweeps", "scan_samples", "icp_iterations", "max_iterations",
                 "stall_iterations"):
        if not getattr(p, name) >= 1:
            raise InputError(f"{param_label(name)} must be a positive integer, got {getattr(p, name)!r}")
    for name in ("coarse_schedule", "fine_schedule"):
        val = getattr(p, name)
        if any(not s > 0 for s in val):
            raise InputError(f"{param_label(name)} must be a list of positive multipliers, got {_show(list(val))}")
    for name, lo, hi, lo_in, hi_in in (("dt_safety", 0, 1, False, False), ("max_angle_deg", 0, 180, False, True),
                                       ("icp_trim", 0, 1, False, True), ("icp_landmark_weight", 0, 1, True, False),
                                       ("landmark_symmetry", 0, 1, True, True)):
        val = getattr(p, name)
        if not ((lo <= val if lo_in else lo < val) and (val <= hi if hi_in else val < hi)):
            interval = f"{'[' if lo_in else '('}{lo}, {hi}{']' if hi_in else ')'}"
            raise InputError(f"{param_label(name)} must lie in {interval}, got {val!r}")


@functools.cache
def _field_hints() -> dict[str, Any]:
    """The resolved annotations of :class:`FitParams` (computed once)."""
    return typing.get_type_hints(FitParams)


def _read_toml(p: Path) -> dict:
    """The table of a TOML file; every way the file can be unusable is an :class:`InputError`."""
    if p.is_dir():
        raise InputError(f"config {p} is a folder, not a TOML file")
    if not p.exists():
        raise InputError(f"config file {p} does not exist")
    if not p.is_file():
        raise InputError(f"config {p} is not a regular file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(f"config {p} cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"config {p} is not UTF-8 text") from None
    from ..io.structured import loads_toml  # depth and decode errors: one line

    return loads_toml(text, p)


@dataclass(frozen=True)
class StageReport:
    """One stage of the schedule.

    Attributes
    ----------
    name : str
        e.g. ``'coarse-1'``, ``'full-2'``.
    iterations : int
        Outer iterations (correspondence updates).
    steps : int
        Integrator steps (explicit) or solves (implicit).
    seconds : float
    converged : bool
    residual_mm : float
        RMS data residual of the attached vertices at the end.
    """

    name: str
    iterations: int
    steps: int
    seconds: float
    converged: bool
    residual_mm: float


@dataclass(frozen=True, eq=False)
class FitResult:
    """Outcome of :func:`fit_skin`.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
        Fitted full-level skin (scan frame).
    status : (V,) int8
        1 data-attached, 0 interpolated (elastic skin only).
    stages : tuple of StageReport
    converged : bool
        The final stage (the one that sets the output) converged before its cap. The stiff
        early stages of the schedule only carry the skin towards the scan, so one of them
        stopping at its cap is no failure; :attr:`capped_stages` names them.
    residual_mm : float
        RMS data residual at the end.
    """

    vertices: np.ndarray
    status: np.ndarray
    stages: tuple[StageReport, ...] = field(default_factory=tuple)
    converged: bool = True
    residual_mm: float = float("nan")

    @property
    def iterations(self) -> int:
        return sum(s.iterations for s in self.stages)

    @property
    def capped_stages(self) -> tuple[str, ...]:
        """Names of the stages that stopped at the iteration cap instead of converging."""
        return tuple(s.name for s in self.stages if not s.converged)


@dataclass(frozen=True, eq=False)
class Level:
    """One resolution level to fit: model, features and the area weights of its vertices.

    Attributes
    ----------
    name : str
        ``'coarse'`` or ``'full'``.
    model : SkinModel
    features : Features or None
    area_weight : (V,) float64
        Vertex areas relative to the full level's mean vertex area.
    tol_scale : float
        The motion tolerances (``tol_mm``) scale with the level's edge length: the closest
        points of a coarser mesh jitter by proportionally more at the noise floor, so its
        stages would otherwise run to the iteration cap without gaining accuracy.
    eligible : (V,) bool or None
        Vertices that may take data forces (None: all); the others follow the elastic skin.
    """

    name: str
    model: SkinModel
    features: Features | None
    area_weight: np.ndarray
    tol_scale: float = 1.0
    eligible: np.ndarray | None = None


def _loads(level: Level, scan: ScanIndex, x: np.ndarray, params: FitParams, mult: float, feat_scale: float,
           samples: np.ndarray | None, sample_normals: np.ndarray | None
           ) -> tuple[Loads, Correspondences]:
    model = level.model
    nrm = model.normals(x)
    corr = model_to_scan(scan, x, nrm, max_distance_mm=params.max_distance_mm,
                         max_angle_deg=params.max_angle_deg, huber_mm=params.huber_mm,
                         point_to_plane=params.point_to_plane, reject_boundary=params.reject_boundary,
                         rim_tolerance_mm=params.rim_tolerance_mm, eligible=level.eligible)
    kd = params.alpha / params.h_norm * level.area_weight * corr.weight
    num = kd[:, None] * corr.target
    kz = kd.copy()
    if params.bidirectional > 0 and samples is not None:
        c2 = scan_to_model(samples, sample_normals, x, nrm, max_distance_mm=params.max_distance_mm,
                           max_angle_deg=params.max_angle_deg, skip=model.boundary)
        # only vertices that also found data themselves: elsewhere (beyond scan borders, over holes)
        # scan points at the edge would pull the free skin sideways
        kb = params.bidirectional * params.alpha / params.h_norm * level.area_weight * c2.weight * (corr.weight > 0)
        num += kb[:, None] * c2.target
        kz += kb
    if level.features is not None and params.beta > 0 and feat_scale > 0:
        tf, kf = level.features.targets(x, params.beta / params.l_norm * feat_scale)
        num += kf[:, None] * tf
        kz += kf
    has = kz > 0
    target = x.copy()
    target[has] = num[has] / kz[has, None]
    return Loads(params.spring_stiffness * mult, params.shape_stiffness * mult, params.bending_stiffness * mult,
                 kz, target), corr


def _check_verlet_reach(params: FitParams, stage: str, ratio: float) -> None:
    """Refuse an explicit stage whose time step is too small for the skin to reach the scan.

    The stable Verlet step is ``2·dt_safety / ω_max`` and the (critically damped) data
    springs pull the skin onto the scan over ``1 / ω_d``, so ``ratio = ω_max / ω_d`` sets
    the steps per relaxation time. When one relaxation time needs more steps than the stage
    may take (``verlet_steps × max_iterations``), the skin stops far short of the scan while
    its per-step motion looks converged: a start-shaped fit reported as a success. The defaults
    stay inside the budget: the Verlet rows of ``benchmarks/selfcheck_skin.py`` fit with them.

    Parameters
    ----------
    params : FitParams
    stage : str
        Stage name, for the message.
    ratio : float
        ``ω_max / ω_d`` of the stage (stiffest mode over the data springs' frequency).

    Raises
    ------
    InputError
        When the stage cannot reach the scan within its step budget.
    """
    budget = params.verlet_steps * params.max_iterations
    need = ratio / (2.0 * params.dt_safety)
    if need <= budget:
        return
    changed = [f"{f.name}={getattr(params, f.name)!r}" for f in _changed_fields(params, _STIFFNESS_FIELDS)]
    why = f" ({', '.join(changed)})" if changed else ""
    raise InputError(
        f"with the explicit (Verlet) integrator the stiffnesses{why} make stage {stage} need about {need:.3g} "
        f"time steps per relaxation time of the data springs, more than its cap of {budget} "
        "(verlet_steps × max_iterations), so the skin would stop short of the scan; use stiffnesses nearer "
        "the defaults, or the implicit integrator")


_STIFFNESS_FIELDS = ("alpha", "h_norm", "beta", "l_norm", "spring_stiffness", "shape_stiffness", "bending_stiffness",
                     "coarse_schedule", "fine_schedule", "density", "dt_safety")


def _changed_fields(params: FitParams, names: tuple[str, ...] | None = None) -> list[dataclasses.Field]:
    """The fields (of ``names``, default all) whose value in ``params`` differs from their default."""
    return [f for f in dataclasses.fields(params)
            if (names is None or f.name in names) and getattr(params, f.name) != f.default]


def diverged_message(params: FitParams, stage: str, what: str) -> str:
    """The error text of a fit that diverged: what happened, and the parameters set away from their defaults.

    Examples
    --------
    >>> diverged_message(FitParams(spring_stiffness=1e200), "coarse-1", "NaN positions")
    'the fit diverged in stage coarse-1 (NaN positions); the parameters set away from their defaults make the solve numerically unstable: spring_stiffness=1e+200 (default 0.5); try values nearer the defaults'
    """
    changed = [f"{f.name}={getattr(params, f.name)!r} (default {f.default!r})" for f in _changed_fields(params)]
    if not changed:
        return f"the fit diverged in stage {stage} ({what}) with the default parameters; please report this scan"
    return (f"the fit diverged in stage {stage} ({what}); the parameters set away from their defaults make the "
            f"solve numerically unstable: {', '.join(changed[:6])}{' …' if len(changed) > 6 else ''}; "
            "try values nearer the defaults")


class StageClock:
    """When a fitting stage has converged: the motion and data-residual tests of :class:`FitParams`.

    One per stage; :meth:`step` is told each iteration's new positions and RMS data residual. The
    stage has converged when the RMS vertex motion per iteration falls below ``tol_mm``, or below
    ``5 tol_mm`` while the residual has settled (changed by less than ``residual_rtol``), or at the
    noise floor: the residual has not improved on its best by ``residual_rtol`` for
    ``stall_iterations`` iterations while the skin has stopped. For that last test the motion is
    taken over the last two iterations (half of ``x_t − x_{t−2}``): at a scan's rim a few vertices gain
    and lose their data from one iteration to the next and swing by millimetres, which keeps the
    per-iteration RMS motion above any tolerance until the cap, while their swings cancel over two.

    Parameters
    ----------
    x : (V, 3) float64, mm
        Positions at the start of the stage.
    tol_mm : float, mm
        Motion tolerance (``FitParams.tol_mm`` times the level's ``tol_scale``).
    residual_rtol : float
    stall_iterations : int

    Examples
    --------
    >>> x = np.zeros((100, 3))
    >>> clock = StageClock(x, tol_mm=0.01, residual_rtol=0.005, stall_iterations=3)
    >>> swing = np.zeros((100, 3)); swing[:2, 0] = 2.0  # two vertices swinging by 2 mm, the rest still
    >>> [clock.step(swing * (k % 2), 0.2 + 0.01 * (k % 2)) for k in range(1, 6)]
    [False, False, False, False, True]
    >>> round(clock.move_mm, 3)  # the RMS motion per iteration, which alone would never have stopped it
    0.283
    >>> clock = StageClock(x, tol_mm=0.01, residual_rtol=0.005, stall_iterations=3)
    >>> [clock.step(swing * k, 0.2) for k in range(1, 6)]  # the same two moving on by 2 mm each time
    [False, False, False, False, False]
    """

    def __init__(self, x: np.ndarray, *, tol_mm: float, residual_rtol: float, stall_iterations: int) -> None:
        self.tol, self.rtol, self.stall_limit = float(tol_mm), float(residual_rtol), int(stall_iterations)
        self._last = np.array(x, dtype=np.float64)  # copies: a caller may update its array in place
        self._before: np.ndarray | None = None
        self.iterations = 0
        self.move_mm = float("inf")
        self.residual_mm = float("nan")
        self._best, self._stalled = float("inf"), 0

    @staticmethod
    def _rms(d: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.einsum("ij,ij->i", d, d))))

    def step(self, x: np.ndarray, residual_mm: float) -> bool:
        """Record an iteration's positions ``x`` (V, 3) and RMS data residual (mm); True once converged."""
        self.iterations += 1
        res_prev = self.residual_mm
        self.move_mm = self._rms(x - self._last)
        self.residual_mm = float(residual_mm)
        if self.residual_mm < self._best * (1.0 - self.rtol):
            self._best, self._stalled = self.residual_mm, 0
        else:
            self._stalled += 1
        settled = (abs(res_prev - self.residual_mm) < self.rtol * max(self.residual_mm, 1e-3)
                   and self.move_mm < 5 * self.tol)
        if not settled and self._stalled >= self.stall_limit and self._before is not None:
            settled = 0.5 * self._rms(x - self._before) < 5 * self.tol
        self._before, self._last = self._last, np.array(x, dtype=np.float64)
        return (self.move_mm < self.tol or settled) and self.iterations > 1


def _run_level(level: Level, scan: ScanIndex, x: np.ndarray, params: FitParams, schedule: tuple[float, ...],
               feat_scale: float, samples, sample_normals, progress: Progress | None
               ) -> tuple[np.ndarray, Correspondences, list[StageReport]]:
    model = level.model
    v = np.zeros_like(x)
    reports = []
    corr = None
    tol = params.tol_mm * level.tol_scale
    solver = ImplicitSolver(model)  # one symbolic factorisation per level: the stages share the pattern
    extent = float(np.linalg.norm(np.ptp(scan.points, axis=0)))
    for si, mult in enumerate(schedule):
        name = f"{level.name}-{si + 1}"
        t0 = time.perf_counter()
        converged = False
        steps = 0
        it = 0
        res = float("nan")
        clock = StageClock(x, tol_mm=tol, residual_rtol=params.residual_rtol,
                           stall_iterations=params.stall_iterations)
        for it in range(1, params.max_iterations + 1):
            loads, corr = _loads(level, scan, x, params, mult, feat_scale, samples, sample_normals)
            att = corr.weight > 0
            if att.sum() < 10:
                raise FitError(f"only {int(att.sum())} skin vertices found scan data within "
                               f"{params.max_distance_mm} mm; check landmarks and units",
                               code="INSUFFICIENT_DATA")
            try:
                # overflowing parameters give non-finite positions, which are caught below
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                    if params.integrator == "implicit":
                        mu = model.masses / params.implicit_dt ** 2
                        x_new, info = implicit(model, x, loads, proximal=mu, sweeps=params.implicit_sweeps,
                                               solver=solver)
                        kinetic_ok = True
                    else:
                        kd_ref = float(np.median(loads.k_zero[att]))
                        omega_d = np.sqrt(kd_ref / float(np.median(model.masses)))
                        if it == 1:
                            _check_verlet_reach(params, name, max_frequency(model, loads) / omega_d)
                        damping = 2.0 * params.damping_ratio * omega_d
                        x_new, v, info = verlet(model, x, v, loads, steps=params.verlet_steps, damping=damping,
                                                safety=params.dt_safety, tol_mm=0.1 * tol)
                        kinetic_ok = info.kinetic < params.kinetic_tol
            except FitError as exc:
                if exc.code != "NON_CONVERGENCE":
                    raise
                raise FitError(diverged_message(params, name, str(exc)), code="NON_CONVERGENCE") from None
            steps += info.steps
            r = loads.target - x_new
            res = float(np.sqrt(np.mean(np.einsum("ij,ij->i", r[att], r[att]))))
            done = clock.step(x_new, res)
            move = clock.move_mm  # RMS vertex motion of this iteration
            if not move <= extent:  # also NaN: the solve lost all precision (overflowing stiffnesses)
                raise FitError(diverged_message(params, name, f"the skin moved {move:.3g} mm (RMS) in one "
                                                f"iteration, more than the scan's size ({extent:.0f} mm)"),
                               code="NON_CONVERGENCE")
            x = x_new
            if progress is not None:
                progress(name, it, params.max_iterations, {"move_mm": move, "residual_mm": res})
            if done and kinetic_ok:
                converged = True
                break
        rep = StageReport(name, it, steps, time.perf_counter() - t0, converged, res)
        log.info("stage %s: %d iterations, %d steps, %.2f s, residual %.3f mm%s", name, it, steps,
                 rep.seconds, res, "" if converged else " (cap)")
        reports.append(rep)
    assert corr is not None
    return x, corr, reports


def fit_skin(levels: list[Level], scan: ScanIndex, x0: np.ndarray, *, params: FitParams,
             upsample: Callable[[np.ndarray], np.ndarray] | None = None,
             progress: Progress | None = None, rng: np.random.Generator | None = None) -> FitResult:
    """Fit the skin level(s) to the scan.

    Parameters
    ----------
    levels : list of Level
        ``[coarse, full]``, ``[full]`` or ``[coarse]``; the last one is the output level
        unless ``upsample`` maps a coarse-only result to the full level.
    scan : ScanIndex
    x0 : (V0, 3) float64, mm
        Start positions of the first level (the aligned prototype).
    params : FitParams
    upsample : callable, optional
        Maps coarse-level positions to full-level positions (scan frame); required
        when the first level is coarse.
    progress : callable, optional
        ``progress(stage, iteration, cap, info)`` after every outer iteration.
    rng : numpy Generator, optional
        For the scan subsample of the scan→model term.

    Returns
    -------
    FitResult
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    samples = sample_normals = None
    if params.bidirectional > 0:
        pool = np.arange(len(scan.points))
        if params.reject_boundary and scan.boundary is not None:
            pool = pool[~scan.boundary]  # rim points would drag the skin into the hole's edge
        pick = rng.choice(pool, size=min(params.scan_samples, len(pool)), replace=False)
        samples = scan.points[pick]
        sample_normals = scan.normals[pick] if scan.normals is not None and scan.oriented else None
    x = np.asarray(x0, dtype=np.float64)
    reports: list[StageReport] = []
    corr = None
    for li, level in enumerate(levels):
        is_coarse = level.name == "coarse"
        schedule = params.coarse_schedule if is_coarse else params.fine_schedule
        feat = 1.0 if is_coarse else params.fine_feature_scale
        if li > 0 and upsample is not None and len(x) != level.model.n_vertices:
            x = upsample(x)
        x, corr, rep = _run_level(level, scan, x, params, schedule, feat, samples, sample_normals, progress)
        reports.extend(rep)
    status_level = corr.weight > 0
    if upsample is not None and levels[-1].name == "coarse":
        x = upsample(x)
        status = None
    else:
        status = status_level.astype(np.int8)
    res = reports[-1].residual_mm
    return FitResult(x, status if status is not None else np.zeros(len(x), dtype=np.int8),
                     tuple(reports), reports[-1].converged, res)


__all__ = ["FitParams", "FitResult", "Level", "Progress", "StageClock", "StageReport", "fit_skin", "param_label"]
