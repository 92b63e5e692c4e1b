"""Frames and the pinhole camera model, shared by the renderer and the onboard code.

Conventions (tested in ``tests/terrain/test_frames.py``):

* Terrain frame: x east, y north, z up, metres, origin at the terrain centre.
* Sensor frame (the OpenCV convention): +z along the boresight, +x toward
  increasing image column, +y toward increasing image row (image "down").
* A pose is a 4×4 world-from-sensor matrix: ``p_world = pose @ [p_sensor, 1]``.
* Images are ``(rows, cols)``; pixel ``(r, c)`` has its centre at
  ``(c + 0.5, r + 0.5)`` in pixel coordinates. Pixels are square and the field
  of view is measured across the columns (the image width).
* A nadir sensor with zero yaw sees north at the top of the image and east to
  the right, like a map: sensor +x = east, sensor +y = south, +z = down.
* Mitsuba's camera frame is the renderer's business:
  :func:`landsafe.render.geometry.mitsuba_to_world`.

This module is pure numpy; it never imports Mitsuba, so onboard code may use it.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "NADIR",
    "focal_length_px",
    "nadir_pose",
    "observed_ground_points",
    "pixel_directions",
    "project_points",
    "rays_world",
    "rotation_matrix",
    "sun_direction",
]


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


def sun_direction(elevation_rad: float, azimuth_rad: float) -> np.ndarray:
    """Unit vector from the ground toward the sun, terrain frame, shape (3,).

    ``azimuth_rad`` is clockwise from north (+y) toward east (+x).
    """
    el, az = float(elevation_rad), float(azimuth_rad)
    return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])


def observed_ground_points(nav_pose, true_pose, x, y, z_nav: float, surface, *,
                           iterations: int = 6):
    """Ground points the sensors actually observed at onboard map positions ``(x, y)``.

    The point ``(x, y, z_nav)`` (m, terrain frame; ``z_nav`` = the nav ground
    estimate, nav z minus nav altitude) is a direction in the sensor frame of
    ``nav_pose``; that direction is cast from ``true_pose`` and intersected with
    ``surface(x, y)`` (true heights, m) by fixed-point iteration on the height
    (converges fast near nadir). Returns ``(x_obs, y_obs)`` shaped like ``x``.
    """
    nav = np.asarray(nav_pose, dtype=float)
    true = np.asarray(true_pose, dtype=float)
    x = np.asarray(x, dtype=float)
    y = np.broadcast_to(np.asarray(y, dtype=float), x.shape)
    p = np.stack([x, y, np.full(x.shape, float(z_nav))], axis=-1)
    d = ((p - nav[:3, 3]) @ nav[:3, :3]) @ true[:3, :3].T  # world direction from the true pose
    o = true[:3, 3]
    if np.any(d[..., 2] >= 0):
        raise ValueError("observed_ground_points: a ray does not point down")
    z = np.full(x.shape, float(z_nav))
    for _ in range(int(iterations)):
        t = (z - o[2]) / d[..., 2]
        gx, gy = o[0] + t * d[..., 0], o[1] + t * d[..., 1]
        z = np.asarray(surface(gx, gy), dtype=float)
    t = (z - o[2]) / d[..., 2]
    return o[0] + t * d[..., 0], o[1] + t * d[..., 1]
