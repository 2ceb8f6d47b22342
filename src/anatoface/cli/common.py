"""Helpers the command modules share (kept apart so that no command module imports another)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from ..errors import InputError


def input_files(*paths: str | Path) -> list[Path]:
    """The files a command reads from its model arguments: a folder's files, or the file itself.

    Outputs may not be any of them (:func:`anatoface.fsutil.atomic_files`), so ``-o`` pointing
    into a model folder cannot overwrite its model.npz, skin.ply or pictures.
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += [q for q in p.iterdir() if q.is_file()]
        elif p.exists():
            out.append(p)
    return out


def check_range(value: float, option: str, lo: float, hi: float, *, unit: str = "") -> None:
    """Refuse a number outside ``[lo, hi]`` (or not finite) with a one-line :class:`InputError`."""
    if not (np.isfinite(value) and lo <= value <= hi):
        raise InputError(f"{option} should be from {lo:g} to {hi:g}{unit}, got {value:g}")


#: ``--theme`` of the commands that write a model folder's pictures
THEME_OPTION = typer.Option("dark", "--theme", help="Colours of preview.png: dark (screens) or print (light, for "
                            "papers).")
#: ``--vmax``, taken as text so that a bad number is one error line (checked by ``check_vmax``)
VMAX_OPTION = typer.Option(None, "--vmax", metavar="MM", help="Top of preview.png's skin→scan distance colour "
                           "scale, mm (> 0); the same value for every subject makes their pictures comparable "
                           "(default: chosen per model).")
#: ``--output-units`` of the model folder's mesh files
OUTPUT_UNITS_OPTION = typer.Option("mm", "--output-units", help="Unit of skin.ply's coordinates: mm, cm, m, or "
                                   "scan (the unit the scan was read in: --units, else its header's, else mm); "
                                   "its header says which, and "
                                   "report.json too. model.npz and report.json stay in mm.")


def picture_options(theme: str, vmax: str | None, output_units: str, units: str | None) -> float | None:
    """Check ``--theme``, ``--vmax`` and ``--output-units`` before any work; return ``--vmax`` in mm.

    Raises
    ------
    InputError
        An unknown theme or unit, a ``--vmax`` that is not a positive number.
    """
    from ..outputs import check_output_units
    from ..viewer.theme import check_theme, check_vmax

    check_theme(theme, name="--theme")
    check_output_units(output_units, scan_units=units, name="--output-units")
    return check_vmax(vmax, name="--vmax")
