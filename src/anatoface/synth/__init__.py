"""Synthetic test data: ground-truth ICT subjects and a virtual range scanner.

Used by the tests and benchmarks to measure fitting accuracy against known
dense correspondence.
"""

from .scanner import (
    CameraPose,
    RangeImage,
    VirtualScan,
    cast_rays,
    default_yaws,
    look_at,
    orbit_pose,
    scan_mesh,
)
from .subjects import SCANNABLE_MATERIALS, Subject, expression_names, ict_subject

__all__ = ["SCANNABLE_MATERIALS", "CameraPose", "RangeImage", "Subject", "VirtualScan", "cast_rays",
           "default_yaws", "expression_names", "ict_subject", "look_at", "orbit_pose", "scan_mesh"]
