"""Landmark detection from the scan's own image (the optional extra ``anatoface[detect]``).

The scan is rendered (texture, vertex colours or shaded geometry) by a vectorised z-buffer
rasteriser (:mod:`.raster`), mediapipe's face mesh finds 478 points in each view
(:mod:`.landmarker`), they are lifted onto the surface through the triangle-id buffer
(:mod:`.lift`), fused over views (:mod:`.fuse`) and named (:mod:`.mapping`): the prototype's
23 landmarks, iBUG-68, and eyelid, lip and brow contours.

>>> from anatoface.detect import detect_landmarks, DetectParams   # doctest: +SKIP
>>> det = detect_landmarks(scan.vertices, scan.faces, uv=scan.corner_uv,
...                        texture=scan.texture_array())          # doctest: +SKIP
>>> det.landmarks()["pronasale"]                                  # doctest: +SKIP
"""

from __future__ import annotations

from .api import Detection, DetectParams, detect_landmarks
from .landmarker import available
from .scan import detect_scan, landmark_sources, landmarks_for_fit

__all__ = ["DetectParams", "Detection", "available", "detect_landmarks", "detect_scan", "landmark_sources",
           "landmarks_for_fit"]
