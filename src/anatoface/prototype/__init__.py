"""The layered prototype head: skin, skull, muscles and 23 landmarks.

>>> from anatoface.prototype import load_prototype  # doctest: +SKIP
>>> proto = load_prototype()                          # doctest: +SKIP
>>> proto.skin.vertices.shape                         # doctest: +SKIP
(11248, 3)
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources

import numpy as np
from scipy.spatial import cKDTree

from .. import assets
from ..errors import InputError
from ..fsutil import atomic_path
from ..mesh.ray import embree_available
from ..muscles import MuscleSet
from ._cache import array_bytes, cached_arrays, code_bytes
from .landmarks import LANDMARK_NAMES, MIRROR, landmark_indices
from .regions import ears, nostril_lining
from .skin import SLIDE_FACES, CoarseLevel, Skin, load_coarse, load_skin

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Prototype:
    """The prototype head. Skull and muscles are loaded on first access.

    Attributes
    ----------
    skin : Skin
    landmarks : dict of str to int
        Skin vertex index per landmark name.
    """

    skin: Skin
    landmarks: dict[str, int]

    @functools.cached_property
    def coarse(self) -> CoarseLevel:
        """Coarse skin level with its mapping to the full skin."""
        return load_coarse()

    @functools.cached_property
    def slide_level(self) -> CoarseLevel:
        """A coarser skin level (about 850 vertices) whose barycentric map to the full skin is the
        basis of the fit's tangential relaxation (:func:`anatoface.skin.slide.slide`)."""
        return load_coarse(SLIDE_FACES)

    @functools.cached_property
    def coarse_nearest(self) -> np.ndarray:
        """(Vc,) int64: the full-level skin vertex nearest each coarse-level vertex (rest frame)."""
        return cKDTree(self.skin.vertices).query(self.coarse.vertices)[1].astype(np.int64)

    @functools.cached_property
    def nostril_lining(self) -> np.ndarray:
        """(V,) bool: the skin vertices lining the nostrils, which no scanner sees
        (:func:`anatoface.prototype.regions.nostril_lining`; the fit gives them no data force).
        Cached on disk (:mod:`anatoface.prototype._cache`): finding them takes 0.3 s."""
        v, f = self.skin.vertices, self.skin.faces
        key = (array_bytes(v, f), json.dumps(sorted(self.landmarks.items())).encode(),
               code_bytes("anatoface.prototype", "regions.py", "landmarks.py"),
               code_bytes("anatoface.mesh", "visibility.py", "geometry.py", "topology.py"))
        return cached_arrays("nostrils", key, lambda: {"lining": nostril_lining(v, f, self.landmarks)})["lining"]

    @functools.cached_property
    def ears(self) -> np.ndarray:
        """(V,) bool: the skin of the external ears, cartilage with no bone under it
        (:func:`anatoface.prototype.regions.ears`): they do not drive the skull warp, and the
        skull's clearance does not judge their depth rays."""
        return ears(self.skin.vertices, self.skin.faces, self.skull.vertices)

    @functools.cached_property
    def skull(self):
        """The placed skull (:class:`anatoface.prototype.skull.Skull`), loaded on first use."""
        from .skull import load_skull  # (LAZY) importing the prototype stays fast

        return load_skull()

    @functools.cached_property
    def muscles(self):
        """The prototype muscle set (:class:`anatoface.muscles.MuscleSet`, :func:`load_prototype_muscles`)."""
        return load_prototype_muscles()

    def skull_basis(self, params=None):
        """What the skull adaptation needs of this prototype alone
        (:class:`anatoface.muscles.adapt.SkullBasis`, :func:`anatoface.muscles.adapt.skull_basis`).

        Kept in memory per ``params``, and on disk (:mod:`anatoface.prototype._cache`) for the
        prototype's own skin: computing it takes about 0.3 s (its ray casts and exact
        closest points). A template (:meth:`with_template`) computes its own, in memory only.

        Parameters
        ----------
        params : anatoface.muscles.adapt.AdaptParams, optional
        """
        from ..muscles.adapt import AdaptParams, SkullBasis, skull_basis  # (LAZY) the layers' code

        params = AdaptParams() if params is None else params
        memo = self.__dict__.setdefault("_skull_bases", {})
        if params in memo:
            return memo[params]
        if self.__dict__.get("_template", False):
            basis = skull_basis(self, params=params)
        else:
            skull, skin = self.skull, self.skin
            rows = [(r.skin_vertex, *np.asarray(r.skull_point, dtype=np.float64).tolist())
                    for r in getattr(skull, "depth_table", ())]
            key = (array_bytes(skin.vertices, skin.faces, np.asarray(skull.vertices, dtype=np.float64),
                               np.asarray(skull.faces, dtype=np.int64)),
                   repr((params, rows)).encode(), b"embree" if embree_available() else b"numpy",
                   code_bytes("anatoface.muscles", "adapt.py"), code_bytes("anatoface.prototype", "regions.py"),
                   code_bytes("anatoface.mesh", "ray.py", "closest.py", "geometry.py", "topology.py"))
            basis = SkullBasis(**cached_arrays(
                "skull-basis", key, lambda: skull_basis(self, params=params).as_arrays()))
        memo[params] = basis
        return basis

    def with_template(self, vertices: np.ndarray) -> Prototype:
        """This prototype with another skin shape in its topology: a template for the fit.

        The skin takes ``vertices`` (a population's mean face, an earlier fit of the same
        person); the coarse level moves with it, each coarse vertex by the displacement of its
        nearest full-level vertex (:attr:`coarse_nearest`), and the offsets of the full level
        from it are recomputed, so that :meth:`CoarseLevel.upsample` of the template's coarse
        vertices gives the template. What depends on the topology alone (landmark indices, the
        slide level, the nostril linings, the ears, ``coarse_nearest``) is shared. The skull and muscles
        stay the prototype's: they belong to its skin, not to the template's, and the pipeline
        adapts them from the prototype.

        Parameters
        ----------
        vertices : (V, 3) float64, mm
            The template skin in the prototype's vertex order and frame.

        Returns
        -------
        Prototype
        """
        v = np.asarray(vertices, dtype=np.float64)
        skin = self.skin.with_vertices(v)
        c = self.coarse
        cv = c.vertices + (v - self.skin.vertices)[self.coarse_nearest]
        bary_points = np.einsum("nk,nkj->nj", c.fine_bary, cv[c.faces[c.fine_face]])
        out = Prototype(skin, self.landmarks)
        shared = {"coarse": CoarseLevel(cv, c.faces, c.fine_face, c.fine_bary, v - bary_points),
                  "slide_level": self.slide_level, "coarse_nearest": self.coarse_nearest,
                  "nostril_lining": self.nostril_lining, "ears": self.ears}
        shared["_template"] = True  # (its skull basis is computed for its skin, not cached on disk)
        out.__dict__.update(shared)  # cached properties, filled in (they are per instance)
        return out

    def with_landmarks(self, extra: Mapping[str, int]) -> Prototype:
        """This prototype with more named skin vertices as landmarks (``extra``: index per name).

        Its own landmarks stay as they are; nothing this instance has computed depends on more
        than them (the nostril linings read the 23 by name), so the skin and every cached level
        (a template's own coarse level, :meth:`with_template`, included) are shared.

        Parameters
        ----------
        extra : mapping of str to int
            Skin vertex per new name (e.g. the detector's ``ibug_NN`` lip points).

        Returns
        -------
        Prototype
            ``self`` when ``extra`` is empty.

        Raises
        ------
        InputError
            A name of ``extra`` that already is a landmark, or an index outside the skin.
        """
        clash = sorted(set(extra) & set(self.landmarks))
        if clash:
            raise InputError(f"`extra` should name new landmarks; {', '.join(clash)} already are")
        bad = [n for n, i in extra.items() if not 0 <= int(i) < len(self.skin.vertices)]
        if bad:
            raise InputError(f"`extra` should index the {len(self.skin.vertices):,} skin vertices; "
                             f"{', '.join(bad)} do not")
        if not extra:
            return self
        out = dataclasses.replace(self, landmarks={**self.landmarks, **{n: int(i) for n, i in extra.items()}})
        out.__dict__.update(self._computed())  # cached properties, filled in (they are per instance)
        return out

    def _computed(self) -> dict:
        """What this instance computed or was given besides its fields: its cached properties, a
        template's coarse level and marker, its skull bases."""
        fields = {f.name for f in dataclasses.fields(self)}
        return {k: v for k, v in vars(self).items() if k not in fields}

    def landmark_positions(self, names: list[str] | tuple[str, ...] | None = None) -> np.ndarray:
        """Skin positions of landmarks, (K, 3) mm, in the order of ``names`` (default all)."""
        names = LANDMARK_NAMES if names is None else names
        return self.skin.vertices[[self.landmarks[n] for n in names]]


