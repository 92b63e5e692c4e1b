"""Registration error of the onboard camera registration, measured against the truth.

Evaluation code: it runs the onboard registration
(:func:`landsafe.fusion.registration.register_camera`: camera rays from the
navigation pose, the range along each ray from the lidar, else the radar
range image, else a plane) on a frame's onboard data, and compares every
camera pixel's registered terrain point with the true hit point of that pixel
(``truth["camera_points"]``, the renderer's truth layer). Unlike
:func:`landsafe.datasets.evaluation.truth_scores.registration_error` (the
camera put on the true height, the pose error alone), this is the whole
onboard error: pose, ranges and their interpolation along the camera rays.

:func:`camera_registration_error` scores one frame; :func:`slant_bench`
renders slanted frames over a procedural terrain and tabulates the error by
off-nadir angle and altitude (``python -m
landsafe.datasets.evaluation.registration_error``).

Measured (``Terrain(seed=1)``, 128² camera, sensor noise on, heading 30 deg,
32-cell grids; horizontal median / p95, mean of seeds 1-4): with the default
navigation errors, 600 m (4 m cells): 2.08 / 2.13 m at 0 deg, 2.14 / 2.21 m at
20 deg, 2.39 / 2.56 m at 45 deg; 2000 m (8 m cells at 0 deg, 16 m slanted):
4.88 / 5.02, 4.64 / 4.90, 4.43 / 5.42 m. The navigation pose error dominates
(one offset per frame, so median and p95 are close); with it zeroed the ranges
and their interpolation leave, at 0 / 20 / 45 deg, p95 0.04 / 0.13 / 0.54 m at
600 m and 0.11 / 0.50 / 2.06 m at 2000 m (radar only, beams 2.4 deg apart).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from landsafe.fusion.registration import register_camera, register_range, sensor_geometry
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.grid import frame_grid, off_nadir

__all__ = ["camera_registration_error", "slant_bench"]

_SOURCES = {2: "lidar", 1: "radar", 0: "plane"}


def _range_points(arr, meta, sensor):
    if sensor not in meta.get("active", ()) or arr is None:
        return None
    arr = np.asarray(arr, dtype=float)
    if not np.isfinite(arr).any():
        return None
    return register_range(arr, sensor_geometry(meta, sensor))


def camera_registration_error(obs, meta: Mapping | None = None, truth: Mapping | None = None,
                              *, grid=None, cells: int = 32, stride: int = 1) -> dict:
    """Horizontal error of the onboard-registered camera pixels against their true points.

    Parameters
    ----------
    obs : Observation or OnboardObservation
        The frame's sensor arrays (``camera``, ``lidar_range``, ``radar_range``).
    meta : mapping, optional
        Onboard meta (default ``obs.meta``): nav pose, altitude, active sensors.
    truth : mapping, optional
        Truth of the frame (default ``obs.truth``) with ``camera_points``
        (rows, cols, 3), m.
    grid : SafetyGrid, optional
        The cells the error is also given in (default ``frame_grid(meta, cells)``).
    stride : int
        Score every ``stride``-th pixel of each row and column.

    Returns
    -------
    dict: ``median_m``, ``p95_m`` (horizontal error, m), ``median_cells``,
    ``p95_cells`` (the same over the grid's cell size), ``vertical_median_m``,
    ``cell_m``, ``n`` (pixels scored), ``off_nadir_deg`` (nav boresight),
    ``sources`` (share of scored pixels whose range came from the lidar, the
    radar or the plane).
    """
    meta = obs.meta if meta is None else meta
    truth = getattr(obs, "truth", None) if truth is None else truth
    if truth is None or truth.get("camera_points") is None:
        raise LandsafeError("camera_registration_error: the truth has no camera_points")
    if "camera" not in meta.get("active", ()):
        raise LandsafeError("camera_registration_error: the camera is not active in this frame")
    stride = int(stride)
    if stride < 1:
        raise LandsafeError(f"stride = {stride!r}: expected an integer >= 1")
    lidar = _range_points(obs.lidar_range, meta, "lidar")
    radar = _range_points(obs.radar_range, meta, "radar")
    pts, _, src = register_camera(meta, lidar, radar)
    true = np.asarray(truth["camera_points"], dtype=float)
    if true.shape != pts.shape:
        raise LandsafeError(f"camera_points: shape {true.shape}, registration gives {pts.shape}")
    pts, true, src = (a[::stride, ::stride] for a in (pts, true, src))
    ok = np.isfinite(pts).all(-1) & np.isfinite(true).all(-1)
    if not ok.any():
        raise LandsafeError("camera_registration_error: no camera pixel has both a registered "
                            "and a true point")
    dxy = np.hypot(*(pts[ok][:, :2] - true[ok][:, :2]).T)
    dz = np.abs(pts[ok][:, 2] - true[ok][:, 2])
    grid = frame_grid(dict(meta), cells) if grid is None else grid
    med, p95 = float(np.median(dxy)), float(np.percentile(dxy, 95))
    n = int(ok.sum())
    return {
        "median_m": med, "p95_m": p95,
        "median_cells": med / grid.cell, "p95_cells": p95 / grid.cell,
        "vertical_median_m": float(np.median(dz)), "cell_m": float(grid.cell), "n": n,
        "off_nadir_deg": math.degrees(off_nadir(meta)),
        "sources": {name: float((src[ok] == code).sum()) / n for code, name in _SOURCES.items()},
    }


def slant_bench(*, angles_deg=(0.0, 20.0, 45.0), altitudes_m=(600.0, 2000.0), heading_deg=30.0,
                seed: int = 1, camera_px: int = 128, cells: int = 32, noise: bool = True,
                nav_error: bool = True, terrain=None) -> list[dict]:
    """Registration error of rendered frames by off-nadir approach angle and altitude.

    One seeded default descent per angle (``approach_deg``, target pointing,
    navigation errors and attitude jitter as the defaults, sensor noise on
    unless ``noise`` is false; ``nav_error = False`` zeroes the navigation
    errors, leaving the error of the ranges and of their interpolation along
    the camera rays) over a seeded procedural terrain (``terrain``,
    default ``Terrain(seed=seed)``), frames at ``altitudes_m``, a
    ``camera_px``² camera. Returns one row per frame: the angle, altitude,
    tier and :func:`camera_registration_error`'s numbers.
    """
    from landsafe.render import Descent, SensorRig, Sun, render_frame
    from landsafe.terrain import Terrain

    terrain = Terrain(seed=seed) if terrain is None else terrain
    rig = SensorRig.from_mapping({"camera": {"shape": [camera_px, camera_px]}})
    sun = Sun(35.0, 120.0)
    nav = {} if nav_error else {"nav_position_sigma_m": 0.0, "nav_position_sigma_frac": 0.0,
                                "nav_attitude_sigma_deg": 0.0, "nav_altitude_sigma_frac": 0.0}
    rows = []
    for ang in angles_deg:
        z0 = float(np.asarray(terrain.height(np.array(0.0), np.array(0.0))))
        d = Descent(approach_deg=float(ang), heading_deg=heading_deg, ground_z=z0, rig=rig,
                    frame_altitudes=sorted(altitudes_m, reverse=True), seed=seed, **nav)
        for f in d.frames:
            obs = render_frame(terrain, f, rig, sun, seed=seed, noise=noise, truth=False)
            err = camera_registration_error(obs, cells=cells)
            rows.append({"approach_deg": float(ang), "altitude_m": f.altitude,
                         "tier": f.tier, "seed": seed, "nav_error": nav_error, **err})
    return rows


def _main() -> None:  # pragma: no cover - a bench, run by hand
    import argparse
    import json

    ap = argparse.ArgumentParser(description=slant_bench.__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, nargs="+", default=[1])
    ap.add_argument("--camera-px", type=int, default=128)
    ap.add_argument("--no-noise", action="store_true", help="noise-free sensors")
    ap.add_argument("--no-nav-error", action="store_true", help="navigation pose = true pose")
    ap.add_argument("--json", help="also write the rows here")
    a = ap.parse_args()
    rows = [r for seed in a.seed for r in slant_bench(
        seed=seed, camera_px=a.camera_px, noise=not a.no_noise, nav_error=not a.no_nav_error)]
    print(f"{'seed':>4} {'approach':>8} {'alt m':>7} {'tier':>4} {'cell m':>6} {'med m':>6} "
          f"{'p95 m':>6} {'med c':>6} {'p95 c':>6}  lidar/radar/plane")
    for r in rows:
        s = r["sources"]
        print(f"{r['seed']:4d} {r['approach_deg']:8.0f} {r['altitude_m']:7.0f} {r['tier']:4d} "
              f"{r['cell_m']:6.2f} "
              f"{r['median_m']:6.2f} {r['p95_m']:6.2f} {r['median_cells']:6.2f} "
              f"{r['p95_cells']:6.2f}  {s['lidar']:.2f}/{s['radar']:.2f}/{s['plane']:.2f}")
    if a.json:
        from landsafe.terrain.fileio import atomic_write_text, json_safe

        atomic_write_text(a.json, json.dumps(json_safe(rows), indent=1) + "\n")
        print(json.dumps({"written": a.json}))


if __name__ == "__main__":  # pragma: no cover
    _main()
