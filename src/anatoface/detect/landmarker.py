"""The 2D face-landmark detector: mediapipe's face mesh (478 points with irises), imported lazily.

mediapipe 0.10.21 ships its face-detection and face-landmark models inside the wheel
(Apache-2.0) and ``mediapipe.solutions.face_mesh`` runs them offline; later releases fetch
models at run time. It is the optional extra ``anatoface[detect]``; without it
:func:`face_mesh_points` raises :class:`~anatoface.errors.DetectionError` with code
``DETECTOR_UNAVAILABLE``. Why not a lighter runtime is recorded in
``docs/decisions/012-landmark-detector.md``.

References
----------
Kartynnik, Ablavatski, Grishchenko & Grundmann, "Real-time Facial Surface Geometry from
Monocular Video on Mobile GPUs", CVPR Workshops 2019, arXiv:1907.06724.
Grishchenko et al., "Attention Mesh: High-fidelity Face Mesh Prediction in Real-time",
CVPR Workshops 2020, arXiv:2006.10962.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import threading

import numpy as np

from ..errors import DetectionError

#: number of points the face mesh gives with ``refine_landmarks=True`` (468 + 2 x 5 iris points)
N_POINTS = 478

_LOCK = threading.Lock()


def available() -> bool:
    """Whether the detector (the ``anatoface[detect]`` extra) can be imported."""
    try:
        _solutions()
    except DetectionError:
        return False
    return True


def installed() -> bool:
    """Whether mediapipe is installed, without importing it (about 3 s): a broken install passes.

    Lets the fit skip detection on a scan that shows no colour without paying for the import;
    :func:`available` is the real test.
    """
    import importlib.util

    try:
        return importlib.util.find_spec("mediapipe") is not None
    except (ImportError, ValueError):  # blocked in sys.modules (None), or a broken parent package
        return False


@functools.lru_cache(maxsize=1)
def _solutions():
    try:
        from mediapipe.python.solutions import face_mesh
    except Exception as exc:  # ImportError, or a broken install (protobuf/numpy mismatch)
        raise DetectionError(
            "landmark detection needs mediapipe 0.10.21 (pip install 'anatoface[detect]'); "
            f"it could not be imported ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})",
            "DETECTOR_UNAVAILABLE") from None
    return face_mesh


@contextlib.contextmanager
def _quiet_stderr():
    """Silence file descriptor 2 (mediapipe's C++ logs and TensorFlow Lite's banner bypass Python)."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (an embedding host): nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


@functools.lru_cache(maxsize=4)
def _mesh(max_faces: int, min_confidence: float):
    fm = _solutions()
    return fm.FaceMesh(static_image_mode=True, max_num_faces=max_faces, refine_landmarks=True,
                       min_detection_confidence=min_confidence)


def face_mesh_points(image: np.ndarray, *, max_faces: int = 2, min_confidence: float = 0.5) -> list[np.ndarray]:
    """Run the face mesh on one RGB image.

    Parameters
    ----------
    image : (H, W, 3) uint8
        RGB pixels.
    max_faces : int
        Most faces looked for (2 lets a caller notice a scan with two faces).
    min_confidence : float
        The face detector's minimum score, in (0, 1).

    Returns
    -------
    list of (478, 2) float64
        Per face found, the pixel coordinates ``(u, v)`` of its points (``u`` right, ``v`` down;
        pixel ``(i, j)`` covers ``[i, i+1) x [j, j+1)``); empty when no face is found.

    Raises
    ------
    DetectionError
        ``DETECTOR_UNAVAILABLE`` when mediapipe cannot be imported.
    """
    img = np.ascontiguousarray(image[..., :3], dtype=np.uint8)
    h, w = img.shape[:2]
    with _LOCK, _quiet_stderr():  # one graph per setting, not re-entrant
        res = _mesh(int(max_faces), float(min_confidence)).process(img)
    out = []
    for face in res.multi_face_landmarks or ():
        xy = np.array([(p.x, p.y) for p in face.landmark], dtype=np.float64)
        if len(xy) != N_POINTS:
            continue
        out.append(xy * np.array([w, h], dtype=np.float64))
    return out
