"""Morphing between faces in correspondence (all layers)."""

from __future__ import annotations

import copy

import numpy as np

from ..errors import InputError
from ..model import check_topology
from ..muscles import MuscleSet
from .stats import similarity_to


def _check_t(t) -> np.ndarray:
    try:
        tt = np.asarray(t, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"`t` should be a number or a 1-D array of numbers, got {t!r}") from None
    if tt.ndim > 1:
        raise InputError(f"`t` should be a number or a 1-D array, shape is {tt.shape}")
    if not np.isfinite(tt).all():
        raise InputError("`t` should be finite (0 gives `a`, 1 gives `b`), got NaN or infinity")
    return tt


def morph(a: np.ndarray, b: np.ndarray, t: float | np.ndarray, *, align: bool = True) -> np.ndarray:
    """Blend two corresponding shapes.

    Parameters
    ----------
    a, b : (V, 3) float64, mm
        Same vertex order (e.g. two reconstructions).
    t : float or (T,) array
        0 gives ``a``, 1 gives ``b``; values outside [0, 1] extrapolate (caricature).
    align : bool
        Rigidly align ``b`` onto ``a`` first so the morph does not swing the head.

    Returns
    -------
    (V, 3) or (T, V, 3) float64

    Raises
    ------
    InputError
        Shapes that differ, or a ``t`` that is not finite.

    Examples
    --------
    >>> a = np.zeros((4, 3)); b = np.ones((4, 3))
    >>> morph(a, b, 0.25, align=False)[0].tolist()
    [0.25, 0.25, 0.25]
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"`a` and `b` must be (V, 3) arrays of one shape, got {a.shape} and {b.shape}")
    if align:
        _, r, tr = similarity_to(b, a, scale=False)
        b = b @ r.T + tr
    tt = _check_t(t)
    if tt.ndim == 0:
        return (1 - tt) * a + tt * b
    return (1 - tt)[:, None, None] * a[None] + tt[:, None, None] * b[None]


def _mismatch(x, y, path: str) -> str | None:
    """Where two muscle layers (JSON trees) differ in structure: keys, list lengths, names; None if nowhere.

    Numbers may differ (they are what the morph blends); everything else must match.
    """
    if isinstance(x, dict) and isinstance(y, dict):
        if set(x) != set(y):
            return f"{path} has the fields {sorted(x)} and {sorted(y)}"
        return next((m for k in x if (m := _mismatch(x[k], y[k], f"{path}.{k}")) is not None), None)
    if isinstance(x, list) and isinstance(y, list):
        if len(x) != len(y):
            return f"{path} has {len(x)} and {len(y)} entries"
        return next((m for i, (a, b) in enumerate(zip(x, y, strict=True))
                     if (m := _mismatch(a, b, f"{path}[{i}]")) is not None), None)
    numbers = (int, float)
    if isinstance(x, numbers) and isinstance(y, numbers) and not isinstance(x, bool) and not isinstance(y, bool):
        return None
    if x != y:
        return f"{path} is {x!r:.40} and {y!r:.40}"
    return None


def _lerp_tree(x, y, t):
    if isinstance(x, dict):  # same keys: checked by _mismatch
        return {k: _lerp_tree(x[k], y[k], t) for k in x}
    if isinstance(x, list) and x and isinstance(x[0], (int, float)) and not isinstance(x[0], bool):
        xa = np.asarray(x, float)
        ya = np.asarray(y, float)
        return ((1 - t) * xa + t * ya).tolist()
    if isinstance(x, list):
        return [_lerp_tree(a, b, t) for a, b in zip(x, y, strict=True)]
    if isinstance(x, float) and isinstance(y, (int, float)):
        return (1 - t) * x + t * y
    return copy.deepcopy(x)


def morph_bundles(a, b, t: float, *, names: tuple[str, str] = ("a", "b")):
    """Morph two model bundles: skin, skull and muscle layer.

    Muscle geometry (attachments, ellipse centres and half-axes, fall-offs) is
    interpolated; skin anchors (triangle indices) are shared by construction. The
    skull is interpolated when both bundles hold it with the same vertex count.

    Parameters
    ----------
    a, b : anatoface.model.ModelBundle
    t : float
        0 gives ``a``, 1 gives ``b``; finite.
    names : (str, str)
        What error messages call ``a`` and ``b`` (their paths on the command line).

    Returns
    -------
    ModelBundle

    Raises
    ------
    InputError
        Different skin topologies, different muscle sets (names, kinds, fibre counts), or a ``t``
        that is not a finite number.
    """
    tt = _check_t(t)
    if tt.ndim != 0:
        raise InputError(f"`t` should be one number, shape is {tt.shape}")
    t = float(tt)
    check_topology([(names[1], b)], a.skin_faces, len(a.skin_vertices), reference=names[0], why="morph")
    _, r, tr = similarity_to(b.skin_vertices, a.skin_vertices, scale=False)
    skin = (1 - t) * a.skin_vertices + t * (b.skin_vertices @ r.T + tr)
    skull = None
    if a.skull_vertices is not None and b.skull_vertices is not None and a.skull_vertices.shape == b.skull_vertices.shape:
        skull = (1 - t) * a.skull_vertices + t * (b.skull_vertices @ r.T + tr)
    muscles = None
    if a.muscles and b.muscles:
        rigid = np.eye(4)
        rigid[:3, :3], rigid[:3, 3] = r, tr
        mb = MuscleSet.from_dict(b.muscles).transformed(rigid).to_dict()
        where = _mismatch(a.muscles, mb, "muscles")
        if where is not None:  # a blend of different muscle sets would pair the wrong muscles
            raise InputError(f"the two models' muscle layers differ ({where}); morph needs models "
                             "reconstructed with the same muscle set")
        muscles = _lerp_tree(a.muscles, mb, t)
    return a.replace(skin_vertices=skin, skull_vertices=skull, muscles=muscles,
                     status=np.minimum(a.status, b.status),
                     meta={**a.meta, "morph": {"t": float(t), "a": a.meta.get("scan_path"),
                                                "b": b.meta.get("scan_path")}})
