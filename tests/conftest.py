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


@pytest.fixture(scope="session")
def textured_scan(tmp_path_factory, prototype):
    """The prototype skin, slightly scaled and shifted, as a textured OBJ scan with landmarks.

    The texture is a smooth colour ramp over the prototype's UV atlas, so a correct
    texture transfer reproduces it.
    """
    import numpy as np

    from anatoface.io import write_landmarks_json, write_obj

    d = tmp_path_factory.mktemp("textured_scan")
    s = prototype.skin
    v = s.vertices * 1.03 + np.array([2.0, -1.0, 3.0])
    h, w = 128, 256
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([xx * 255 // (w - 1), yy * 255 // (h - 1), np.full_like(xx, 128)], axis=2).astype(np.uint8)
    # the atlas spans u in [0, 2]; store UVs scaled into [0, 1] so the scan texture is one tile
    cuv = s.corner_uv.copy()
    cuv[..., 0] /= 2.0
    write_obj(d / "face.obj", v, s.faces, corner_uv=cuv, texture=img)
    write_landmarks_json(d / "face.json", {n: v[i] for n, i in prototype.landmarks.items()})
    return d / "face.obj", d / "face.json", img


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory, textured_scan):
    """A reconstruction of :func:`textured_scan` written by ``reconstruct_file`` (once per session)."""
    from anatoface.outputs import reconstruct_file

    scan, lms, _ = textured_scan
    out = tmp_path_factory.mktemp("recon") / "face"
    reconstruct_file(scan, lms, out)
    return out
