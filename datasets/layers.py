"""From an observation to named EXR layers and back (the on-disk schema).

Sensor files (one EXR per sensor, channels named ``<sensor>.<quantity>``)::

    camera.exr          camera.Y (float32 linear image, W m^-2 sr^-1),
                        camera.counts (uint16 DN), camera.valid (1 = finite camera.Y)
    lidar.exr           lidar.range (m along the ray), lidar.intensity, lidar.valid
    radar.exr           radar.range (m along the beam), radar.window_start, radar.valid
    radar_waveform.exr  radar.waveform: (rows * cols, n_bins), beam-major
    camera.png          camera.counts as a 16-bit grayscale PNG (where the camera is
                        active): value = DN << (16 - bit_depth), sBIT = bit_depth

Truth files, one per sensor (``truth_<sensor>.exr``): ``points.X/Y/Z``
(true hit point, terrain frame, m), ``true_range``, optionally ``depth``
(z along the boresight, m: ``[output] z_depth`` / ``render frame --z-depth``),
the hazard masks ``hazard.rock`` / ``hazard.crater`` and the sensor's other
truth images (``radiance``, ``dropout``), plus ``valid`` (1 where every float
channel is finite; NaN = no hit). Labels (the ``(ny, nx)`` safety grid, see
:mod:`landsafe.terrain.truth`), two sets: ``labels.exr`` (pose-consistent:
each onboard cell judged where the sensors observed it) and
``labels_terrain.exr`` (terrain-fixed), channels ``<stem>.<key>``: the bool
masks of :data:`LABEL_MASKS` (``safe``, ``slope``, ``rock``, ``crater``,
``roughness``, ``assessable``, ``assessable_<cause>``) and the float layers
(``unsafe_fraction``, ``safe_fraction``, ``<cause>_fraction``,
``fraction_se``, ``slope_deg``, ``roughness_m``, ``rock_height_m``).

Storage (schema 2.0, :mod:`landsafe.terrain.exr`): bool masks are HALF
channels holding 0.0 / 1.0, integer channels (``camera.counts``) FLOAT
holding the exact integers, floats FLOAT; every common EXR reader reads them
as floats with the right values. Files of earlier datasets hold UINT channels
for masks and counts; :func:`decode_layer` reads both.

Every file's channels, their original dtypes and shapes and, for truth
channels, the key they came from are recorded in ``meta.json`` under
``layers``: :mod:`landsafe.datasets.check` verifies files against it and
:mod:`landsafe.datasets.reader` decodes with it, so arrays come back with the
dtype, shape and key they were rendered with. Each EXR also describes itself
in its header (:func:`layer_attributes`): ``landsafe:schema_version``,
``landsafe:sample``, ``landsafe:layer``, ``landsafe:dtype:<channel>`` and
``landsafe:units:<channel>``, the conventions (``landsafe:convention:<key>``,
:data:`landsafe.datasets.conventions.CONVENTIONS`); sensor and truth files add
``landsafe:sensor``, the sensor's ``landsafe:intrinsics`` (3x3 ``K``, m33d) and
``landsafe:world_from_sensor`` (4x4, m44d) with ``landsafe:pose_kind``: the
navigation pose (onboard) in sensor files, the true pose in truth files.
Label files add ``landsafe:grid`` (x0, y0, cell; m).
"""
from __future__ import annotations

import numpy as np

from landsafe.datasets.conventions import CONVENTIONS, SCHEMA_VERSION, UNITS
from landsafe.terrain.frames import boresight_depth, intrinsics_matrix
from landsafe.terrain.png import png16_bytes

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
    "channel_units",
    "layer_attributes",
    "sensor_intrinsics",
    "with_z_depth",
    "image_files",
    "encode_images",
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


#: Truth keys that hold a matrix, not an image (written into meta.json).
_MATRIX_KEYS = frozenset({"pose"})


