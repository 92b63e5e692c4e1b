"""One sample as a flat mapping of named arrays, the same names for every sample.

The streaming export (:mod:`landsafe.datasets.export`) writes these fields;
they follow ``Sample.as_dict``'s names. Every name is lowercase without dots,
so ``<sample id>.<field>.npy`` is a WebDataset member:

``camera``, ``camera_counts``, ``lidar_range``, ``lidar_intensity``, ``radar_range``, ...
    ``radar_window_start`` and ``radar_waveform``: the sensor channels of
    :data:`~landsafe.datasets.layers.SENSOR_LAYERS` (the attributes of
    ``Sample.observation``), in their recorded dtype and shape
    (``radar_waveform``: ``(rows, cols, n_bins)``).
``valid_<sensor>``
    A sensor file's validity channel (``camera.valid`` ...), bool.
``<stem>_<quantity>``
    Any other channel ``<stem>.<quantity>`` of a sensor file (a z-depth, say).
``labels_<key>``, ``labels_terrain_<key>``
    The ``(ny, nx)`` cell labels, pose-consistent and terrain-fixed
    (``labels_safe``, ``labels_slope_deg``, ``labels_terrain_unsafe_fraction`` ...).
``nav_pose`` (4, 4), ``sun_direction`` (3,)
    Onboard navigation pose (world from sensor) and sun direction, float64.
``truth_<key>`` (only when truth is asked for)
    ``Sample.truth``'s arrays, their key path joined by ``_``
    (``truth_camera_points`` (H, W, 3), ``truth_hazards_camera_rock``,
    ``truth_camera_true_range``).

A field a sample lacks (truth of an inactive sensor, a truth validity mask the
writer left out because nothing was NaN) is filled to the dataset's spec:
NaN for floats, 0 for integers, False for bool masks, True for a missing
``truth_<sensor>_valid`` when that sensor's truth is there (the writer omits
it exactly when every value is finite). :func:`dataset_specs` gives each
field's dtype and shape over a whole dataset from the ``meta.json`` files only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import metadata

import numpy as np

from landsafe.datasets.conventions import UNITS
from landsafe.datasets.layers import LABEL_STEMS, SENSOR_LAYERS

__all__ = ["FieldSpec", "field_name", "sample_specs", "dataset_specs", "sample_fields",
           "fill_value", "units_of", "recipe_identity", "landsafe_version", "ONBOARD_FIELDS",
           "LABEL_UNITS", "FEATURE_UNITS"]

#: The onboard pose fields, (name, shape), float64.
ONBOARD_FIELDS = (("nav_pose", (4, 4)), ("sun_direction", (3,)))
_ATTR = {channel: attr for _, attr, channel, _ in SENSOR_LAYERS}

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
    "points": UNITS["points"], "true_range": UNITS["true_range"], "depth": UNITS["depth"],
    "radiance": "W m^-2 sr^-1 (noise-free)", "dropout": "bool", "valid": "bool",
}


@dataclass(frozen=True)
class FieldSpec:
    """dtype (numpy name), shape and group (``sensor``, ``labels``, ``onboard``,
    ``truth``) of one field; ``stem`` is the sample file it comes from."""

    dtype: str
    shape: tuple[int, ...]
    group: str
    stem: str | None = None

    def to_dict(self) -> dict:
        return {"dtype": self.dtype, "shape": list(self.shape), "group": self.group}


def _clean(name: str) -> str:
    return name.replace(".", "_").replace("-", "_").lower()


def field_name(stem: str, channel: str, info: dict | None = None) -> str:
    """The field name of channel ``channel`` of layer ``stem`` (module docstring)."""
    if stem.startswith("truth_"):
        key = (info or {}).get("key") or (stem, channel)
        return _clean("truth_" + "_".join(str(k) for k in key))
    if stem in LABEL_STEMS:
        return _clean(f"{stem}_{channel.split('.', 1)[-1]}")
    if channel in _ATTR:
        return _ATTR[channel]
    if channel.rsplit(".", 1)[-1] == "valid":
        return f"valid_{stem}"
    return _clean(channel)


def _group(stem: str) -> str:
    return "truth" if stem.startswith("truth_") else "labels" if stem in LABEL_STEMS else "sensor"


def sample_specs(meta: dict, *, truth: bool = False) -> dict[str, FieldSpec]:
    """The fields of one sample, from its ``meta.json`` (no array is read)."""
    out: dict[str, FieldSpec] = {}
    for stem, schema in sorted(meta["layers"].items()):
        group = _group(stem)
        if group == "truth" and not truth:
            continue
        for channel, info in sorted(schema["channels"].items()):
            shape = tuple(info.get("array_shape") or info["shape"])
            if "component" in info:  # X, Y, Z channels stack into one (..., 3) array
                shape = (*shape, 3)
            out[field_name(stem, channel, info)] = FieldSpec(info["dtype"], shape, group, stem)
    for name, shape in ONBOARD_FIELDS:
        out[name] = FieldSpec("float64", shape, "onboard")
    return dict(sorted(out.items()))


def dataset_specs(metas, *, truth: bool = False) -> dict[str, FieldSpec]:
    """Union of :func:`sample_specs` over ``metas``: each field's spec from the first
    sample that has it (so every sample of the dataset gets the same fields)."""
    out: dict[str, FieldSpec] = {}
    for meta in metas:
        for name, spec in sample_specs(meta, truth=truth).items():
            out.setdefault(name, spec)
    return dict(sorted(out.items()))


def fill_value(name: str, spec: FieldSpec, *, present_stems=()) -> np.ndarray:
    """The array standing in for field ``name`` where a sample lacks it (module docstring)."""
    dt = np.dtype(spec.dtype)
    if dt.kind == "f":
        return np.full(spec.shape, np.nan, dt)
    if dt.kind == "b":  # a truth valid mask is left out when every value is finite
        whole = spec.group == "truth" and name.endswith("_valid") and spec.stem in present_stems
        return np.full(spec.shape, whole, dt)
    return np.zeros(spec.shape, dt)


def _truth_arrays(truth: dict) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}

    def walk(d, prefix):
        for k, v in d.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}_")
            elif isinstance(v, np.ndarray):
                out[_clean(f"truth_{prefix}{k}")] = v
    walk(truth, "")
    return out


def sample_fields(sample, specs: dict[str, FieldSpec] | None = None, *,
                  truth: bool = False) -> dict[str, np.ndarray]:
    """The fields of ``sample`` (a :class:`~landsafe.datasets.reader.Sample`), sorted by name.

    With ``specs`` (:func:`dataset_specs`), exactly those fields: the ones the
    sample lacks filled (:func:`fill_value`), none beyond them.
    """
    out: dict[str, np.ndarray] = {}
    for stem in sample.layer_names:
        if stem.startswith("truth_"):
            continue
        schema = sample.meta["layers"][stem]["channels"]
        for channel, a in sample.layer(stem).items():
            out[field_name(stem, channel, schema[channel])] = a
    onboard = sample.observation.meta
    out["nav_pose"] = np.asarray(onboard.get("nav_pose", np.full((4, 4), np.nan)), np.float64)
    sun = onboard.get("sun", {}).get("direction", [np.nan] * 3)
    out["sun_direction"] = np.asarray(sun, np.float64)
    if truth or (specs and any(s.group == "truth" for s in specs.values())):
        out.update(_truth_arrays(sample.truth))
    if specs is not None:
        stems = set(sample.layer_names)
        out = {n: out[n] if n in out else fill_value(n, s, present_stems=stems)
               for n, s in specs.items()}
    return dict(sorted(out.items()))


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
