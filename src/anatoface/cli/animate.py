"""``anatoface animate``: pose a model with muscle activations and export the expression.

Writes ``OUT/<name>.glb`` (the neutral skin with the expression as a morph target and
an animation of its weight from neutral to the pose), ``OUT/<name>.obj`` and
``OUT/<name>.ply`` (the final pose), and appends the displacement to
``expressions.npz`` in the model folder (``OUT`` for the prototype) so the viewer can
offer a slider per expression. Several presets (``--expression happiness,surprise`` or
``--all-presets``) go into one GLB as named morph targets, each with its animation, and
an ``.obj``/``.ply`` pose each. The GLB is in metres (a 0.001 node scale over millimetre
data), with normals, the ``--texture`` atlas as its material and, with ``--layers``, the
skull and the muscles as nodes of their own.

Options and the existing ``expressions.npz`` are checked before any work: an unreadable
one, or one holding another skin's expressions, is an error (it may hold earlier work, so
it is never replaced silently). The four files are written to temporary paths and renamed
together at the end, so a failure leaves none of them (and no new ``OUT`` folder).
"""

from __future__ import annotations

import logging
import re
import time
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer
from rich.markup import escape

from ..errors import InputError
from . import app, console, name_list, user_errors

if TYPE_CHECKING:
    from ..animate import AnimParams

log = logging.getLogger(__name__)
#: an expression's name as the commands take it (``--name``, capture labels): it becomes a file name
#: (``OUT/<name>.glb``) and a key of ``expressions.npz``, so letters, digits, ``_``, ``-`` and ``.``
#: only, not starting with ``.``, at most 100 characters
EXPRESSION_NAME = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}$")
#: most animation frames (the glTF holds one morph weight per frame; the poses solved are the keyframes)
MAX_FRAMES = 10_000


