"""Expression capture: the muscle activations that explain an expressive face.

Every reconstruction shares the prototype's topology and carries its own muscles, so an
expressive reconstruction of a subject and a neutral one are two states of one model. The
inverse of :meth:`anatoface.animate.Animator.pose` then recovers the activations that take
the neutral model to the expression:

1. the expressive skin is aligned rigidly onto the neutral one (trimmed Procrustes, so the
   moving mouth and jaw do not tilt the head);
2. each independent control's response is sampled once, ``(pose(level · e_j) − rest) / level``,
   giving a linear model ``x(a) ≈ rest + B a`` (:func:`response_basis`);
3. the activations solve ``min |W (B a − d)|² + λ |a|²`` with ``0 ≤ a ≤ 1`` (bounded least
   squares; ``W`` weighs the residual's part along the skin down, where two reconstructions
   of one face differ by layout noise, and a rigid motion of the target is solved with it), and the nonlinear residual ``d − (pose(a) − rest)`` is fed back through the
   same ``B`` until it stops falling (a chord iteration: each step costs one pose solve).

The activations are the model's own controls, so they replay on any other reconstruction
(``anatoface animate OTHER --activations activations.json``): expression retargeting in the
anatomical parameterisation, with "the same controls give the same expression on every face".

References
----------
Terzopoulos, D. & Waters, K. (1993). Analysis and synthesis of facial image sequences using
physical and anatomical models. IEEE TPAMI 15(6), 569–579. https://doi.org/10.1109/34.216726
(the idea of estimating muscle contractions from observed faces).
Zhang, Y., Sim, T. & Sung, E. (2005). Anatomy-based human face reconstruction using
multi-layer deformation. WSCG 2005.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..mesh import vertex_normals
from ..sides import sided_partner
from .stats import similarity_to

#: ``progress(stage, done, total)``; stages ``'basis'`` and ``'solve'``
CaptureProgress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class CaptureParams:
    """Parameters of :func:`capture_expression`.

    Attributes
    ----------
    level : float
        Activation (0–1) at which each control's response is sampled for the linear model.
    ridge : float
        Tikhonov weight λ, relative to the mean squared response of a control over the
        region (so it does not depend on the face's size or vertex count). It picks the
        smallest activations among near-equivalent muscle combinations.
    symmetric : bool
        Tie each right control to its left partner (one activation per pair): for
        expressions known to be symmetric, and steadier on noisy reconstructions.
    iterations : int
        Most pose solves of the nonlinear refinement.
    tol_mm : float, mm
        Refinement stops when the RMS residual improves by less than this.
    align : bool
        Align the expressive skin rigidly onto the neutral one first (off: they already
        share a frame, e.g. both posed from the same model).
    trim : float
        Share (0–1] of the vertices kept by each round of the trimmed alignment (those that
        moved least: the skull-fixed part of the face).
    tangential_weight : float
        Weight (0–1) of the residual's part along the skin surface, relative to its part along
        the normal. Two reconstructions of one face differ mostly by where their vertices sit
        along the surface (the fit's tangential layout noise), hardly across it; weighting
        that part down keeps the muscles from explaining layout noise. 1 weighs all
        directions alike (for targets posed by a model, without such noise). The default
        0.1 reproduced the true expressions best among 1, 0.3, 0.1, 0.03 and 0 on pairs of
        reconstructed virtual scans (``benchmarks/bench_capture.py`` measures it).
    """

    level: float = 0.5
    ridge: float = 1e-4
    symmetric: bool = False
    iterations: int = 6
    tol_mm: float = 0.005
    align: bool = True
    trim: float = 0.5
    tangential_weight: float = 0.1

    def __post_init__(self) -> None:
        checks = (("level", 0.05, 1.0), ("ridge", 0.0, 1e3), ("tol_mm", 0.0, 10.0), ("trim", 0.05, 1.0),
                  ("tangential_weight", 0.0, 1.0))
        for name, lo, hi in checks:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not lo <= v <= hi:
                raise InputError(f"capture parameter {name} should be a number from {lo:g} to {hi:g}, got {v!r}")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or not 0 <= self.iterations <= 100:
            raise InputError(f"capture parameter iterations should be an integer from 0 to 100, "
                             f"got {self.iterations!r}")


@dataclass(frozen=True, eq=False)
class Capture:
    """Result of :func:`capture_expression`.

    Attributes
    ----------
    activations : dict of str to float
        Every independent control's activation (0–1), in the animator's control order.
    vertices : (V, 3) float64, mm
        The neutral model posed with those activations (the neutral model's frame).
    target : (V, 3) float64, mm
        The expressive skin, aligned onto the neutral one.
    residual : (V,) float64, mm
        Distance from each posed vertex to its target vertex.
    region : (V,) bool
        Vertices the activations were fitted to.
    residual_rms_mm, expression_rms_mm : float, mm
        RMS over the region of the residual and of the expression itself (target − neutral).
    explained : float
        ``1 − residual_rms² / expression_rms²``: the share of the expression's squared
        displacement the muscles reproduce (1 = all of it; 0 when there is no expression).
    iterations : int
        Pose solves of the refinement.
    seconds : float
    history_mm : tuple of float
        RMS residual (weighted by ``tangential_weight``) after the linear solve and after each
        refinement step.
    """

    activations: dict[str, float]
    vertices: np.ndarray
    target: np.ndarray
    residual: np.ndarray
    region: np.ndarray
    residual_rms_mm: float
    expression_rms_mm: float
    explained: float
    iterations: int
    seconds: float
    history_mm: tuple[float, ...]

    def active(self, threshold: float = 0.02) -> dict[str, float]:
        """The controls above ``threshold``, strongest first."""
        return dict(sorted(((k, v) for k, v in self.activations.items() if v > threshold),
                           key=lambda kv: -kv[1]))


def independent_controls(controls: Sequence[str]) -> list[str]:
    """The controls that do not overlap: a muscle is left out when its parts are controls.

    ``frontalis_R`` moves the same fibres as ``frontalis_R:medial`` plus
    ``frontalis_R:lateral``; fitting all three would make the solve ill-posed.

    Examples
    --------
    >>> independent_controls(["frontalis_R", "frontalis_R:medial", "frontalis_R:lateral", "jaw"])
    ['frontalis_R:medial', 'frontalis_R:lateral', 'jaw']
    """
    names = list(controls)
    return [c for c in names if not any(o.startswith(c + ":") for o in names)]


def response_basis(animator, controls: Sequence[str], *, level: float = 0.5,
                   progress: CaptureProgress | None = None) -> np.ndarray:
    """Each control's displacement per unit activation, sampled at ``level``.

    Parameters
    ----------
    animator : anatoface.animate.Animator
    controls : sequence of str
        Controls of ``animator`` (e.g. :func:`independent_controls`).
    level : float
        Activation of the sample (the response is divided by it).
    progress : callable, optional
        ``progress('basis', done, total)``.

    Returns
    -------
    (V, 3, C) float64, mm per unit activation
    """
    rest = animator.rest
    out = np.empty((len(rest), 3, len(controls)))
    for j, c in enumerate(controls):
        out[:, :, j] = (animator.pose({c: level}) - rest) / level
        if progress is not None:
            progress("basis", j + 1, len(controls))
    return out


def align_rigid(source: np.ndarray, target: np.ndarray, *, region: np.ndarray | None = None, trim: float = 0.5,
                rounds: int = 5) -> np.ndarray:
    """``source`` moved rigidly onto ``target`` by trimmed Procrustes over ``region``.

    Each round keeps the ``trim`` share of the region's vertices that lie closest after the
    previous round, so the parts that moved (mouth, jaw, brows) do not tilt the estimate.

    Parameters
    ----------
    source, target : (V, 3) float64, mm
        Corresponding vertices.
    region : (V,) bool, optional
    trim : float
    rounds : int

    Returns
    -------
    (V, 3) float64, mm
    """
    src = np.asarray(source, dtype=np.float64)
    tgt = np.asarray(target, dtype=np.float64)
    idx = np.flatnonzero(region) if region is not None else np.arange(len(src))
    keep = idx
    out = src
    for _ in range(rounds):
        _, r, t = similarity_to(src[keep], tgt[keep], scale=False)
        out = src @ r.T + t
        d = np.linalg.norm(out[idx] - tgt[idx], axis=1)
        k = max(3, int(np.ceil(trim * len(idx))))
        keep = idx[np.argsort(d, kind="stable")[:k]]
    return out


def _pairs(controls: list[str], symmetric: bool) -> np.ndarray:
    """(C, G) 0/1 matrix mapping fitted parameters (G) to controls (C)."""
    if not symmetric:
        return np.eye(len(controls))
    col: dict[str, int] = {}
    cols = []
    for c in controls:
        p = sided_partner(c)
        key = min(c, p) if p in controls else c
        if key not in col:
            col[key] = len(col)
        cols.append(col[key])
    m = np.zeros((len(controls), len(col)))
    m[np.arange(len(controls)), cols] = 1.0
    return m


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(d * d, axis=-1)))) if len(d) else 0.0


def capture_expression(animator, target: np.ndarray, *, params: CaptureParams = CaptureParams(),
                       region: np.ndarray | None = None, basis: np.ndarray | None = None,
                       controls: Sequence[str] | None = None,
                       progress: CaptureProgress | None = None) -> Capture:
    """Muscle activations that pose ``animator``'s neutral skin into ``target``.

    Parameters
    ----------
    animator : anatoface.animate.Animator
        Built on the subject's neutral model (skin, skull, muscles).
    target : (V, 3) float64, mm
        The same subject's expressive skin, in correspondence with the neutral one (another
        reconstruction of the prototype), in any frame when ``params.align``.
    params : CaptureParams
    region : (V,) bool, optional
        Vertices to fit (default: all). The prototype's face region (ICT's, with the front of
        the neck) leaves out the scalp, the ears and the back of the head, which carry no
        expression and which scans often miss.
    basis : (V, 3, C) float64, optional
        A :func:`response_basis` of ``animator`` for ``controls`` from an earlier call (the
        costly part: one pose solve per control); computed when absent.
    controls : sequence of str, optional
        Controls to fit (default: :func:`independent_controls` of the animator's).
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    Capture

    Raises
    ------
    InputError
        A target of another shape, with NaN, or an empty region; a basis of another shape.

    Examples
    --------
    >>> anim = Animator(skin_v, faces, muscles, skull_v, skull_f)   # doctest: +SKIP
    >>> smile = anim.pose({"zygomaticus_major_R": 0.6, "zygomaticus_major_L": 0.6})  # doctest: +SKIP
    >>> capture_expression(anim, smile).active()                    # doctest: +SKIP
    {'zygomaticus_major_R': 0.6, 'zygomaticus_major_L': 0.6}
    """
    t0 = time.perf_counter()
    rest = animator.rest
    tgt = np.asarray(target, dtype=np.float64)
    if tgt.shape != rest.shape:
        raise InputError(f"the expressive skin has {tgt.shape[0] if tgt.ndim == 2 else tgt.shape} vertices, the "
                         f"neutral model {len(rest)}: both must be reconstructions in the prototype's topology")
    if not np.isfinite(tgt).all():
        raise InputError("the expressive skin contains NaN or infinite coordinates")
    reg = np.ones(len(rest), dtype=bool) if region is None else np.asarray(region, dtype=bool)
    if reg.shape != (len(rest),) or not reg.any():
        raise InputError(f"region should be a (V,) boolean mask with some vertices set, got shape {reg.shape}")
    ctr = independent_controls(animator.controls) if controls is None else list(controls)
    unknown = [c for c in ctr if c not in animator.controls]
    if unknown or not ctr:
        raise InputError(f"unknown controls {unknown}; known: {', '.join(animator.controls)}")
    if params.align:
        tgt = align_rigid(tgt, rest, region=reg, trim=params.trim)
    if basis is None:
        basis = response_basis(animator, ctr, level=params.level, progress=progress)
    if basis.shape != (len(rest), 3, len(ctr)):
        raise InputError(f"basis should have shape {(len(rest), 3, len(ctr))}, got {basis.shape}")

    pair = _pairs(ctr, params.symmetric)
    reg_idx = np.flatnonzero(reg)
    # per-vertex square-root weight: n nᵀ + √w_t (I − n nᵀ), normals of the neutral skin

    nrm = vertex_normals(rest, animator.faces)[reg_idx]
    nn = nrm[:, :, None] * nrm[:, None, :]
    W = nn + np.sqrt(params.tangential_weight) * (np.eye(3) - nn)  # (R, 3, 3)

    def weigh(m: np.ndarray) -> np.ndarray:
        """Rows (3R, ...) of per-vertex residual blocks, weighted."""
        return np.einsum("rij,rj...->ri...", W, m.reshape(len(reg_idx), 3, *m.shape[1:])).reshape(m.shape)

    B = weigh(basis[reg_idx].reshape(-1, len(ctr)) @ pair)  # (3R, G)
    G = B.shape[1]
    scale = float(np.mean(B * B)) * len(B)  # mean squared column norm
    lam = np.sqrt(params.ridge * max(scale, 1e-12))
    n_rigid = 6 if params.align else 0
    hi = np.concatenate([np.ones(G), np.full(n_rigid, np.inf)])
    aligned0 = tgt

    def solve(T: np.ndarray, x: np.ndarray, g0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One linearised step: activations ``g`` and a small rigid motion of the target (ω, τ)."""
        cols = [B]
        if n_rigid:
            q = T[reg_idx] - T[reg_idx].mean(axis=0)
            z = np.zeros(len(q))
            # ω × q as a linear map of ω, stacked per vertex (x, y, z rows); minus: the target moves
            jr = np.stack([np.stack([z, q[:, 2], -q[:, 1]], 1), np.stack([-q[:, 2], z, q[:, 0]], 1),
                           np.stack([q[:, 1], -q[:, 0], z], 1)], axis=1).reshape(-1, 3)
            jt = np.tile(np.eye(3), (len(q), 1))
            cols += [weigh(jr), -weigh(jt)]
        A = np.hstack(cols)
        A = np.vstack([A, np.hstack([lam * np.eye(G), np.zeros((G, n_rigid))])])
        # the ridge pulls the total activation (g0 + step) towards 0, not the step
        b = np.concatenate([weigh((T - x)[reg_idx].reshape(-1)), -lam * g0])
        lo = np.concatenate([-g0, np.full(n_rigid, -np.inf)])
        r = lsq_linear(A, b, bounds=(lo, hi - np.concatenate([g0, np.zeros(n_rigid)])), method="bvls")
        g = np.clip(g0 + r.x[:G], 0.0, 1.0)
        if n_rigid:
            c = T[reg_idx].mean(axis=0)
            R = Rotation.from_rotvec(-r.x[G:G + 3]).as_matrix()
            T = (T - c) @ R.T + c + r.x[G + 3:]
        return g, T

    g = np.zeros(G)
    x = rest
    history: list[float] = []
    best = (np.inf, pair @ g, rest, tgt)
    steps = 0
    for k in range(params.iterations + 1):
        g, tgt = solve(tgt, x, g)
        a = pair @ g
        x = animator.pose(dict(zip(ctr, a, strict=True)))
        steps += 1
        # the weighted RMS residual: what the solve minimises, so what decides the best step and the stop
        err = _rms(weigh((tgt - x)[reg_idx].reshape(-1)).reshape(-1, 3))
        history.append(err)
        if progress is not None:
            progress("solve", k + 1, params.iterations + 1)
        if err < best[0]:
            best = (err, a, x, tgt)
        if len(history) > 1 and history[-2] - err < params.tol_mm:
            break
    _, a, x, tgt = best
    err = _rms((tgt - x)[reg])
    steps -= 1  # the first solve is the linear estimate, not a refinement
    expr = _rms((aligned0 - rest)[reg])  # the expression's own size, as the trimmed alignment sees it
    explained = 1.0 - (err / expr) ** 2 if expr > 1e-9 else 0.0  # no expression: nothing to explain
    return Capture({c: float(v) for c, v in zip(ctr, a, strict=True)}, x, tgt, np.linalg.norm(x - tgt, axis=1), reg,
                   err, expr, float(explained), steps, time.perf_counter() - t0, tuple(history))


__all__ = ["Capture", "CaptureParams", "align_rigid", "capture_expression", "independent_controls",
           "response_basis"]
