"""Assemble benchmarks/README.md from the per-area result files (results_*.md).

Each benchmark script writes its own ``results_<area>.md`` (tables, machine, command);
this keeps README.md a faithful concatenation of them: ``python benchmarks/make_readme.py``.
"""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent
ORDER = [
    ("results_fit_idle.md", "Skin fitting vs peers, idle machine (issue 3)"),
    ("results_fit_subjects.md", "Skin fitting on 12 subjects: how much the headline's 4 vary (issue 3)"),
    ("results_fit_ideal.md", "Skin fitting on ideal scans: what the tangential layout costs (issue 3)"),
    ("results_fit_true_rest.md", "Skin fitting from the true layout: what the fit itself costs (issue 3)"),
    ("results_fit_identity.md", "Skin fitting with the identity prior (issue 3)"),
    ("results_fit_variants.md", "Skin-fit variants (issue 3)"),
    ("results_fit_no_landmarks.md", "Skin fitting without landmarks (pose search)"),
    ("results_detect.md", "Landmark detection on real annotated scans (issue 29)"),
    ("results_fit_integrators.md", "Integrators on the benchmark cases: implicit solver vs the paper's Verlet–leapfrog (issue 3)"),
    ("results_skin.md", "Skin fitting self-check and integrators (issue 3)"),
    ("results_simpop.md", "Inter-subject correspondence on MeshMonk's simulated faces (issue 3)"),
    ("results_simpop_diagnosis.md", "Where the simulated faces' transfer error lies, and the variants tried (issue 29)"),
    ("results_real.md", "Landmark accuracy on real annotated scans: anatoface vs MeshMonk (issue 29)"),
    ("results_template.md", "Fitting from a template: a person's expressions from their neutral model (issue 3)"),
    ("results_animation.md", "Animation: every action unit vs ICT expressions, lip/eyelid contact, symmetry, speed (issues 4 and 30)"),
    ("results_volume.md", "The soft-tissue volume layer: volume kept, time per pose, effect on every action unit (issue 30)"),
    ("results_animation_baseline.md", "Animation before issue 30: the same benchmark on the earlier code"),
    ("results_capture.md", "Expression capture: muscle activations from expressive faces"),
    ("results_capture_prototype.md", "Expression capture on the prototype with the jaw, lid and lip controls (issue 30)"),
    ("results_muscles.md", "Muscle layer and adaptation (issues 2 and 4)"),
    ("results_skull.md", "Skull placement and warp (issue 2)"),
    ("results_skull_clearance.md", "The adapted skull under the skin: clearance, rays, stretch (issue 30)"),
    ("results_viewer.md", "Viewer and previews (issue 5)"),
    ("results_io.md", "File I/O (issue 2)"),
    ("results_reliability.md", "Refusing hostile files: time and memory (issue 33)"),
    ("results_batch_kills.md", "A batch killed and rerun: resumes, no refits, no orphans (issue 33)"),
    ("results_closest.md", "Exact closest points on a mesh vs trimesh"),
    ("results_kernels.md", "Kernels: the package's own vs the libraries' (issue 31)"),
    ("results_e2e.md", "End to end: whole-process reconstruct and batch vs MeshMonk (issue 31)"),
    ("results_speed.md", "Whole-process reconstruct on james against an earlier commit, stage by stage (issues 31 and 29)"),
    ("results_speed_parts.md", "The parts the speed work changed, old against new (issue 31)"),
    ("results_pcg.md", "Skin-fit solves: refactorising against PCG on a kept factorisation (issue 31)"),
    ("results_nearest.md", "Skin-fit correspondence searches: the k-d tree every query against the tracker (issue 31)"),
    ("results_pictures.md", "The pictures (preview.png, anatomy.png, view.html) without matplotlib (issue 31)"),
    ("results_texture.md", "Texture transfer by atlas size"),
    ("results_anthropometry.md", "Anthropometric measurements from reconstructions"),
    ("results_refactor_31.md", "The typed reconstruction stages give the same fits (issue 31)"),
    ("results_tests.md", "The test suite's time: where its CPU goes, and pytest-xdist"),
    ("results_readme_history.md", "The README's former results section, with the history of its figures"),
]

HEAD = """# Benchmarks

Every table below is produced by a script in this folder; the command, the machine and the
conditions are given with each table. Machine: the 2-core / 24 GB x86_64 development box
(the same kind CI runs on), Python 3.11. Several runs shared the machine with other jobs: those
say so, and their wall times are upper bounds (CPU seconds are the steadier figure).
Regenerate this file with `python benchmarks/make_readme.py` after re-running a benchmark.

Contents:
"""


def main() -> None:
    parts = [HEAD]
    present = [(f, t) for f, t in ORDER if (HERE / f).is_file()]
    listed = {f for f, _ in ORDER}
    for path in sorted(HERE.glob("results_*.md")):
        if path.name not in listed:
            print(f"warning: {path.name} is not in ORDER and is left out of benchmarks/README.md")
    for f, t in present:
        anchor = t.lower().replace(" ", "-")
        parts.append(f"- [{t}](#{''.join(c for c in anchor if c.isalnum() or c == '-')}) (`{f}`)\n")
    for f, t in present:
        body = (HERE / f).read_text().strip().splitlines()
        if body and body[0].startswith("# "):
            body = body[1:]
        body = [("#" + line) if line.startswith("#") else line for line in body]
        parts.append(f"\n## {t}\n" + "\n".join(body) + "\n")
    (HERE / "README.md").write_text("".join(parts))


if __name__ == "__main__":
    main()
