"""Shared pytest set-up: point anatoface at the local data mirror, never the network."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if not os.environ.get("ANATOFACE_DATA"):
    os.environ["ANATOFACE_DATA"] = str((ROOT.parent / "shared" / "data").resolve())

DATA = Path(os.environ["ANATOFACE_DATA"])


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The local data mirror (``ANATOFACE_DATA``)."""
    if not (DATA / "ict" / "generic_neutral_mesh.obj").is_file():
        pytest.skip(f"data mirror not found at {DATA}")
    return DATA


@pytest.fixture(scope="session")
def prototype(data_dir):
    """The prototype head (loaded once per session)."""
    from anatoface.prototype import load_prototype

    return load_prototype()


@pytest.fixture()
def rng():
    import numpy as np

    return np.random.default_rng(20050131)
