"""The Khronos glTF-Validator as a test oracle (npm ``gltf-validator``, run by node).

``.ci/run`` installs it into ``.ci/npm``; ``ANATOFACE_GLTF_VALIDATOR`` may name another
folder holding ``node_modules/gltf-validator``. Tests that need it are skipped without it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).with_name("gltf_validate.mjs")


def validator_dir() -> Path | None:
    """The folder whose ``node_modules`` holds ``gltf-validator``, or None."""
    base = Path(os.environ.get("ANATOFACE_GLTF_VALIDATOR", ROOT / ".ci" / "npm"))
    pkg = base / "node_modules" / "gltf-validator"
    return pkg if (pkg / "package.json").is_file() and shutil.which("node") else None


def validate(*paths: Path) -> list[dict]:
    """One report per file: ``{"file", "errors", "warnings", "infos", "messages"}``."""
    pkg = validator_dir()
    if pkg is None:
        pytest.skip("gltf-validator (npm) or node not installed; .ci/run installs them")
    out = subprocess.run(["node", str(SCRIPT), str(pkg), *map(str, paths)], capture_output=True, text=True,
                         timeout=120, check=True)
    return [json.loads(line) for line in out.stdout.splitlines() if line.strip()]


def assert_valid(*paths: Path) -> None:
    """0 errors and 0 warnings for every file (infos allowed), with the messages on failure."""
    for rep in validate(*paths):
        bad = [m for m in rep["messages"] if m["severity"] <= 1]
        assert rep["errors"] == 0 and rep["warnings"] == 0, f"{rep['file']}: {bad}"
