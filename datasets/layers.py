"""From an observation to named EXR layers and back (the on-disk schema).

Sensor files (one EXR per sensor, channels named ``<sensor>.<quantity>``)::

    camera.exr          camera.Y (float32 linear image, W m^-2 sr^-1),
                        camera.counts (uint16 DN), camera.valid (1 = finite camera.Y)
    lidar.exr           lidar.range (m along the ray), lidar.intensity, lidar.valid
    radar.exr           radar.range (m along the beam), radar.window_start, radar.valid
    radar_waveform.exr  radar.waveform: (rows * cols, n_bins), beam-major

Truth files, one per sensor (``truth_<sensor>.exr``): ``points.X/Y/Z``
(true hit point, terrain frame, m), ``true_range``, the hazard masks
``hazard.rock`` / ``hazard.crater`` and the sensor's other truth images
(``radiance``, ``dropout``), plus ``valid`` (1 where every float channel is
finite; NaN = no hit). Labels (the ``(ny, nx)`` safety grid, see
:mod:`landsafe.terrain.truth`), two sets: ``labels.exr`` (pose-consistent:
each onboard cell judged where the sensors observed it) and
``labels_terrain.exr`` (terrain-fixed), channels ``<stem>.<key>``: the bool
masks of :data:`LABEL_MASKS` (``safe``, ``slope``, ``rock``, ``crater``,
``roughness``, ``assessable``, ``assessable_<cause>``) and the float layers
(``unsafe_fraction``, ``safe_fraction``, ``<cause>_fraction``,
``fraction_se``, ``slope_deg``, ``roughness_m``, ``rock_height_m``).

Every file's channels, their original dtypes and shapes and, for truth
channels, the key they came from are recorded in ``meta.json`` under
``layers``: :mod:`landsafe.datasets.check` verifies files against it and
:mod:`landsafe.datasets.reader` decodes with it, so arrays come back with the
dtype, shape and key they were rendered with.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "SENSOR_LAYERS",
    "LABEL_KEYS",
    "LABEL_MASKS",
    "LABEL_STEMS",
    "observation_layers",
    "truth_layers",
    "label_layers",
    "layer_schema",
    "decode_layer",
    "join_truth",
    "image_channels",
]

#: (file stem, observation attribute, channel, primary?) of the sensor layers.
SENSOR_LAYERS = (
    ("camera", "camera", "camera.Y", True),
    ("camera", "camera_counts", "camera.counts", False),
    ("lidar", "lidar_range", "lidar.range", True),
    ("lidar", "lidar_intensity", "lidar.intensity", False),
    ("radar", "radar_range", "radar.range", True),
    ("radar", "radar_window_start", "radar.window_start", False),
    ("radar_waveform", "radar_waveform", "radar.waveform", False),
)
#: The cell-level hazard masks every label set has (ground_truth attributes), stored as bool.
LABEL_KEYS = ("safe", "slope", "rock", "crater", "roughness")
#: Every bool mask of a label set: the hazard masks and the assessable masks.
LABEL_MASKS = (*LABEL_KEYS, "assessable", "assessable_slope", "assessable_roughness",
               "assessable_rock", "assessable_crater")
#: The label files: pose-consistent (the default) and terrain-fixed.
LABEL_STEMS = ("labels", "labels_terrain")
_SENSORS = ("camera", "lidar", "radar")
_XYZ = ("X", "Y", "Z")


def _as_image(a: np.ndarray) -> np.ndarray:
    """2-D view of an array for EXR: (H, W, C) beyond XYZ becomes (H * W, C)."""
    return a if a.ndim == 2 else a.reshape(-1, a.shape[-1])


def observation_layers(obs) -> dict[str, dict[str, np.ndarray]]:
    """Sensor layers of an observation (anything with the Observation attributes).

    Arrays keep their dtype and shape; :func:`layer_schema` records them and
    the writer stores 2-D images.
    """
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


def _walk(truth, path=()):
    items = truth.items() if isinstance(truth, dict) else vars(truth).items()
    for k, v in items:
        p = (*path, str(k))
        if isinstance(v, dict):
            yield from _walk(v, p)
        else:
            yield p, v


def _is_image(v) -> bool:
    return isinstance(v, np.ndarray) and v.ndim >= 2 and v.shape != (4, 4)


def _place(path: tuple[str, ...]) -> tuple[str, str]:
    """(file stem, channel name) of a truth array at ``path``."""
    if len(path) == 3 and path[0] == "hazards" and path[1] in _SENSORS:
        return f"truth_{path[1]}", f"hazard.{path[2]}"
    head, _, rest = path[0].partition("_")
    if head in _SENSORS and rest:
        return f"truth_{head}", ".".join((rest, *path[1:]))
    return f"truth_{path[0]}", ".".join(path)


def truth_layers(truth) -> tuple[dict, dict, dict]:
    """Split a truth mapping into EXR layers, their source keys and JSON.

    Returns
    -------
    layers : dict
        File stem -> channel -> array. ``<sensor>_<name>`` arrays and
        ``hazards[<sensor>][<kind>]`` go to ``truth_<sensor>``; any other
        image array ``k`` to ``truth_k``. ``(H, W, 3)`` arrays become three
        channels ``.X .Y .Z``.
    sources : dict
        File stem -> channel -> ``{"key": [...], "component": i}``: where the
        channel came from (for :func:`join_truth`).
    rest : dict
        The truth mapping without its image arrays (written into meta.json).
    """
    layers: dict[str, dict[str, np.ndarray]] = {}
    sources: dict[str, dict[str, dict]] = {}
    for path, v in _walk(truth):
        if not _is_image(v):
            continue
        stem, name = _place(path)
        if v.ndim == 3 and v.shape[2] == 3:
            for i, c in enumerate(_XYZ):
                layers.setdefault(stem, {})[f"{name}.{c}"] = v[..., i]
                sources.setdefault(stem, {})[f"{name}.{c}"] = {"key": list(path), "component": i}
        else:
            layers.setdefault(stem, {})[name] = v
            sources.setdefault(stem, {})[name] = {"key": list(path)}
    for stem, chans in layers.items():  # NaN only where flagged: valid = every float finite
        floats = [np.asarray(a) for a in chans.values() if np.asarray(a).dtype.kind == "f"]
        if any(np.isnan(a).any() for a in floats):
            chans["valid"] = np.logical_and.reduce([np.isfinite(a) for a in floats])
            sources[stem]["valid"] = {"key": [f"{stem[len('truth_'):]}_valid"]}

    def strip(t, path=()):
        items = t.items() if isinstance(t, dict) else vars(t).items()
        out = {}
        for k, v in items:
            if isinstance(v, dict):
                sub = strip(v, (*path, str(k)))
                if sub or not v:
                    out[k] = sub
            elif not _is_image(v):
                out[k] = v
        return out

    return layers, sources, strip(truth)


def label_layers(labels, stem: str = "labels") -> dict[str, dict[str, np.ndarray]]:
    """``<stem>.exr`` channels from a ground-truth object or mapping of ``(ny, nx)`` arrays.

    ``stem`` is ``labels`` (pose-consistent) or ``labels_terrain`` (terrain-fixed).
    The masks of :data:`LABEL_MASKS` are stored as bool; further arrays of a
    ``GroundTruth`` (``arrays()``: ``unsafe_fraction``, ``slope_deg``, ...) as
    they are.
    """
    if stem not in LABEL_STEMS:
        raise ValueError(f"stem = {stem!r}: expected one of {', '.join(LABEL_STEMS)}")
    if isinstance(labels, dict):
        arrays = dict(labels)
    elif hasattr(labels, "arrays"):
        arrays = dict(labels.arrays())
    else:
        arrays = {k: getattr(labels, k) for k in LABEL_KEYS if getattr(labels, k, None) is not None}
    chans = {}
    for k, v in arrays.items():
        v = np.asarray(v)
        chans[f"{stem}.{k}"] = v.astype(bool) if k in LABEL_MASKS else v
    return {stem: chans}


def layer_schema(layers: dict[str, dict[str, np.ndarray]],
                 sources: dict | None = None) -> dict:
    """The ``meta.json["layers"]`` record of each file.

    Per channel: original ``dtype``, ``shape`` as stored (2-D) and, if it
    differs, ``array_shape``; for truth channels the source ``key``.
    """
    out = {}
    sources = sources or {}
    for stem, chans in sorted(layers.items()):
        valid = next((c for c in chans if c.rsplit(".", 1)[-1] == "valid"), None)
        rec = {}
        for c, a in sorted(chans.items()):
            a = np.asarray(a)
            info = {"dtype": str(a.dtype), "shape": list(_as_image(a).shape)}
            if a.ndim != 2:
                info["array_shape"] = list(a.shape)
            info.update(sources.get(stem, {}).get(c, {}))
            rec[c] = info
        out[stem] = {"file": f"{stem}.exr", "channels": rec, "valid": valid}
    return out


def image_channels(layers: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray]]:
    """The layers as 2-D images (what the EXR files hold)."""
    return {s: {c: _as_image(np.asarray(a)) for c, a in ch.items()} for s, ch in layers.items()}


def decode_layer(raw: dict[str, np.ndarray], schema: dict) -> dict[str, np.ndarray]:
    """Channels read from an EXR back in their recorded dtypes and shapes."""
    out = {}
    for c, info in schema["channels"].items():
        a = raw[c]
        dt = np.dtype(info["dtype"])
        a = a.astype(dt) if a.dtype != dt else a
        if "array_shape" in info:
            a = a.reshape(info["array_shape"])
        out[c] = a
    return out


def join_truth(layers: dict[str, dict[str, np.ndarray]], schemas: dict, meta_truth: dict) -> dict:
    """Rebuild the nested truth mapping from decoded ``truth_*`` layers and ``meta['truth']``."""
    import copy

    truth = copy.deepcopy(meta_truth)
    stacks: dict[tuple, dict[int, np.ndarray]] = {}
    for stem, chans in layers.items():
        info = schemas[stem]["channels"]
        for c, a in chans.items():
            key = tuple(info[c].get("key") or (stem, c))
            if "component" in info[c]:
                stacks.setdefault(key, {})[int(info[c]["component"])] = a
            else:
                _set(truth, key, a)
    for key, parts in stacks.items():
        _set(truth, key, np.stack([parts[i] for i in sorted(parts)], axis=-1))
    return truth


def _set(d: dict, path: tuple, value) -> None:
    *head, last = path
    for h in head:
        d = d.setdefault(h, {})
    d[last] = value
