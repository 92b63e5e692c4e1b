"""Sensor geometry shared by the renderer and the onboard code.

Conventions (tested in ``tests/test_geometry.py``):

* Terrain frame: x east, y north, z up, metres, origin at the terrain centre.
* Sensor frame (the OpenCV convention): +z along the boresight, +x toward
  increasing image column, +y toward increasing image row (image "down").
* A pose is a 4×4 world-from-sensor matrix: ``p_world = pose @ [p_sensor, 1]``.
* Images are ``(rows, cols)``; pixel ``(r, c)`` has its centre at
  ``(c + 0.5, r + 0.5)`` in pixel coordinates. Pixels are square and the field
  of view is measured across the columns (the image width).
* A nadir sensor with zero yaw sees north at the top of the image and east to
  the right, like a map: sensor +x = east, sensor +y = south, +z = down.
* Mitsuba's camera looks along its local +z with local +x to the image *left*
  and local +y *up*; :func:`mitsuba_to_world` converts a pose to it.

This module is pure numpy; it never imports Mitsuba, so onboard code may use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Sun",
    "focal_length_px",
    "pixel_directions",
    "rays_world",
    "nadir_pose",
    "rotation_matrix",
    "mitsuba_to_world",
    "project_points",
    "sun_azimuth_in_image",
]


@dataclass(frozen=True)
class Sun:
    """The sun as seen from the terrain.

    Parameters
    ----------
    elevation_deg : float
        Angle above the local horizon, degrees, in (0, 90].
    azimuth_deg : float
        Clockwise from terrain north (+y) toward east (+x), degrees.
    """

    elevation_deg: float = 30.0
    azimuth_deg: float = 135.0

    def __post_init__(self):
        if not (0.0 < self.elevation_deg <= 90.0):
            raise ValueError(
                f"sun elevation_deg = {self.elevation_deg!r}: expected a number in (0, 90]"
            )

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from the ground toward the sun, terrain frame, shape (3,)."""
        el = np.radians(self.elevation_deg)
        az = np.radians(self.azimuth_deg)
        return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])

    @classmethod
    def from_direction(cls, d) -> Sun:
        d = np.asarray(d, dtype=float)
        d = d / np.linalg.norm(d)
        el = np.degrees(np.arcsin(np.clip(d[2], -1, 1)))
        az = np.degrees(np.arctan2(d[0], d[1])) % 360.0
        return cls(float(el), float(az))

    def to_dict(self) -> dict:
        return {
            "elevation_deg": self.elevation_deg,
            "azimuth_deg": self.azimuth_deg,
            "direction": self.direction.tolist(),
        }


def focal_length_px(width: int, fov_deg: float) -> float:
    """Pinhole focal length in pixels for a horizontal field of view."""
    return 0.5 * width / np.tan(0.5 * np.radians(fov_deg))


def pixel_directions(shape: tuple[int, int], fov_deg: float) -> np.ndarray:
    """Unit ray directions of every pixel centre, sensor frame.

    Parameters
    ----------
    shape : (rows, cols)
    fov_deg : float
        Full field of view across the columns, degrees.

    Returns
    -------
    ndarray, shape (rows, cols, 3), float64
    """
    rows, cols = shape
    f = focal_length_px(cols, fov_deg)
    u = (np.arange(cols) + 0.5 - 0.5 * cols) / f
    v = (np.arange(rows) + 0.5 - 0.5 * rows) / f
    uu, vv = np.meshgrid(u, v)
    d = np.stack([uu, vv, np.ones_like(uu)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def rays_world(pose: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and world directions (..., 3) of sensor-frame ``directions``."""
    pose = np.asarray(pose, dtype=float)
    return pose[:3, 3].copy(), directions @ pose[:3, :3].T


def rotation_matrix(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, angles in radians."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


#: Sensor axes of a nadir sensor with zero yaw, as columns in the terrain frame:
#: +x east, +y south, +z down.
NADIR = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def nadir_pose(position, *, yaw: float = 0.0, tilt: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """World-from-sensor pose of a downward-looking sensor.

    Parameters
    ----------
    position : (3,) metres, terrain frame.
    yaw : float
        Rotation about the vertical, radians, counter-clockwise seen from above.
    tilt : (about_x, about_y)
        Off-nadir tilt of the boresight, radians: a rotation about the terrain
        x axis then the y axis (small attitude errors).
    """
    r = rotation_matrix(tilt[0], tilt[1], yaw) @ NADIR
    pose = np.eye(4)
    pose[:3, :3] = r
    pose[:3, 3] = np.asarray(position, dtype=float)
    return pose


#: Our sensor frame (x right, y down) expressed in Mitsuba's camera frame (x left, y up).
_TO_MITSUBA = np.diag([-1.0, -1.0, 1.0, 1.0])


def mitsuba_to_world(pose: np.ndarray) -> np.ndarray:
    """Mitsuba ``to_world`` matrix of a camera with world-from-sensor ``pose``."""
    return np.asarray(pose, dtype=float) @ _TO_MITSUBA


def project_points(pose: np.ndarray, points: np.ndarray, shape, fov_deg: float):
    """Project world points into a sensor's image.

    Returns ``(rows, cols, depth)`` as float arrays: sub-pixel image coordinates
    (pixel centres at integer + 0.5 conventions undone, so pixel ``(r, c)``
    spans ``[r, r+1) × [c, c+1)``) and the depth along the boresight.
    """
    pose = np.asarray(pose, dtype=float)
    rel = np.asarray(points, dtype=float) - pose[:3, 3]
    p = rel @ pose[:3, :3]  # sensor frame
    f = focal_length_px(shape[1], fov_deg)
    with np.errstate(divide="ignore", invalid="ignore"):
        cols = p[..., 0] / p[..., 2] * f + 0.5 * shape[1]
        rows = p[..., 1] / p[..., 2] * f + 0.5 * shape[0]
    return rows, cols, p[..., 2]


def sun_azimuth_in_image(sun_direction, pose: np.ndarray) -> float:
    """Direction toward the sun in an image, degrees.

    Measured from the +column axis toward image up (−row), the convention of
    :func:`landsafe.fusion.detect_craters`. Computed by projecting the
    terrain-frame sun direction onto the image plane of ``pose``.
    """
    d = np.asarray(sun_direction, dtype=float) @ np.asarray(pose)[:3, :3]  # sensor frame
    return float(np.degrees(np.arctan2(-d[1], d[0])) % 360.0)