def _is_image(v, key: str) -> bool:
    """Whether truth value ``v`` at ``key`` is an image (an EXR channel), by its name, not its
    shape: a 4 x 4 sensor's range image is an image; the 4 x 4 ``pose`` is not."""
    return isinstance(v, np.ndarray) and v.ndim >= 2 and key not in _MATRIX_KEYS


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
        if not _is_image(v, path[-1]):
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
            elif not _is_image(v, str(k)):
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
    """Channels read from an EXR back in their recorded dtypes and shapes.

    HALF 0/1 masks become bool, FLOAT integers their integer dtype (exact), as
    do the UINT channels of files written before schema 2.0.
    """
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


# -- self-description: units, header attributes, intrinsics, z-depth, the camera PNG ----

def _sensor_of(stem: str) -> str | None:
    """The sensor a file belongs to (``radar_waveform`` and ``truth_radar``: radar)."""
    name = stem[len("truth_"):] if stem.startswith("truth_") else stem.split("_", 1)[0]
    return name if name in _SENSORS else None


def channel_units(channel: str, dtype) -> str | None:
    """Units of a channel, from :data:`~landsafe.datasets.conventions.UNITS` and key suffixes.

    Masks (bool) read ``mask: 1 = true, 0 = false`` (``valid``: finite / NaN);
    ``<name>_deg`` degrees, ``<name>_m`` metres, fractions 0..1. None if unknown.
    """
    if np.dtype(dtype) == bool:
        if channel.rsplit(".", 1)[-1] == "valid":
            return "mask: 1 = valid (finite values), 0 = no valid value (NaN)"
        return "mask: 1 = true, 0 = false"
    head, _, key = channel.rpartition(".")
    for name in (channel, head, key):
        if name in UNITS:
            return UNITS[name]
    if key == "radiance":
        return UNITS["camera.Y"]
    if key.endswith("_deg"):
        return "deg"
    if key.endswith("_m"):
        return "m"
    if "fraction" in key:
        return "fraction (0..1) of the cell's landing positions"
    return None


def sensor_intrinsics(sensors: dict) -> dict[str, list]:
    """``{sensor: 3x3 K}`` (lists) of onboard sensor meta with ``shape`` and ``fov_deg``.

    :func:`landsafe.terrain.frames.intrinsics_matrix`; the lidar's ``fov_deg``
    in its meta is the angle its scan rays span, so ``K`` maps its rays too.
    """
    out = {}
    for name, m in sorted((sensors or {}).items()):
        if isinstance(m, dict) and m.get("shape") and m.get("fov_deg"):
            out[name] = intrinsics_matrix(tuple(m["shape"]), float(m["fov_deg"])).tolist()
    return out


def with_z_depth(truth: dict) -> dict:
    """``truth`` plus ``<sensor>_depth`` (float32, m) for every ``<sensor>_points`` array.

    z along the boresight of the true ``truth["pose"]``
    (:func:`landsafe.terrain.frames.boresight_depth`), NaN where there is no hit;
    the truth writer puts it in ``truth_<sensor>.exr`` as channel ``depth``.
    """
    out = dict(truth)
    pose = truth.get("pose")
    for s in _SENSORS:
        pts = truth.get(f"{s}_points")
        if pose is not None and isinstance(pts, np.ndarray):
            out[f"{s}_depth"] = boresight_depth(pose, pts).astype(np.float32)
    return out


def image_files(layers: dict[str, dict[str, np.ndarray]], meta: dict) -> dict:
    """The ``meta.json["images"]`` record: ``camera.png`` where the camera is active.

    ``{"camera.png": {"channel": "camera.counts", "bit_depth": b, "shift": 16 - b}}``
    with ``b`` the camera's ``bit_depth`` (onboard meta; 16 if it has none).
    """
    counts = layers.get("camera", {}).get("camera.counts")
    if counts is None or "camera" not in meta.get("active", []):
        return {}
    cam = (meta.get("onboard", {}).get("sensors") or {}).get("camera") or {}
    bits = int(cam.get("bit_depth", 16))
    return {"camera.png": {"channel": "camera.counts", "bit_depth": bits, "shift": 16 - bits,
                           "format": "PNG 16-bit grayscale, value = counts << shift (sBIT = "
                                     "bit_depth): counts = value >> shift"}}


