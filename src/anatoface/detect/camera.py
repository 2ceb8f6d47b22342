"""Orthographic cameras looking at a scan: frames, projection, and the views to render.

A :class:`Camera` maps scan points (mm) to pixel coordinates ``(u, v)`` (``u`` to the
right, ``v`` down, pixel ``(i, j)`` covering ``[i, i+1) x [j, j+1)``) and a depth that
grows towards the viewer. Its rotation's rows are the image's right, up and
towards-the-viewer directions in scan coordinates (a right-handed frame).

Examples
--------
>>> cam = Camera(np.eye(3), np.zeros(3), 2.0, 100)
>>> uv, depth = cam.project(np.array([[10.0, 5.0, 3.0]]))
>>> uv.tolist(), depth.tolist()
([[70.0, 40.0]], [3.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class Camera:
    """An orthographic camera.

    Attributes
    ----------
    rotation : (3, 3) float64
        Rows: the image's right, up and towards-the-viewer unit vectors, in scan coordinates.
    center : (3,) float64
        Scan point (mm) at the image centre.
    pixels_per_mm : float
        Image scale.
    size : int
        Image width and height, pixels.
    """

    rotation: np.ndarray
    center: np.ndarray
    pixels_per_mm: float
    size: int

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise InputError(f"`rotation` should be a (3, 3) rotation matrix, got {r.round(3).tolist()}")
        c = np.asarray(self.center, dtype=np.float64)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise InputError(f"`center` should be a finite (3,) point, got {c.tolist()}")
        if not (np.isfinite(self.pixels_per_mm) and self.pixels_per_mm > 0):
            raise InputError(f"`pixels_per_mm` should be > 0, got {self.pixels_per_mm}")
        if int(self.size) < 16:
            raise InputError(f"`size` should be at least 16 pixels, got {self.size}")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", int(self.size))

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit vector from the scene towards the viewer."""
        return self.rotation[2]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates and depth of scan points.

        Parameters
        ----------
        points : (N, 3) float64, mm

        Returns
        -------
        uv : (N, 2) float64
            Pixel coordinates (``u`` right, ``v`` down).
        depth : (N,) float64, mm
            Distance along :attr:`forward` from the centre (larger is nearer).
        """
        q = (np.asarray(points, dtype=np.float64) - self.center) @ self.rotation.T
        half = self.size / 2.0
        uv = np.column_stack([half + self.pixels_per_mm * q[:, 0], half - self.pixels_per_mm * q[:, 1]])
        return uv, q[:, 2]


def frame(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation whose rows are right, up and forward, from a viewing direction and an up hint.

    Parameters
    ----------
    forward : (3,) float
        Direction from the face towards the viewer (need not be unit).
    up : (3,) float
        Up hint, not parallel to ``forward``.

    Returns
    -------
    (3, 3) float64

    Raises
    ------
    InputError
        ``forward`` is zero or ``up`` is parallel to it.

    Examples
    --------
    >>> frame(np.array([0, 0, 2.0]), np.array([0, 1.0, 0])).tolist()
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    f = np.asarray(forward, dtype=np.float64)
    n = np.linalg.norm(f)
    if not n > 1e-12:
        raise InputError("`forward` should be a non-zero vector")
    f = f / n
    u = np.asarray(up, dtype=np.float64) - f * float(np.dot(up, f))
    m = np.linalg.norm(u)
    if not m > 1e-9:
        raise InputError("`up` should not be parallel to `forward`")
    u = u / m
    return np.stack([np.cross(u, f), u, f])


def turn(rotation: np.ndarray, yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """A camera frame turned about its own up (yaw), right (pitch) and forward (roll) axes.

    Parameters
    ----------
    rotation : (3, 3) float64
        Rows right, up, forward.
    yaw_deg, pitch_deg, roll_deg : float
        Angles, degrees (positive yaw moves the camera towards the frame's right).

    Returns
    -------
    (3, 3) float64
    """
    def rot(axis: int, deg: float) -> np.ndarray:
        a = np.radians(deg)
        c, s = np.cos(a), np.sin(a)
        i, j = [k for k in range(3) if k != axis]
        m = np.eye(3)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    # rows of the new frame expressed in the old frame's coordinates, then in scan coordinates
    local = rot(1, yaw_deg) @ rot(0, -pitch_deg) @ rot(2, roll_deg)
    return local.T @ rotation


def fit_camera(rotation: np.ndarray, points: np.ndarray, size: int, *, fill: float = 0.9,
               center: np.ndarray | None = None) -> Camera:
    """A camera with ``rotation`` that frames ``points`` (their projected extent fills ``fill`` of the image).

    Parameters
    ----------
    rotation : (3, 3) float64
    points : (N, 3) float64, mm
    size : int
        Image size, pixels.
    fill : float
        Share of the image the points' larger projected extent covers.
    center : (3,) float64, optional
        Image centre; by default the centre of the points' projected bounding box.

    Returns
    -------
    Camera
    """
    q = np.asarray(points, dtype=np.float64) @ rotation.T
    lo, hi = q.min(axis=0), q.max(axis=0)
    if center is None:
        mid = (lo + hi) / 2.0
        center = rotation.T @ mid
        extent = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    else:
        c = rotation @ np.asarray(center, dtype=np.float64)
        extent = 2.0 * float(max(np.abs(q[:, :2] - c[:2]).max(), 1e-9))
    return Camera(rotation, center, fill * size / max(extent, 1e-9), size)
