"""The ``_R``/``_L`` naming convention shared by landmarks, muscles and controls.

``_R`` and ``_L`` are the *subject's* right and left; a muscle part keeps its side on the
muscle (``frontalis_R:medial``).
"""

from __future__ import annotations


def sided_partner(name: str) -> str | None:
    """The other side's name (``risorius_R`` ↔ ``risorius_L``, parts included), or None.

    Examples
    --------
    >>> sided_partner("frontalis_R:medial"), sided_partner("cheilion_L"), sided_partner("procerus")
    ('frontalis_L:medial', 'cheilion_R', None)
    """
    base, sep, part = name.partition(":")
    for a, b in (("_R", "_L"), ("_L", "_R")):
        if base.endswith(a):
            return base[: -len(a)] + b + sep + part
    return None


__all__ = ["sided_partner"]