def encode_images(layers: dict[str, dict[str, np.ndarray]], meta: dict) -> dict[str, bytes]:
    """The files of ``meta["images"]`` as bytes (16-bit PNGs of integer channels)."""
    out = {}
    for name, rec in sorted((meta.get("images") or {}).items()):
        stem = rec["channel"].split(".", 1)[0]
        counts = np.asarray(layers[stem][rec["channel"]])
        bits = int(rec["bit_depth"])
        text = {"Title": f"{rec['channel']} of landsafe sample {meta.get('sample')}",
                "Description": f"{UNITS.get(rec['channel'], '')}; {bits}-bit values shifted "
                               f"left by {rec['shift']} (sBIT {bits}): "
                               f"{rec['channel']} = value >> {rec['shift']}",
                "Software": f"landsafe (sample schema {SCHEMA_VERSION})"}
        out[name] = png16_bytes(counts, bits=bits, text=text)
    return out


def _matrix(v, shape) -> np.ndarray | None:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return None
    return a if a.shape == shape and np.isfinite(a).all() else None


def layer_attributes(stem: str, channels: dict[str, np.ndarray], meta: dict) -> dict:
    """The EXR header attributes of ``<stem>.exr`` (see the module docstring).

    ``channels`` are the file's arrays in their original dtypes; ``meta`` the
    sample's ``meta.json`` (its ``sample``, ``onboard``, ``truth``, ``intrinsics``,
    ``grid``). Deterministic: values only from those.
    """
    attrs: dict = {"landsafe:schema_version": SCHEMA_VERSION, "landsafe:layer": stem}
    if meta.get("sample") is not None:
        attrs["landsafe:sample"] = str(meta["sample"])
    for key, text in CONVENTIONS.items():
        if isinstance(text, str):
            attrs[f"landsafe:convention:{key}"] = text
    valid = next((c for c in channels if c.rsplit(".", 1)[-1] == "valid"), None)
    if valid is not None:
        attrs["landsafe:valid"] = valid
    for c, a in channels.items():
        a = np.asarray(a)
        attrs[f"landsafe:dtype:{c}"] = str(a.dtype)
        units = channel_units(c, a.dtype)
        if units:
            attrs[f"landsafe:units:{c}"] = units
        if a.ndim != 2:
            attrs[f"landsafe:array_shape:{c}"] = np.array(a.shape, dtype=np.int32)
    sensor = _sensor_of(stem)
    if sensor is not None:
        attrs["landsafe:sensor"] = sensor
        k = _matrix((meta.get("intrinsics") or {}).get(sensor), (3, 3))
        if k is not None:
            attrs["landsafe:intrinsics"] = k
        truth = stem.startswith("truth_")
        src = meta.get("truth" if truth else "onboard")
        pose = (_matrix(src.get("pose" if truth else "nav_pose"), (4, 4))
                if isinstance(src, dict) else None)
        if pose is not None:
            attrs["landsafe:world_from_sensor"] = pose
            attrs["landsafe:pose_kind"] = ("true pose (meta.json truth.pose)" if truth else
                                           "navigation estimate (meta.json onboard.nav_pose)")
        bin_m = ((meta.get("onboard", {}).get("sensors") or {}).get(sensor) or {}).get("bin_m")
        if stem == "radar_waveform" and bin_m is not None:
            attrs["landsafe:bin_m"] = float(bin_m)  # bin i starts at radar.window_start + i bin_m
    grid = meta.get("grid") or {}
    if stem in LABEL_STEMS and all(k in grid for k in ("x0", "y0", "cell")):
        attrs["landsafe:grid"] = np.array([grid["x0"], grid["y0"], grid["cell"]], dtype=float)
    return attrs
