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
