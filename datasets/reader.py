"""Read a dataset: ``landsafe.datasets.open(DIR)``.

>>> ds = landsafe.datasets.open("build/datasets/small")
>>> len(ds), ds.counts()
>>> s = ds.split("train").tier(3)[0]
>>> s.observation.lidar_range.shape, s.observation.meta["nav_pose"]
>>> s.labels.safe.mean(), s.grid.cell

A :class:`Sample` loads its files lazily and caches them. The onboard view
(``sample.observation``, an :class:`OnboardObservation`) carries the sensor
arrays and the onboard metadata of the observation ``render_frame`` returns,
and nothing else: it has no ``truth`` and no way back to the sample. Ground
truth is in ``sample.truth``, ``sample.labels`` (pose-consistent),
``sample.labels_terrain`` (terrain-fixed) and ``sample.meta["truth"]``.

PyTorch: a :class:`Dataset` is map-style (``len`` and integer indexing);
``ds.torch_view(truth=..., sensors=..., transform=...)`` returns a
:class:`TorchView` whose items are plain dicts of numpy arrays and scalars
with the same keys, shapes and dtypes for every sample (inactive sensors
NaN-filled; the key table is in :class:`TorchView`), which
``torch.utils.data.DataLoader``'s default collate turns into batched tensors
across tiers. Nothing here imports torch.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable, Iterator
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np

from landsafe.datasets.items import ItemTemplate, TorchView
from landsafe.datasets.layers import LABEL_STEMS, SENSOR_LAYERS, decode_layer, join_truth
from landsafe.render.observation import OnboardObservation
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.exr import read_exr
from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.paths import UnsafePathError, check_plain_name, confined

__all__ = ["open_dataset", "open_sample", "Dataset", "Sample", "OnboardInputs",
           "OnboardObservation", "CellLabels", "TorchView"]


class OnboardInputs(NamedTuple):
    """The onboard inputs of one frame, in the order ``OnboardPipeline.run`` takes them."""

    observation: OnboardObservation
    meta: dict
    grid: SafetyGrid
    lander: LanderSpec


class CellLabels:
    """Cell-level ground truth of a sample's safety grid, ``(ny, nx)`` arrays.

    ``safe``, ``slope``, ``rock``, ``crater``, ``roughness`` are bool masks (a
    hazard mask is True where that test fails at some landing position),
    ``assessable`` and ``assessable_<cause>`` bool; further arrays the ground
    truth provided (``unsafe_fraction``, ``safe_fraction``, ``<cause>_fraction``,
    ``fraction_se``, ``slope_deg``, ``roughness_m``, ``rock_height_m``) are
    attributes too (:mod:`landsafe.terrain.truth`).
    """

    def __init__(self, arrays: dict[str, np.ndarray]):
        self._arrays = dict(arrays)

    def __getattr__(self, name):
        try:
            return self.__dict__["_arrays"][name]
        except KeyError:
            raise AttributeError(name) from None

    def __repr__(self) -> str:
        return f"CellLabels({sorted(self._arrays)})"

    def as_dict(self) -> dict[str, np.ndarray]:
        return dict(self._arrays)


class Sample:
    """One frame of a dataset (files read on first access, then cached)."""

    def __init__(self, root: Path, record: dict):
        self.root = Path(root)
        self.record = record

    def __repr__(self) -> str:
        r = self.record
        return f"Sample({r['sample']!r}, split={r['split']!r}, tier={r['tier']})"

    # manifest fields
    @property
    def id(self) -> str:
        return self.record["sample"]

    @property
    def split(self) -> str:
        return self.record["split"]

    @property
    def tier(self) -> int:
        return int(self.record["tier"])

    @property
    def terrain(self) -> str:
        return self.record["terrain"]

    @cached_property
    def path(self) -> Path:
        """The sample folder: the manifest ``path``, refused unless it resolves (links
        followed) inside the dataset folder (:func:`landsafe.terrain.paths.confined`)."""
        rel = self.record.get("path")
        try:
            return confined(self.root, rel, where="path", what="the dataset folder")
        except UnsafePathError:  # name the manifest line (looked up only now, on failure)
            return confined(self.root, rel, where=_where_in_manifest(self.root, self.record),
                            what="the dataset folder")

    def _file(self, name, key: str) -> Path:
        """``name`` (a file name from ``meta.json``) inside the sample folder, or an error."""
        return confined(self.path, name, where=f"{self.path / 'meta.json'}: {key}",
                        what="the sample folder")

    # files
    @cached_property
    def meta(self) -> dict:
        """The whole ``meta.json`` (onboard meta under ``onboard``, truth under ``truth``)."""
        return json.loads(confined(self.path, "meta.json", where=str(self.path),
                                   what="the sample folder").read_text("utf-8"))

    def layer(self, stem: str) -> dict[str, np.ndarray]:
        """Channels of ``<stem>.exr`` in their recorded dtypes (cached)."""
        cache = self.__dict__.setdefault("_layers", {})
        if stem not in cache:
            schema = self.meta["layers"].get(stem)
            if schema is None:
                raise KeyError(f"{self.path}: no layer {stem!r}; has {sorted(self.meta['layers'])}")
            path = self._file(schema["file"], f"layers.{stem}.file")
            cache[stem] = decode_layer(read_exr(path), schema)
        return cache[stem]

    @property
    def layer_names(self) -> list[str]:
        return sorted(self.meta["layers"])

    @cached_property
    def observation(self) -> OnboardObservation:
        """Sensor arrays and onboard meta: the input of onboard code (no truth in it)."""
        arrays: dict = {}
        for stem, attr, channel, _ in SENSOR_LAYERS:
            arrays[attr] = self.layer(stem).get(channel) if stem in self.meta["layers"] else None
        onboard = {k: v for k, v in self.meta["onboard"].items() if k != "truth"}
        return OnboardObservation(meta=onboard, **arrays)

    @cached_property
    def truth(self) -> dict:
        """Truth arrays (per sensor: true XYZ, hazard masks) and true values (pose...)."""
        layers = {s: self.layer(s) for s in self.layer_names if s.startswith("truth_")}
        return join_truth(layers, self.meta["layers"], self.meta.get("truth", {}))

    @cached_property
    def labels(self) -> CellLabels:
        """Pose-consistent cell labels: each onboard cell judged where the sensors saw it."""
        chans = self.layer("labels")
        return CellLabels({c.split(".", 1)[1]: a for c, a in chans.items()})

    @cached_property
    def labels_terrain(self) -> CellLabels:
        """Terrain-fixed cell labels (the cell at its nominal terrain coordinates)."""
        chans = self.layer("labels_terrain")
        return CellLabels({c.split(".", 1)[1]: a for c, a in chans.items()})

    @cached_property
    def grid(self) -> SafetyGrid:
        """The sample's safety grid (laid out from the navigation pose)."""
        return SafetyGrid.from_dict(self.meta["grid"])

    @cached_property
    def lander(self) -> LanderSpec:
        """The lander the labels were made for (and the onboard chain assumes)."""
        return LanderSpec.coerce(self.meta.get("lander"))

    def onboard_inputs(self) -> OnboardInputs:
        """What the onboard chain reads for this frame; nothing true is in it."""
        return OnboardInputs(self.observation, self.observation.meta, self.grid, self.lander)

    def as_dict(self, *, truth: bool = False, sensors=None, labels=LABEL_STEMS,
                template: ItemTemplate | None = None) -> dict:
        """Plain dict of numpy arrays and scalars (for a DataLoader's default collate).

        The keys are those of :class:`TorchView` (its docstring has the table):
        ``id``, ``tier``, ``altitude``, ``time``, ``nav_pose``, ``angular_rate``,
        ``sun_direction``, ``grid``, ``active_<sensor>``; the sensor arrays
        (``camera``, ``camera_counts`` int32, ``lidar_range``, ``lidar_intensity``,
        ``radar_range``, ``radar_window_start``, ``radar_waveform``) and
        ``valid_<sensor>`` masks of every sensor of the rig, NaN / False / 0
        where the sensor is inactive; ``labels_<name>`` and
        ``labels_terrain_<name>``; with ``truth=True`` the ``truth_*`` arrays,
        ``truth_pose`` and ``truth_altitude``.

        Alone (``template=None``) a sample knows only its own truth files, so
        its truth keys are those of its active sensors; ``Dataset.torch_view``
        passes the dataset's :class:`ItemTemplate`, which has every sensor's.
        """
        template = template or ItemTemplate.from_samples([self])
        return template.item(self, template.select(truth=truth, sensors=sensors, labels=labels))


