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
    "TIER_FLOORS_M",
    "tier_of_altitude",
    "FEATURES_BY_TIER",
    "ALL_FEATURES",
    "FEATURE_SENSOR",
    "FEATURE_SETS",
    "DEFAULT_FEATURE_SET",
    "FEATURE_CAUSE",
    "CAUSES",
    "check_tier",
    "check_feature_set",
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

#: Table 2's tier floors (altitude above ground, m): tier 1 above 8 km, tier 2 from
#: 8 km down to 1 km, tier 3 below 1 km. A floor belongs to the lower tier.
TIER_FLOORS_M: tuple[float, float] = (8000.0, 1000.0)


def tier_of_altitude(altitude_m: float, *, floors: tuple[float, float] = TIER_FLOORS_M) -> int:
    """Sensor tier (1, 2 or 3) of an altitude above ground, Table 2 of the paper.

    Parameters
    ----------
    altitude_m : float
        Altitude above the ground, metres.
    floors : (tier2_top, tier3_top)
        Tier boundaries, metres (default :data:`TIER_FLOORS_M`); a boundary
        altitude belongs to the lower tier (8000 m is tier 2, 1000 m tier 3).
    """
    if altitude_m > floors[0]:
        return 1
    if altitude_m > floors[1]:
        return 2
    return 3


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
    # the landsafe set's additions
    "rock_height": "camera", "texture_gradient": "camera", "texture_spread": "camera",
    "shadow_fraction": "camera", "lidar_fp_slope": "lidar", "lidar_fp_roughness": "lidar",
}


#: The four ways a landing footprint fails (ground truth, :mod:`landsafe.terrain.truth`).
CAUSES: tuple[str, ...] = ("slope", "roughness", "rock", "crater")

#: Features beyond Table 3 (the ``landsafe`` set), measured at the scale of one
#: landing footprint or as scale-free camera texture (units in
#: :mod:`landsafe.fusion.features`).
_LANDSAFE_FEATURES: dict[int, tuple[str, ...]] = {
    # Tier 1: the radar alone; nothing resolves a footprint, so the relief at the
    # beam baseline is the evidence (Table 3 as printed).
    1: ("height", "radar_slope"),
    # Tier 2: camera texture (a rock field is visible as texture before single rocks
    # are), detected craters and rocks by the footprint rule; the radar slope is the
    # only slope evidence at this altitude.
    2: ("radar_slope", "craters", "rock_height", "texture_gradient", "texture_spread",
        "shadow_fraction"),
    # Tier 3: rocks by the footprint rule, texture, craters, and the lidar's slope
    # and roughness over the points inside one footprint; the radar is the
    # altimeter and ground plane only.
    3: ("craters", "rock_height", "texture_gradient", "texture_spread", "shadow_fraction",
        "lidar_fp_slope", "lidar_fp_roughness"),
}

#: Named feature sets per tier: ``paper`` is Table 3 exactly as printed,
#: ``landsafe`` (the default) the footprint-scale set.
FEATURE_SETS: dict[str, dict[int, tuple[str, ...]]] = {
    "paper": FEATURES_BY_TIER,
    "landsafe": _LANDSAFE_FEATURES,
}
DEFAULT_FEATURE_SET = "landsafe"

#: The hazard cause each feature is evidence of (the veto groups features by it).
FEATURE_CAUSE: dict[str, str] = {
    "height": "slope", "radar_slope": "slope", "camera_roughness": "roughness",
    "craters": "crater", "rocks": "rock", "lidar_slope": "slope", "lidar_roughness": "roughness",
    "rock_height": "rock", "texture_gradient": "rock", "texture_spread": "rock",
    "shadow_fraction": "rock", "lidar_fp_slope": "slope", "lidar_fp_roughness": "roughness",
}


def check_feature_set(name, what: str = "feature set") -> str:
    """``name`` if it names a feature set; a ConfigError listing them otherwise."""
    if name not in FEATURE_SETS:
        raise ConfigError(f"{what} = {name!r}: expected one of {', '.join(FEATURE_SETS)}")
    return name


def check_tier(tier, what: str = "tier") -> int:
    """``tier`` as an int; a ConfigError naming ``what`` unless it is 1, 2 or 3."""
    if isinstance(tier, bool) or tier not in TIERS:
        raise ConfigError(f"{what} = {tier!r}: expected 1, 2 or 3")
    return int(tier)
