"""Muscle-field kernels: the pull turned along the skin, a sheet's mobile origin."""

from __future__ import annotations

import numpy as np

from ..muscles.types import SheetMuscle
from ..muscles.waters import MuscleField


def tangential_pull(fld: MuscleField, vertices: np.ndarray, normals: np.ndarray, share: float) -> MuscleField:
    """The field with its pull turned toward the skin's tangent plane (``AnimParams.muscle_normal_share``).

    Parameters
    ----------
    fld : MuscleField
    vertices : (V, 3) float64, mm
        Rest skin.
    normals : (V, 3) float64
        Unit rest normals of the skin.
    share : float
        Share of the normal component of each pull direction that is kept, in [0, 1].

    Returns
    -------
    MuscleField
        The same vertices and weights; each pull point at its old distance from its vertex, in the
        direction ``t + share * n`` (``t`` and ``n`` the tangential and normal parts of the old one).

    References
    ----------
    Kähler, K., Haber, J. & Seidel, H.-P. (2001). Geometry-based muscle modeling for facial
    animation. Graphics Interface 2001, 37–46.

    Examples
    --------
    >>> fld = MuscleField("m", "linear", np.array([0]), np.array([1.0]), np.array([[3.0, 0.0, -4.0]]))
    >>> tangential_pull(fld, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), 0.0).pull
    array([[5., 0., 0.]])
    """
    if share >= 1.0 or not len(fld.index):
        return fld
    x = vertices[fld.index]
    d = fld.pull - x
    n = normals[fld.index]
    dt = d - (1.0 - share) * np.einsum("ij,ij->i", d, n)[:, None] * n
    ln, lt = np.linalg.norm(d, axis=1), np.linalg.norm(dt, axis=1)
    # a pull straight along the normal has no tangential part: it keeps its direction
    ok = lt > 1e-6 * np.maximum(ln, 1e-12)
    pull = np.where(ok[:, None], x + dt * (ln / np.where(ok, lt, 1.0))[:, None], fld.pull)
    return MuscleField(fld.name, fld.kind, fld.index, fld.weight, pull)


def mobile_origin(fld: MuscleField, muscle: SheetMuscle, vertices: np.ndarray, faces: np.ndarray,
                  share: float) -> MuscleField:
    """A sheet's field with the skin near its attachment line drawn toward the insertion (a mobile origin).

    A sheet attached to an aponeurosis that slides on the bone (the frontalis on the galea) shortens from both
    ends: the skin over the upper ``share`` of its fibre length, measured from the attachment line along the
    mean fibre, is pulled toward the insertion (down), the rest toward the attachment (up) as in any
    sheet (``SheetMuscle.mobile_origin``, from ``mobile_origin`` in ``muscles.toml``; ADR 022).

    Parameters
    ----------
    fld : MuscleField
        The sheet's field (pull points toward its attachment line).
    muscle : SheetMuscle
    vertices : (V, 3) float64, mm
        Rest skin.
    faces : (F, 3) int64
    share : float
        Share of the mean fibre length, in [0, 1], from the attachment line.

    Returns
    -------
    MuscleField
        The same vertices and weights; on the upper part each pull point mirrored through its vertex (the
        same distance, the opposite direction).
    """
    if not len(fld.index) or share <= 0:
        return fld
    a = np.array([fb.attachment for fb in muscle.fibres]).mean(axis=0)
    b = np.array([fb.insertion.position(vertices, faces) for fb in muscle.fibres]).mean(axis=0)
    t = b - a
    length = float(np.linalg.norm(t))
    if length < 1e-9:
        return fld
    x = vertices[fld.index]
    upper = (x - a) @ (t / length) < share * length
    pull = np.where(upper[:, None], 2.0 * x - fld.pull, fld.pull)
    return MuscleField(fld.name, fld.kind, fld.index, fld.weight, pull)
