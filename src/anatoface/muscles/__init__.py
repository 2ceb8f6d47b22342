"""Facial muscles: types, the prototype muscle layer, adaptation after skin fitting.

The prototype's muscles are authored in ``anatoface/prototype/data/muscles.toml``.
"""

from .types import Fibre, LinearMuscle, Muscle, MuscleSet, SheetMuscle, SkinAnchor, SphincterMuscle

__all__ = ["Fibre", "LinearMuscle", "Muscle", "MuscleSet", "SheetMuscle", "SkinAnchor",
           "SphincterMuscle"]