class Dataset:
    """A dataset folder, or a filtered view of one (map-style: ``len``, ``[i]``)."""

    def __init__(self, root: str | Path, records: list[dict] | None = None):
        self.root = Path(root)
        if records is None:
            records = self._manifest()
            self.__dict__["_all_records"] = records
        self.records = records

    def _manifest(self) -> list[dict]:
        manifest = self.root / "manifest.jsonl"
        if not manifest.exists():
            raise LandsafeError(f"{self.root}: not a dataset (no manifest.jsonl)")
        return [json.loads(line) for line in manifest.read_text("utf-8").splitlines()
                if line.strip()]

    def _view(self, records: list[dict]) -> Dataset:
        """A filtered view sharing this dataset's manifest and item template."""
        view = Dataset(self.root, records)
        for k in ("_all_records", "item_template"):
            if k in self.__dict__:
                view.__dict__[k] = self.__dict__[k]
        return view

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, {len(self)} samples)"

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return self._view(self.records[i])
        return Sample(self.root, self.records[int(i)])

    def __iter__(self) -> Iterator[Sample]:
        for r in self.records:
            yield Sample(self.root, r)

    def where(self, predicate: Callable[[dict], bool]) -> Dataset:
        """Samples whose manifest record satisfies ``predicate``."""
        return self._view([r for r in self.records if predicate(r)])

    def split(self, name: str) -> Dataset:
        """Samples of split ``name`` (``train``, ``val``, ``test``)."""
        return self.where(lambda r: r["split"] == name)

    def tier(self, t: int) -> Dataset:
        """Samples of tier ``t`` (1, 2, 3)."""
        return self.where(lambda r: int(r["tier"]) == int(t))

    def terrain(self, terrain_id: str) -> Dataset:
        return self.where(lambda r: r["terrain"] == terrain_id)

    @property
    def terrains(self) -> list[str]:
        return sorted({r["terrain"] for r in self.records})

    def counts(self) -> dict:
        """Samples per (split, tier)."""
        return dict(sorted(Counter((r["split"], int(r["tier"])) for r in self.records).items()))

    @cached_property
    def recipe(self):
        """The dataset's ``recipe.toml`` as a :class:`~landsafe.datasets.recipe.Recipe`
        (checked as a recipe, not against the renderer or its DEM: reading needs neither)."""
        from landsafe.datasets.recipe import load_recipe

        return load_recipe(self.root / "recipe.toml", check_deep=False)

    def catalogue(self, terrain_id: str) -> dict:
        """The hazard catalogue of a terrain (``terrains/<id>/catalogue.json``)."""
        check_plain_name(terrain_id, where=f"{self.root / 'manifest.jsonl'}: terrain")
        path = confined(self.root, f"terrains/{terrain_id}/catalogue.json",
                        where=f"terrain {terrain_id}: catalogue", what="the dataset folder")
        return json.loads(path.read_text())

    @cached_property
    def item_template(self) -> ItemTemplate:
        """The keys, shapes and dtypes of every item of this dataset (cached).

        Derived from the whole dataset's manifest, not this view's, so every
        view of one dataset has the same keys: from the first sample of each
        tier and, for a sensor active in none of them, the first sample where
        it is active (``meta.json`` only; no image is read).
        """
        records = self.__dict__.get("_all_records")
        if records is None:
            records = self.__dict__["_all_records"] = self._manifest()
        chosen, tiers = [], set()
        for r in records:
            if int(r["tier"]) not in tiers:
                tiers.add(int(r["tier"]))
                chosen.append(Sample(self.root, r))
        seen = {s for x in chosen for s in (x.meta.get("onboard") or {}).get("active", ())}
        rig = {s for x in chosen for s in (x.meta.get("onboard") or {}).get("sensors", {})}
        for r in records:
            if rig <= seen:
                break
            s = Sample(self.root, r)
            if set(s.meta["onboard"].get("active", ())) - seen:
                chosen.append(s)
                seen |= set(s.meta["onboard"]["active"])
        return ItemTemplate.from_samples(chosen)

    def torch_view(self, *, truth: bool = False, sensors=None, labels=LABEL_STEMS,
                   transform=None) -> TorchView:
        """Map-style view for ``torch.utils.data.DataLoader``: one item layout for every sample.

        Parameters
        ----------
        truth : bool
            Add the ``truth_*`` arrays of every sensor of the rig (NaN / False
            where a sensor is inactive), ``truth_pose`` and ``truth_altitude``.
        sensors : sequence of str, optional
            Only these sensors' keys (default: every sensor of the rig);
            an unknown name is an error.
        labels : sequence of str
            Label sets to include: ``"labels"`` (pose-consistent) and/or
            ``"labels_terrain"`` (terrain-fixed); ``()`` for none.
        transform : callable, optional
            ``transform(item) -> item``, applied last (must pickle for
            ``num_workers > 0``).

        The keys are tabulated in :class:`TorchView`; ``view.spec`` gives
        each one's shape and dtype.
        """
        return TorchView(self, self.item_template, truth=truth, sensors=sensors, labels=labels,
                         transform=transform)


