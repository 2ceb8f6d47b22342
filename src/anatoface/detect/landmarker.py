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
import importlib
import importlib.util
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
    try:
        return importlib.util.find_spec("mediapipe") is not None
    except (ImportError, ValueError):  # blocked in sys.modules (None), or a broken parent package
        return False


def _complete_on_use(module, spec, first: tuple[str, ...] = ()) -> None:
    """Run a package's own ``__init__`` (skipped by :func:`_import_face_mesh`) on its first missing attribute.

    ``first``: its subpackages that the ``__init__`` expects imported (it deletes their names).
    """
    def __getattr__(name: str):
        del module.__dict__["__getattr__"]
        for sub in first:
            importlib.import_module(f"{module.__name__}.{sub}")
        spec.loader.exec_module(module)
        return getattr(module, name)

    module.__getattr__ = __getattr__


def _import_face_mesh():
    """``mediapipe.python.solutions.face_mesh`` without the top-level packages' ``__init__``.

    ``mediapipe/__init__.py`` imports the whole tasks API and ``mediapipe.python.solutions``'s imports
    matplotlib (for its drawing utilities): about 2.8 s of a 3 s import (``benchmarks/results_detect.md``),
    none of which the face mesh uses. Both packages are put in ``sys.modules`` with their real specs,
    their ``__init__`` deferred to the first use of an attribute the face mesh did not import (so
    ``import mediapipe`` elsewhere in the process still gets all of it). Where mediapipe is imported
    already, or the lean route fails, the ordinary import runs.
    """
    if "mediapipe" in sys.modules:  # imported already (or blocked: None raises ImportError)
        from mediapipe.python.solutions import face_mesh

        return face_mesh
    try:
        spec = importlib.util.find_spec("mediapipe")
        if spec is None:
            raise ImportError("No module named 'mediapipe'")
        pkg = importlib.util.module_from_spec(spec)
        sys.modules["mediapipe"] = pkg
        _complete_on_use(pkg, spec, ("framework", "gpu", "modules", "util", "python", "tasks.python"))
        python = importlib.import_module("mediapipe.python")
        sspec = importlib.util.find_spec("mediapipe.python.solutions")
        sol = importlib.util.module_from_spec(sspec)
        sys.modules["mediapipe.python.solutions"] = sol
        python.solutions = sol
        _complete_on_use(sol, sspec)
        return importlib.import_module("mediapipe.python.solutions.face_mesh")
    except Exception:  # not installed, broken, or an unforeseen layout: the ordinary import decides
        for name in [n for n in sys.modules if n == "mediapipe" or n.startswith("mediapipe.")]:
            del sys.modules[name]
        from mediapipe.python.solutions import face_mesh

        return face_mesh


@functools.lru_cache(maxsize=1)
def _solutions():
    try:
        face_mesh = _import_face_mesh()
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
