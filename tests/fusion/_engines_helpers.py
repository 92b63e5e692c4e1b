"""Hand-made feature grids and contexts for the engines tests (issue 6)."""

from __future__ import annotations

import numpy as np

LANDER = {"footprint_diameter_m": 3.0, "max_slope_deg": 15.0, "max_rock_height_m": 0.5,
          "max_roughness_m": 0.2}

META = {
    "tier": 3, "altitude": 300.0, "active": ["radar", "camera", "lidar"],
    "angular_rate": [0.01, 0.02, 0.005],
    "sun": {"elevation_deg": 20.0, "azimuth_deg": 90.0},
    "sensors": {"radar": {"range_min": 50.0, "range_max": 12000.0},
                "camera": {"range_min": 1.0, "range_max": 10000.0},
                "lidar": {"range_min": 10.0, "range_max": 1000.0}},
}


def random_features(rng, shape, *, tier=3, nan_frac=0.0):
    """Feature grids spanning every breakpoint of the default membership table."""
    f = {
        "height": rng.uniform(-30.0, 30.0, shape),
        "radar_slope": rng.uniform(0.0, 0.35, shape),
        "camera_roughness": rng.uniform(0.0, 0.01, shape),
        "craters": (rng.random(shape) < 0.2).astype(float),
        "rocks": (rng.random(shape) < 0.2).astype(float),
        "lidar_slope": rng.uniform(0.0, 0.35, shape),
        "lidar_roughness": rng.uniform(0.0, 0.7, shape),
    }
    keep = {1: ("height", "radar_slope"),
            2: ("height", "radar_slope", "craters", "camera_roughness"),
            3: ("height", "radar_slope", "rocks", "camera_roughness", "lidar_roughness",
                "lidar_slope")}[tier]
    f = {k: v for k, v in f.items() if k in keep}
    if nan_frac:
        for v in f.values():
            v[rng.random(shape) < nan_frac] = np.nan
    return f


def context(rng, shape, *, tier=3, layers=True):
    ctx = {"tier": tier, "lander": dict(LANDER), "meta": dict(META, tier=tier)}
    if layers:
        ctx["lidar_intensity"] = rng.uniform(0.05, 2.0, shape)
        ctx["lidar_incidence"] = rng.uniform(0.0, 1.4, shape)
        ctx["radar_incidence"] = rng.uniform(0.0, 1.4, shape)
        ctx["range"] = {"radar": rng.uniform(50.0, 12000.0, shape),
                        "camera": rng.uniform(1.0, 10000.0, shape),
                        "lidar": rng.uniform(10.0, 1000.0, shape)}
    return ctx


def random_landsafe_features(rng, shape, *, tier=3, nan_frac=0.0):
    """The ``landsafe`` set's features of ``tier``, spanning every veto breakpoint."""
    lim = LANDER
    f = {
        "height": rng.uniform(-30.0, 30.0, shape),
        "radar_slope": rng.uniform(0.0, 0.35, shape),
        "craters": (rng.random(shape) < 0.1).astype(float),
        "rock_height": np.where(rng.random(shape) < 0.6, 0.0,
                                rng.uniform(0.0, 2.0 * lim["max_rock_height_m"], shape)),
        "texture_gradient": rng.uniform(0.0, 0.5, shape),
        "texture_spread": rng.uniform(0.0, 0.35, shape),
        "shadow_fraction": rng.uniform(0.0, 0.2, shape),
        "lidar_fp_slope": rng.uniform(0.0, 0.35, shape),
        "lidar_fp_roughness": rng.uniform(0.0, 4.0 * lim["max_roughness_m"], shape),
    }
    from landsafe.terrain.tables import FEATURE_SETS

    f = {k: v for k, v in f.items() if k in FEATURE_SETS["landsafe"][tier]}
    if nan_frac:
        for v in f.values():
            v[rng.random(shape) < nan_frac] = np.nan
    return f


def landsafe_context(rng, shape, *, tier=3, camera=0.1, lidar=0.3, radar=30.0):
    """A context whose aux layers give each sensor's ground spacing (m), jittered by 10 %."""
    ctx = context(rng, shape, tier=tier)
    ctx["aux"] = {f"spacing_{s}": v * rng.uniform(0.9, 1.1, shape)
                  for s, v in (("camera", camera), ("lidar", lidar), ("radar", radar))}
    return ctx
