"""Landmarks from the scan's own image: render, detect in 2D, lift to the surface, fuse, name.

:func:`detect_landmarks` renders the scan (its texture, its vertex colours, or shaded
geometry) in a search over viewing directions until mediapipe's face mesh finds a face,
derives the face's frame from the points lifted in that view, renders a few views around
it, lifts and fuses the points, checks that they form a face, moves the inner eye corners and
the nose tip onto the surface features their definitions name (:mod:`anatoface.detect.refine`), and
maps them to the prototype's 23 landmarks, to iBUG-68 and to eyelid/lip/brow contours.
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass, field, fields
from typing import Literal

import numpy as np

from ..align import umeyama
from ..errors import DetectionError, InputError
from ..mesh import face_areas, face_normals
from ..prototype import load_prototype
from ..prototype.landmarks import LANDMARK_NAMES
from .camera import Camera, fit_camera, frame, turn
from .fuse import fuse_views
from .landmarker import _solutions, face_mesh_points
from .lift import Lifted, lift_points
from .mapping import gather, mediapipe_map
from .profile import MIDLINE_POINTS, profile_landmarks
from .raster import rasterize
from .refine import crease_end, refine_to_pit, refine_to_tip
from .shade import DEPTH_NOISE_MM, HOLE_MM, hole_depth, shade, shading_normals

log = logging.getLogger(__name__)

Source = Literal["texture", "colors", "shading"]

#: mediapipe points that fix the face frame: eye corners (subject's right, left) and mouth corners
_EYES = (33, 133, 362, 263)
_MOUTH = (61, 291)
_NOSE_TIP = 4
#: the 468 face-mesh points (the last 10 are irises)
_FACE = slice(0, 468)
#: prototype landmarks whose positions test that the detected points form a face (stable, well defined)
_SHAPE_NAMES = ("exocanthion_R", "exocanthion_L", "endocanthion_R", "endocanthion_L", "pronasale", "subnasale",
                "cheilion_R", "cheilion_L", "labiale_superius", "labiale_inferius", "nasion", "gnathion")
#: landmarks whose detected points place the prototype's frame on the scan (eye and mouth corners, lips, nose
#: tip: features the face mesh marks as such, unlike the bony or extremal midline points)
_FRAME_NAMES = ("exocanthion_R", "exocanthion_L", "endocanthion_R", "endocanthion_L", "cheilion_R", "cheilion_L",
                "labiale_superius", "labiale_inferius", "pronasale")
#: iBUG-68 points that are profile landmarks by their written definitions (:mod:`anatoface.prototype.ibug68`):
#: 27 the top of the nasal bridge between the eyes (the nasion, the bridge's deepest point) and 33 the subnasale;
#: 28 and 29 divide the bridge between 27 and 30 (the nose tip, mediapipe's point 4) in thirds
_IBUG_ON_PROFILE = {27: "nasion", 33: "subnasale"}
#: the profile landmarks that replace the face mesh's stand-ins: those of the nose's root and base. The chin's
#: (sublabiale, pogonion) are extrema of a rounded curve whose place along it is ill-defined, and no manual point
#: tests them; placed on the profile they moved the fitted lower lip away from its manual points
#: (``benchmarks/results_real.md``), so they keep mediapipe's points 18 and 199. The nose tip keeps mediapipe's
#: point 4 too (on a coarse scan the profile's most prominent point is no closer to the manual tip, the profile's
#: plane running a little off the tip; ``benchmarks/results_real.md``), moved to the most prominent
#: surface point within ``DetectParams.tip_mm`` of it, seen from the face's front (a search over the surface, not
#: along the profile's line; :func:`_refine`)
_PROFILE_USED = ("nasion", "glabella", "subnasale")
#: face-mesh points moved to the surface's pit near them (:func:`anatoface.detect.refine.refine_to_pit`): the inner
#: eye corners (133, 362: endocanthion, iBUG 39/42), whose definition (where the lids meet, in the medial canthus)
#: is a pit of the surface. The outer eye corners (33, 263) and the mouth corners (61, 291) are left out: the pit
#: near them is not their definition's point, and on shaded renders the fit from detected landmarks is worse with
#: them (ADR 021, ``benchmarks/results_detect.md``); the mouth corners follow the lip line instead
PITS = (133, 362)
#: face-mesh mouth corners (61: cheilion_R, iBUG 48; 291: cheilion_L, iBUG 54) moved to the lateral end of the lip
#: line (:func:`anatoface.detect.refine.crease_end`), and the side each is followed to in the face's frame (whose
#: right axis points to the subject's left)
CREASE_ENDS = {61: -1, 291: 1}


@dataclass(frozen=True)
class DetectParams:
    """Parameters of :func:`detect_landmarks`.

    Attributes
    ----------
    image_size : int
        Width and height of the fused views, pixels.
    search_size : int
        Width and height of the views searched for a face, pixels.
    yaw_deg, pitch_deg : float
        Turn of the side and up/down views around the face direction, degrees.
    views : {1, 3, 5}
        Views fused: frontal; plus left/right; plus up/down.
    face_fill : float
        Share of the image the face spans in the fused views.
    max_grazing_deg : float
        A view whose line of sight meets the surface at more than this angle from its normal is
        dropped for that point, degrees.
    inlier_mm : float
        Views farther than this from the median of a point are dropped (hidden or mislocated), mm.
    min_detector_score : float
        The 2D face detector's minimum score, in (0, 1).
    max_shape_rms_mm : float
        The detected eye, nose and mouth points must match the prototype's after a similarity
        within this RMS (at the prototype's scale), mm; else the "face" is rejected.
    max_search_views : int
        Most views (directions x four rolls) searched for a face before giving up.
    profile : bool
        Place the nasion, glabella and subnasale and iBUG 27-29 and 33 on the scan's midsagittal
        profile by their definitions (:mod:`anatoface.detect.profile`, :data:`_PROFILE_USED`) instead
        of at the face mesh's stand-in points. The other midline landmarks (pronasale, sublabiale,
        pogonion) keep the face mesh's points, the nose tip refined by ``tip_mm``.
    min_nose_mm : float
        The nose tip must lie this far in front of the eye corners, seen from the view it was found
        in, mm; else the "face" is rejected (the inside of an open face scan, seen from behind,
        looks like a face: the hollow-face illusion).
    refine_mm : float
        Move the inner eye corners (endocanthion, :data:`PITS`) to the surface point lying deepest below
        its surroundings within this radius of the detected point, seen from the face's front, mm
        (:func:`anatoface.detect.refine.refine_to_pit`); 0 for none.
    tip_mm : float
        Move the nose tip (pronasale, iBUG 30) to the surface point standing farthest towards the face's
        front within this radius of the detected point, mm (:func:`anatoface.detect.refine.refine_to_tip`);
        0 for none.
    crease_mm : float
        Move the mouth corners (cheilion, :data:`CREASE_ENDS`) to the lateral end of the lip line, followed
        from the detected point at most this far, mm (:func:`anatoface.detect.refine.crease_end`); 0 for none.
    """

    image_size: int = field(default=320, metadata={"help": "render size of the fused views, pixels",
                                                   "range": (128, 2048)})
    search_size: int = field(default=256, metadata={"help": "render size of the search views, pixels",
                                                    "range": (128, 2048)})
    yaw_deg: float = field(default=20.0, metadata={"help": "side-view turn, degrees", "range": (0.0, 60.0)})
    pitch_deg: float = field(default=12.0, metadata={"help": "up/down-view turn, degrees", "range": (0.0, 45.0)})
    views: int = field(default=5, metadata={"help": "views fused (1, 3 or 5)", "range": (1, 5)})
    face_fill: float = field(default=0.6, metadata={"help": "share of the image the face spans", "range": (0.2, 1.0)})
    max_grazing_deg: float = field(default=70.0, metadata={"help": "drop views beyond this angle", "range": (10.0, 89.0)})
    inlier_mm: float = field(default=3.0, metadata={"help": "view agreement radius, mm", "range": (0.1, 50.0)})
    min_detector_score: float = field(default=0.5, metadata={"help": "2D face detector score", "range": (0.05, 0.99)})
    max_shape_rms_mm: float = field(default=7.0, metadata={"help": "face-shape check RMS, mm", "range": (0.5, 50.0)})
    max_search_views: int = field(default=24, metadata={"help": "most views searched for a face",
                                                        "range": (1, 200)})
    min_nose_mm: float = field(default=5.0, metadata={"help": "nose tip in front of the eye corners, mm",
                                                      "range": (0.0, 40.0)})
    profile: bool = field(default=True, metadata={"help": "midline landmarks by their definitions on the profile",
                                                  "range": (0, 1)})
    refine_mm: float = field(default=3.0, metadata={"help": "inner eye corners to the surface's pit within, mm",
                                                     "range": (0.0, 10.0)})
    tip_mm: float = field(default=2.5, metadata={"help": "nose tip to the most prominent point within, mm",
                                                  "range": (0.0, 10.0)})
    crease_mm: float = field(default=8.0, metadata={"help": "mouth corners along the lip line at most, mm",
                                                     "range": (0.0, 20.0)})

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = f.metadata["range"]
            val = getattr(self, f.name)
            if not (isinstance(val, (int, float)) and np.isfinite(val) and lo <= val <= hi):
                raise InputError(f"DetectParams.{f.name} should be in [{lo}, {hi}], got {val!r}")
        if self.views not in (1, 3, 5):
            raise InputError(f"DetectParams.views should be 1, 3 or 5, got {self.views!r}")


@dataclass(frozen=True)
class Detection:
    """Landmarks detected on a scan.

    Attributes
    ----------
    names : tuple of str
        Prototype landmark names found (a subset of the 23, in their order).
    points : (N, 3) float64, mm
        Their positions on the scan surface.
    confidence : (N,) float64 in [0, 1]
        Per landmark: view agreement times how closely the detector's point matches the definition.
    ibug68 : (68, 3) float64, mm
        iBUG-68 points (NaN where not seen); 17-26 are eyebrow hair, not skin.
    ibug68_confidence : (68,) float64
    contours : dict of str to (K, 3) float64
        Ordered points along ``eyelid_R/L``, ``lips_outer/inner``, ``brow_{R,L}_{lower,upper}``
        (NaN where not seen).
    mediapipe : (478, 3) float64, mm
        All fused face-mesh points.
    source : {'texture', 'colors', 'shading'}
        What the renders showed.
    forward : (3,) float64
        Unit direction the face looks towards, scan coordinates.
    rotation : (3, 3) float64
        The face's frame in scan coordinates (columns: towards the subject's left, up, forward),
        i.e. the rotation from the prototype's frame to the scan's.
    views : int
        Views fused.
    seconds : float
        Wall time of the detection.
    reason : str or None
        Why the renders did not show the scan's texture or colours (black or unreadable), if so.
    """

    names: tuple[str, ...]
    points: np.ndarray
    confidence: np.ndarray
    ibug68: np.ndarray
    ibug68_confidence: np.ndarray
    contours: dict[str, np.ndarray]
    mediapipe: np.ndarray
    source: Source
    forward: np.ndarray
    rotation: np.ndarray
    views: int
    seconds: float
    reason: str | None = None

    def landmarks(self, *, min_confidence: float = 0.0) -> dict[str, np.ndarray]:
        """The prototype landmarks as a name → (3,) dict, those at or above ``min_confidence``."""
        return {n: p.copy() for n, p, c in zip(self.names, self.points, self.confidence, strict=True)
                if c >= min_confidence}


def _blank(image: np.ndarray) -> bool:
    """Whether an image carries no picture (black, or one flat colour)."""
    small = image[:: max(1, image.shape[0] // 256), :: max(1, image.shape[1] // 256), :3].astype(np.float64)
    return bool(small.max() < 8.0 or small.std() < 2.0)


def _colour_source(n_vertices: int, n_faces: int, corner_uv, texture, colors) -> tuple[Source, np.ndarray | None,
                                                                                         np.ndarray | None,
                                                                                         np.ndarray | None, str | None]:
    reason = None
    if texture is not None:
        tex = np.asarray(texture)
        if tex.ndim != 3 or tex.shape[2] not in (3, 4) or tex.dtype != np.uint8 or min(tex.shape[:2]) < 2:
            raise InputError(f"`texture` should be an (H, W, 3|4) uint8 image, got shape {tex.shape} {tex.dtype}")
        if corner_uv is None:
            reason = "the scan has a texture but no texture coordinates; rendered its shaded geometry"
        elif _blank(tex):
            reason = "the scan's texture is black or blank; rendered its shaded geometry"
        else:
            return "texture", corner_uv, tex, None, None
    if colors is not None:
        c = np.asarray(colors, dtype=np.float64)
        if c.shape != (n_vertices, 3):
            raise InputError(f"`colors` should have shape ({n_vertices}, 3), shape is {c.shape}")
        c = np.nan_to_num(c)
        if c.max() > 1.0 + 1e-9:
            c = c / 255.0
        if _blank(255.0 * c[None]):
            reason = reason or "the scan's vertex colours are black or uniform; rendered its shaded geometry"
        else:
            return "colors", None, None, c, reason
    return "shading", None, None, None, reason


def _corner_uv(uv, faces: np.ndarray, n_vertices: int) -> np.ndarray | None:
    if uv is None:
        return None
    a = np.asarray(uv, dtype=np.float64)
    if a.shape == (len(faces), 3, 2):
        return a
    if a.shape == (n_vertices, 2):
        return a[faces]
    raise InputError(f"`uv` should have shape ({n_vertices}, 2) or ({len(faces)}, 3, 2), shape is {a.shape}")


def _search_frames(vertices: np.ndarray, faces: np.ndarray, forward, up) -> list[np.ndarray]:
    """Camera frames to look for a face in: the given direction, else the scan's and its principal axes."""
    if forward is not None:
        fw = np.asarray(forward, dtype=np.float64)
        ups = [np.asarray(up, dtype=np.float64)] if up is not None else []
        cands = [fw]
    else:
        c = vertices - vertices.mean(axis=0)
        axes = np.linalg.svd(c[:: max(1, len(c) // 5000)], full_matrices=False)[2]
        mean_n = (face_normals(vertices, faces) * face_areas(vertices, faces)[:, None]).sum(axis=0)
        cands = [np.array([0.0, 0, 1])]  # most scanners write +z towards the camera, +y up
        for a in list(axes) + list(np.eye(3)):
            cands += [a, -a]
        # an open face scan's area-weighted normal points out of the face
        if np.linalg.norm(mean_n) > 1e-9:
            m = mean_n / np.linalg.norm(mean_n)
            cands.sort(key=lambda d: -float(np.dot(d, m)) if abs(np.dot(d, m)) > 0.5 else 0.0)
        ups = []
    out: list[np.ndarray] = []
    for fw in cands:
        fw = fw / np.linalg.norm(fw)
        if any(np.dot(fw, r[2]) > 0.9 for r in out[::4]):
            continue
        hints = ups + [np.array([0.0, 1, 0]), np.array([0.0, 0, 1]), np.array([1.0, 0, 0])]
        hint = next(h for h in hints if abs(np.dot(h / np.linalg.norm(h), fw)) < 0.9)
        r0 = frame(fw, hint)
        out += [turn(r0, 0.0, 0.0, roll) for roll in (0.0, 90.0, 180.0, 270.0)]
    return out


def _face_frame(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame (rows right, up, forward) of a face from its lifted mediapipe points, and its centre."""
    eyes_r, eyes_l = p[[_EYES[0], _EYES[1]]].mean(axis=0), p[[_EYES[2], _EYES[3]]].mean(axis=0)
    mouth = p[list(_MOUTH)].mean(axis=0)
    right = eyes_l - eyes_r                 # towards the subject's left = the viewer's right
    up = (eyes_r + eyes_l) / 2 - mouth
    fw = np.cross(right, up)
    return frame(fw, up), np.nanmean(p[_FACE], axis=0)


class _Scene:
    """The scan and what to paint it with, rendered through any camera."""

    def __init__(self, vertices, faces, corner_uv, texture, colors, size: int):
        if texture is not None and max(texture.shape[:2]) > 2 * size:
            # renders never show more than about `size` texels across the face: sample a smaller copy
            from PIL import Image

            k = 2 * size / max(texture.shape[:2])
            im = Image.fromarray(np.ascontiguousarray(texture[..., :3]))
            texture = np.asarray(im.resize((max(2, round(im.width * k)), max(2, round(im.height * k))),
                                           Image.Resampling.BOX))
        self.v, self.f, self.uv, self.tex, self.col = vertices, faces, corner_uv, texture, colors
        self.renders = 0
        # shaded geometry of a dense mesh (a raw range scan): smoothed normals, a cavity term that averages over
        # the depth noise, holes painted over (ADR 029); a coarse mesh is shaded as before (flat, raw depth)
        self.normals = shading_normals(vertices, faces) if texture is None and colors is None else None
        dense = self.normals is not None
        self.hole_mm, self.depth_noise_mm = (HOLE_MM, DEPTH_NOISE_MM) if dense else (0.0, 0.0)

    def look(self, cam: Camera, max_faces: int, score: float):
        buf = rasterize(self.v, self.f, cam)
        img = shade(buf, self.v, self.f, corner_uv=self.uv, texture=self.tex, colors=self.col, normals=self.normals,
                    hole_mm=self.hole_mm, depth_noise_mm=self.depth_noise_mm)
        self.renders += 1
        return buf, face_mesh_points(img, max_faces=max_faces, min_confidence=score)


#: view cosine given to a point lifted onto a hole's interpolated surface (:func:`_lift`): it counts as a
#: moderately oblique view when the views are fused (not observed, but where the surface around it says)
_HOLE_COSINE = 0.5


def _lift(uv: np.ndarray, buf, scene: _Scene) -> Lifted:
    """:func:`lift_points`, and on a range scan (``scene.hole_mm > 0``) the points that fall in a hole placed on
    the depth interpolated across it (:func:`anatoface.detect.shade.hole_depth`): a mouth corner in a dropout
    is where the surface around it says, not missing (which rejected the whole face)."""
    li = lift_points(uv, buf, scene.v, scene.f)
    if scene.hole_mm <= 0:
        return li
    cam = buf.camera
    miss = ~np.isfinite(li.points).all(axis=1) & np.isfinite(uv).all(axis=1)
    px = np.floor(np.where(miss[:, None], uv, -1.0)).astype(np.int64)
    miss &= (px >= 0).all(axis=1) & (px < cam.size).all(axis=1)
    if not miss.any():
        return li
    d = hole_depth(buf, scene.hole_mm)[px[miss, 1], px[miss, 0]]
    ok = np.isfinite(d)
    if not ok.any():
        return li
    idx = np.nonzero(miss)[0][ok]
    half = cam.size / 2.0
    q = np.column_stack([(uv[idx, 0] - half) / cam.pixels_per_mm, (half - uv[idx, 1]) / cam.pixels_per_mm, d[ok]])
    points, cosine = li.points.copy(), li.cosine.copy()
    points[idx] = cam.center + q @ cam.rotation
    cosine[idx] = _HOLE_COSINE
    return Lifted(points, li.face, li.bary, cosine, li.inside)


@functools.lru_cache(maxsize=2)
def _prototype_points(names: tuple[str, ...]) -> np.ndarray:
    """(len(names), 3) positions of the landmarks ``names`` on the prototype skin, mm (:data:`_FRAME_NAMES`,
    :data:`_SHAPE_NAMES`)."""
    return load_prototype().landmark_positions(names)


def _on_profile(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, confidence: np.ndarray,
                named: np.ndarray, named_conf: np.ndarray, ib: np.ndarray, ibc: np.ndarray) -> None:
    """Move the midline landmarks and the iBUG bridge and subnasale onto the scan's profile, in place.

    ``points``/``confidence``: the fused face-mesh points; ``named``/``named_conf``: the 23 landmarks
    (:data:`LANDMARK_NAMES` order); ``ib``/``ibc``: iBUG-68. The prototype's frame is placed on the scan by
    the similarity of :data:`_FRAME_NAMES`; a landmark gets the definition's agreement (1) times the
    mean view agreement of the midline points the profile is drawn through
    (:func:`anatoface.detect.profile.profile_landmarks`).
    """
    idx = {n: i for i, n in enumerate(LANDMARK_NAMES)}
    src = _prototype_points(_FRAME_NAMES)
    dst = named[[idx[n] for n in _FRAME_NAMES]]
    ok = np.isfinite(dst).all(axis=1)
    if ok.sum() < 4:
        return
    t = umeyama(src[ok], dst[ok])
    axes = t.rotation.T
    mid = points[list(MIDLINE_POINTS)]
    guess = {n: named[idx[n]].copy() for n in ("endocanthion_R", "endocanthion_L", "pronasale", "labiale_superius",
                                        "labiale_inferius")}
    try:
        prof = profile_landmarks(vertices, faces, axes=axes, scale=t.scale, midline=mid, guess=guess)
    except InputError:
        return
    seen = np.isfinite(mid).all(axis=1)
    conf = float(confidence[list(MIDLINE_POINTS)][seen].mean())
    for n in _PROFILE_USED:
        if n in prof.points:
            named[idx[n]], named_conf[idx[n]] = prof.points[n], conf
    for k, n in _IBUG_ON_PROFILE.items():
        if n in prof.points:
            ib[k], ibc[k] = prof.points[n], conf
    if "nasion" in prof.points and np.isfinite(ib[30]).all():
        # 28 and 29 at the thirds of the bridge's height from 27 down to 30
        top, tip = (prof.points["nasion"] - prof.origin) @ axes[1], (ib[30] - prof.origin) @ axes[1]
        for k, fr in ((28, 1.0 / 3.0), (29, 2.0 / 3.0)):
            p = prof.at_height(float(top + fr * (tip - top)))
            if np.isfinite(p).all():
                ib[k], ibc[k] = p, conf


def _refine(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, which: tuple[int, ...],
            radius_mm: float, tip_mm: float, crease_mm: float, depth_noise_mm: float = 0.0) -> None:
    """Move fused face-mesh points onto the features their definitions name, seen from the face's front, in place.

    ``which`` to the surface's pit within ``radius_mm``, the nose tip (point 4) to the most prominent point within
    ``tip_mm``, the mouth corners (:data:`CREASE_ENDS`) to the lateral end of the lip line within ``crease_mm``
    (0: not moved); ``depth_noise_mm``: the cavity's averaging of a range scan's depth noise (the scene's).
    """
    if not np.isfinite(points[list(_EYES + _MOUTH)]).all():
        return
    rot = _face_frame(points)[0]
    for k in which:
        if np.isfinite(points[k]).all():
            points[k] = refine_to_pit(vertices, faces, points[k], rot, radius_mm=radius_mm,
                                       depth_noise_mm=depth_noise_mm)
    if tip_mm > 0 and np.isfinite(points[_NOSE_TIP]).all():
        points[_NOSE_TIP] = refine_to_tip(vertices, faces, points[_NOSE_TIP], rot, radius_mm=tip_mm)
    if crease_mm > 0:
        for k, side in CREASE_ENDS.items():
            if np.isfinite(points[k]).all():
                points[k] = crease_end(vertices, faces, points[k], rot, side, reach_mm=crease_mm,
                                       depth_noise_mm=depth_noise_mm)


def _reject(points: np.ndarray, forward: np.ndarray, params: DetectParams) -> str | None:
    """Why lifted face-mesh points do not form a face (``None`` when they do).

    A face's eyes and mouth lie on the surface, its nose tip stands in front of its eye corners
    (seen from the view it was found in), and its eye, nose and mouth points match the
    prototype's after a similarity.
    """
    key = list(_EYES + _MOUTH) + [_NOSE_TIP]
    if not np.isfinite(points[key]).all():
        return "its eyes, nose or mouth do not lie on the scan"
    nose = float((points[_NOSE_TIP] - points[list(_EYES)].mean(axis=0)) @ forward)
    if nose < params.min_nose_mm:
        return f"its nose tip is {nose:.0f} mm in front of its eyes (< {params.min_nose_mm:g} mm: not a face's relief)"
    m = mediapipe_map()
    src = _prototype_points(_SHAPE_NAMES)
    dst, _ = gather(points, np.ones(len(points)), [m.prototype[n] for n in _SHAPE_NAMES])
    ok = np.isfinite(dst).all(axis=1)
    if ok.sum() < 6:
        return f"only {int(ok.sum())} of its {len(_SHAPE_NAMES)} eye, nose and mouth points lie on the scan"
    t = umeyama(src[ok], dst[ok])
    rms = float(np.sqrt(((t.apply(src[ok]) - dst[ok]) ** 2).sum(axis=1).mean())) / t.scale
    if not (0.5 < t.scale < 2.0) or rms > params.max_shape_rms_mm:
        return (f"its points do not have a face's layout on the surface (scale {t.scale:.2f} of the prototype's, "
                f"shape RMS {rms:.1f} mm > {params.max_shape_rms_mm:g} mm)")
    return None


def detect_landmarks(vertices: np.ndarray, faces: np.ndarray, *, uv: np.ndarray | None = None,
                     texture: np.ndarray | None = None, colors: np.ndarray | None = None,
                     forward: np.ndarray | None = None, up: np.ndarray | None = None,
                     params: DetectParams = DetectParams()) -> Detection:
    """Detect face landmarks on a scan from renders of its texture, colours or shaded geometry.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64
        Triangles (a point cloud cannot be rendered).
    uv : (V, 2) or (F, 3, 2) float64, optional
        Texture coordinates per vertex or per face corner (OBJ convention, ``v`` up).
    texture : (H, W, 3|4) uint8, optional
        Texture image.
    colors : (V, 3) float, optional
        Vertex colours in [0, 1] (or [0, 255]); used when there is no usable texture.
    forward, up : (3,) float, optional
        Direction the face looks towards and its up direction, if known (e.g. from the
        pose search); otherwise the scan's axes and principal axes are tried, each at four rolls.
    params : DetectParams

    Returns
    -------
    Detection

    Raises
    ------
    DetectionError
        ``NO_FACE`` (no view shows a face, or what was found does not have a face's layout),
        ``MULTIPLE_FACES`` (a view shows two), ``DETECTOR_UNAVAILABLE`` (the extra is not installed).
    InputError
        Bad arrays.

    References
    ----------
    Kartynnik et al., "Real-time Facial Surface Geometry from Monocular Video on Mobile GPUs",
    CVPR Workshops 2019, arXiv:1907.06724.
    """
    t0 = time.perf_counter()
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.isfinite(v).all():
        raise InputError(f"`vertices` should be finite with shape (V, 3), V >= 3; shape is {v.shape}")
    if faces is None:
        raise InputError("landmark detection renders the scan's surface: it needs faces (got a point cloud)")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or not len(f) or f.min() < 0 or f.max() >= len(v):
        raise InputError(f"`faces` should be (F, 3) indices into {len(v)} vertices, F >= 1; shape is {f.shape}")
    f = f.astype(np.int64)
    source, cuv, tex, col, reason = _colour_source(len(v), len(f), _corner_uv(uv, f, len(v)), texture, colors)
    if reason:
        log.warning("%s", reason)
    _solutions()  # DETECTOR_UNAVAILABLE before any rendering
    scene = _Scene(v, f, cuv, tex, col, params.image_size)

    # 1. search: the first view (direction x roll) that shows one face
    first = None
    rejected: list[str] = []
    for rot in _search_frames(v, f, forward, up)[: params.max_search_views]:
        cam = fit_camera(rot, v, params.search_size, fill=0.95)
        buf, faces2d = scene.look(cam, 2, params.min_detector_score)
        good = []
        for uv2d in faces2d:
            li = _lift(uv2d, buf, scene)
            why = _reject(li.points, cam.forward, params)
            if why is None:
                good.append(li)
            else:
                rejected.append(why)
        if len(good) > 1:
            raise DetectionError("two faces were found in one view of the scan; crop it to one face", "MULTIPLE_FACES")
        if good:
            first = good[0]
            break
    if first is None:
        why = f"; {len(rejected)} candidate(s) rejected, the last because {rejected[-1]}" if rejected else ""
        raise DetectionError(f"no face was found in {scene.renders} renders of the scan ({source}) from its "
                             f"axes and principal axes{why}", "NO_FACE")

    # 2. views around the face's own frame, zoomed on it
    rot0, centre = _face_frame(first.points)
    turns = [(0.0, 0.0), (params.yaw_deg, 0.0), (-params.yaw_deg, 0.0), (0.0, params.pitch_deg),
             (0.0, -params.pitch_deg)][: params.views]
    face_pts = first.points[_FACE][np.isfinite(first.points[_FACE]).all(axis=1)]
    lifted, cos = [], []
    for yaw, pitch in turns:
        rot = turn(rot0, yaw, pitch)
        cam = fit_camera(rot, face_pts, params.image_size, fill=params.face_fill, center=centre)
        # the search's graph (two faces): its first face is the one a one-face graph finds, the best-scoring
        # detection, and one graph loads its models once per process instead of twice
        buf, faces2d = scene.look(cam, 2, params.min_detector_score)
        if not faces2d:
            continue
        li = _lift(faces2d[0], buf, scene)
        lifted.append(li.points)
        cos.append(li.cosine)
    if not lifted:
        lifted, cos = [first.points], [first.cosine]
    fused = fuse_views(np.stack(lifted), np.stack(cos), min_cosine=float(np.cos(np.radians(params.max_grazing_deg))),
                       inlier_mm=params.inlier_mm)
    why = _reject(fused.points, rot0[2], params)
    if why is not None:
        raise DetectionError(f"the face found does not hold up over {len(lifted)} views: {why}", "NO_FACE")

    _refine(v, f, fused.points, PITS if params.refine_mm > 0 else (), params.refine_mm, params.tip_mm,
            params.crease_mm, scene.depth_noise_mm)

    # 3. names
    m = mediapipe_map()
    pts, conf = gather(fused.points, fused.confidence, [m.prototype[n] for n in LANDMARK_NAMES])
    conf = conf * np.array([m.agreement[n] for n in LANDMARK_NAMES])
    ib, ibc = gather(fused.points, fused.confidence, m.ibug68)
    if params.profile:
        _on_profile(v, f, fused.points, fused.confidence, pts, conf, ib, ibc)
    keep = np.isfinite(pts).all(axis=1) & (conf > 0)
    contours = {k: fused.points[list(idx)].copy() for k, idx in m.contours.items()}
    return Detection(
        names=tuple(n for n, k in zip(LANDMARK_NAMES, keep, strict=True) if k),
        points=pts[keep], confidence=conf[keep], ibug68=ib, ibug68_confidence=ibc, contours=contours,
        mediapipe=fused.points, source=source, forward=rot0[2].copy(), rotation=rot0.T.copy(), views=len(lifted),
        seconds=time.perf_counter() - t0, reason=reason)