def parse_levels(text: str, what: str) -> dict[str, float]:
    """Parse ``"A=0.8,B=0.5"`` into ``{"A": 0.8, "B": 0.5}``.

    Raises
    ------
    InputError
        Empty items, a missing ``=``, or a value that is not a number.
    """
    out: dict[str, float] = {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--{what} expects NAME=LEVEL pairs separated by commas, got {item!r}")
        try:
            out[key.strip()] = float(val)
        except ValueError:
            raise InputError(f"--{what} {key.strip()}: level {val!r} is not a number") from None
    if not out:
        raise InputError(f"--{what} is empty")
    return out


def load_head(model: str):
    """The layers an expression needs, from a model folder, a ``model.npz`` or ``"prototype"``.

    Shared by ``animate``, ``capture`` and the applications that pose models.

    Returns
    -------
    tuple
        ``(skin_v (V, 3) mm, skin_f (F, 3), uv (V, 2) or None, skull_v (S, 3) mm, skull_f,
        muscles: MuscleSet, model_dir: Path or None)``; ``model_dir`` is None for the prototype.

    Raises
    ------
    InputError
        No model there, or a model without its skull or muscle layer.
    """
    from ..muscles import MuscleSet

    if model.strip().lower() == "prototype":
        from ..prototype import load_prototype

        proto = load_prototype()
        sk = proto.skull
        return (proto.skin.vertices, proto.skin.faces, proto.skin.uv, sk.vertices, sk.faces,
                proto.muscles, None)
    from ..model import ModelBundle

    path = Path(model)
    if not path.exists():
        raise InputError(f"no model at {path} (give a model folder, a model.npz or 'prototype')")
    b = ModelBundle.load(path)
    if b.skull_vertices is None or b.skull_faces is None:
        raise InputError(f"{path} has no skull layer; reconstruct it with the muscle/skull adaptation")
    if not b.muscles:
        raise InputError(f"{path} has no muscle layer; reconstruct it with the muscle/skull adaptation")
    try:
        muscles = MuscleSet.from_dict(b.muscles)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: the muscle layer is unreadable ({exc})") from None
    folder = path if path.is_dir() else path.parent
    return b.skin_vertices, b.skin_faces, b.skin_uv, b.skull_vertices, b.skull_faces, muscles, folder


def read_activations(path: Path) -> dict[str, float]:
    """Control levels from a JSON file: ``anatoface capture``'s output or a plain object.

    The capture file's ``activations`` object is used when present; otherwise the file must
    be an object of control names (muscles, muscle parts, ``jaw``) to levels in [0, 1].
    Names a model lacks are mapped as :func:`anatoface.animate.resolve_controls` does.

    Raises
    ------
    InputError
        Missing or unreadable file, not JSON, not such an object, or a level outside [0, 1].
    """
    from ..io.structured import load_json

    if not path.exists():
        raise InputError(f"no activations file at {path}")
    if path.is_dir():
        raise InputError(f"--activations {path} is a folder; give the .json that 'anatoface capture' wrote")
    try:
        doc = load_json(path, what="activations file")
    except InputError as exc:  # say what the file should have been
        if ": not valid JSON (" not in str(exc):
            raise
        raise InputError(str(exc).replace(": not valid JSON (", ": not a JSON activations file (", 1)) from None
    acts = doc.get("activations", doc) if isinstance(doc, dict) else doc
    if not isinstance(acts, dict) or not acts:
        raise InputError(f"{path} should hold an object of control names to levels (or capture's 'activations')")
    out: dict[str, float] = {}
    for k, v in acts.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not 0.0 <= v <= 1.0:
            raise InputError(f"{path}: control {k!r} should have a level from 0 to 1, got {v!r}")
        out[str(k)] = float(v)
    return out


def read_expressions(path: Path, shape: tuple[int, ...]) -> tuple[list[str], list[np.ndarray]]:
    """The expressions already stored in an ``expressions.npz`` (none when the file is missing).

    Parameters
    ----------
    path : Path
        The file (``names`` (n,) str, ``displacements`` (n, V, 3) float32 mm).
    shape : tuple of int
        ``(V, 3)`` of the skin the new expression belongs to.

    Returns
    -------
    names : list of str
    displacements : list of (V, 3) ndarray

    Raises
    ------
    InputError
        The file is unreadable, not an expressions file, or holds another skin's expressions.
    """
    if not path.exists():
        return [], []
    hint = "move it aside (or delete it) and run again"
    if not path.is_file():
        raise InputError(f"{path} is not a file; {hint}")
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path} is not an .npz expressions file; {hint}")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = [str(s) for s in z["names"]]
            disp = np.asarray(z["displacements"])
    except Exception as exc:  # noqa: BLE001 - a broken file is a user problem
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise InputError(f"{path} is not a readable expressions file ({reason}); {hint}") from None
    if disp.ndim != 3 or len(disp) != len(names) or disp.shape[2:] != (3,):
        raise InputError(f"{path} is not a valid expressions file ({len(names)} names, displacements "
                         f"{disp.shape}); {hint}")
    if len(disp) and disp.shape[1:] != tuple(shape):
        raise InputError(f"{path} holds expressions of another skin ({disp.shape[1]} vertices, this model has "
                         f"{shape[0]}); {hint}")
    return names, list(disp)


def expressions_with(names: list[str], disp: list[np.ndarray], name: str, displacement: np.ndarray
                     ) -> tuple[list[str], list[np.ndarray]]:
    """``names``/``disp`` with ``name`` added at the end, or replaced where it already is."""
    names, disp = list(names), list(disp)
    if name in names:
        disp[names.index(name)] = displacement
    else:
        names.append(name)
        disp.append(displacement)
    return names, disp


def save_expressions(path: Path, names: list[str], disp: list[np.ndarray]) -> Path:
    """Write an ``expressions.npz`` to ``path`` (not atomic: give it a temporary path)."""
    with open(path, "wb") as fh:
        np.savez_compressed(fh, names=np.array(names), displacements=np.asarray(disp, dtype=np.float32))
    return path


