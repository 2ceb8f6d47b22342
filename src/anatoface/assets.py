"""Public base assets, fetched by pinned URL and verified by SHA-256.

The product never ships third-party data. Each asset is fetched with :mod:`pooch`
from a pinned commit of its public repository into the user cache
(``pooch.os_cache("anatoface")``), checked against its SHA-256. When the
environment variable ``ANATOFACE_DATA`` names a folder with the layout of the
development mirror (``ict/``, ``skull/``, ``scans/``...), files are read from there
instead, still hash-checked, and nothing is downloaded.

Assets
------
ICT-FaceKit generic neutral head (MIT, USC ICT, 2020);
skull mesh (CC BY 3.0, YahooJAPAN via Thingiverse 182365, remeshed by odedstein/meshes);
menpo3d ``james`` sample scan (BSD-3, Imperial College London);
ICT identity and expression deltas (MIT, repacked from the ICT-FaceKit OBJ files).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from .errors import AssetError

_ICT = "https://raw.githubusercontent.com/ICT-VGL/ICT-FaceKit/da5f95a607f5e6b37755b38d3385d7f2853732e5/FaceXModel/"
_SKULL = "https://raw.githubusercontent.com/odedstein/meshes/835213277571d625722d25880c9c3010c6f45a5a/objects/skull/"
_MENPO = "https://raw.githubusercontent.com/menpo/menpo3d/9a19872484f2b529b2c22b6e46d3243f9d895904/menpo3d/data/"
_MONK = "https://raw.githubusercontent.com/TheWebMonks/meshmonk/7debc59a153afc7fffeb243e5489733fac20ec18/data/"


@dataclass(frozen=True)
class Asset:
    """One pinned public file.

    Attributes
    ----------
    key : str
        Path of the file inside the mirror layout, e.g. ``"ict/generic_neutral_mesh.obj"``.
    url : str or None
        Pinned public URL; ``None`` for files only available from a mirror
        (repacks that have no single public URL).
    sha256 : str or None
        Expected SHA-256 hex digest; ``None`` skips the check (mirror-only repacks).
    licence : str
        Short licence and attribution line.
    """

    key: str
    url: str | None
    sha256: str | None
    licence: str


ASSETS: dict[str, Asset] = {
    a.key: a
    for a in [
        Asset("ict/generic_neutral_mesh.obj", _ICT + "generic_neutral_mesh.obj",
              "eedbc2576d8e5ea57f55255b8f98263213a1efb5431d8bfceed1d7aef10271f9",
              "MIT, Copyright 2020 USC Institute for Creative Technologies (ICT-FaceKit)"),
        Asset("ict/vertex_indices.json", _ICT + "vertex_indices.json",
              "4f9b35306299980dd46bee4a6b79bb95dfae1953693b74b35a64f7febfd081a5",
              "MIT, Copyright 2020 USC Institute for Creative Technologies (ICT-FaceKit)"),
        Asset("ict/ICTFaceModelMaterial.mtl", _ICT + "ICTFaceModelMaterial.mtl",
              "9c2c6daf384a2d1f5536d330339a897a312f57d89587b9be31bec7fe7b37c297",
              "MIT, Copyright 2020 USC Institute for Creative Technologies (ICT-FaceKit)"),
        Asset("skull/skull.obj", _SKULL + "skull.obj",
              "823d83ed28a41ba714163bec7922c6bb7a82e9d82810ced1cc675660309e1817",
              "CC BY 3.0, YahooJAPAN via Thingiverse thing 182365, remeshed by odedstein/meshes"),
        Asset("skull/skull_low_resolution.obj", _SKULL + "skull_low_resolution.obj",
              "3f23c22b8a0f0d1fe9f49b3324c587eb4156fc2410045a4bf571887a06e8794c",
              "CC BY 3.0, YahooJAPAN via Thingiverse thing 182365, remeshed by odedstein/meshes"),
        Asset("scans/james/james.obj", _MENPO + "james.obj",
              "80cb729b6a751b25794d9d571668ff3c022f111119b307dd93dc8fbed6eed110",
              "BSD-3, menpo3d (Imperial College London)"),
        Asset("scans/james/james.jpg", _MENPO + "james.jpg",
              "829589c076a9cb7b8904b08cc0b301a01e75d6096bf2ca01ed7a8e9d4a615a77",
              "BSD-3, menpo3d (Imperial College London)"),
        Asset("scans/james/james.ljson", _MENPO + "james.ljson",
              "02a9e32271c47db90ec51ec0027eb302b68e52f974d6b2856a3f7e55b13b0ee2",
              "BSD-3, menpo3d (Imperial College London)"),
        Asset("scans/james/james.obj.mtl", _MENPO + "james.obj.mtl", None,
              "BSD-3, menpo3d (Imperial College London)"),
        Asset("scans/demoface/DemoFace_10K.obj", _MONK + "DemoFace_10K.obj",
              "460a5109ce8e8b00a704796b5e05859058662dd255538fe2595f2cf4852d9e4b",
              "Apache-2.0, MeshMonk"),
        Asset("ict/ict_identity_modes.npz", None, None,
              "MIT, repack of ICT-FaceKit identityNNN.obj minus neutral (cm)"),
        Asset("ict/ict_expression_shapes.npz", None, None,
              "MIT, repack of ICT-FaceKit expression OBJs minus neutral (cm)"),
    ]
}


def mirror_dir() -> Path | None:
    """Return the local mirror folder named by ``ANATOFACE_DATA``, or ``None``."""
    value = os.environ.get("ANATOFACE_DATA")
    if not value:
        return None
    return Path(value).expanduser().resolve()


def cache_dir() -> Path:
    """The user cache folder of anatoface: ``pooch.os_cache("anatoface")``, without importing pooch.

    Downloaded assets and the prototype's derived caches (coarse level, skull, muscles) live under it.
    """
    import platformdirs  # (LAZY) what pooch.os_cache calls; pooch itself imports requests (0.1 s)

    return Path(platformdirs.user_cache_dir("anatoface"))


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


_VERIFIED: dict[Path, float] = {}


def fetch(key: str) -> Path:
    """Return a local path to asset ``key``, fetching it if needed.

    Parameters
    ----------
    key : str
        Mirror-layout path, a key of :data:`ASSETS`.

    Returns
    -------
    pathlib.Path
        Local file, hash-verified.

    Raises
    ------
    AssetError
        Unknown key, missing mirror file, hash mismatch, or download failure
        (with a hint to set ``ANATOFACE_DATA``).
    """
    if key not in ASSETS:
        raise AssetError(f"unknown asset {key!r}; known: {', '.join(sorted(ASSETS))}")
    asset = ASSETS[key]
    mirror = mirror_dir()
    if mirror is not None:
        path = mirror / key
        if not path.is_file():
            raise AssetError(
                f"ANATOFACE_DATA={mirror} has no {key}; point it at a folder with the "
                "layout of the development mirror (ict/, skull/, scans/)"
            )
        mtime = path.stat().st_mtime
        if asset.sha256 is not None and _VERIFIED.get(path) != mtime:
            digest = _sha256(path)
            if digest != asset.sha256:
                raise AssetError(f"{path} has SHA-256 {digest}, expected {asset.sha256}")
            _VERIFIED[path] = mtime
        return path
    if asset.url is None:
        raise AssetError(
            f"{key} has no public download URL (it is a repack); set ANATOFACE_DATA to a "
            "mirror folder that holds it"
        )
    import pooch

    cache = cache_dir()
    try:
        local = pooch.retrieve(
            asset.url,
            known_hash=None if asset.sha256 is None else f"sha256:{asset.sha256}",
            fname=key.rsplit("/", 1)[-1],
            path=cache / key.rsplit("/", 1)[0],
            progressbar=False,
        )
    except Exception as exc:  # network, hash mismatch: one clear line
        raise AssetError(
            f"could not fetch {key} from {asset.url} ({type(exc).__name__}: {exc}); "
            "when offline, set ANATOFACE_DATA to a local mirror folder"
        ) from exc
    return Path(local)


def fetch_group(keys: list[str]) -> list[Path]:
    """Fetch several assets that must sit side by side (an OBJ, its MTL and texture)."""
    return [fetch(k) for k in keys]
