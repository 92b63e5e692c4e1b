"""Units and provenance of the fields the exports write (table, WebDataset shards).

The fixed item layout itself (which arrays a sample has, their shapes and
dtypes, the fills where a sensor is inactive) is defined once, by the PyTorch
view (:mod:`landsafe.datasets.items`); the exports use it. Here: the units of
every field name (:func:`units_of`), the recipe a dataset's samples recorded
(:func:`recipe_identity`) and the installed landsafe version.
"""

from __future__ import annotations

import re
from importlib import metadata

from landsafe.datasets.conventions import UNITS
from landsafe.datasets.layers import SENSOR_LAYERS

__all__ = ["units_of", "recipe_identity", "landsafe_version", "LABEL_UNITS", "FEATURE_UNITS"]

#: Units of the label keys of both label sets (:mod:`landsafe.terrain.truth`).
LABEL_UNITS = {
    **{k: "bool (True: the test fails at some landing position of the cell)"
       for k in ("slope", "rock", "crater", "roughness")},
    "safe": "bool (True: every landing position of the cell is safe)",
    "assessable": "bool (every cause resolved and its footprint reach seen)",
    **{f"assessable_{c}": f"bool ({c}: resolved and its footprint reach seen)"
       for c in ("slope", "roughness", "rock", "crater")},
    "unsafe_fraction": "1 (share of the cell's landing positions that fail)",
    "safe_fraction": "1 (share of the cell's landing positions that are safe)",
    **{f"{c}_fraction": f"1 (share of landing positions failing {c})"
       for c in ("slope", "roughness", "rock", "crater")},
    "fraction_se": "1 (standard error of the fractions; 0 on a full lattice)",
    "slope_deg": "deg (worst footprint slope)",
    "roughness_m": "m (worst footprint roughness)",
    "rock_height_m": "m (tallest rock a footprint touches)",
}

#: Units of the onboard features (:mod:`landsafe.fusion.features`).
FEATURE_UNITS = {
    "height": "m", "radar_slope": "rad", "camera_roughness": "intensity^2",
    "craters": "0/1", "rocks": "0/1", "lidar_slope": "rad", "lidar_roughness": "m",
    "rock_height": "m", "texture_gradient": "1", "texture_spread": "1",
    "shadow_fraction": "1", "lidar_fp_slope": "rad", "lidar_fp_roughness": "m",
}

_OTHER_UNITS = {
    **{attr: UNITS[channel] for _, attr, channel, _ in SENSOR_LAYERS if channel in UNITS},
    "nav_pose": "m, 4x4 world-from-sensor (navigation estimate)",
    "sun_direction": UNITS["sun.direction"],
    "angular_rate": UNITS["angular_rate"], "grid": UNITS["grid"],
    "truth_pose": "m, 4x4 world-from-sensor (true pose)",
    "points": UNITS["points"], "true_range": UNITS["true_range"], "depth": UNITS["depth"],
    "radiance": "W m^-2 sr^-1 (noise-free)", "dropout": "bool", "valid": "bool",
}


def units_of(name: str) -> str | None:
    """Units of a field or table column by its name (None where unknown)."""
    for prefix in ("labels_terrain_", "labels_"):
        if name.startswith(prefix) and name[len(prefix):] in LABEL_UNITS:
            return LABEL_UNITS[name[len(prefix):]]
    if name in LABEL_UNITS:
        return LABEL_UNITS[name]
    m = re.fullmatch(r"feat_[a-z0-9]+_(.+)", name)
    if m and m.group(1) in FEATURE_UNITS:
        return FEATURE_UNITS[m.group(1)]
    if name.startswith("valid_") or name.startswith("observed") or name.endswith("_observed"):
        return "bool"
    if name in _OTHER_UNITS:
        return _OTHER_UNITS[name]
    if name.startswith("truth_"):
        if name.startswith("truth_hazards_"):
            return "bool (a hazard of that kind under the pixel)"
        tail = name.split("_", 2)[-1]
        return _OTHER_UNITS.get(tail)
    return None


def recipe_identity(dataset) -> tuple[str, str]:
    """(recipe name, recipe hash) the dataset's samples were built with.

    From the first sample's ``meta.json`` (what the build recorded), else from
    ``recipe.toml``.
    """
    for s in dataset:
        m = s.meta
        if m.get("recipe") and m.get("recipe_hash"):
            return str(m["recipe"]), str(m["recipe_hash"])
        break
    return dataset.recipe.name, dataset.recipe.hash


def landsafe_version() -> str:
    """The installed landsafe distribution's version (``unknown`` from a bare checkout)."""
    try:
        return metadata.version("landsafe")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "unknown"