@app.command("animate")
@user_errors
def animate(
    model: str = typer.Argument(..., help="Model folder, model.npz, or 'prototype'."),
    out: Path = typer.Option(..., "-o", "--out", help="Output folder (created)."),  # noqa: B008
    expression: str | None = typer.Option(None, "--expression", "-e",
                                          help="Preset: neutral, happiness, sadness, surprise, anger, disgust, fear; "
                                          "several, comma-separated, go into one GLB as named morph targets."),
    all_presets: bool = typer.Option(False, "--all-presets", help="Every preset but neutral, as morph targets of "
                                     "one GLB (like --expression happiness,sadness,...)."),
    au: str | None = typer.Option(None, "--au", help="Action units, e.g. AU12=0.8,AU6=0.5."),
    muscle: str | None = typer.Option(None, "--muscle", help="Muscle activations, e.g. zygomaticus_major_R=0.7."),
    activations: Path | None = typer.Option(None, "--activations", help="Activations file: the .json that "  # noqa: B008
                                            "'anatoface capture' writes (retargets a captured expression), or a "
                                            "JSON object of control names to levels."),
    frames: int = typer.Option(30, "--frames", help=f"Frames of the animation from neutral (2 to {MAX_FRAMES})."),
    fps: float = typer.Option(30.0, "--fps", help="Frames per second of the animation."),
    name: str | None = typer.Option(None, "--name", help="Output file stem (default: the expression or "
                                    "'expression'; 'expressions' for several): letters, digits, '_', '-', '.', "
                                    "not starting with '.'."),
    texture: Path | None = typer.Option(None, "--texture", help="Texture atlas (e.g. from 'anatoface texture') "  # noqa: B008
                                        "for the GLB's material and the OBJ's MTL."),
    layers: bool = typer.Option(False, "--layers", help="Put the skull and the muscles into the GLB as nodes."),
    volume_stiffness: float = typer.Option(0.05, "--volume-stiffness", help="(mN/mm²) Incompressibility of the "
                                           "soft-tissue prisms between the skin and the skull, >= 0; 0 leaves "
                                           "the volume layer out."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Print nothing but errors."),
) -> None:
    """Pose MODEL with muscle activations (preset, FACS AUs or muscles) and export it."""
    from ..animate import PRESETS, AnimParams

    params = AnimParams(volume_stiffness=volume_stiffness)   # checked before anything is read

    if all_presets or (expression is not None and "," in expression):
        if au is not None or muscle is not None or activations is not None:
            raise InputError("several expressions (--all-presets or a list in --expression) take presets only; "
                             "leave out --au, --muscle and --activations")
        names = [p for p in PRESETS if p != "neutral"] if all_presets else name_list(expression, "--expression")
        _animate_presets(model, out, names, frames=frames, fps=fps, name=name or "expressions",
                         texture=texture, layers=layers, quiet=quiet, params=params)
        return
    _animate_one(model, out, expression=expression, au=au, muscle=muscle, activations=activations,
                 frames=frames, fps=fps, name=name, texture=texture, layers=layers, quiet=quiet, params=params)


def _atlas(uv):
    """The UVs on the texture atlas image (:func:`anatoface.apps.texture.atlas_uv`), None stays None."""
    from ..apps.texture import atlas_uv

    return None if uv is None else atlas_uv(uv)


def _check_common(frames: int, fps: float, texture: Path | None, label: str) -> None:
    if not (2 <= frames <= MAX_FRAMES):
        raise InputError(f"--frames should be from 2 to {MAX_FRAMES}, got {frames}")
    if not (np.isfinite(fps) and 0.1 <= fps <= 1000):
        raise InputError(f"--fps should be from 0.1 to 1000 frames per second, got {fps:g}")
    if texture is not None and not texture.is_file():
        raise InputError(f"--texture {texture}: no such image file")
    if not EXPRESSION_NAME.match(label):
        raise InputError(f"--name should be a plain file name stem (letters, digits, '_', '-', '.', not "
                         f"starting with '.', at most 100 characters), got {label!r}")


def _animate_presets(model: str, out: Path, names: list[str], *, frames: int, fps: float, name: str,
                     texture: Path | None, layers: bool, quiet: bool, params: AnimParams) -> None:
    """Several presets: one GLB with a morph target and an animation each, a pose file pair each."""
    from ..animate import Animator, preset, resolve_controls
    from ..fsutil import atomic_files
    from ..io.writers import write_mesh
    from ..outputs import write_head_glb
    from .common import input_files

    _check_common(frames, fps, texture, name)
    if len(set(names)) != len(names):
        raise InputError(f"--expression names an expression twice: {', '.join(names)}")
    tables = {n: preset(n) for n in names}  # unknown presets fail here, before the set-up
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {out} exists and is not a folder")
    glb = out / f"{name}.glb"
    poses = [out / f"{n}{ext}" for n in names for ext in (".obj", ".ply")]
    for p in (glb, *poses):
        if p.is_dir():
            raise InputError(f"cannot write {p}: it is a folder")
    t_start = time.perf_counter()
    skin_v, skin_f, uv, skull_v, skull_f, muscles, folder = load_head(model)
    store = (folder or out) / "expressions.npz"
    stored = read_expressions(store, np.shape(skin_v))
    anim = Animator(skin_v, skin_f, muscles, skull_v, skull_f, params=params)
    times = np.arange(frames) / fps
    disps: dict[str, np.ndarray] = {}
    finals: dict[str, np.ndarray] = {}
    clips = []
    for n in names:
        final, weights = anim.sequence_weights(resolve_controls(tables[n], anim.controls), frames)
        disps[n], finals[n] = final - anim.rest, final
        clips.append({"times": times, "weights": {n: weights}, "name": f"neutral-to-{n}"})
    keep_names, keep = stored
    for n in names:
        keep_names, keep = expressions_with(keep_names, keep, n, disps[n].astype(np.float32))
    sources = [] if folder is None else [p for p in input_files(folder) if p.name != store.name]
    with atomic_files([glb, *poses, store], inputs=sources) as tmps:
        write_head_glb(tmps[0], anim.rest, skin_f, uv=uv, texture=texture, expressions=disps, animations=clips,
                       skull_vertices=skull_v if layers else None, skull_faces=skull_f if layers else None,
                       muscles=muscles.to_dict() if layers else None)
        for k, n in enumerate(names):
            write_mesh(tmps[1 + 2 * k], finals[n], skin_f, uv=_atlas(uv) if texture is not None else uv,
                       texture=texture)
            write_mesh(tmps[2 + 2 * k], finals[n], skin_f)
        save_expressions(tmps[-1], keep_names, keep)
    if not quiet:
        console.print(f"{len(names)} expressions ({', '.join(names)}) as morph targets of one GLB, "
                      f"{frames} frames each, in {time.perf_counter() - t_start:.1f} s", highlight=False)
        for p in (glb, *poses, store):
            console.print(f"  wrote {escape(str(p))}", highlight=False)


def _animate_one(model: str, out: Path, *, expression: str | None, au: str | None, muscle: str | None,
                 activations: Path | None, frames: int, fps: float, name: str | None, texture: Path | None,
                 layers: bool, quiet: bool, params: AnimParams) -> None:
    from ..animate import JAW_ALIASES, Animator, activations_from_aus, preset, resolve_controls
    from ..io.writers import write_mesh
    from ..outputs import write_head_glb

    if expression is None and au is None and muscle is None and activations is None:
        raise InputError("give --expression, --au, --muscle or --activations")
    # parse everything before the expensive set-up, so bad input fails fast
    table_acts: dict[str, float] = {}
    if expression is not None:
        table_acts.update(preset(expression))
    label = name if name is not None else (expression or "expression")
    _check_common(frames, fps, texture, label)
    if au is not None:
        for k, v in activations_from_aus(parse_levels(au, "au")).items():
            table_acts[k] = min(1.0, table_acts.get(k, 0.0) + v)
    from_file: dict[str, float] = read_activations(activations) if activations is not None else {}
    for k, v in from_file.items():
        table_acts[k] = max(table_acts.get(k, 0.0), v)
    if expression is None and activations is not None and name is None:
        label = activations.stem if EXPRESSION_NAME.match(activations.stem) else "expression"
    direct = parse_levels(muscle, "muscle") if muscle is not None else {}
    for k, v in direct.items():
        if not (np.isfinite(v) and 0.0 <= v <= 1.0):
            raise InputError(f"muscle {k}: activation should be in [0, 1], got {v}")
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {out} exists and is not a folder")
    targets = [out / f"{label}{ext}" for ext in (".glb", ".obj", ".ply")]
    for p in targets:
        if p.is_dir():
            raise InputError(f"cannot write {p}: it is a folder")

    skin_v, skin_f, uv, skull_v, skull_f, muscles, folder = load_head(model)
    # the expressions file is checked (and read) before any work, and written with the other outputs
    store = (folder or out) / "expressions.npz"
    stored = read_expressions(store, np.shape(skin_v))
    t0 = time.perf_counter()
    anim = Animator(skin_v, skin_f, muscles, skull_v, skull_f, params=params)
    acts = resolve_controls(table_acts, anim.controls)
    # presets and AUs name muscles a model may lack on purpose; a file's names were meant for a model
    lost = sorted(k for k, v in from_file.items() if v > 0 and not resolve_controls({k: v}, anim.controls))
    if lost and len(lost) == sum(v > 0 for v in from_file.values()):
        raise InputError(f"{activations}: none of its active controls is in this model ({', '.join(lost[:5])}"
                         f"{', ...' if len(lost) > 5 else ''}); known: {', '.join(anim.controls)}")
    if lost:
        log.warning("%s: controls not in this model, left out: %s", activations, ", ".join(lost))
    for k, v in direct.items():
        k = JAW_ALIASES.get(k, k)
        if k not in anim.controls:
            raise InputError(f"unknown muscle or control {k!r} for this model (known: {', '.join(anim.controls)})")
        acts[k] = v
    # the API clamps a jaw pose outside its envelope; the command refuses it, naming the nearest pose inside
    _, clamped = anim.jaw_envelope(acts)
    if clamped is not None:
        near = ",".join(f"{k}={v:.2f}" for k, v in clamped.items() if v > 0)
        raise InputError(f"the jaw pose is outside the jaw's envelope (the condyles would slide more than "
                         f"{anim.params.jaw_condyle_travel_mm:g} mm); the nearest pose inside it is {near}")
    t1 = time.perf_counter()
    final, weights = anim.sequence_weights(acts, frames)  # the keyframes only, not frames x vertices
    t2 = time.perf_counter()
    rest = anim.rest
    disp = final - rest
    times = np.arange(frames) / fps
    names, displacements = expressions_with(*stored, label, disp.astype(np.float32))

    from ..fsutil import atomic_files
    from .common import input_files

    # -o may be the model folder itself: its own files (skin.ply, model.npz, ...) stay untouched
    sources = [] if folder is None else [p for p in input_files(folder) if p.name != store.name]
    with atomic_files([*targets, store], inputs=sources) as (t_glb, t_obj, t_ply, t_store):
        write_head_glb(t_glb, rest, skin_f, uv=uv, texture=texture, expressions={label: disp},
                       animations=[{"times": times, "weights": weights[:, None], "name": f"neutral-to-{label}"}],
                       skull_vertices=skull_v if layers else None, skull_faces=skull_f if layers else None,
                       muscles=muscles.to_dict() if layers else None, name=label)
        write_mesh(t_obj, final, skin_f, uv=_atlas(uv) if texture is not None else uv, texture=texture)
        write_mesh(t_ply, final, skin_f)
        save_expressions(t_store, names, displacements)
    moved = np.linalg.norm(disp, axis=1)
    if quiet:
        return
    console.print(f"{label}: {len(acts)} controls active, max displacement {moved.max():.1f} mm, "
                  f"set-up {t1 - t0:.1f} s, {frames} frames {t2 - t1:.1f} s", highlight=False)
    for p in (*targets, store):
        console.print(f"  wrote {escape(str(p))}", highlight=False)
