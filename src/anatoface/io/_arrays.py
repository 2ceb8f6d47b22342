"""Argument checks shared by the readers and writers (one clear InputError line each)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def as_points(name: str, a, width: int = 3, *, allow_empty: bool = False,
              finite: bool = True) -> np.ndarray:
    """``a`` as (N, width) float64, or an InputError naming ``name``."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` should be a numeric (N, {width}) array, got {type(a).__name__}") from None
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InputError(f"`{name}` should have shape (N, {width}), shape is {arr.shape}")
    if not allow_empty and len(arr) == 0:
        raise InputError(f"`{name}` is empty")
    if finite and not np.isfinite(arr).all():
        raise InputError(f"`{name}` contains NaN or infinite values")
    return arr


def as_faces(name: str, f, n_vertices: int, *, allow_empty: bool = True) -> np.ndarray:
    """``f`` as (F, 3) int64 with indices in ``[0, n_vertices)``."""
    try:
        arr = np.asarray(f)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` should be an integer (F, 3) array") from None
    if arr.size == 0:
        arr = arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"`{name}` should have shape (F, 3), shape is {arr.shape}")
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise InputError(f"`{name}` should hold integer vertex indices")
    elif arr.dtype.kind not in "iu":
        raise InputError(f"`{name}` should hold integer vertex indices, dtype is {arr.dtype}")
    arr = arr.astype(np.int64)
    if not allow_empty and len(arr) == 0:
        raise InputError(f"`{name}` is empty")
    if len(arr) and (arr.min() < 0 or arr.max() >= n_vertices):
        raise InputError(
            f"`{name}` refers to vertex {int(arr.min()) if arr.min() < 0 else int(arr.max())}, "
            f"but there are {n_vertices} vertices"
        )
    return arr


def as_colors(name: str, c, n: int) -> np.ndarray:
    """Per-vertex colours as (n, 3) or (n, 4) float64 in [0, 1]; uint8 input is scaled by 1/255."""
    arr = np.asarray(c)
    if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] not in (3, 4):
        raise InputError(f"`{name}` should have shape ({n}, 3) or ({n}, 4), shape is {arr.shape}")
    if arr.dtype == np.uint8:
        return arr.astype(np.float64) / 255.0
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise InputError(f"`{name}` contains NaN or infinite values")
    if arr.min() < 0 or arr.max() > 1:
        raise InputError(f"`{name}` should be floats in [0, 1] or uint8 in [0, 255]")
    return arr
