"""Parameter fields that carry their own unit, range and help: validation and CLI from one place.

A parameter dataclass declares each field with :func:`param`; :func:`validate` (called from
``__post_init__``) coerces every value to its annotated type and checks the range the field's
metadata gives, and the command line builds its options and ``--help`` from the same metadata
(:func:`help_text`). Nothing is retyped: a default, a unit or a range lives in the field only.

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class P:
...     step_mm: float = param(1.0, unit="mm", help="Step length.", gt=0)
...     def __post_init__(self):
...         validate(self)
>>> P(step_mm=2).step_mm
2.0
>>> P(step_mm=0)
Traceback (most recent call last):
...
anatoface.errors.InputError: fit parameter step_mm (--step-mm) must be positive, got 0.0
>>> help_text(P, "step_mm")
'(mm) Step length.'
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import typing
from typing import Any, Literal

import numpy as np

from .errors import InputError

_SHOW_MAX = 60


def param(default: Any, *, help: str, unit: str | None = None, gt: float | None = None,  # noqa: A002
          ge: float | None = None, lt: float | None = None, le: float | None = None, items_gt: float | None = None,
          note: str | None = None) -> Any:
    """A dataclass field with its help, unit and range in its metadata.

    Parameters
    ----------
    default : object
        The default value (immutable: numbers, strings, tuples).
    help : str
        What the parameter does, one or a few sentences of plain text (it becomes ``--help``).
    unit : str, optional
        Its unit (``'mm'``, ``'mN/mm'``, ...), shown before the help.
    gt, ge, lt, le : float, optional
        Bounds: greater than, at least, less than, at most.
    items_gt : float, optional
        Every item of a tuple parameter is greater than this.
    note : str, optional
        A short remark shown with a range error, e.g. ``'0 = off'``.
    """
    meta = {"help": help, "unit": unit, "gt": gt, "ge": ge, "lt": lt, "le": le, "items_gt": items_gt, "note": note}
    return dataclasses.field(default=default, metadata=meta)


def param_label(name: str) -> str:
    """How an error message names a fit parameter: its TOML key and its command-line option.

    Examples
    --------
    >>> param_label("h_norm")
    'fit parameter h_norm (--h-norm)'
    """
    return f"fit parameter {name} (--{name.replace('_', '-')})"


def help_text(cls: type, name: str) -> str:
    """The ``--help`` text of parameter ``name`` of ``cls``: ``(unit) help``."""
    meta = _fields(cls)[name].metadata
    unit = meta.get("unit")
    return f"({unit}) {meta.get('help', '')}" if unit else str(meta.get("help", ""))


def validate(obj: Any) -> None:
    """Coerce every field of the frozen dataclass ``obj`` to its annotation and check its range.

    Raises
    ------
    InputError
        One line naming the first parameter whose value has the wrong type or range.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        value = _coerce(f.name, hints[f.name], getattr(obj, f.name))
        object.__setattr__(obj, f.name, value)
    for f in dataclasses.fields(obj):
        _check_range(f, getattr(obj, f.name))


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@functools.cache
def _fields(cls: type) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _show(value: Any) -> str:
    """A value as a short one-line ``repr`` for a message."""
    text = repr(value)
    return text if len(text) <= _SHOW_MAX else text[:_SHOW_MAX - 3] + "..."


def _check_range(f: dataclasses.Field, val: Any) -> None:
    """The range of ``f``'s metadata on the coerced ``val``; an :class:`InputError` naming it."""
    m = f.metadata
    label, note = param_label(f.name), f" ({m['note']})" if m.get("note") else ""
    if m.get("items_gt") is not None:
        if any(not s > m["items_gt"] for s in val):
            raise InputError(f"{label} must be a list of positive multipliers, got {_show(list(val))}")
        return
    lo, hi = (m.get("gt"), m.get("ge")), (m.get("lt"), m.get("le"))
    ok = ((lo[0] is None or val > lo[0]) and (lo[1] is None or val >= lo[1])
          and (hi[0] is None or val < hi[0]) and (hi[1] is None or val <= hi[1]))
    if ok:
        return
    low = lo[0] if lo[0] is not None else lo[1]
    high = hi[0] if hi[0] is not None else hi[1]
    if isinstance(val, int):
        if high is not None:
            raise InputError(f"{label} must be an integer in {low}..{high}{note}, got {val!r}")
        kind = "a positive" if (lo[0] == 0 or lo[1] == 1) else "a non-negative"
        raise InputError(f"{label} must be {kind} integer{note}, got {val!r}")
    if high is None:
        raise InputError(f"{label} must be {'positive' if lo[0] == 0 else 'non-negative'}{note}, got {val!r}")
    interval = f"{'(' if lo[0] is not None else '['}{low}, {high}{')' if hi[0] is not None else ']'}"
    raise InputError(f"{label} must lie in {interval}{note}, got {val!r}")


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


def positive_mm(value: Any, name: str, *, role: str = "") -> float:
    """``value`` as a positive, finite length in mm, for options that are not dataclass fields.

    Parameters
    ----------
    value : float, int or str
        A number, or a string that reads as one (a command line's or a config file's text).
    name : str
        The option as the message names it (``"`vmax`"``, ``"--reach"``).
    role : str, optional
        What the length is, for the message (``"the top of the colour scale"``).

    Returns
    -------
    float
        The length, mm.

    Raises
    ------
    InputError
        Not a number, or zero, negative, NaN or infinite.
    """
    what = f"a positive number of mm ({role})" if role else "a positive number of mm"
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} should be {what}, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise InputError(f"{name} should be {what}, got {value!r}")
    return x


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
