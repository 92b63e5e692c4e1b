"""Synthetic inputs for the feature tests: analytic height fields, numpy shading.

The images here are made independently of the detectors: a height field on a
pixel grid, Lambertian shading with cast shadows found by marching toward the
sun, in the same image/sun conventions as render/geometry.py.
"""

from __future__ import annotations

import numpy as np


def bowl_crater(z, gsd, row, col, diameter, depth_ratio=0.2, rim_ratio=0.04):
    """Add a paraboloid bowl (floor ``-depth_ratio*D``) with a raised rim to ``z``."""
    h, w = z.shape
    rr, cc = np.mgrid[0:h, 0:w] + 0.5
    r = np.hypot(rr - row, cc - col) * gsd
    big_r = 0.5 * diameter
    d, rim = depth_ratio * diameter, rim_ratio * diameter
    inside = r <= big_r
    z[inside] += (rim + d) * (r[inside] / big_r) ** 2 - d
    out = (r > big_r) & (r < 2 * big_r)
    z[out] += rim * (1 - (r[out] - big_r) / big_r) ** 2
    return z


def box_rock(z, row, col, half_px, height):
    """Add a square flat-topped rock centred at pixel (row, col)."""
    z[row - half_px : row + half_px, col - half_px : col + half_px] += height
    return z


