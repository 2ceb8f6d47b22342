"""Ground-truth test subjects from the ICT-FaceKit identity and expression models.

A subject is the full ICT head (26,719 vertices: skin, mouth and eye sockets, gums,
teeth, eyeballs) deformed by a random identity and an optional expression:

    x = neutral + Σ_i w_i · identity_i + Σ_e a_e · expression_e,   w_i ~ N(0, 1)

The ICT shapes are in centimetres; subjects are in millimetres. Skin vertex ``i`` of
the prototype is ICT vertex ``i`` (``prototype.skin.ict_index`` is the identity), so
``subject.skin_vertices[i]`` is the true position of prototype skin vertex ``i``.

The scannable surface (:attr:`Subject.faces`) leaves out the see-through overlay
layers of the ICT head (eyelashes, lacrimal fluid, eye blend and eye occlusion
shells): a range scanner does not see them, and they would hide the eyes.

References
----------
Li, R. et al. (2020). Learning formation of physically-based face attributes. CVPR.
(ICT-FaceKit, MIT licence, https://github.com/ICT-VGL/ICT-FaceKit.)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .. import assets
from ..errors import InputError
from ..io.obj import read_obj
from ..prototype.skin import CM_TO_MM, N_IDENTITY_MODES, N_SKIN

#: ICT materials a range scanner can see (the others are transparent overlays)
SCANNABLE_MATERIALS = ("M_Face", "M_BackHead", "M_GumsTongue", "M_Teeth", "M_ScleraLeft",
                       "M_IrisLeft", "M_ScleraRight", "M_IrisRight")


@dataclass(frozen=True, eq=False)
class Subject:
    """A ground-truth head.

    Attributes
    ----------
    vertices : (26719, 3) float64, mm
        Every ICT vertex (skin first, then sockets, teeth, eyes...).
    faces : (F, 3) int64
        Triangles of the scannable surface (skin, sockets, gums, teeth, eyeballs).
    skin_faces : (F,) bool
        True for the faces of :attr:`faces` that belong to the skin
        (all three vertices among the first 11,248).
    weights : (n_modes,) float64
        Identity weights ``w_i`` (unitless, N(0, 1) draws).
    expression : dict of str to float
        Expression shape weights (ARKit names), empty for a neutral face.
    """

    vertices: np.ndarray
    faces: np.ndarray
    skin_faces: np.ndarray
    weights: np.ndarray
    expression: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = self.vertices
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < N_SKIN:
            raise InputError(f"vertices should have shape (>= {N_SKIN}, 3), shape is {v.shape}")
        if self.skin_faces.shape != (len(self.faces),):
            raise InputError("skin_faces should have one flag per face")

    @property
    def skin_vertices(self) -> np.ndarray:
        """True positions of the prototype skin vertices, (11248, 3) float64 mm."""
        return self.vertices[:N_SKIN]


@dataclass(frozen=True, eq=False)
class _IctData:
    neutral: np.ndarray  # (26719, 3) mm
    faces: np.ndarray
    skin_faces: np.ndarray


@functools.lru_cache(maxsize=2)
def _ict(mirror: str | None) -> _IctData:
    obj = read_obj(assets.fetch("ict/generic_neutral_mesh.obj"))
    keep_mat = np.isin(np.asarray(obj.materials), SCANNABLE_MATERIALS)
    faces = obj.faces[keep_mat[obj.face_material]].astype(np.int64)
    skin = (faces < N_SKIN).all(axis=1)
    return _IctData(obj.vertices * CM_TO_MM, faces, skin)


@functools.lru_cache(maxsize=2)
def _deltas(key: str, mirror: str | None) -> tuple[np.ndarray, tuple[str, ...]]:
    with np.load(assets.fetch(key)) as d:
        deltas = np.asarray(d["deltas"], dtype=np.float32)
        names = tuple(str(n) for n in d["names"]) if "names" in d else tuple(
            str(i) for i in range(len(deltas)))
    return deltas, names


def _mirror() -> str | None:
    m = assets.mirror_dir()
    return None if m is None else str(m)


def expression_names() -> tuple[str, ...]:
    """Names of the 57 ICT expression shapes (ARKit blendshape names)."""
    return _deltas("ict/ict_expression_shapes.npz", _mirror())[1]


def ict_subject(rng: np.random.Generator | int | None = None, *, n_modes: int = N_IDENTITY_MODES,
                expression: dict[str, float] | None = None, scale: float = 1.0) -> Subject:
    """Draw a random ICT identity, optionally with an expression.

    Parameters
    ----------
    rng : numpy.random.Generator or int or None
        Source of the identity weights (an int seeds a new generator).
    n_modes : int
        Number of identity modes used (1–100); the others get weight 0.
        ``n_modes=0`` gives the neutral ICT head.
    expression : dict of str to float, optional
        Expression weights by ICT/ARKit name, e.g. ``{"jawOpen": 0.4, "mouthSmile_L": 0.6}``
        (usual range 0–1).
    scale : float
        Standard deviation of the identity weights (1 = the model's own spread).

    Returns
    -------
    Subject
        Millimetres, ICT frame (y up, z forward, +x the subject's left).

    Examples
    --------
    >>> s = ict_subject(0, n_modes=10)  # doctest: +SKIP
    >>> s.skin_vertices.shape           # doctest: +SKIP
    (11248, 3)
    """
    if not 0 <= int(n_modes) <= N_IDENTITY_MODES:
        raise InputError(f"n_modes should be in 0..{N_IDENTITY_MODES}, got {n_modes}")
    if not np.isfinite(scale) or scale < 0:
        raise InputError(f"scale should be a finite number >= 0, got {scale}")
    rng = np.random.default_rng(rng)
    n_modes = int(n_modes)
    mirror = _mirror()
    ict = _ict(mirror)
    weights = rng.standard_normal(n_modes) * scale
    v = ict.neutral.copy()
    if n_modes:
        ident, _ = _deltas("ict/ict_identity_modes.npz", mirror)
        v += CM_TO_MM * np.tensordot(weights, ident[:n_modes], axes=1).astype(np.float64)
    expr = dict(expression or {})
    if expr:
        shapes, names = _deltas("ict/ict_expression_shapes.npz", mirror)
        index = {n: i for i, n in enumerate(names)}
        unknown = sorted(set(expr) - set(index))
        if unknown:
            raise InputError(f"unknown expression shape(s) {unknown}; known: {', '.join(names)}")
        for name, a in expr.items():
            if not np.isfinite(a):
                raise InputError(f"expression weight for {name!r} should be finite, got {a}")
            v += CM_TO_MM * float(a) * shapes[index[name]].astype(np.float64)
    return Subject(v, ict.faces, ict.skin_faces, weights, expr)


__all__ = ["SCANNABLE_MATERIALS", "Subject", "expression_names", "ict_subject"]
