"""The paper's shared vocabulary: sensors, tiers, and Tables 2 and 3, written once.

Every stage needs these names (the renderer decides which sensors fire per
tier, the onboard features and engines read the same tables, the evaluation
reports by them), so they live on the ground floor and are imported from
here, directly or through :mod:`landsafe.fusion.names`.
"""

from __future__ import annotations

from landsafe.terrain.config import ConfigError

__all__ = [
    "SENSORS",
    "TIERS",
    "TIER_KEYS",
    "TIER_SENSORS",
    "FEATURES_BY_TIER",
    "ALL_FEATURES",
    "FEATURE_SENSOR",
    "check_tier",
]

#: Altitude tiers, and the same as the string keys that results files use.
TIERS: tuple[int, ...] = (1, 2, 3)
TIER_KEYS: tuple[str, ...] = tuple(str(t) for t in TIERS)

#: Table 2: the active sensors of each tier (10-8 km, 8-1 km, 1 km - touchdown).
TIER_SENSORS: dict[int, tuple[str, ...]] = {
    1: ("radar",),
    2: ("radar", "camera"),
    3: ("radar", "camera", "lidar"),
}

#: Sensor names, in the order of Table 1 (all three fly in tier 3).
SENSORS: tuple[str, ...] = TIER_SENSORS[3]

#: Table 3: the features f1-f7 that each tier uses, exactly as printed.
FEATURES_BY_TIER: dict[int, tuple[str, ...]] = {
    1: ("height", "radar_slope"),
    2: ("height", "radar_slope", "craters", "camera_roughness"),
    3: ("height", "radar_slope", "rocks", "camera_roughness", "lidar_roughness", "lidar_slope"),
}

#: f1-f7 in the paper's order.
ALL_FEATURES: tuple[str, ...] = ("height", "radar_slope", "camera_roughness", "craters",
                                 "rocks", "lidar_slope", "lidar_roughness")

#: The sensor each feature comes from.
FEATURE_SENSOR: dict[str, str] = {
    "height": "radar", "radar_slope": "radar", "camera_roughness": "camera",
    "craters": "camera", "rocks": "camera", "lidar_slope": "lidar", "lidar_roughness": "lidar",
}


def check_tier(tier, what: str = "tier") -> int:
    """``tier`` as an int; a ConfigError naming ``what`` unless it is 1, 2 or 3."""
    if isinstance(tier, bool) or tier not in TIERS:
        raise ConfigError(f"{what} = {tier!r}: expected 1, 2 or 3")
    return int(tier)
