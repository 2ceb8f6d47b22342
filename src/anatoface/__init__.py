"""anatoface: animatable, anatomy-based head models from 3D face scans.

Implements Zhang, Sim & Sung, "Anatomy-based Human Face Reconstruction Using
Multi-layer Deformation" (WSCG 2005): a layered prototype head (skin, skull,
facial muscles) is fitted to a range scan outside-in, skin first with a
mass-spring-damper system, then the muscle layer and the skull follow, and the
result animates with Waters-style muscles.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import AnatofaceError, AssetError, FitError, InputError  # noqa: E402


def __getattr__(name: str):
    # lazy public API, so `import anatoface` stays fast
    if name in ("reconstruct", "Reconstruction", "ReconstructParams"):
        import importlib

        _r = importlib.import_module(".reconstruct", __name__)  # the package, callable as the function

        return _r if name == "reconstruct" else getattr(_r, name)
    if name == "load_prototype":
        from .prototype import load_prototype

        return load_prototype
    if name == "ModelBundle":
        from .model import ModelBundle

        return ModelBundle
    raise AttributeError(f"module 'anatoface' has no attribute {name!r}")


__all__ = ["AnatofaceError", "AssetError", "FitError", "InputError", "ModelBundle",
           "ReconstructParams", "Reconstruction", "__version__", "load_prototype", "reconstruct"]