@functools.lru_cache(maxsize=2)
def _cached(key: str | None) -> Prototype:
    return Prototype(load_skin(), landmark_indices())


def load_prototype() -> Prototype:
    """The prototype head (cached per asset location)."""
    m = assets.mirror_dir()
    return _cached(None if m is None else str(m))


def _build_muscles() -> MuscleSet:
    from ..muscles.build import build_muscles  # on first use (LAZY)

    proto = load_prototype()
    skull = proto.skull
    return build_muscles(proto.skin.vertices, proto.skin.faces, proto.landmarks, skull.vertices, skull.faces)


def _muscle_cache_path():
    """``pooch.os_cache("anatoface")/muscles/muscles-<hash>.json``: the hash covers the muscle code,
    the muscle definitions, everything the prototype skull's cache key covers and the ray backend,
    so that any change rebuilds the layer."""
    from .skull import _cache_key as skull_key  # (LAZY) the skull is built on first use

    h = hashlib.sha256(skull_key("low").encode())
    for part in ("build.py", "types.py"):
        h.update(resources.files("anatoface.muscles").joinpath(part).read_bytes())
    h.update(resources.files("anatoface.prototype").joinpath("data/muscles.toml").read_bytes())
    h.update(resources.files("anatoface.prototype").joinpath("__init__.py").read_bytes())
    h.update(resources.files("anatoface.mesh").joinpath("ray.py").read_bytes())
    h.update(b"embree" if embree_available() else b"numpy")
    return assets.cache_dir() / "muscles" / f"muscles-{h.hexdigest()[:24]}.json"


