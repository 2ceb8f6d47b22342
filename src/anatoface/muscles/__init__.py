"""Facial muscles: types, the prototype muscle layer, adaptation after skin fitting.

The prototype's muscles are authored in ``anatoface/prototype/data/muscles.toml``.
"""

from .types import Fibre, LinearMuscle, Muscle, MuscleSet, SheetMuscle, SkinAnchor, SphincterMuscle


def load_prototype_muscles() -> MuscleSet:
    """The prototype muscle layer (see :mod:`anatoface.muscles.build`)."""
    from .build import load_prototype_muscles as _load

    return _load()


__all__ = ["Fibre", "LinearMuscle", "Muscle", "MuscleSet", "SheetMuscle", "SkinAnchor",
           "SphincterMuscle", "load_prototype_muscles"]
