"""Former home of the reconstruction, kept so that old imports work: see :mod:`anatoface.reconstruct`."""

from .reconstruct import (
    FitParams,
    FlatParams,
    Reconstruction,
    biharmonic_fill,
    reconstruct,
    snap_landmarks,
    validate_template,
)

__all__ = ["FitParams", "FlatParams", "Reconstruction", "biharmonic_fill", "reconstruct", "snap_landmarks", "validate_template"]
