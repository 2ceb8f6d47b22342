"""The skin-fitting schedule; it reads :class:`FitParams` (the spring system) and :class:`CorrespondenceParams`.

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
import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import FitError, InputError
from ..pairs import NearestTracker
from ..params import CorrespondenceParams, FitParams, FlatParams
from ..paramspec import param_label
from .contours import Contours
from .correspond import Correspondences, ScanIndex, model_to_scan, scan_to_model
from .forces import Features
from .integrate import ImplicitSolver, Loads, implicit, max_frequency, verlet
from .model import SkinModel

log = logging.getLogger(__name__)

#: progress callback: (stage name, iteration, iteration cap, info dict)
Progress = Callable[[str, int, int, dict], None]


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
    contours : Contours or None
        Contour constraints (:mod:`anatoface.skin.contours`), weighted like the features.
    """

    name: str
    model: SkinModel
    features: Features | None
    area_weight: np.ndarray
    tol_scale: float = 1.0
    eligible: np.ndarray | None = None
    contours: Contours | None = None


def _loads(level: Level, scan: ScanIndex, x: np.ndarray, params: FitParams, pairs: CorrespondenceParams, mult: float,
           feat_scale: float, samples: np.ndarray | None, sample_normals: np.ndarray | None,
           nearest: NearestTracker | None = None) -> tuple[Loads, Correspondences]:
    model = level.model
    nrm = model.normals(x)
    corr = model_to_scan(scan, x, nrm, params=pairs, eligible=level.eligible, nearest=nearest)
    kd = params.alpha / params.h_norm * level.area_weight * corr.weight
    num = kd[:, None] * corr.target
    kz = kd.copy()
    if pairs.bidirectional > 0 and samples is not None:
        c2 = scan_to_model(samples, sample_normals, x, nrm, params=pairs, skip=model.boundary)
        # only vertices that also found data themselves: elsewhere (beyond scan borders, over holes)
        # scan points at the edge would pull the free skin sideways
        kb = pairs.bidirectional * params.alpha / params.h_norm * level.area_weight * c2.weight * (corr.weight > 0)
        num += kb[:, None] * c2.target
        kz += kb
    if level.features is not None and params.beta > 0 and feat_scale > 0:
        tf, kf = level.features.targets(x, params.beta / params.l_norm * feat_scale)
        num += kf[:, None] * tf
        kz += kf
    if level.contours is not None and params.beta > 0 and feat_scale > 0:  # contour constraints (ADR 013)
        tc, kc = level.contours.targets(x, nrm, params.beta / params.l_norm * feat_scale)
        num += kc[:, None] * tc
        kz += kc
    has = kz > 0
    target = x.copy()
    target[has] = num[has] / kz[has, None]
    return Loads(params.spring_stiffness * mult, params.shape_stiffness * mult, params.bending_stiffness * mult,
                 kz, target, params.shape_local), corr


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


def _run_level(level: Level, scan: ScanIndex, x: np.ndarray, params: FitParams, pairs: CorrespondenceParams,
               schedule: tuple[float, ...], feat_scale: float, samples, sample_normals, progress: Progress | None
               ) -> tuple[np.ndarray, Correspondences, list[StageReport]]:
    model = level.model
    v = np.zeros_like(x)
    reports = []
    corr = None
    tol = params.tol_mm * level.tol_scale
    solver = ImplicitSolver(model)  # one symbolic factorisation per level: the stages share the pattern
    nearest = NearestTracker(scan.tree, pairs)  # the skin moves little per iteration: fewer tree searches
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
            loads, corr = _loads(level, scan, x, params, pairs, mult, feat_scale, samples, sample_normals, nearest)
            att = corr.weight > 0
            if att.sum() < 10:
                raise FitError(f"only {int(att.sum())} skin vertices found scan data within "
                               f"{pairs.distance_text()}; check landmarks and units",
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
             correspondence: CorrespondenceParams | None = None,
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
        The spring system: forces, schedule, solver, convergence.
    correspondence : CorrespondenceParams, optional
        How the skin finds the scan (default ``CorrespondenceParams()``). Omitted with a flat
        :class:`FlatParams` as ``params`` (every stage's parameters in one flat set, ADR 011), its
        correspondence fields are used, with a ``DeprecationWarning``.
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
    pairs = _pairs(params, correspondence)
    rng = rng if rng is not None else np.random.default_rng(0)
    samples = sample_normals = None
    if pairs.bidirectional > 0:
        pool = np.arange(len(scan.points))
        if pairs.reject_boundary and scan.boundary is not None:
            pool = pool[~scan.boundary]  # rim points would drag the skin into the hole's edge
        pick = rng.choice(pool, size=min(pairs.scan_samples, len(pool)), replace=False)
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
        x, corr, rep = _run_level(level, scan, x, params, pairs, schedule, feat, samples, sample_normals, progress)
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


def _pairs(params: FitParams, correspondence: CorrespondenceParams | None) -> CorrespondenceParams:
    """:func:`fit_skin`'s correspondence parameters: given, from a flat ``params`` (deprecated), or the defaults."""
    if not isinstance(params, FitParams):
        raise InputError(f"params should be a FitParams, got {type(params).__name__}")
    if correspondence is not None:
        if not isinstance(correspondence, CorrespondenceParams):
            raise InputError(f"correspondence should be a CorrespondenceParams, got {type(correspondence).__name__}")
        return correspondence
    if isinstance(params, FlatParams):
        warnings.warn("fit_skin(params=FlatParams(...)) is deprecated: pass the spring system as params=FitParams(...) "
                      "and the correspondences as correspondence=CorrespondenceParams(...)", DeprecationWarning,
                      stacklevel=3)
        return params
    return CorrespondenceParams()


__all__ = ["CorrespondenceParams", "FitParams", "FitResult", "Level", "Progress", "StageClock", "StageReport", "fit_skin", "param_label"]
