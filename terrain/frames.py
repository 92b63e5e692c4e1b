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
    "SLANT_MIN_DEG",
    "boresight_depth",
    "focal_length_px",
    "intrinsics_matrix",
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


def intrinsics_matrix(shape: tuple[int, int], fov_deg: float) -> np.ndarray:
    """The 3x3 pinhole intrinsics ``K`` of a sensor image, pixel units, float64.

    ``K = [[f, 0, cols/2], [0, f, rows/2], [0, 0, 1]]`` with ``f =``
    :func:`focal_length_px` ``(cols, fov_deg)``: ``K @ d / d_z`` maps a
    sensor-frame direction ``d`` to continuous pixel coordinates ``(u, v)``
    (``u`` along the columns) in which pixel ``(r, c)`` spans ``[c, c+1) x
    [r, r+1)``, so its centre is ``(c + 0.5, r + 0.5)`` (the rays of
    :func:`pixel_directions`). No distortion.
    """
    rows, cols = (int(s) for s in shape)
    f = focal_length_px(cols, fov_deg)
    return np.array([[f, 0.0, 0.5 * cols], [0.0, f, 0.5 * rows], [0.0, 0.0, 1.0]])


def boresight_depth(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """z-depth of world ``points`` (..., 3): distance along the sensor's boresight, m.

    ``(p - origin) . z_axis`` with the origin and the +z axis (third column) of
    the world-from-sensor ``pose``; float64, NaN where a point is NaN (no hit).
    Range (along the ray) is ``depth / cos(angle off the boresight)``.
    """
    pose = np.asarray(pose, dtype=float)
    rel = np.asarray(points, dtype=float) - pose[:3, 3]
    return rel @ pose[:3, 2]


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
    (converges fast near nadir); where it has not converged after
    ``iterations`` in a slanted view (true boresight more than
    :data:`SLANT_MIN_DEG` off nadir: steep ground seen at a slant), by
    bracketing the first crossing along the ray and bisecting it. Returns ``(x_obs, y_obs)`` shaped
    like ``x``.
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
    z_prev = z
    for _ in range(int(iterations)):
        t = (z - o[2]) / d[..., 2]
        gx, gy = o[0] + t * d[..., 0], o[1] + t * d[..., 1]
        z_prev, z = z, np.asarray(surface(gx, gy), dtype=float)
    t = (z - o[2]) / d[..., 2]
    # the iteration contracts only where |slope| tan(off-nadir) < 1: steep ground seen
    # at a slant does not converge; there, the first crossing of the ray by bracketing
    # (slanted views only: nadir views keep the iteration's points, and their labels)
    slanted = -float(true[2, 2]) < np.cos(np.radians(SLANT_MIN_DEG))
    bad = ~(np.abs(z - z_prev) <= CONVERGED_M)
    if slanted and iterations and bad.any():
        t = np.array(t, dtype=float)
        t[bad] = _first_crossing(o, d[bad], surface, float(z_nav), t[bad])
    return o[0] + t * d[..., 0], o[1] + t * d[..., 1]


#: Height change (m) below which the fixed-point iteration of
#: :func:`observed_ground_points` counts as converged in a slanted view.
CONVERGED_M = 1e-3

#: Boresights within this angle of nadir (degrees) are nadir views: the
#: attitude jitter of a nadir descent (a few degrees) stays below it. Slanted
#: views get the slant-range footprint (:func:`landsafe.terrain.grid.footprint_side`)
#: and the bracketing fallback of :func:`observed_ground_points`; nadir views keep
#: what they had before slanted descents existed (and datasets their bytes).
SLANT_MIN_DEG = 10.0


def _first_crossing(o, d, surface, z_ref: float, t_fallback, *, steps: int = 256,
                    bisections: int = 48, chunk: int = 2048) -> np.ndarray:
    """Ray parameter of the first crossing of rays ``o + t d`` (d (n, 3)) with ``surface``.

    The rays are marched in ``steps`` from the height ``z_ref + h/2`` down to
    ``z_ref - h/2`` (``h = o_z - z_ref``, the altitude) and the first bracket
    where the ray goes below the surface is bisected. Rays with no crossing in
    that span keep ``t_fallback``.
    """
    h = float(o[2]) - z_ref
    out = np.array(t_fallback, dtype=float).reshape(-1)
    frac = np.linspace(0.0, 1.0, steps + 1)
    for i in range(0, len(d), chunk):
        dd = d[i:i + chunk]
        t0 = (z_ref + 0.5 * h - o[2]) / dd[:, 2]
        t1 = (z_ref - 0.5 * h - o[2]) / dd[:, 2]
        tt = t0[:, None] + (t1 - t0)[:, None] * frac[None, :]
        f = o[2] + tt * dd[:, 2:3] - np.asarray(
            surface(o[0] + tt * dd[:, 0:1], o[1] + tt * dd[:, 1:2]), dtype=float)
        below = f <= 0.0
        has = below.any(axis=1) & (f[:, 0] > 0.0)
        if not has.any():
            continue
        k = np.argmax(below, axis=1)[has]
        rows = np.flatnonzero(has)
        lo, hi = tt[rows, k - 1], tt[rows, k]
        dh = dd[rows]
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            fm = o[2] + mid * dh[:, 2] - np.asarray(
                surface(o[0] + mid * dh[:, 0], o[1] + mid * dh[:, 1]), dtype=float)
            up = fm > 0.0
            lo = np.where(up, mid, lo)
            hi = np.where(up, hi, mid)
        out[i + rows] = 0.5 * (lo + hi)
    return out
