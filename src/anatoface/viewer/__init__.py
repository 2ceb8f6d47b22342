"""Looking at results: the interactive HTML page and the ``preview.png`` renderer.

- :func:`write_page` / :func:`build_page`: self-contained three.js page of a model
  (scan overlay, distance colours, landmarks, skull, muscles, morph-target sliders).
- :func:`render_preview`: front and side views as a PNG (a numpy z-buffer and PIL; no matplotlib, no OpenGL).
- :func:`muscle_lines`: the muscle layer as drawable line segments.
- :func:`write_picker_page`: a page to place the 23 landmarks on a scan by clicking.
"""

import importlib
from typing import Any

#: public name -> submodule that defines it; loaded on first use (PEP 562), so that a command that only
#: checks its picture options (:mod:`.theme`) does not load the renderer and the page builder
_SOURCES = {"build_page": "html", "page_data": "html", "write_page": "html",
            "build_picker_page": "picker", "guess_landmarks": "picker", "write_picker_page": "picker",
            "render_preview": "preview",
            **dict.fromkeys(("MorphTargets", "ScanMesh", "load_morph_targets", "load_scan", "muscle_lines",
                             "skin_distance"), "scene")}


def __getattr__(name: str) -> Any:
    if name not in _SOURCES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_SOURCES[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_SOURCES})


__all__ = ["MorphTargets", "ScanMesh", "build_page", "build_picker_page", "guess_landmarks", "load_morph_targets",
           "load_scan", "muscle_lines", "page_data", "render_preview", "skin_distance", "write_page",
           "write_picker_page"]
