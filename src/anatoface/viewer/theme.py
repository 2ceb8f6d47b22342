"""The figures' colour themes and the checks of the picture options (``theme``, ``vmax``).

Apart from :mod:`anatoface.viewer.preview`, which draws with them, so that a command checks its
picture options before the work without loading the renderer (``--no-pictures`` never loads it).

Examples
--------
>>> check_theme("print")["background"]
'#ffffff'
>>> check_vmax("2.5")
2.5
"""

from __future__ import annotations

from ..errors import InputError
from ..paramspec import positive_mm

#: figure colours: ``dark`` for screens (the default), ``print`` light for papers and slides
THEMES: dict[str, dict[str, str]] = {
    "dark": {"background": "#1b1d22", "text": "#c8ccd4", "title": "#e6e8ec", "edge": "k",
             "scan_mark": "#ff8c00", "model_mark": "#00e5ff", "offset": "#fff36b"},
    "print": {"background": "#ffffff", "text": "#222222", "title": "#000000", "edge": "#333333",
              "scan_mark": "#e66100", "model_mark": "#0072b2", "offset": "#7a5c00"},
}


def check_theme(theme: str, *, name: str = "`theme`") -> dict[str, str]:
    """The colours of a figure theme (:data:`THEMES`).

    Raises
    ------
    InputError
        An unknown theme name.
    """
    if theme not in THEMES:
        raise InputError(f"{name} should be one of {', '.join(THEMES)}, got {theme!r}")
    return THEMES[theme]


def check_vmax(vmax: float | None, *, name: str = "`vmax`") -> float | None:
    """A fixed top of the distance colour scale, mm: a positive, finite number, or None (automatic).

    Raises
    ------
    InputError
        Zero, negative, NaN or infinite.
    """
    if vmax is None:
        return None
    return positive_mm(vmax, name, role="the top of the colour scale")


__all__ = ["THEMES", "check_theme", "check_vmax"]
