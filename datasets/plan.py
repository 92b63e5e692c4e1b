"""Plan a dataset: every sample (frame) it will hold, its split, seeds and folder.

The plan is a pure function of the recipe: the same recipe gives the same
samples with the same seeds and paths, whatever renders them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from landsafe.datasets.recipe import (
    SPLITS,
    Recipe,
    descent_params,
    sensor_rig,
    tier_of_altitude,
)
from landsafe.datasets.seeds import (
    NOISE_STREAMS,
    Stream,
    descent_stream,
    frame_stream,
    terrain_stream,
)
from landsafe.render.descent import DescentSpec

__all__ = ["SampleTask", "plan_samples", "shard_tasks", "frame_schedule", "default_schedule",
           "terrain_split"]


@dataclass(frozen=True)
class SampleTask:
    """One sample to render: frame ``frame`` of descent ``descent`` over terrain ``terrain``.

    Attributes
    ----------
    split : str
        ``train``, ``val`` or ``test`` (fixed by the terrain).
    terrain : int
        Terrain number ``k`` over the whole dataset (train first).
    descent, frame : int
        Descent over that terrain and frame within the descent's schedule.
    altitude_m : float
        Planned altitude above ground of the frame, metres.
    tier : int
        Planned sensor tier (Table 2).
    root_seed : int
        The recipe's root seed (all stream seeds derive from it).
    """

    split: str
    terrain: int
    descent: int
    frame: int
    altitude_m: float
    tier: int
    root_seed: int

    @property
    def terrain_id(self) -> str:
        return f"t{self.terrain:04d}"

    @property
    def sample_id(self) -> str:
        return f"{self.terrain_id}-d{self.descent:02d}-f{self.frame:03d}"

    @property
    def path(self) -> str:
        """Sample folder relative to the dataset root."""
        return f"samples/{self.split}/{self.sample_id}"

    def streams(self) -> dict[str, Stream]:
        """Every random stream of this sample by name (the tree of :mod:`~landsafe.datasets.seeds`).

        ``terrain``, ``terrain_draw``, ``trajectory``, ``sun``, ``site``,
        ``frame`` and the frame's children :data:`~landsafe.datasets.seeds.NOISE_STREAMS`.
        """
        t = terrain_stream(self.root_seed, self.terrain)
        d = descent_stream(self.root_seed, self.terrain, self.descent)
        f = frame_stream(self.root_seed, self.terrain, self.descent, self.frame)
        out = {
            "terrain": t.child(0),
            "terrain_draw": t.child(1),
            "trajectory": d.child(0),
            "sun": d.child(1),
            "site": d.child(2),
            "frame": f,
        }
        for i, s in enumerate(NOISE_STREAMS):
            out[s] = f.child(i)
        return out

    def stream(self, name: str) -> Stream:
        """The stream ``name`` of :meth:`streams` (``.sequence`` for APIs that spawn)."""
        streams = self.streams()
        if name not in streams:
            raise KeyError(f"stream {name!r}: expected one of {', '.join(streams)}")
        return streams[name]

    def rng(self, name: str) -> np.random.Generator:
        """A generator on the stream ``name`` (``sun``, ``site``, ``terrain_draw``...)."""
        return self.stream(name).rng()

    def seeds(self) -> dict:
        """Every stream seed of this sample, with its spawn key (recorded in meta.json)."""
        return {"root": self.root_seed,
                **{name: s.to_dict() for name, s in self.streams().items()}}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SampleTask:
        return cls(**d)


def terrain_split(recipe: Recipe) -> list[str]:
    """Split of each terrain number: ``train`` × n, then ``val``, then ``test``."""
    out: list[str] = []
    for s in SPLITS:
        out += [s] * getattr(recipe.splits, s)
    return out


def frame_schedule(recipe: Recipe) -> list[tuple[float, int]]:
    """``(altitude_m, tier)`` of each frame of a descent, highest first.

    From ``descent.altitudes_m``; when that is empty, the frames of the
    default trajectory of :class:`landsafe.render.Descent`.
    """
    alts = sorted(recipe.descent.altitudes_m, reverse=True)
    if alts:
        return [(float(a), tier_of_altitude(a)) for a in alts]
    return default_schedule(recipe)


def default_schedule(recipe: Recipe) -> list[tuple[float, int]]:
    """(altitude_m, tier) of the frames of the recipe's trajectory (no explicit schedule).

    From the descent spec's altitude law alone; no trajectory is built.
    """
    spec = DescentSpec.from_mapping(descent_params(recipe))
    rig = sensor_rig(recipe)
    return [(a, rig.tier(a)) for a in spec.planned_altitudes()]


def plan_samples(recipe: Recipe) -> list[SampleTask]:
    """Every sample of the dataset, ordered by split, terrain, descent, frame."""
    schedule = frame_schedule(recipe)
    tasks = []
    for k, split in enumerate(terrain_split(recipe)):
        for d in range(recipe.descent.per_terrain):
            for f, (alt, tier) in enumerate(schedule):
                tasks.append(SampleTask(split, k, d, f, alt, tier, recipe.seed))
    return tasks


def shard_tasks(tasks: Sequence[SampleTask], *, shard_size: int = 8) -> list[list[SampleTask]]:
    """Group samples into shards: frames of one descent, at most ``shard_size`` each.

    A worker renders a shard in one go, so the terrain of a descent is built
    once per shard, not once per frame.
    """
    shards: list[list[SampleTask]] = []
    for t in tasks:
        last = shards[-1] if shards else None
        if (last and (last[0].terrain, last[0].descent) == (t.terrain, t.descent)
                and len(last) < shard_size):
            last.append(t)
        else:
            shards.append([t])
    return shards
