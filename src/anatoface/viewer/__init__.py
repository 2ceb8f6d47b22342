"""Looking at results: the interactive HTML page and the ``preview.png`` renderer.

- :func:`write_page` / :func:`build_page`: self-contained three.js page of a model
  (scan overlay, distance colours, landmarks, skull, muscles, morph-target sliders).
- :func:`render_preview`: front and side views as a PNG (a numpy z-buffer and PIL; no matplotlib, no OpenGL).
- :func:`muscle_lines`: the muscle layer as drawable line segments.
- :func:`write_picker_page`: a page to place the 23 landmarks on a scan by clicking.
"""

from .html import build_page, page_data, write_page
from .picker import build_picker_page, guess_landmarks, write_picker_page
from .preview import render_preview
from .scene import (
           MorphTargets,
           ScanMesh,
           load_morph_targets,
           load_scan,
           muscle_lines,
           skin_distance,
)

__all__ = ["MorphTargets", "ScanMesh", "build_page", "build_picker_page", "guess_landmarks", "load_morph_targets",
           "load_scan", "muscle_lines", "page_data", "render_preview", "skin_distance", "write_page",
           "write_picker_page"]
