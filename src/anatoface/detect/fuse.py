"""Fusing one point set lifted from several views: a robust per-point estimate and its confidence.

Per point, views where it is missing or grazing are dropped; the median over the rest
seeds the estimate; views farther than ``inlier_mm`` from it are dropped as hidden or
mislocated (a detector places occluded points on whatever surface is in front); the
estimate is the cosine-weighted mean of the remaining views.

Examples
--------
>>> p = np.array([[[0.0, 0, 0]], [[1.0, 0, 0]], [[0.5, 0, 0]], [[40.0, 0, 0]]])   # 4 views, 1 point
>>> fused = fuse_views(p, np.ones((4, 1)), min_cosine=0.3, inlier_mm=3.0)
>>> fused.points.tolist(), fused.views.tolist()
([[0.5, 0.0, 0.0]], [3])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class Fused:
    """A point set fused over views.

    Attributes
    ----------
    points : (N, 3) float64, mm
        NaN where no view saw the point.
    confidence : (N,) float64 in [0, 1]
        Share of the views that agree, times their mean cosine, times a spread term
        (1 when the agreeing views coincide, ``exp(-1)`` when they scatter by ``inlier_mm``).
    views : (N,) int64
        Views that agree on each point.
    spread_mm : (N,) float64
        RMS distance of the agreeing views from the estimate (NaN where no view saw the point).
    """

    points: np.ndarray
    confidence: np.ndarray
    views: np.ndarray
    spread_mm: np.ndarray


def fuse_views(points: np.ndarray, cosine: np.ndarray, *, min_cosine: float, inlier_mm: float) -> Fused:
    """Fuse points lifted from ``K`` views.

    Parameters
    ----------
    points : (K, N, 3) float64, mm
        Lifted points per view (NaN where a view did not see the point).
    cosine : (K, N) float64
        ``|n . view|`` per view and point (see :class:`anatoface.detect.lift.Lifted`).
    min_cosine : float
        Views with a smaller cosine are grazing and dropped.
    inlier_mm : float
        Views farther than this from the median are dropped.

    Returns
    -------
    Fused

    Raises
    ------
    InputError
        Shapes that do not match.
    """
    p = np.asarray(points, dtype=np.float64)
    c = np.asarray(cosine, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 3 or c.shape != p.shape[:2]:
        raise InputError(f"`points` should be (K, N, 3) and `cosine` (K, N), shapes are {p.shape} and {c.shape}")
    k, n = c.shape
    valid = np.isfinite(p).all(axis=2) & (c >= min_cosine)
    q = np.where(valid[..., None], p, np.nan)
    seen = valid.any(axis=0)
    med = np.full((n, 3), np.nan)
    if seen.any():
        med[seen] = np.nanmedian(q[:, seen], axis=0)
    r = np.linalg.norm(q - med[None], axis=2)
    inlier = valid & (r <= inlier_mm)
    # no view near the median (two clusters): keep the view nearest it
    lone = seen & ~inlier.any(axis=0)
    if lone.any():
        rr = np.where(valid[:, lone], r[:, lone], np.inf)
        inlier[np.argmin(rr, axis=0), np.nonzero(lone)[0]] = True
    w = np.where(inlier, np.maximum(c, 1e-6), 0.0)
    wsum = w.sum(axis=0)
    est = np.full((n, 3), np.nan)
    est[seen] = np.einsum("kn,knj->nj", w[:, seen], np.nan_to_num(p[:, seen])) / wsum[seen, None]
    d2 = np.where(inlier, ((np.nan_to_num(p) - np.nan_to_num(est)[None]) ** 2).sum(axis=2), 0.0)
    count = inlier.sum(axis=0)
    spread = np.full(n, np.nan)
    spread[seen] = np.sqrt(d2[:, seen].sum(axis=0) / count[seen])
    mean_cos = np.where(count > 0, (np.where(inlier, c, 0.0)).sum(axis=0) / np.maximum(count, 1), 0.0)
    conf = np.zeros(n)
    conf[seen] = (count[seen] / k) * mean_cos[seen] * np.exp(-((spread[seen] / inlier_mm) ** 2))
    return Fused(est, np.clip(conf, 0.0, 1.0), count.astype(np.int64), spread)
