"""Items of one layout for every sample of a dataset (the PyTorch view's contract).

``torch.utils.data.DataLoader``'s default collate stacks every key of a
batch, so each item of a dataset must have the same keys, shapes and dtypes
whatever its tier. An :class:`ItemTemplate` fixes them once per dataset:
shapes come from the samples' recorded layer schemas (``meta.json["layers"]``)
and the rig (``meta.json["onboard"]["sensors"]`` / ``["rig"]`` shapes), never
from the item being read, and :meth:`ItemTemplate.item` fills what a sample
lacks or what an inactive sensor left: NaN (floats), False (masks), 0
(integers). Nothing here imports torch.

Key naming (the table of keys is in :class:`TorchView`):

* a sensor file's channel ``<sensor>.<quantity>`` is the key of
  :data:`~landsafe.datasets.layers.SENSOR_LAYERS` (``camera.Y`` -> ``camera``,
  ``lidar.range`` -> ``lidar_range``...) or ``<sensor>_<quantity>`` for a
  channel that table does not list; ``<sensor>.valid`` is ``valid_<sensor>``;
* a label channel ``<stem>.<key>`` is ``<stem>_<key>`` (``labels_safe``,
  ``labels_terrain_slope_deg``);
* a truth array is ``truth_`` + its key path in ``Sample.truth`` joined by
  ``_`` (``truth_camera_points`` (H, W, 3), ``truth_hazards_camera_rock``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import NamedTuple

import numpy as np

from landsafe.datasets.layers import LABEL_STEMS, SENSOR_LAYERS, join_truth
from landsafe.terrain.config import LandsafeError

__all__ = ["Field", "ItemTemplate", "TorchView", "SCALAR_FIELDS"]

#: Unsigned integers widen to the signed type that holds them (torch batches signed ones).
_WIDEN = {np.dtype(np.uint16): np.dtype(np.int32), np.dtype(np.uint32): np.dtype(np.int64),
          np.dtype(np.uint64): np.dtype(np.int64)}
_ATTR = {(stem, channel): attr for stem, attr, channel, _ in SENSOR_LAYERS}


class Field(NamedTuple):
    """One key of an item: its shape and dtype, and where it is read from.

    ``kind`` is ``"scalar"`` (from ``meta.json``), ``"layer"`` (channel
    ``channel`` of file ``stem``), ``"truth"`` (the truth array at key path
    ``path`` rebuilt from file ``stem``) or ``"truth_valid"`` (the truth
    file's ``valid`` channel; where a file has none, every float channel of it
    was finite, :func:`~landsafe.datasets.layers.truth_layers`). ``sensor`` is
    the sensor the array belongs to (None: the frame's).
    """

    key: str
    shape: tuple[int, ...]
    dtype: np.dtype
    kind: str
    sensor: str | None = None
    stem: str | None = None
    channel: str | None = None
    path: tuple[str, ...] | None = None
    group: str = "onboard"  # "onboard", "labels" or "truth"

    def fill(self) -> np.ndarray:
        """The array of an absent or inactive entry: NaN, False or 0."""
        if self.dtype.kind == "f":
            return np.full(self.shape, np.nan, self.dtype)
        return np.zeros(self.shape, self.dtype)


#: The per-frame keys of every item (python scalars collate to 1-D tensors).
SCALAR_FIELDS = (
    Field("tier", (), np.dtype(np.int64), "scalar"),
    Field("altitude", (), np.dtype(np.float64), "scalar"),
    Field("time", (), np.dtype(np.float64), "scalar"),
    Field("nav_pose", (4, 4), np.dtype(np.float64), "scalar"),
    Field("angular_rate", (3,), np.dtype(np.float64), "scalar"),
    Field("sun_direction", (3,), np.dtype(np.float64), "scalar"),
    Field("grid", (3,), np.dtype(np.float64), "scalar"),
)
_TRUTH_SCALARS = (
    Field("truth_pose", (4, 4), np.dtype(np.float64), "scalar", group="truth"),
    Field("truth_altitude", (), np.dtype(np.float64), "scalar", group="truth"),
)


def _item_dtype(recorded: str) -> np.dtype:
    dt = np.dtype(recorded)
    return _WIDEN.get(dt, dt)


def _channel_shape(info: dict) -> tuple[int, ...]:
    return tuple(int(n) for n in info.get("array_shape", info["shape"]))


def _flatten(d: dict, prefix: str = "truth_") -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """``truth_<k1>_<k2>...`` -> (key path, array) for the arrays of a nested mapping."""
    out = {}

    def walk(node, path):
        for k, v in node.items():
            if isinstance(v, dict):
                walk(v, (*path, str(k)))
            elif isinstance(v, np.ndarray):
                p = (*path, str(k))
                out[prefix + "_".join(p)] = (p, v)

    walk(d, ())
    return out


def _zeros(schema: dict) -> dict[str, np.ndarray]:
    """Arrays of a layer's recorded dtypes and shapes (to derive truth keys from a schema)."""
    return {c: np.zeros(_channel_shape(i), np.dtype(i["dtype"]))
            for c, i in schema["channels"].items()}


def _rig(meta: dict) -> dict[str, dict]:
    """Sensor name -> its settings (onboard ``sensors`` first, else the recipe's ``rig``)."""
    onboard = (meta.get("onboard") or {}).get("sensors") or {}
    rig = {k: v for k, v in (meta.get("rig") or {}).items()
           if isinstance(v, dict) and "shape" in v}
    return {**rig, **{k: v for k, v in onboard.items() if isinstance(v, dict)}}


def _active(meta: dict) -> set[str]:
    onboard = meta.get("onboard") or {}
    return set(onboard.get("active", meta.get("active", ())))


class ItemTemplate:
    """The keys, shapes and dtypes of a dataset's items (:class:`Field` by key).

    Build it with :meth:`from_samples` from a few samples that between them
    cover every tier (``Dataset.item_template`` picks them); every key any of
    them has is in it, for every sensor of the rig.
    """

    def __init__(self, fields: Iterable[Field], sensors: Sequence[str], source: Sequence[str],
                 channels: dict[str, set[str]] | None = None):
        self.fields: dict[str, Field] = {f.key: f for f in fields}
        self.sensors = tuple(sensors)
        self.source = tuple(source)  # the sample ids it was derived from
        #: file stem -> the channels the template's samples recorded in it
        self.channels = {k: set(v) for k, v in (channels or {}).items()}

    def __repr__(self) -> str:
        return f"ItemTemplate({len(self.fields)} keys, sensors={self.sensors})"

    @classmethod
    def from_samples(cls, samples: Sequence) -> ItemTemplate:
        """Union of the layouts of ``samples`` (objects with ``meta`` and ``id``).

        Raises :class:`LandsafeError` if two samples record one key with
        different shapes or dtypes.
        """
        rig: dict[str, dict] = {}
        for s in samples:
            for k, v in _rig(s.meta).items():
                rig.setdefault(k, v)
        sensors = tuple(rig)
        fields: dict[str, Field] = {}
        origin: dict[str, str] = {}

        def add(f: Field, sample_id: str) -> None:
            old = fields.get(f.key)
            if old is None:
                fields[f.key], origin[f.key] = f, sample_id
            elif (old.shape, old.dtype) != (f.shape, f.dtype):
                raise LandsafeError(
                    f"{f.key}: {sample_id} has shape {f.shape} {f.dtype}, {origin[f.key]} "
                    f"{old.shape} {old.dtype}; the samples of one dataset must agree")

        for f in SCALAR_FIELDS:
            fields[f.key] = f
        for s in sensors:
            fields[f"active_{s}"] = Field(f"active_{s}", (), np.dtype(bool), "scalar", sensor=s)
        channels: dict[str, set[str]] = {}
        for s in samples:
            for stem, schema in s.meta["layers"].items():
                channels.setdefault(stem, set()).update(schema["channels"])
            for f in _layer_fields(s.meta["layers"], sensors):
                add(f, s.id)
        for f in _rig_fields(rig, fields):
            fields.setdefault(f.key, f)
        for f in fields.values():
            if f.channel is not None:
                channels.setdefault(f.stem, set()).add(f.channel)
        for f in _TRUTH_SCALARS:
            fields[f.key] = f
        return cls(_ordered(fields.values(), sensors), sensors, [s.id for s in samples], channels)

    def select(self, *, truth: bool = False, sensors: Sequence[str] | None = None,
               labels: Sequence[str] = LABEL_STEMS) -> list[Field]:
        """The fields of a view: ``sensors`` (default all), ``labels`` stems, truth or not."""
        if isinstance(sensors, str):
            sensors = (sensors,)
        chosen = self.sensors if sensors is None else tuple(sensors)
        unknown = [s for s in chosen if s not in self.sensors]
        if unknown:
            raise LandsafeError(f"sensors = {', '.join(map(repr, unknown))}: unknown sensor; "
                                f"this dataset's rig has {', '.join(self.sensors)}")
        if isinstance(labels, str):
            labels = (labels,)
        bad = [x for x in labels if x not in LABEL_STEMS]
        if bad:
            raise LandsafeError(f"labels = {', '.join(map(repr, bad))}: expected some of "
                                f"{', '.join(LABEL_STEMS)}")
        out = []
        for f in self.fields.values():
            if f.group == "truth" and not truth:
                continue
            if f.group == "labels" and f.stem not in labels:
                continue
            if f.sensor is not None and f.sensor not in chosen:
                continue
            out.append(f)
        return out

    def item(self, sample, fields: Sequence[Field]) -> dict:
        """``sample`` as a dict of exactly ``fields`` (values filled where absent or inactive)."""
        meta = sample.meta
        active = _active(meta)
        schemas = meta["layers"]
        out: dict = {"id": sample.id}
        by_stem: dict[str, list[Field]] = {}
        for f in fields:
            if f.kind == "scalar":
                out[f.key] = _scalar(f, meta, active)
            else:
                by_stem.setdefault(f.stem, []).append(f)
        for stem, group in by_stem.items():
            sensor = group[0].sensor
            if stem not in schemas or (sensor is not None and sensor not in active):
                values = {}
            elif group[0].group == "truth":
                values = self._truth(sample, stem, group)
            else:
                values = self._layer(sample, stem)
            for f in group:
                a = values.get(f.key)
                out[f.key] = f.fill() if a is None else _conform(f, a, sample)
        return {k: out[k] for k in ("id", *(f.key for f in fields))}

    def _check_channels(self, sample, stem: str) -> None:
        recorded = set(sample.meta["layers"][stem]["channels"])
        extra = sorted(recorded - self.channels.get(stem, set()))
        if extra:
            raise LandsafeError(
                f"{sample.path}: {stem}.exr has channels {', '.join(extra)} that the dataset's "
                f"item template (from samples {', '.join(self.source)}) lacks")

    def _layer(self, sample, stem: str) -> dict[str, np.ndarray]:
        self._check_channels(sample, stem)
        keys = {f.channel: f.key for f in self.fields.values() if f.stem == stem}
        return {keys[c]: a for c, a in sample.layer(stem).items()}

    def _truth(self, sample, stem: str, group: list[Field]) -> dict[str, np.ndarray]:
        self._check_channels(sample, stem)
        chans = sample.layer(stem)
        truth = join_truth({stem: chans}, sample.meta["layers"], {})
        values = {k: a for k, (_, a) in _flatten(truth).items()}
        for f in group:
            if f.kind == "truth_valid" and f.key not in values:
                floats = [a for a in chans.values() if a.dtype.kind == "f"]
                values[f.key] = np.logical_and.reduce([np.isfinite(a) for a in floats])
        return values


def _layer_fields(schemas: dict, sensors: Sequence[str]) -> list[Field]:
    """The fields of one sample's recorded layers."""
    out = []
    for stem, schema in sorted(schemas.items()):
        chans = schema["channels"]
        if stem in LABEL_STEMS:
            for c, info in chans.items():
                key = f"{stem}_{c.split('.', 1)[1]}"
                out.append(Field(key, _channel_shape(info), _item_dtype(info["dtype"]), "layer",
                                 stem=stem, channel=c, group="labels"))
        elif stem.startswith("truth_"):
            out.extend(_truth_fields(stem, schema, schemas, sensors))
        else:
            for c, info in chans.items():
                sensor, _, quantity = c.partition(".")
                key = (_ATTR.get((stem, c)) or
                       (f"valid_{sensor}" if quantity == "valid" else c.replace(".", "_")))
                out.append(Field(key, _channel_shape(info), _item_dtype(info["dtype"]), "layer",
                                 sensor=sensor if sensor in sensors else None,
                                 stem=stem, channel=c))
    return out


def _truth_fields(stem: str, schema: dict, schemas: dict, sensors) -> list[Field]:
    """Fields of a truth file, keyed as ``Sample.truth`` nests its arrays."""
    name = stem[len("truth_"):]
    sensor = name if name in sensors else None
    truth = join_truth({stem: _zeros(schema)}, schemas, {})
    out = []
    for key, (path, a) in _flatten(truth).items():
        valid = path == (f"{name}_valid",)
        out.append(Field(key, a.shape, _item_dtype(str(a.dtype)),
                         "truth_valid" if valid else "truth", sensor=sensor, stem=stem,
                         channel="valid" if valid else None, path=path, group="truth"))
    if any(np.dtype(i["dtype"]).kind == "f" for i in schema["channels"].values()):
        # truth_layers writes `valid` only where some float is NaN: every item gets it
        key = f"truth_{name}_valid"
        if all(f.key != key for f in out):
            out.append(Field(key, _channel_shape(next(iter(schema["channels"].values()))),
                             np.dtype(bool), "truth_valid", sensor=sensor, stem=stem,
                             channel="valid", path=(f"{name}_valid",), group="truth"))
    return out


def _rig_fields(rig: dict[str, dict], have: dict[str, Field]) -> list[Field]:
    """The sensor arrays of :data:`SENSOR_LAYERS` from the rig shapes (where no sample had them).

    ``radar_waveform`` is ``(rows, cols, n_bins)``; ``camera_counts`` int32.
    """
    out = []
    for stem, attr, channel, primary in SENSOR_LAYERS:
        sensor = channel.split(".", 1)[0]
        if sensor not in rig or "shape" not in rig[sensor]:
            continue
        shape = tuple(int(n) for n in rig[sensor]["shape"])
        if attr == "radar_waveform":
            if "n_bins" not in rig[sensor]:
                continue
            shape = (*shape, int(rig[sensor]["n_bins"]))
        dt = np.dtype(np.int32) if attr == "camera_counts" else np.dtype(np.float32)
        if attr not in have:
            out.append(Field(attr, shape, dt, "layer", sensor=sensor, stem=stem, channel=channel))
        if primary and f"valid_{sensor}" not in have:
            out.append(Field(f"valid_{sensor}", shape, np.dtype(bool), "layer", sensor=sensor,
                             stem=stem, channel=f"{sensor}.valid"))
    return out


def _ordered(fields: Iterable[Field], sensors: Sequence[str]) -> list[Field]:
    """Scalars, then each sensor's arrays, labels, truth (each sorted by key)."""
    rank = {"onboard": 0, "labels": 1, "truth": 2}
    srank = {s: i for i, s in enumerate(sensors)}

    def order(f: Field):
        return (rank[f.group], f.kind != "scalar", srank.get(f.sensor, -1), f.key)

    return sorted(fields, key=order)


def _scalar(f: Field, meta: dict, active: set[str]):
    onboard = meta.get("onboard") or {}
    if f.key == "tier":
        return int(onboard.get("tier", meta.get("tier", 0)))
    if f.key.startswith("active_"):
        return f.sensor in active
    if f.key in ("altitude", "time"):
        return float(onboard.get(f.key, np.nan))
    if f.key == "truth_altitude":
        return float((meta.get("truth") or {}).get("altitude", np.nan))
    if f.key == "nav_pose":
        v = onboard.get("nav_pose")
    elif f.key == "truth_pose":
        v = (meta.get("truth") or {}).get("pose")
    elif f.key == "angular_rate":
        v = onboard.get("angular_rate")
    elif f.key == "sun_direction":
        v = (onboard.get("sun") or meta.get("sun") or {}).get("direction")
    elif f.key == "grid":
        g = meta["grid"]
        v = [g["x0"], g["y0"], g["cell"]]
    else:  # pragma: no cover - every scalar field is listed above
        raise KeyError(f.key)
    return f.fill() if v is None else np.asarray(v, dtype=f.dtype).reshape(f.shape)


def _conform(f: Field, a: np.ndarray, sample) -> np.ndarray:
    if a.shape != f.shape:
        raise LandsafeError(f"{sample.path}: {f.key} has shape {a.shape}; this dataset's items "
                            f"have {f.shape}")
    return a if a.dtype == f.dtype else a.astype(f.dtype)


class TorchView:
    """Map-style view (``len``, ``[i]``) of a dataset for ``torch.utils.data.DataLoader``.

    Every item is a plain dict of numpy arrays, python scalars and the id
    string, with the same keys, shapes and dtypes for every sample of the
    dataset, whatever its tier, so the default collate batches any mix of
    tiers. Arrays of an inactive sensor (``active_<sensor>`` False), or that a
    sample lacks, are NaN (floats), False (masks) or 0 (integers). Nothing
    here imports torch; ``view.spec`` lists the keys with their shapes and dtypes.

    ==============================  ====================  =========  ============================
    key                             shape                 dtype      meaning
    ==============================  ====================  =========  ============================
    ``id``                          --                    str        sample id
    ``tier``                        --                    int        altitude tier (1, 2, 3)
    ``altitude``                    --                    float      navigation altitude (m)
    ``time``                        --                    float      frame time (s)
    ``nav_pose``                    (4, 4)                float64    navigation world-from-sensor
    ``angular_rate``                (3,)                  float64    rad/s, sensor frame
    ``sun_direction``               (3,)                  float64    unit vector toward the sun
    ``grid``                        (3,)                  float64    x0, y0, cell of the grid (m)
    ``active_<sensor>``             --                    bool       sensor active in this tier
    ``camera``                      (H, W)                float32    radiance W m^-2 sr^-1
    ``camera_counts``               (H, W)                int32      DN (0 where inactive)
    ``valid_<sensor>``              sensor shape          bool       finite return
    ``lidar_range``                 (rows, cols)          float32    m along the ray
    ``lidar_intensity``             (rows, cols)          float32    relative return power
    ``radar_range``                 (rows, cols)          float32    m along the beam
    ``radar_window_start``          (rows, cols)          float32    m, range of bin 0
    ``radar_waveform``              (rows, cols, n_bins)  float32    power per range bin
    ``<sensor>_<quantity>``         as stored             as stored  further sensor channels
    ``labels_<key>``                (ny, nx)              bool/f32   pose-consistent cell labels
    ``labels_terrain_<key>``        (ny, nx)              bool/f32   terrain-fixed cell labels
    ``truth_<sensor>_points``       sensor shape + (3,)   float32    true hit XYZ (terrain frame)
    ``truth_<sensor>_true_range``   sensor shape          float32    true range (m)
    ``truth_<sensor>_<name>``       sensor shape          as stored  further truth images
    ``truth_<sensor>_valid``        sensor shape          bool       every truth float finite
    ``truth_hazards_<sensor>_<k>``  sensor shape          bool       pixel on a rock / crater
    ``truth_pose``                  (4, 4)                float64    true world-from-sensor
    ``truth_altitude``              --                    float      true altitude (m)
    ==============================  ====================  =========  ============================

    ``truth_*`` keys only with ``truth=True``; a sensor's keys (its arrays,
    ``valid_``, ``active_`` and truth) only for the ``sensors`` chosen;
    ``labels_terrain_*`` only if ``"labels_terrain"`` is in ``labels``. The
    truth keys are those the dataset's files hold (derived, not listed here),
    for each sensor of the rig. ``transform(item) -> item`` runs last.
    """

    def __init__(self, dataset, template: ItemTemplate, *, truth: bool = False,
                 sensors: Sequence[str] | None = None, labels: Sequence[str] = LABEL_STEMS,
                 transform: Callable[[dict], dict] | None = None):
        if transform is not None and not callable(transform):
            raise LandsafeError(f"transform = {transform!r}: expected a callable item -> item")
        self.dataset = dataset
        self.template = template
        self.truth = truth
        self.fields = template.select(truth=truth, sensors=sensors, labels=labels)
        self.transform = transform

    def __repr__(self) -> str:
        return f"TorchView({len(self)} items, {len(self.fields) + 1} keys)"

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} items")
        item = self.template.item(self.dataset[i], self.fields)
        return self.transform(item) if self.transform is not None else item

    @property
    def keys(self) -> list[str]:
        """The keys of every item (before ``transform``)."""
        return ["id", *(f.key for f in self.fields)]

    @property
    def spec(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Key -> (shape, dtype) of every item (``id`` is a str; before ``transform``)."""
        return {f.key: (f.shape, f.dtype) for f in self.fields}
