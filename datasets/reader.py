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
``ds.torch_view()`` returns one whose items are plain dicts of numpy arrays
and scalars (``Sample.as_dict``), which ``torch.utils.data.DataLoader``'s
default collate turns into batched tensors. Nothing here imports torch.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Iterator
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np

from landsafe.datasets.layers import SENSOR_LAYERS, decode_layer, join_truth
from landsafe.render.observation import OnboardObservation
from landsafe.terrain.config import LandsafeError
from landsafe.terrain.exr import read_exr
from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.lander import LanderSpec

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

    @property
    def path(self) -> Path:
        return self.root / self.record["path"]

    # files
    @cached_property
    def meta(self) -> dict:
        """The whole ``meta.json`` (onboard meta under ``onboard``, truth under ``truth``)."""
        return json.loads((self.path / "meta.json").read_text("utf-8"))

    def layer(self, stem: str) -> dict[str, np.ndarray]:
        """Channels of ``<stem>.exr`` in their recorded dtypes (cached)."""
        cache = self.__dict__.setdefault("_layers", {})
        if stem not in cache:
            schema = self.meta["layers"].get(stem)
            if schema is None:
                raise KeyError(f"{self.path}: no layer {stem!r}; has {sorted(self.meta['layers'])}")
            cache[stem] = decode_layer(read_exr(self.path / schema["file"]), schema)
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

    def as_dict(self, *, truth: bool = False) -> dict:
        """Plain dict of numpy arrays and scalars (for a DataLoader's default collate).

        Keys: ``camera``, ``camera_counts`` (int32, zeros if absent),
        ``lidar_range``, ``lidar_intensity``, ``radar_range``, ``valid_<sensor>``
        masks, ``labels_<name>`` (and ``labels_terrain_<name>``) arrays, ``tier``,
        ``altitude``, ``nav_pose``
        (4, 4), ``sun_direction`` (3,), ``grid`` (x0, y0, cell) and ``index``;
        with ``truth=True`` also ``truth_<group>_<key>`` arrays.
        """
        o = self.observation
        out: dict = {
            "camera": o.camera, "lidar_range": o.lidar_range,
            "lidar_intensity": o.lidar_intensity, "radar_range": o.radar_range,
            "camera_counts": (o.camera_counts.astype(np.int32) if o.camera_counts is not None
                              else np.zeros(o.camera.shape, np.int32)),
        }
        for stem in ("camera", "lidar", "radar"):
            if stem in self.meta["layers"]:
                out[f"valid_{stem}"] = self.layer(stem)[f"{stem}.valid"]
        for k, v in self.labels.as_dict().items():
            out[f"labels_{k}"] = v
        if "labels_terrain" in self.meta["layers"]:
            for k, v in self.labels_terrain.as_dict().items():
                out[f"labels_terrain_{k}"] = v
        m = o.meta
        out["tier"] = self.tier
        out["altitude"] = float(m.get("altitude", np.nan))
        out["nav_pose"] = np.asarray(m.get("nav_pose", np.eye(4)), dtype=np.float64)
        sun = m.get("sun", {})
        out["sun_direction"] = np.asarray(sun.get("direction", [np.nan] * 3), dtype=np.float64)
        g = self.meta["grid"]
        out["grid"] = np.array([g["x0"], g["y0"], g["cell"]], dtype=np.float64)
        out["id"] = self.id
        if truth:
            def walk(d, prefix):
                for k, v in d.items():
                    if isinstance(v, dict):
                        walk(v, f"{prefix}{k}_")
                    elif isinstance(v, np.ndarray):
                        out[f"truth_{prefix}{k}"] = v
            walk(self.truth, "")
        return out


class Dataset:
    """A dataset folder, or a filtered view of one (map-style: ``len``, ``[i]``)."""

    def __init__(self, root: str | Path, records: list[dict] | None = None):
        self.root = Path(root)
        if records is None:
            manifest = self.root / "manifest.jsonl"
            if not manifest.exists():
                raise LandsafeError(f"{self.root}: not a dataset (no manifest.jsonl)")
            records = [json.loads(line) for line in manifest.read_text("utf-8").splitlines()
                       if line.strip()]
        self.records = records

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, {len(self)} samples)"

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return Dataset(self.root, self.records[i])
        return Sample(self.root, self.records[int(i)])

    def __iter__(self) -> Iterator[Sample]:
        for r in self.records:
            yield Sample(self.root, r)

    def where(self, predicate: Callable[[dict], bool]) -> Dataset:
        """Samples whose manifest record satisfies ``predicate``."""
        return Dataset(self.root, [r for r in self.records if predicate(r)])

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
        return json.loads((self.root / "terrains" / terrain_id / "catalogue.json").read_text())

    def torch_view(self, *, truth: bool = False) -> TorchView:
        """Map-style view whose items are ``Sample.as_dict()`` (for a PyTorch DataLoader)."""
        return TorchView(self, truth=truth)


class TorchView:
    """``len`` + ``__getitem__`` returning plain dicts of numpy arrays (no torch import)."""

    def __init__(self, dataset: Dataset, *, truth: bool = False):
        self.dataset = dataset
        self.truth = truth

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict:
        return self.dataset[i].as_dict(truth=self.truth)


def open_dataset(root: str | Path) -> Dataset:
    """Open the dataset in folder ``root`` (exported as ``landsafe.datasets.open``)."""
    return Dataset(root)


def open_sample(sample_dir: str | Path) -> Sample:
    """A :class:`Sample` for one sample folder, outside its dataset's manifest."""
    sample_dir = Path(sample_dir)
    meta_path = sample_dir / "meta.json"
    if not meta_path.is_file():
        raise LandsafeError(f"{sample_dir}: not a sample folder (no meta.json)")
    meta = json.loads(meta_path.read_text())
    record = {"sample": meta.get("sample", sample_dir.name), "path": sample_dir.name,
              "split": meta.get("split", "?"), "tier": meta.get("tier", 0),
              "terrain": meta.get("terrain", "?")}
    return Sample(sample_dir.parent, record)
