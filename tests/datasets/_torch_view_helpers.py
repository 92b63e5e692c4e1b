"""Helpers of the PyTorch-view tests: a tiny real-rendered dataset over every tier, and
the expected item values read through the public :class:`~landsafe.datasets.Sample` API.

The oracle here does not use :mod:`landsafe.datasets.items`: it reads each sample's
own arrays (``observation``, ``layer``, ``labels``, ``truth``) and names them by the
documented key rules, so the view is checked against the sample, not against itself.
"""

from __future__ import annotations

import numpy as np

from landsafe.datasets.build import build
from landsafe.datasets.recipe import recipe_from_mapping

SENSORS = ("camera", "lidar", "radar")


def mixed_recipe(terrains: int = 1) -> dict:
    """Tiers 1, 2, 3, 3 per descent; small sensors (a 4 x 4 radar would read as a pose)."""
    return {
        "name": "mixed-tiers", "seed": 3,
        "splits": {"train": terrains, "val": 0, "test": 0},
        "terrain": {"spec": {"extent_m": 3000.0, "rocks": {"field_size_m": 100.0}}},
        "descent": {"altitudes_m": [9000.0, 2500.0, 300.0, 150.0]},
        "rig": {"camera": {"shape": [48, 48]}, "lidar": {"shape": [12, 12]},
                "radar": {"shape": [5, 5], "n_bins": 48}},
        "grid": {"cells": 8},
    }


def build_mixed(out, terrains: int = 1):
    rep = build(recipe_from_mapping(mixed_recipe(terrains)), out, workers=0, show_progress=False)
    assert not rep.failed, rep.failed
    return out


def sensor_of(key: str) -> str | None:
    """The sensor an item key belongs to, by the documented naming (None: the frame's)."""
    for s in SENSORS:
        if (key == s or key.startswith((f"{s}_", f"valid_{s}", f"active_{s}",
                                        f"truth_{s}_", f"truth_hazards_{s}_"))):
            return s
    return None


def expected_arrays(sample) -> dict[str, np.ndarray]:
    """What the sample itself holds, under the item keys (absent: not in the dict)."""
    o = sample.observation
    exp = {k: getattr(o, k) for k in ("camera", "camera_counts", "lidar_range",
                                      "lidar_intensity", "radar_range", "radar_window_start",
                                      "radar_waveform") if getattr(o, k) is not None}
    for s in SENSORS:
        if s in sample.layer_names:
            exp[f"valid_{s}"] = sample.layer(s)[f"{s}.valid"]
    for k, a in sample.labels.as_dict().items():
        exp[f"labels_{k}"] = a
    for k, a in sample.labels_terrain.as_dict().items():
        exp[f"labels_terrain_{k}"] = a

    def walk(d, path):
        for k, v in d.items():
            if isinstance(v, dict):
                walk(v, (*path, k))
            elif isinstance(v, np.ndarray):
                exp["truth_" + "_".join((*path, k))] = v

    walk(sample.truth, ())
    for s in SENSORS:  # a truth file without `valid`: every float in it was finite
        floats = [a for k, a in exp.items() if k.startswith("truth_") and sensor_of(k) == s
                  and a.dtype.kind == "f"]
        if floats and f"truth_{s}_valid" not in exp:
            exp[f"truth_{s}_valid"] = np.logical_and.reduce(
                [np.isfinite(a).reshape(a.shape[:2] + (-1,)).all(axis=-1) for a in floats])
    return exp