def shade(z, gsd, sun_azimuth_deg, sun_elevation_deg, *, ambient=0.02, albedo=1.0):
    """Lambertian image of height field ``z`` (rows, cols) with cast shadows.

    ``sun_azimuth_deg`` is the direction toward the sun in the image, from +col
    toward image up (−row).
    """
    az, el = np.radians(sun_azimuth_deg), np.radians(sun_elevation_deg)
    s_row, s_col = -np.sin(az), np.cos(az)
    dzdr, dzdc = np.gradient(z, gsd)
    # a vertical wall (box rock side) is invisible from above: its pixels see the flat top
    # or the flat ground next to it, so treat gradients steeper than ~80 degrees as flat
    wall = np.hypot(dzdr, dzdc) > 6.0
    dzdr[wall] = 0.0
    dzdc[wall] = 0.0
    # normal (d/dcol, d/drow, up) = (-dz/dc, -dz/dr, 1); sun (col, row, up)
    sun = np.array([np.cos(el) * s_col, np.cos(el) * s_row, np.sin(el)])
    n = np.stack([-dzdc, -dzdr, np.ones_like(z)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    lam = np.clip(n @ sun, 0, None)
    # cast shadows: march toward the sun one pixel at a time (nearest-pixel heights)
    h, w = z.shape
    lit = np.ones(z.shape, dtype=bool)
    span = float(np.nanmax(z) - np.nanmin(z))
    rise = gsd * np.tan(el)
    for k in range(1, int(np.ceil(span / rise)) + 2):
        dr, dc = int(round(k * s_row)), int(round(k * s_col))
        if abs(dr) >= h or abs(dc) >= w:
            break
        # target pixel (r, c) looks at (r + dr, c + dc)
        src = z[max(dr, 0) : h + min(dr, 0), max(dc, 0) : w + min(dc, 0)]
        dst = (slice(max(-dr, 0), h + min(-dr, 0)), slice(max(-dc, 0), w + min(-dc, 0)))
        dist = np.hypot(dr, dc) * gsd * np.tan(el)
        lit[dst] &= src <= z[dst] + dist + 1e-9
    return albedo * (ambient + lam * lit) / (ambient + np.sin(el))


def supersampled(fn, shape, factor=4):
    """Render at ``factor``× resolution and average down (anti-aliasing)."""
    big = fn((shape[0] * factor, shape[1] * factor), factor)
    return big.reshape(shape[0], factor, shape[1], factor).mean(axis=(1, 3))


# ---------------------------------------------------------------------------
# Analytic range images and rendered frames (shared, cached per session)
# ---------------------------------------------------------------------------

SENSORS_META = {
    "radar": {"fov_deg": 24.0, "shape": [10, 10]},
    "camera": {"fov_deg": 10.0, "shape": [256, 256]},
    "lidar": {"fov_deg": 7.2, "shape": [100, 100]},  # a 7.2 deg scan (1.25 mrad)
}


def plane_hits(pose, shape, fov_deg, plane):
    """Analytic range and XYZ of every pixel ray on the plane ``z = a x + b y + c``."""
    from landsafe.terrain.frames import pixel_directions, rays_world

    o, d = rays_world(pose, pixel_directions(tuple(shape), fov_deg))
    a, b, c = plane
    t = (a * o[0] + b * o[1] + c - o[2]) / (d[..., 2] - a * d[..., 0] - b * d[..., 1])
    return t, o + t[..., None] * d


def analytic_frame(pose, plane, *, altitude=None, tier=3, active=("radar", "camera", "lidar"),
                   sensors=None, sun=(30.0, 135.0), seed=0):
    """Observation dict + onboard meta of a textured plane seen by ideal sensors."""
    from landsafe.render.geometry import Sun

    sensors = sensors or SENSORS_META
    rr, _ = plane_hits(pose, sensors["radar"]["shape"], sensors["radar"]["fov_deg"], plane)
    lr, _ = plane_hits(pose, sensors["lidar"]["shape"], sensors["lidar"]["fov_deg"], plane)
    cr, cp = plane_hits(pose, sensors["camera"]["shape"], sensors["camera"]["fov_deg"], plane)
    rng = np.random.default_rng(seed)
    cam = 20 + 2 * np.sin(cp[..., 0]) * np.cos(1.3 * cp[..., 1]) + rng.normal(0, 0.2, cr.shape)
    obs = {
        "radar_range": rr.astype(np.float32),
        "lidar_range": lr.astype(np.float32),
        "lidar_intensity": np.ones(lr.shape, np.float32),
        "camera": cam.astype(np.float32),
    }
    alt = float(pose[2, 3] - plane[2]) if altitude is None else altitude
    meta = {"index": 0, "time": 0.0, "tier": tier, "active": list(active), "altitude": alt,
            "nav_pose": np.asarray(pose).tolist(), "angular_rate": [0.0, 0.0, 0.0],
            "sun": Sun(*sun).to_dict(), "sensors": sensors}
    return obs, meta, cp


_RENDER_CACHE: dict = {}


def rendered(name):
    """Small Mitsuba renders shared by the rendered tests (cached per session)."""
    if name in _RENDER_CACHE:
        return _RENDER_CACHE[name]
    from _render_helpers import make_frame

    from landsafe.render import SensorRig, Sun, render_frame
    from landsafe.terrain import AnalyticTerrain, Crater, Rock
    from landsafe.terrain.frames import nadir_pose

    rig = SensorRig().replace(camera={"shape": (256, 256)})
    if name == "craters":
        # 300 m: camera footprint 52 m, gsd 0.2 m; craters 1.2-9 m (6-44 px)
        spec = [(-14, 12, 9.0), (9, 14, 6.0), (-12, -11, 4.0), (12, -9, 3.0), (0, 0, 5.0),
                (-2, 16, 2.5), (19, 2, 3.5), (-19, 0, 2.2), (3, -17, 1.4), (-5, -3, 1.2)]
        craters = [Crater(x=float(x), y=float(y), diameter=d, depth=0.2 * d,
                          rim_height=0.04 * d) for x, y, d in spec]
        terrain = AnalyticTerrain(craters=craters)
        frame = make_frame(nadir_pose([0.0, 0.0, 300.0], yaw=0.2))
        sun = Sun(30.0, 135.0)
    elif name == "rocks":
        # 100 m: footprint 17.5 m, gsd 0.068 m; rocks 0.35-1.2 m (5-18 px), h/D 0.3-0.7
        rocks = []
        for i, hd in enumerate((0.3, 0.5, 0.7)):
            for j, d in enumerate((0.35, 0.55, 0.8, 1.2)):
                rocks.append(Rock(x=-6.0 + 4.0 * j, y=-5.0 + 5.0 * i, diameter=d, height=hd * d))
        terrain = AnalyticTerrain(rocks=rocks)
        frame = make_frame(nadir_pose([0.0, 0.0, 100.0]))
        sun = Sun(30.0, 250.0)
    elif name == "plane":
        terrain = AnalyticTerrain(z0=4.0, slope_deg=6.0, azimuth_deg=40.0)
        frame = make_frame(nadir_pose([3.0, -2.0, 250.0], yaw=0.3, tilt=(0.03, -0.02)),
                           ground_z=4.0)
        sun = Sun(35.0, 200.0)
    else:
        raise KeyError(name)
    obs = render_frame(terrain, frame, rig, sun, seed=3)
    _RENDER_CACHE[name] = (terrain, frame, obs)
    return _RENDER_CACHE[name]
