"""Application commands: ``batch``, ``texture``, ``morph``, ``stats``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from . import app, console, name_list, user_errors


@app.command("batch")
@user_errors
def batch(
    scans: list[Path] = typer.Argument(..., help="Scan files or folders of scans. Landmarks are found beside "
                                       "each scan by stem (.ljson, .json, .csv, .pp)."),
    output: Path = typer.Option(Path("anatoface-batch"), "-o", "--output", help="Folder with one model folder per scan."),
    scheduler: str = typer.Option(None, help="Dask scheduler address (tcp://host:8786) of a cluster; default: a "
                                  "local Dask cluster; 'processes' for no Dask; 'serial' for debugging."),
    workers: int = typer.Option(2, help="Local worker processes (ignored with a cluster address)."),
    units: str = typer.Option(None, help="Scan units mm|cm|m (default mm with a unit check)."),
    config: Path = typer.Option(None, help="TOML file of fit parameters (FitParams fields)."),
    pictures: bool = typer.Option(True, "--pictures/--no-pictures", help="Write preview.png/anatomy.png per scan."),
    landmark_names: str = typer.Option(None, "--landmark-names",
                                       help="Comma-separated prototype names for the rows of landmark CSV files "
                                            "without names, in file order."),
) -> None:
    """Reconstruct many scans in parallel, on this machine or an existing Dask cluster.

    Failures are recorded per scan with their error code in OUTPUT/batch.json and the batch
    carries on; the exit code is 0 when every scan succeeded, 1 when some failed.
    """
    from ..batch import plan, run_batch, write_summary
    from ..skin.fit import FitParams

    jobs = plan(scans, output, units=units, pictures=pictures,
                landmark_names=name_list(landmark_names, "--landmark-names"))
    cfg = FitParams.from_toml(config).to_dict() if config else None
    output.mkdir(parents=True, exist_ok=True)
    with Progress(TextColumn("[bold]batch"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console) as prog:
        task = prog.add_task("batch", total=len(jobs))

        def tick(r):
            prog.advance(task)
            if not r.ok:
                console.print(f"[yellow]{escape(f'{Path(r.scan).name}: {r.code}: {r.message}')}")

        results = run_batch(jobs, scheduler=scheduler, workers=workers, config=cfg, on_result=tick)
    write_summary(results, output / "batch.json")
    n_ok = sum(r.ok for r in results)
    console.print(f"{n_ok}/{len(results)} scans reconstructed; summary in {escape(str(output / 'batch.json'))}")
    if n_ok < len(results):
        raise typer.Exit(1)


@app.command("texture")
@user_errors
def texture(
    model: Path = typer.Argument(..., help="Model folder (or model.npz) of a reconstruction of a textured scan."),
    output: Path = typer.Option(..., "-o", "--output", help="Output PNG in the prototype's UV atlas."),
    scan: Path = typer.Option(None, help="Textured scan (default: the scan recorded in the model)."),
    height: int = typer.Option(1024, help="Atlas height in texels (width follows the UV layout)."),
    max_distance: float = typer.Option(3.0, help="Texels farther than this from the scan (mm) get no scan colour."),
) -> None:
    """Transfer a scan's texture into the prototype's UV atlas (usable on every reconstruction)."""
    from PIL import Image

    from ..apps.texture import transfer_texture
    from ..errors import InputError
    from ..fsutil import atomic_path
    from ..io import read_scan
    from ..model import ModelBundle
    from ..prototype import load_skin

    b = ModelBundle.load(model)
    scan_path = scan or b.meta.get("scan_path")
    if not scan_path:
        raise InputError("the model does not record its scan; pass --scan")
    s = read_scan(scan_path, units=b.meta.get("units"))
    if s.corner_uv is None or (s.texture is None and s.texture_image is None):
        raise InputError(f"{scan_path} has no texture (needs UVs and an image)")
    img = s.texture_image if s.texture_image is not None else np.asarray(Image.open(s.texture).convert("RGB"))
    skin = load_skin()
    with console.status("transferring texture"):
        res = transfer_texture(b.skin_vertices, b.skin_faces, skin.corner_uv, s.vertices, s.faces, s.corner_uv,
                               img, height=height, max_distance_mm=max_distance)
    with atomic_path(output) as tmp:
        Image.fromarray(res.image).save(tmp, format="PNG")
    console.print(f"wrote {escape(str(output))} ({res.image.shape[1]}x{res.image.shape[0]}, "
                  f"{100 * res.mask.mean():.0f}% of texels from the scan)")


@app.command("morph")
@user_errors
def morph_cmd(
    a: Path = typer.Argument(..., help="First model folder."),
    b: Path = typer.Argument(..., help="Second model folder."),
    output: Path = typer.Option(..., "-o", "--output", help="Output .glb with the morph as an animated morph target."),
    t: float = typer.Option(0.5, help="Blend written as OUTPUT's .ply/.obj companion (0 = A, 1 = B)."),
    frames: int = typer.Option(30, help="Animation frames from A to B."),
) -> None:
    """Morph between two reconstructions (skin, skull and muscles stay in correspondence)."""
    from ..apps.morph import morph, morph_bundles
    from ..io import write_glb, write_mesh
    from ..model import ModelBundle

    A, B = ModelBundle.load(a), ModelBundle.load(b)
    mid = morph_bundles(A, B, t)
    end = morph(A.skin_vertices, B.skin_vertices, 1.0)
    times = np.linspace(0, 2.0, frames)
    write_glb(output, A.skin_vertices, A.skin_faces, morph_targets={"morph": end - A.skin_vertices},
              animation={"times": times, "weights": np.linspace(0, 1, frames)[:, None]})
    write_mesh(output.with_suffix(".ply"), mid.skin_vertices, mid.skin_faces)
    console.print(f"wrote {escape(str(output))} and {escape(str(output.with_suffix('.ply')))} (t={t})")


@app.command("stats")
@user_errors
def stats(
    models: list[Path] = typer.Argument(..., help="Two or more model folders."),
    output: Path = typer.Option(..., "-o", "--output", help="Output .npz shape model (mean, modes, stdev)."),
    variance: float = typer.Option(0.98, help="Keep the fewest modes explaining this variance."),
    keep_size: bool = typer.Option(False, help="Keep size in the analysis (default: removed by Procrustes)."),
) -> None:
    """Procrustes-align reconstructions and fit a PCA shape model; print variance and asymmetry."""
    from ..apps.stats import asymmetry, fit_shape_model, mirror_correspondence
    from ..errors import InputError
    from ..fsutil import atomic_path
    from ..model import ModelBundle
    from ..prototype import load_skin

    if len(models) < 2:
        raise InputError(f"stats needs two or more model folders to compare, got {len(models)}")
    bundles = [ModelBundle.load(m) for m in models]
    shapes = np.stack([bb.skin_vertices for bb in bundles])
    model = fit_shape_model(shapes, faces=bundles[0].skin_faces, variance=variance, scale=not keep_size)
    mirror = mirror_correspondence(load_skin().vertices)
    asym = [float(np.median(asymmetry(s, mirror))) for s in shapes]
    with atomic_path(output) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, mean=model.mean, modes=model.modes, stdev=model.stdev,
                                explained=model.explained, faces=model.faces)
    out = {"faces": len(shapes), "modes": len(model.modes),
           "explained": [round(float(e), 4) for e in model.explained],
           "median_asymmetry_mm": dict(zip([str(m) for m in models], [round(x, 3) for x in asym], strict=True))}
    typer.echo(json.dumps(out, indent=2))


@app.command("database")
@user_errors
def database(
    models: list[Path] = typer.Argument(..., help="Model folders of the subjects (reconstructions with muscles)."),
    output: Path = typer.Option(..., "-o", "--output", help="Database folder (replaced as a whole)."),
    expressions: str = typer.Option(",".join(("neutral", "happiness", "sadness", "surprise", "anger", "disgust", "fear")),
                                    help="Comma-separated expression presets."),
    intensities: str = typer.Option("0.5,1.0", help="Comma-separated expression intensities in (0, 1]."),
    poses: int = typer.Option(0, help="Random head poses per expression (besides the frontal one)."),
    seed: int = typer.Option(0, help="Random seed for the poses."),
) -> None:
    """Build a face-recognition database: each subject in every expression, intensity and pose, labelled."""
    from ..apps.database import DatabaseParams, build_database
    from ..errors import InputError
    from ..model import ModelBundle

    try:
        lv = tuple(float(x) for x in intensities.split(",") if x.strip())
    except ValueError:
        raise InputError(f"--intensities must be numbers, got {intensities!r}") from None
    params = DatabaseParams(tuple(e.strip() for e in expressions.split(",") if e.strip()), lv, poses)
    subjects = []
    for m in models:
        b = ModelBundle.load(m)
        name = Path(m).name if Path(m).is_dir() else Path(m).stem
        taken = {n for n, _ in subjects}
        base, k = name, 2
        while name in taken:  # the same folder twice, or two folders of one name
            name, k = f"{base}_{k}", k + 1
        subjects.append((name, b))
    with console.status("building database") as st:
        build_database(subjects, output, params=params, rng=np.random.default_rng(seed),
                       progress=lambda n: st.update(f"built {n}"))
    console.print(f"wrote {escape(str(output))}/ (labels.csv, database.json, one folder per subject)")
