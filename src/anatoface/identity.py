"""Identity prior: the prototype morphed by the ICT identity modes to fit the scan.

The skin fit's elastic forces hold the tangential layout of their rest shape: where the
scan's surface is smooth (cheeks, forehead, neck) nothing in the data says where along it
a vertex belongs, so the layout comes from the rest shape. By default that is the prototype,
similarity-aligned and warped to the landmarks. With an identity prior the rest shape is
first the ICT morphable model's best explanation of the scan,

    x(w) = T(neutral + Σ_i w_i · mode_i),   w ~ N(0, I),

so the rest shape carries the layout that a face of that shape has in the model, not the
mean face's. The weights minimise a robust least-squares energy (a MAP estimate under the
Gaussian prior of the modes):

    Σ_j ρ(n_j · (x_j(w) − p_j)) / σ_d² + Σ_k |x_{q_k}(w) − s_k|² / σ_l² + |w|²,

over a sample of face-region vertices ``j`` with their closest scan points ``p_j`` and scan
normals ``n_j`` (point-to-plane, so the data constrain only the surface's shape and the
layout is left to the model), ``ρ`` the Huber function (expressions and scan artefacts that
the identity modes cannot explain are down-weighted, not fitted by a distorted identity),
and the landmarks ``s_k`` with their prototype vertices ``q_k``. Closest points are
re-found after each solve (a few Gauss–Newton/ICP rounds; each is a K×K linear solve).

The modes are ICT-FaceKit's 100 identity modes (MIT). Their file is a repack with no public
URL of its own (:mod:`anatoface.assets`), so the prior needs ``ANATOFACE_DATA``.

References
----------
Blanz, V. and Vetter, T. (1999). A morphable model for the synthesis of 3D faces. SIGGRAPH.
Li, R. et al. (2020). Learning formation of physically-based face attributes. CVPR (ICT-FaceKit).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import assets
from .align import Similarity
from .errors import InputError
from .mesh import vertex_normals
from .mesh.threads import query_workers
from .pairs import CorrespondenceParams
from .prototype.skin import CM_TO_MM, N_IDENTITY_MODES, N_SKIN
from .skin.correspond import ScanIndex

#: number of identity modes in the ICT model
N_MODES = N_IDENTITY_MODES
#: Gauss–Newton/ICP rounds at most; they stop earlier once the shape moves less than this (mm RMS)
MAX_ROUNDS = 10
ROUND_TOL_MM = 0.01
#: :func:`fit_identity`'s closest-point rules by default: the skin fit's, the distance limit capped at 5 mm
IDENTITY_PAIRS = CorrespondenceParams().capped(5.0)


@functools.lru_cache(maxsize=2)
def _modes(mirror: str | None) -> np.ndarray:
    with np.load(assets.fetch("ict/ict_identity_modes.npz")) as d:
        deltas = np.asarray(d["deltas"], dtype=np.float64)
    if deltas.ndim != 3 or deltas.shape[1] < N_SKIN or deltas.shape[2] != 3:
        raise InputError(f"ict/ict_identity_modes.npz: deltas should have shape (K, >= {N_SKIN}, 3), "
                         f"shape is {deltas.shape}")
    out = deltas[:, :N_SKIN] * CM_TO_MM
    out.setflags(write=False)
    return out


def identity_modes(n: int = N_MODES) -> np.ndarray:
    """The first ``n`` ICT identity modes on the prototype skin.

    Parameters
    ----------
    n : int
        Number of modes, 1–100 (ICT's order: largest variance first).

    Returns
    -------
    (n, 11248, 3) float64, mm, read-only
        Displacement of each skin vertex for a unit weight, prototype frame.

    Raises
    ------
    InputError
        ``n`` out of range.
    AssetError
        The modes file is not available (it needs ``ANATOFACE_DATA``).
    """
    if not 1 <= int(n) <= N_MODES:
        raise InputError(f"the number of identity modes should be in 1..{N_MODES}, got {n}")
    m = assets.mirror_dir()
    return _modes(None if m is None else str(m))[: int(n)]


@dataclass(frozen=True, eq=False)
class IdentityFit:
    """The identity prior fitted to a scan.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
        The morphed prototype skin in the scan frame: ``T(neutral + Σ w_i mode_i)``.
    weights : (K,) float64
        Mode weights (unitless; the model's spread is 1).
    rounds : int
        Closest-point rounds used.
    residual_mm : float, mm
        RMS point-to-plane distance of the matched sample vertices at the end (before Huber).
    matched_index : (M,) int64
        The sample vertices with an accepted closest point in the last round.
    """

    vertices: np.ndarray
    weights: np.ndarray
    rounds: int
    residual_mm: float
    matched_index: np.ndarray

    @property
    def matched(self) -> int:
        """Number of sample vertices matched to the scan in the last round."""
        return len(self.matched_index)


def fit_identity(rest: np.ndarray, faces: np.ndarray, modes: np.ndarray, T: Similarity, scan: ScanIndex,
                 sample: np.ndarray, *, landmark_index: np.ndarray | None = None,
                 landmarks: np.ndarray | None = None, data_sigma_mm: float = 0.5,
                 landmark_sigma_mm: float = 1.0, huber_mm: float = 0.5,
                 pairs: CorrespondenceParams = IDENTITY_PAIRS) -> IdentityFit:
    """Fit identity-mode weights to a scan (MAP, robust point-to-plane; see the module docstring).

    Parameters
    ----------
    rest : (V, 3) float64, mm
        The neutral skin (prototype frame).
    faces : (F, 3) int64
        Its triangles (for the model's normals in the angle test).
    modes : (K, V, 3) float64, mm
        Identity modes (:func:`identity_modes`).
    T : Similarity
        Prototype frame → scan frame.
    scan : ScanIndex
        The scan. Without normals (a point cloud) they are estimated at the matched points;
        the angle test is sign-blind when they are not oriented.
    sample : (S,) int64
        Vertices that take part in the data term (e.g. a subsample of the face region).
    landmark_index, landmarks : (L,) int64 and (L, 3) float64 mm, optional
        Prototype vertices of the landmarks and their scan positions.
    data_sigma_mm, landmark_sigma_mm : float, mm
        Standard deviations of the data and landmark residuals against the modes' unit prior.
    huber_mm : float, mm
        Huber threshold on the point-to-plane residuals.
    pairs : CorrespondenceParams
        Closest-point rejection: beyond its distance limit (:func:`anatoface.pairs.nearest_within`),
        or normals more than its ``max_angle_deg`` apart (default :data:`IDENTITY_PAIRS`: 5 mm,
        60°). Its Huber threshold is not used: ``huber_mm`` is this fit's own.

    Returns
    -------
    IdentityFit

    Raises
    ------
    InputError
        Shapes that do not match, non-positive sigmas or threshold.
    """
    rest = np.asarray(rest, dtype=np.float64)
    modes = np.asarray(modes, dtype=np.float64)
    if modes.ndim != 3 or modes.shape[1:] != rest.shape:
        raise InputError(f"modes should have shape (K, {len(rest)}, 3), shape is {modes.shape}")
    for name, val in (("data_sigma_mm", data_sigma_mm), ("landmark_sigma_mm", landmark_sigma_mm),
                      ("huber_mm", huber_mm)):
        if not val > 0:
            raise InputError(f"{name} should be positive, got {val!r}")
    k = len(modes)
    sample = np.asarray(sample, dtype=np.int64)
    li = np.zeros(0, np.int64) if landmark_index is None else np.asarray(landmark_index, dtype=np.int64)
    lp = np.zeros((0, 3)) if landmarks is None else np.asarray(landmarks, dtype=np.float64)
    if lp.shape != (len(li), 3):
        raise InputError(f"landmarks should have shape ({len(li)}, 3), shape is {lp.shape}")
    a = T.scale * (modes @ T.rotation.T)  # (K, V, 3): the modes in the scan frame
    base = T.apply(rest)
    # landmark rows are fixed: |base + A w - s|^2 over the landmark coordinates
    al = a[:, li].transpose(1, 2, 0).reshape(-1, k)
    bl = (lp - base[li]).reshape(-1)
    m_lm = al.T @ al / landmark_sigma_mm ** 2
    r_lm = al.T @ bl / landmark_sigma_mm ** 2
    prior = np.eye(k)
    w = np.zeros(k)
    x = base
    residual, matched, rounds = 0.0, sample[:0], 0
    for rounds in range(1, MAX_ROUNDS + 1):
        nm = vertex_normals(x, faces)[sample]
        ok, jj, sn = scan.matches(x[sample], nm, pairs)  # a point cloud without normals: local PCA, unoriented
        si, nj = sample[ok], sn[ok]
        ad = np.einsum("kic,ic->ik", a[:, si], nj)  # (n, K): d(n · x)/dw
        bd = np.einsum("ic,ic->i", scan.points[jj[ok]] - base[si], nj)
        # Huber as iteratively reweighted least squares, weights from the current residuals; not in the
        # first round, where the large residuals are the identity still to be fitted, not outliers
        res = np.abs(ad @ w - bd)
        rw = np.where(res <= huber_mm, 1.0, huber_mm / np.maximum(res, 1e-12)) if rounds > 1 else np.ones(len(res))
        adw = ad * rw[:, None]
        m = adw.T @ ad / data_sigma_mm ** 2 + m_lm + prior
        w_new = np.linalg.solve(m, adw.T @ bd / data_sigma_mm ** 2 + r_lm)
        x_new = base + np.tensordot(w_new, a, axes=1)
        moved = float(np.sqrt(np.mean(np.sum((x_new - x) ** 2, axis=1))))
        w, x = w_new, x_new
        matched = si
        residual = float(np.sqrt(np.mean((ad @ w - bd) ** 2))) if len(si) else 0.0
        if moved < ROUND_TOL_MM:
            break
    return IdentityFit(x, w, rounds, residual, matched)


def fade_from_data(displacement: np.ndarray, rest: np.ndarray, matched_index: np.ndarray,
                   falloff_mm: float) -> np.ndarray:
    """The prior's displacement kept where the scan constrained it, fading away from there.

    The modes move the whole head together, so a face that the scan shows also moves the
    back of the head, the neck's rim and the shoulders, where nothing checks the
    extrapolation. Each vertex keeps ``exp(-(d / falloff_mm)²)`` of its displacement, ``d`` the
    distance (rest shape) to the nearest matched vertex.

    Parameters
    ----------
    displacement : (V, 3) float64, mm
    rest : (V, 3) float64, mm
        Positions that measure the distances (e.g. the prototype skin).
    matched_index : (M,) int64
        Vertices the scan constrained (:attr:`IdentityFit.matched_index`).
    falloff_mm : float, mm
        Gaussian length; ``inf`` keeps the displacement everywhere.

    Returns
    -------
    (V, 3) float64, mm
    """
    if not np.isfinite(falloff_mm):
        return np.array(displacement, dtype=np.float64)
    if len(matched_index) == 0:
        return np.zeros_like(displacement, dtype=np.float64)

    d, _ = cKDTree(rest[matched_index]).query(rest, workers=query_workers(len(rest)))
    return displacement * np.exp(-((d / falloff_mm) ** 2))[:, None]


__all__ = ["N_MODES", "IdentityFit", "fade_from_data", "fit_identity", "identity_modes"]
