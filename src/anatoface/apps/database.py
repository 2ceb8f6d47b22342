"""Face-recognition databases with inter- and intra-subject variation.

Inter-subject variation comes from different identities (reconstructions of real scans,
or faces sampled from a shape model); intra-subject variation from muscle-driven
expressions (the same activations on every subject, thanks to the adapted muscle layer),
random expression intensities and head pose. Every sample is labelled with its subject,
its expression controls and its pose, so recognition methods can be tested for
invariance to exactly one factor at a time.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..animate import Animator, preset, resolve_controls
from ..errors import InputError
from ..fsutil import atomic_dir
from ..io import write_ply
from ..muscles import MuscleSet

DEFAULT_EXPRESSIONS = ("neutral", "happiness", "sadness", "surprise", "anger", "disgust", "fear")


@dataclass(frozen=True)
class DatabaseParams:
    """How many variations to make of each subject.

    Attributes
    ----------
    expressions : tuple of str
        Preset names (see :func:`anatoface.animate.preset`).
    intensities : tuple of float
        Expression intensities in (0, 1] (activations are scaled by them).
    poses : int
        Random head poses per expression (0 keeps the frontal pose only).
    max_yaw_deg, max_pitch_deg, max_roll_deg : float
        Uniform pose ranges (degrees).
    captured : tuple of (str, tuple of (str, float))
        Further expressions by name, each as control activations, e.g. captured from a real
        expressive scan by :func:`anatoface.apps.capture.capture_expression` (``anatoface
        capture`` writes them): every subject is posed with them, names mapped to its controls
        as :func:`anatoface.animate.resolve_controls` does.
    """

    expressions: tuple[str, ...] = DEFAULT_EXPRESSIONS
    intensities: tuple[float, ...] = (0.5, 1.0)
    poses: int = 0
    max_yaw_deg: float = 30.0
    max_pitch_deg: float = 15.0
    max_roll_deg: float = 10.0
    captured: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()

    def __post_init__(self) -> None:
        if not self.expressions and not self.captured:
            raise InputError("`expressions` must name at least one preset (or give captured expressions)")
        names = [n for n, _ in self.captured]
        clash = sorted({n for n in names if names.count(n) > 1 or n in self.expressions})
        if clash:
            raise InputError(f"captured expression names must be unique and differ from the presets: {clash}")
        for n, acts in self.captured:
            if not acts or any(not (np.isfinite(v) and 0.0 <= v <= 1.0) for _, v in acts):
                raise InputError(f"captured expression {n!r} needs activations in [0, 1]")
        if any(not (0 < i <= 1) for i in self.intensities):
            raise InputError("`intensities` must lie in (0, 1]")
        if self.poses < 0:
            raise InputError("`poses` must be >= 0")


@dataclass(frozen=True)
class Sample:
    """One face of the database: subject, expression, intensity, pose and its skin."""

    subject: str
    expression: str
    intensity: float
    pose_deg: tuple[float, float, float]
    vertices: np.ndarray


def _rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    y, p, r = np.radians([yaw, pitch, roll])
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    return rz @ rx @ ry


def subject_samples(name: str, animator, params: DatabaseParams, *, rng: np.random.Generator
                    ) -> list[Sample]:
    """All variations of one subject.

    Parameters
    ----------
    name : str
        Subject label.
    animator : anatoface.animate.Animator
        Built on the subject's skin, skull and adapted muscles.
    params : DatabaseParams
    rng : numpy.random.Generator

    Returns
    -------
    list of Sample
    """
    out: list[Sample] = []
    centre = animator.rest.mean(axis=0)
    captured = {n: resolve_controls(dict(acts), animator.controls) for n, acts in params.captured}
    for n, acts in params.captured:
        if any(v > 0 for _, v in acts) and not captured[n]:
            raise InputError(f"captured expression {n!r}: none of its active controls is in subject {name!r}'s "
                             "model (captured on another muscle set?)")
    for expr in (*params.expressions, *captured):
        acts = captured[expr] if expr in captured else preset(expr)
        levels = (0.0,) if not acts else params.intensities
        for lvl in levels:
            v = animator.rest if not acts else animator.pose({k: a * lvl for k, a in acts.items()})
            poses = [(0.0, 0.0, 0.0)] + [
                (float(rng.uniform(-params.max_yaw_deg, params.max_yaw_deg)),
                 float(rng.uniform(-params.max_pitch_deg, params.max_pitch_deg)),
                 float(rng.uniform(-params.max_roll_deg, params.max_roll_deg)))
                for _ in range(params.poses)]
            for pose in poses:
                r = _rotation(*pose)
                out.append(Sample(name, expr, float(lvl), pose, (v - centre) @ r.T + centre))
    return out


def build_database(subjects: Sequence[tuple[str, object]], output: str | Path, *,
                   params: DatabaseParams = DatabaseParams(), rng: np.random.Generator | None = None,
                   progress=None, inputs: Sequence[str | Path] = ()) -> Path:
    """Write a labelled database of faces with inter- and intra-subject variation.

    Parameters
    ----------
    subjects : sequence of (name, ModelBundle)
        Each bundle must hold the skull and the adapted muscle layer.
    output : str or Path
        Folder (replaced as a whole): ``<subject>/<expression>_<intensity>_<k>.ply``,
        ``labels.csv`` (file, subject, expression, intensity, yaw, pitch, roll) and
        ``database.json`` (parameters).
    params : DatabaseParams
    rng : numpy.random.Generator, optional
    progress : callable, optional
        Called with the subject name after each subject.
    inputs : sequence of paths
        The subjects' model files or folders; ``output`` may not hold them.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        No or duplicate subjects, a subject without layers, or an output folder that may not be
        replaced (:func:`anatoface.fsutil.check_output_dir`).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    if not subjects:
        raise InputError("no subjects given")
    names = [n for n, _ in subjects]
    if len(set(names)) != len(names):
        raise InputError(f"subject names must be unique, got {names}")
    rows = []
    with atomic_dir(output, kind="database", inputs=inputs) as tmp:
        for name, b in subjects:
            if b.muscles is None or b.skull_vertices is None:
                raise InputError(f"subject {name!r} has no muscle/skull layer; reconstruct it with layers")
            anim = Animator(b.skin_vertices, b.skin_faces, MuscleSet.from_dict(b.muscles),
                            b.skull_vertices, b.skull_faces)
            (tmp / name).mkdir()
            counts: dict[tuple[str, float], int] = {}
            for s in subject_samples(name, anim, params, rng=rng):
                k = counts.get((s.expression, s.intensity), 0)
                counts[(s.expression, s.intensity)] = k + 1
                rel = f"{name}/{s.expression}_{s.intensity:.2f}_{k:02d}.ply"
                write_ply(tmp / rel, s.vertices, b.skin_faces)
                rows.append([rel, name, s.expression, s.intensity, *s.pose_deg])
            if progress is not None:
                progress(name)
        with open(tmp / "labels.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["file", "subject", "expression", "intensity", "yaw_deg", "pitch_deg", "roll_deg"])
            w.writerows(rows)
        (tmp / "database.json").write_text(json.dumps(
            {"subjects": [n for n, _ in subjects], "samples": len(rows),
             "params": {k: (dict((n, dict(a)) for n, a in params.captured) if k == "captured" else getattr(params, k))
                        for k in params.__dataclass_fields__}}, indent=2))
    return Path(output)
