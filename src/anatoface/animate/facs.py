"""The FACS action-unit table, the preset expressions and the control names and their resolution."""

from __future__ import annotations

import functools
import logging
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources

import numpy as np

from ..errors import InputError

log = logging.getLogger(__name__)

JAW = "jaw"
#: the jaw's other degrees of freedom (protrusion, lateral excursion toward the subject's left / right)
JAW_FORWARD, JAW_LEFT, JAW_RIGHT = "jaw_forward", "jaw_left", "jaw_right"
#: names accepted for the opening control besides :data:`JAW`
JAW_ALIASES = {"jaw_open": JAW}
PRESETS = ("neutral", "happiness", "sadness", "surprise", "anger", "disgust", "fear")


@functools.lru_cache(maxsize=1)
def facs_table() -> dict:
    """The FACS action-unit table (``prototype/data/facs.toml``), parsed.

    Returns
    -------
    dict
        ``{"au": {"AU12": {"name": ..., "muscles": {name: activation}}, ...},
        "presets": {"happiness": {"AU6": 1.0, ...}, ...}}``
    """
    raw = resources.files("anatoface.prototype").joinpath("data/facs.toml").read_text()
    return tomllib.loads(raw)


def au_names() -> list[str]:
    """Action units in the table, e.g. ``['AU1', 'AU2', ...]``."""
    return list(facs_table()["au"])


def _check_level(what: str, name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} {name}: activation should be a number in [0, 1], got {value!r}") from None
    if not (np.isfinite(v) and 0.0 <= v <= 1.0):
        raise InputError(f"{what} {name}: activation should be in [0, 1], got {value!r}")
    return v


def activations_from_aus(aus: Mapping[str, float]) -> dict[str, float]:
    """Muscle activations for FACS action-unit intensities.

    Each AU contributes its table activations scaled by its intensity; contributions
    to the same muscle add and are clipped at 1.

    Parameters
    ----------
    aus : mapping of str to float
        AU name (``"AU12"``, case-insensitive, ``"12"`` also accepted) to intensity in [0, 1].

    Returns
    -------
    dict of str to float
        Control name (muscle, muscle part or ``"jaw"``) to activation in [0, 1].

    Raises
    ------
    InputError
        Unknown AU or intensity outside [0, 1].

    Examples
    --------
    >>> activations_from_aus({"AU26": 0.5})
    {'jaw': 0.25}
    """
    table = facs_table()["au"]
    out: dict[str, float] = {}
    for key, level in aus.items():
        k = str(key).strip().upper()
        if not k.startswith("AU"):
            k = "AU" + k
        if k not in table:
            raise InputError(f"unknown action unit {key!r} (known: {', '.join(table)})")
        lv = _check_level("action unit", k, level)
        for m, a in table[k]["muscles"].items():
            out[m] = min(1.0, out.get(m, 0.0) + lv * float(a))
    return out


def resolve_controls(activations: Mapping[str, float], controls: Sequence[str]) -> dict[str, float]:
    """Map table control names onto the controls one model has.

    A name the model has is kept. Otherwise: a sided name (``mentalis_R``) falls back
    to the side-less muscle (``mentalis``), a side-less name to both sides, a part
    (``frontalis_R:medial``) to the whole muscle; what still does not exist is dropped
    (logged). Activations landing on the same control take the maximum.

    Parameters
    ----------
    activations : mapping of str to float
    controls : sequence of str
        The model's controls (:attr:`Animator.controls`).

    Returns
    -------
    dict of str to float

    Examples
    --------
    >>> resolve_controls({"mentalis_R": 0.5, "frontalis_L:medial": 1.0}, ["mentalis", "frontalis_L"])
    {'mentalis': 0.5, 'frontalis_L': 1.0}
    """
    have = set(controls)
    out: dict[str, float] = {}

    def put(k: str, v: float) -> None:
        out[k] = max(out.get(k, 0.0), v)

    for name, v in activations.items():
        name = JAW_ALIASES.get(name, name)
        cands = [name]
        base, _, part = name.partition(":")
        if part:
            cands.append(base)
        for c in list(cands):
            b = c.partition(":")[0]
            if b.endswith(("_R", "_L")):
                cands.append(b[:-2] + (":" + part if part and c != base else ""))
                cands.append(b[:-2])
        done = False
        for c in cands:
            if c in have:
                put(c, v)
                done = True
                break
        if not done:
            sides = [f"{name}_R", f"{name}_L"] if not part else [f"{base}_R:{part}", f"{base}_L:{part}"]
            hit = [s for s in sides if s in have]
            if not hit and part:
                hit = [s for s in (f"{base}_R", f"{base}_L") if s in have]
            for s in hit:
                put(s, v)
            if not hit:
                log.info("control %r is not in this model; ignored", name)
    return out


def preset_aus(name: str) -> dict[str, float]:
    """The AU intensities of a preset expression.

    Parameters
    ----------
    name : {'neutral', 'happiness', 'sadness', 'surprise', 'anger', 'disgust', 'fear'}

    Returns
    -------
    dict of str to float
    """
    presets = facs_table()["presets"]
    key = str(name).strip().lower()
    if key not in presets:
        raise InputError(f"unknown expression {name!r} (known: {', '.join(presets)})")
    return {k: float(v) for k, v in presets[key].items()}


def preset(name: str) -> dict[str, float]:
    """Muscle activations of a preset expression (Ekman's prototypical AU combinations).

    Parameters
    ----------
    name : {'neutral', 'happiness', 'sadness', 'surprise', 'anger', 'disgust', 'fear'}

    Returns
    -------
    dict of str to float
        Control name to activation.

    Examples
    --------
    >>> preset("neutral")
    {}
    """
    return activations_from_aus(preset_aus(name))