def _where_in_manifest(root: Path, record: dict) -> str:
    """``"<root>/manifest.jsonl line N: path"`` for the line holding ``record`` (for errors)."""
    manifest = Path(root) / "manifest.jsonl"
    try:
        for i, text in enumerate(manifest.read_text("utf-8").splitlines(), 1):
            if text.strip() and json.loads(text) == record:
                return f"{manifest} line {i}: path"
    except (OSError, ValueError):
        pass
    return f"{manifest}: sample {record.get('sample')!r}: path"


def open_dataset(root: str | Path) -> Dataset:
    """Open the dataset in folder ``root`` (exported as ``landsafe.datasets.open``)."""
    return Dataset(root)


def open_sample(sample_dir: str | Path) -> Sample:
    """A :class:`Sample` for one sample folder, outside its dataset's manifest."""
    sample_dir = Path(sample_dir)
    if sample_dir.name in ("", ".", ".."):  # its name is its path below its parent
        sample_dir = Path(os.path.abspath(sample_dir))
    meta_path = sample_dir / "meta.json"
    if not meta_path.is_file():
        raise LandsafeError(f"{sample_dir}: not a sample folder (no meta.json)")
    meta = json.loads(meta_path.read_text())
    record = {"sample": meta.get("sample", sample_dir.name), "path": sample_dir.name,
              "split": meta.get("split", "?"), "tier": meta.get("tier", 0),
              "terrain": meta.get("terrain", "?")}
    return Sample(sample_dir.parent, record)