@functools.lru_cache(maxsize=2)
def _muscles(mirror: str | None) -> MuscleSet:
    path = _muscle_cache_path()
    if path.is_file():
        try:
            return MuscleSet.from_dict(json.loads(path.read_text()))
        except (OSError, KeyError, TypeError, ValueError) as exc:  # a stale or broken cache file: rebuild
            log.warning("ignoring unreadable muscle cache %s: %s", path, exc)
    muscles = _build_muscles()
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(muscles.to_dict()))
    except OSError as exc:
        log.warning("could not write the muscle cache %s: %s", path, exc)
    return muscles


def load_prototype_muscles() -> MuscleSet:
    """The prototype muscle layer, built on the prototype skin and skull (cached in memory per asset
    location and on disk beside the skull's cache: building takes about a second).

    Returns
    -------
    MuscleSet
        30 muscles: 23 linear (11 pairs and procerus), 4 sheet (frontalis and
        platysma, left and right), 3 sphincter (orbicularis oris, orbicularis oculi
        left and right).

    Examples
    --------
    >>> ms = load_prototype_muscles()                 # doctest: +SKIP
    >>> len(ms), len(ms.of_kind("sphincter"))         # doctest: +SKIP
    (28, 3)
    """
    m = assets.mirror_dir()
    return _muscles(None if m is None else str(m))


__all__ = ["LANDMARK_NAMES", "MIRROR", "CoarseLevel", "Prototype", "Skin", "landmark_indices",
           "load_coarse", "load_prototype", "load_prototype_muscles", "load_skin"]
