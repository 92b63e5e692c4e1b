"""From an observation to named EXR layers and back (the on-disk schema).

Sensor files (one EXR per sensor, channels named ``<sensor>.<quantity>``)::

    camera.exr   camera.Y (float32 linear image), camera.counts (uint16 DN,
                 if the renderer made them), camera.valid (1 = finite camera.Y)
    lidar.exr    lidar.range (m along the ray), lidar.intensity, lidar.valid
    radar.exr    radar.range (m along the beam), radar.valid

Truth files (``truth_<group>.exr``, one per group of same-shaped truth
arrays, e.g. per sensor): an ``(H, W, 3)`` array ``key`` becomes channels
``key.X``, ``key.Y``, ``key.Z``; an ``(H, W)`` array ``key`` one channel.
Labels (``labels.exr``, ``(ny, nx)`` cells): ``labels.safe``,
``labels.slope``, ``labels.rock``, ``labels.crater``, ``labels.roughness``.

Every file's channels, their original dtypes (bool, uint16 come back as
such) and its validity channel are recorded in ``meta.json`` under
``layers``, which is what :mod:`landsafe.datasets.check` verifies and
:mod:`landsafe.datasets.reader` decodes with.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "SENSOR_LAYERS",
    "LABEL_KEYS",
    "observation_layers",
    "truth_layers",
    "label_layers",
    "layer_schema",
    "decode_layer",
    "join_truth",
]

#: (file stem, observation attribute, channel, primary?) of the sensor layers.
SENSOR_LAYERS = (
    ("camera", "camera", "camera.Y", True),
    ("camera", "camera_counts", "camera.counts", False),
    ("lidar", "lidar_range", "lidar.range", True),
    ("lidar", "lidar_intensity", "lidar.intensity", False),
    ("radar", "radar_range", "radar.range", True),
)
#: Cell-level label masks (ground_truth attributes), in channel order.
LABEL_KEYS = ("safe", "slope", "rock", "crater", "roughness")
_XYZ = ("X", "Y", "Z")


def observation_layers(obs) -> dict[str, dict[str, np.ndarray]]:
    """Sensor layers of an observation (anything with the Observation attributes)."""
    layers: dict[str, dict[str, np.ndarray]] = {}
    for stem, attr, channel, primary in SENSOR_LAYERS:
        a = getattr(obs, attr, None)
        if a is None:
            continue
        a = np.asarray(a)
        layers.setdefault(stem, {})[channel] = a
        if primary:
            layers[stem][f"{stem}.valid"] = np.isfinite(a)
    return layers


def _truth_arrays(truth, prefix=""):
    """Yield (dotted key, array) for the image-like arrays of a nested truth mapping."""
    items = truth.items() if isinstance(truth, dict) else vars(truth).items()
    for k, v in items:
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _truth_arrays(v, key + ".")
        elif isinstance(v, np.ndarray) and v.ndim >= 2 and not (v.ndim == 2 and v.shape == (4, 4)):
            yield key, v


def truth_layers(truth) -> tuple[dict[str, dict[str, np.ndarray]], dict]:
    """Split a truth mapping into EXR layers (image arrays) and JSON (everything else).

    Arrays are grouped into ``truth_<first key>`` files (``truth["camera"]["xyz"]``
    goes to ``truth_camera.exr``, channels ``xyz.X/Y/Z``); a top-level array
    ``truth["k"]`` to ``truth_k.exr``, channel ``k``. A file whose float
    channels hold NaN gets a ``valid`` channel (1 where all are finite), which
    comes back as ``truth[group]["valid"]``.
    """
    layers: dict[str, dict[str, np.ndarray]] = {}
    arrays = dict(_truth_arrays(truth))
    for key, a in arrays.items():
        group, _, rest = key.partition(".")
        rest = rest or key  # a top-level array k: file truth_k, channel k
        stem = f"truth_{group}"
        if a.ndim == 3 and a.shape[2] == 3:
            for i, c in enumerate(_XYZ):
                layers.setdefault(stem, {})[f"{rest}.{c}"] = a[..., i]
        elif a.ndim == 2:
            layers.setdefault(stem, {})[rest] = a
        else:
            raise ValueError(f"truth[{key!r}]: cannot store shape {a.shape} as image channels")
    for chans in layers.values():  # NaN only where flagged: valid = every float finite
        floats = [np.asarray(a) for a in chans.values() if np.asarray(a).dtype.kind == "f"]
        if any(np.isnan(a).any() for a in floats):
            chans["valid"] = np.logical_and.reduce([np.isfinite(a) for a in floats])

    def strip(t, prefix=""):
        items = t.items() if isinstance(t, dict) else vars(t).items()
        out = {}
        for k, v in items:
            key = f"{prefix}{k}"
            if key in arrays:
                continue
            out[k] = strip(v, key + ".") if isinstance(v, dict) else v
        return out

    return layers, strip(truth)


def label_layers(labels) -> dict[str, dict[str, np.ndarray]]:
    """``labels.exr`` channels from a ground-truth object or mapping of ``(ny, nx)`` arrays.

    The masks of :data:`LABEL_KEYS` are stored as bool; further arrays of a
    ``GroundTruth`` (``arrays()``: ``unsafe_fraction``, ``slope_deg``, ...) as
    they are.
    """
    if isinstance(labels, dict):
        arrays = dict(labels)
    elif hasattr(labels, "arrays"):
        arrays = dict(labels.arrays())
    else:
        arrays = {k: getattr(labels, k) for k in LABEL_KEYS if getattr(labels, k, None) is not None}
    chans = {}
    for k, v in arrays.items():
        v = np.asarray(v)
        chans[f"labels.{k}"] = v.astype(bool) if k in LABEL_KEYS else v
    return {"labels": chans}


def layer_schema(layers: dict[str, dict[str, np.ndarray]]) -> dict:
    """The ``meta.json["layers"]`` record: channels with original dtype and shape, validity."""
    out = {}
    for stem, chans in sorted(layers.items()):
        valid = next((c for c in chans if c.rsplit(".", 1)[-1] == "valid"), None)
        out[stem] = {
            "file": f"{stem}.exr",
            "channels": {c: {"dtype": str(np.asarray(a).dtype), "shape": list(np.shape(a))}
                         for c, a in sorted(chans.items())},
            "valid": valid,
        }
    return out


def decode_layer(raw: dict[str, np.ndarray], schema: dict) -> dict[str, np.ndarray]:
    """Channels read from an EXR back in their recorded dtypes."""
    out = {}
    for c, info in schema["channels"].items():
        a = raw[c]
        dt = np.dtype(info["dtype"])
        out[c] = a.astype(dt) if a.dtype != dt else a
    return out


def join_truth(layers: dict[str, dict[str, np.ndarray]], meta_truth: dict) -> dict:
    """Rebuild the nested truth mapping from ``truth_*`` layers and ``meta['truth']``."""
    truth = {k: v for k, v in meta_truth.items()}
    for stem, chans in layers.items():
        if not stem.startswith("truth_"):
            continue
        group = stem[len("truth_"):]
        xyz: dict[str, dict[str, np.ndarray]] = {}
        flat: dict[str, np.ndarray] = {}
        for c, a in chans.items():
            base, _, last = c.rpartition(".")
            if base and last in _XYZ:
                xyz.setdefault(base, {})[last] = a
            else:
                flat[c] = a
        for base, parts in xyz.items():
            if set(parts) == set(_XYZ):
                flat[base] = np.stack([parts[c] for c in _XYZ], axis=-1)
            else:
                flat.update({f"{base}.{last}": a for last, a in parts.items()})
        for c, a in flat.items():
            if c == group:
                truth[group] = a
            else:
                _set(truth.setdefault(group, {}), c, a)
    return truth


def _set(d: dict, dotted: str, value) -> None:
    *head, last = dotted.split(".")
    for h in head:
        d = d.setdefault(h, {})
    d[last] = value
