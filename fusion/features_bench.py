"""Benchmarks of the features stage (``landsafe bench``), one core (BLAS/OpenMP limited to 1).

* ``tier3_extraction``: :func:`extract_features` of one tier-3 frame, 1024²
  camera (numpy-shaded rocks with cast shadows on a textured tilted plane),
  100² lidar over a 7.2° scan, 10² radar (analytic ranges), 64² grid (0.5 m
  cells at 200 m), for the default ``landsafe`` feature set and for ``paper``
  (Table 3). Target ≤ 80 ms for the default set (the issue's 100 ms per frame
  covers features, engines and fusion), ≤ 150 ms for ``paper``.
* ``tier3_feature_costs``: the same frame, each ``landsafe`` tier-3 feature
  alone, minus the registration that every call does (``features=()``);
  features sharing a detector (``rocks`` / ``rock_height``) share its cost.
* ``lmeds_100x100_9x9``: :func:`lmeds_plane_fit` on 100² heights, 9×9
  windows, 30 subsets. Target ≤ 100 ms.
* ``lmeds_vs_ransac``: the same against a per-window loop of scikit-learn's
  ``RANSACRegressor`` timed on a sample of windows and scaled to all of them;
  reported as a speed-up ratio measured in the same run.
* ``craters_1024``: :func:`detect_craters` on a 1024² shaded field of 25
  rimless bowls (some overlapping), with how many of them were found.
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from landsafe.fusion.camera_features import sun_azimuth_in_image
from landsafe.terrain.frames import nadir_pose, pixel_directions, rays_world, sun_direction
from landsafe.terrain.grid import frame_grid
from landsafe.terrain.tables import SENSORS
from landsafe.terrain.timing import median_time

__all__ = ["BENCHMARKS", "synthetic_tier3_frame"]

#: The lidar's scan angle (Table 1: 1.25 mrad x 100 points).
LIDAR_SCAN_DEG = 7.2


def _plane_hits(pose, shape, fov_deg, plane):
    o, d = rays_world(pose, pixel_directions(tuple(shape), fov_deg))
    a, b, c = plane
    t = (a * o[0] + b * o[1] + c - o[2]) / (d[..., 2] - a * d[..., 0] - b * d[..., 1])
    return t, o + t[..., None] * d


def _shade_heights(z, gsd, sun_row_col, el):
    """Lambert shading with cast shadows of a height field on the image grid."""
    dzdr, dzdc = np.gradient(z, gsd)
    n = np.stack([-dzdc, -dzdr, np.ones_like(z)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    s = np.array([np.cos(el) * sun_row_col[1], np.cos(el) * sun_row_col[0], np.sin(el)])
    lam = np.clip(n @ s, 0, None)
    h, w = z.shape
    lit = np.ones(z.shape, bool)
    rise = gsd * np.tan(el)
    for k in range(1, int(np.ceil((z.max() - z.min()) / rise)) + 2):
        dr, dc = int(round(k * sun_row_col[0])), int(round(k * sun_row_col[1]))
        src = z[max(dr, 0): h + min(dr, 0), max(dc, 0): w + min(dc, 0)]
        dst = (slice(max(-dr, 0), h + min(-dr, 0)), slice(max(-dc, 0), w + min(-dc, 0)))
        lit[dst] &= src <= z[dst] + np.hypot(dr, dc) * rise + 1e-9
    return 0.02 + lam * lit


def synthetic_tier3_frame(*, camera_px: int = 1024, altitude: float = 200.0, n_rocks: int = 60,
                          seed: int = 0):
    """A tier-3 frame made with numpy: (observation dict, meta, grid)."""
    rng = np.random.default_rng(seed)
    pose = nadir_pose([0.0, 0.0, altitude], yaw=0.2, tilt=(0.01, -0.01))
    plane = (np.tan(np.radians(4.0)), 0.0, 0.0)
    sensors = {"radar": {"fov_deg": 24.0, "shape": [10, 10]},
               "camera": {"fov_deg": 10.0, "shape": [camera_px, camera_px]},
               "lidar": {"fov_deg": LIDAR_SCAN_DEG, "shape": [100, 100]}}
    sun_el, sun_az = np.radians(30.0), np.radians(135.0)
    sun = sun_direction(sun_el, sun_az)
    rr, _ = _plane_hits(pose, (10, 10), 24.0, plane)
    lr, _ = _plane_hits(pose, (100, 100), LIDAR_SCAN_DEG, plane)
    gsd = altitude * 2 * np.tan(np.radians(5.0)) / camera_px
    # rocks: hemispheres 4-20 px wide on the image grid
    yy, xx = np.mgrid[0:camera_px, 0:camera_px].astype(np.float32)
    z = np.zeros((camera_px, camera_px), np.float32)
    for _ in range(n_rocks):
        r0, c0 = rng.uniform(30, camera_px - 30, 2)
        rad = rng.uniform(2, 10)
        sl = (slice(int(r0 - rad - 1), int(r0 + rad + 2)), slice(int(c0 - rad - 1),
                                                                 int(c0 + rad + 2)))
        d2 = (yy[sl] - r0) ** 2 + (xx[sl] - c0) ** 2
        z[sl] = np.maximum(z[sl], np.sqrt(np.clip(rad**2 - d2, 0, None)) * gsd)
    az = sun_azimuth_in_image(sun, pose)
    img = _shade_heights(z, gsd, (-np.sin(az), np.cos(az)), sun_el)
    img = (20.0 * img * (1 + 0.05 * rng.standard_normal(img.shape))).astype(np.float32)
    obs = {"radar_range": rr.astype(np.float32), "lidar_range": lr.astype(np.float32),
           "lidar_intensity": np.ones((100, 100), np.float32), "camera": img}
    meta = {"index": 0, "time": 0.0, "tier": 3, "active": list(SENSORS),
            "altitude": altitude, "nav_pose": pose.tolist(), "angular_rate": [0.0, 0.0, 0.0],
            "sun": {"direction": sun.tolist(), "elevation_deg": 30.0, "azimuth_deg": 135.0},
            "sensors": sensors}
    return obs, meta, frame_grid(meta, 64)


def bench_tier3_extraction() -> dict:
    from landsafe.fusion.features import extract_features

    obs, meta, grid = synthetic_tier3_frame()
    with threadpool_limits(1):
        t = median_time(lambda: extract_features(obs, meta, grid), repeat=5)
        tp = median_time(lambda: extract_features(obs, meta, grid, feature_set="paper"),
                         repeat=5)
        fs = extract_features(obs, meta, grid)
    return {"median_s": t["median_s"], "min_s": t["min_s"], "target_s": 0.080,
            "meets_target": t["median_s"] <= 0.080,
            "paper_median_s": tp["median_s"], "paper_target_s": 0.150,
            "paper_meets_target": tp["median_s"] <= 0.150, "n_rocks_found": len(fs.rocks),
            "camera_stride": fs.info.get("camera_stride")}


def bench_tier3_feature_costs() -> dict:
    from landsafe.fusion.features import extract_features
    from landsafe.terrain.tables import FEATURE_SETS

    obs, meta, grid = synthetic_tier3_frame()
    out = {}
    with threadpool_limits(1):
        base = median_time(lambda: extract_features(obs, meta, grid, features=()), repeat=5)
        out["registration_s"] = base["median_s"]
        for f in FEATURE_SETS["landsafe"][3]:
            t = median_time(lambda f=f: extract_features(obs, meta, grid, features=(f,)),
                            repeat=5)
            out[f"{f}_s"] = max(t["median_s"] - base["median_s"], 0.0)
        tex = ("texture_gradient", "texture_spread", "shadow_fraction")
        t = median_time(lambda: extract_features(obs, meta, grid, features=tex), repeat=5)
        out["texture_all_three_s"] = max(t["median_s"] - base["median_s"], 0.0)
    return out


def _lmeds_input(seed=0):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:100, 0:100] * 0.5
    z = 0.15 * xx + 0.05 * yy + rng.normal(0, 0.02, (100, 100))
    out = rng.random((100, 100)) < 0.1
    z[out] += rng.uniform(0.2, 1.0, out.sum())
    return z


def bench_lmeds() -> dict:
    from landsafe.fusion.lmeds import lmeds_plane_fit

    z = _lmeds_input()
    with threadpool_limits(1):
        t = median_time(lambda: lmeds_plane_fit(z, 0.5, 9, n_subsets=30), repeat=7)
    return {"median_s": t["median_s"], "min_s": t["min_s"], "target_s": 0.100,
            "meets_target": t["median_s"] <= 0.100, "n_subsets": 30}


def bench_lmeds_vs_ransac(n_sample: int = 40) -> dict:
    import warnings

    from sklearn.linear_model import RANSACRegressor

    from landsafe.fusion.lmeds import lmeds_plane_fit

    z = _lmeds_input()
    w, h = 9, 4
    n_windows = (100 - w + 1) ** 2
    yy, xx = np.mgrid[-h: h + 1, -h: h + 1] * 0.5
    design = np.c_[xx.ravel(), yy.ravel()]
    rng = np.random.default_rng(1)
    centres = rng.integers(h, 100 - h, size=(n_sample, 2))
    with threadpool_limits(1):
        vec = median_time(lambda: lmeds_plane_fit(z, 0.5, w, n_subsets=30), repeat=5)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for r, c in centres:
                RANSACRegressor(random_state=0).fit(
                    design, z[r - h: r + h + 1, c - h: c + h + 1].ravel())
        per_window = (time.perf_counter() - t0) / n_sample
    scaled = per_window * n_windows
    return {"vectorised_median_s": vec["median_s"], "ransac_per_window_s": per_window,
            "ransac_scaled_s": scaled, "n_windows": n_windows, "n_sampled": n_sample,
            "speedup_ratio": scaled / vec["median_s"]}


def bench_craters_1024() -> dict:
    from landsafe.fusion.craters import detect_craters

    n, gsd = 1024, 1.0
    rng = np.random.default_rng(2)
    z = np.zeros((n, n))
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    planted = []
    for _ in range(25):
        r0, c0 = rng.uniform(60, n - 60, 2)
        d = rng.uniform(12, 80)
        planted.append((r0, c0, d))
        rr = np.hypot(yy - r0, xx - c0) / (0.5 * d)
        inside = rr <= 1
        z[inside] += 0.24 * d * rr[inside] ** 2 - 0.2 * d
    img = _shade_heights(z, gsd, (-np.sin(np.radians(40)), np.cos(np.radians(40))),
                         np.radians(30.0)).astype(np.float32)
    with threadpool_limits(1):
        sun_az, sun_el = np.radians(40.0), np.radians(30.0)
        t = median_time(lambda: detect_craters(img, sun_az, sun_el, gsd), repeat=3)
        found = detect_craters(img, sun_az, sun_el, gsd)
    hits = sum(any(np.hypot(c.row - r0, c.col - c0) < 0.25 * d for c in found)
               for r0, c0, d in planted)
    return {"median_s": t["median_s"], "n_detected": len(found), "n_planted": 25,
            "n_planted_found": int(hits)}


BENCHMARKS = {
    "tier3_extraction": bench_tier3_extraction,
    "tier3_feature_costs": bench_tier3_feature_costs,
    "lmeds_100x100_9x9": bench_lmeds,
    "lmeds_vs_ransac": bench_lmeds_vs_ransac,
    "craters_1024": bench_craters_1024,
}
