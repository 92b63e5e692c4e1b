"""The per-sample render function: terrain + descent + sensors -> :class:`SampleData`.

:class:`MitsubaRenderer` is the default renderer of a build. A worker
process builds one and keeps it for many samples: Mitsuba is imported (and
its JIT warmed) once, and the terrain of the last descent is kept, so the
frames of one shard share it.

A renderer is any class ``Renderer(recipe)`` with ``render(task) ->
SampleData``; :func:`assemble_sample` turns an observation and its labels
into one in the on-disk schema (:mod:`landsafe.datasets.layers`), so other
renderers (tests use a cheap synthetic one) write exactly the same layout.
"""

from __future__ import annotations

import math
import os

import numpy as np

from landsafe.datasets.layers import label_layers, layer_schema, observation_layers, truth_layers
from landsafe.datasets.plan import SampleTask
from landsafe.datasets.recipe import Recipe, flatten_vary
from landsafe.datasets.writer import SampleData, dumps_json
from landsafe.terrain.config import ConfigError, from_mapping

__all__ = [
    "MitsubaRenderer",
    "assemble_sample",
    "check_recipe",
    "default_schedule",
    "descent_params",
    "draw_terrain_spec",
    "draw_sun",
    "draw_target",
    "label_summary",
]


# -- recipe -> component configs ----------------------------------------------------

def _set_dotted(d: dict, dotted: str, value) -> None:
    *head, last = dotted.split(".")
    for h in head:
        nxt = d.get(h)
        if not isinstance(nxt, dict):
            nxt = d[h] = {}
        d = nxt
    d[last] = value


def _draw(rng: np.random.Generator, spec: list):
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec)
    if numeric and len(spec) == 2:
        lo, hi = spec
        if isinstance(lo, int) and isinstance(hi, int):
            return int(rng.integers(lo, hi + 1))
        return float(rng.uniform(lo, hi))
    return spec[int(rng.integers(len(spec)))]


def draw_terrain_spec(recipe: Recipe, task: SampleTask) -> dict:
    """The TerrainSpec mapping of a task's terrain: ``terrain.spec`` plus the draws.

    Draws come from the terrain's ``terrain_draw`` stream in sorted key
    order, so they depend only on the root seed and the terrain number.
    """
    import copy

    spec = copy.deepcopy(recipe.terrain.spec)
    rng = np.random.default_rng(np.random.SeedSequence(
        task.root_seed, spawn_key=tuple(task.seeds()["terrain_draw"]["spawn_key"])))
    for key, choice in sorted(flatten_vary(recipe.terrain.vary).items()):
        _set_dotted(spec, key, _draw(rng, choice))
    return spec


def _stream_rng(task: SampleTask, name: str) -> np.random.Generator:
    key = tuple(task.seeds()[name]["spawn_key"])
    return np.random.default_rng(np.random.SeedSequence(task.root_seed, spawn_key=key))


def draw_sun(recipe: Recipe, task: SampleTask) -> tuple[float, float]:
    """(elevation_deg, azimuth_deg) of a task's descent, uniform in the recipe ranges."""
    rng = _stream_rng(task, "sun")
    el = float(rng.uniform(*recipe.sun.elevation_deg))
    az = float(rng.uniform(*recipe.sun.azimuth_deg)) % 360.0
    return el, az


def draw_target(recipe: Recipe, task: SampleTask) -> tuple[float, float]:
    """Touchdown target (x, y), m: uniform in the disc of ``descent.target_radius_m``."""
    rng = _stream_rng(task, "site")
    r = recipe.descent.target_radius_m * math.sqrt(float(rng.uniform()))
    a = float(rng.uniform(0.0, 2.0 * math.pi))
    return r * math.cos(a), r * math.sin(a)


def descent_params(recipe: Recipe) -> dict:
    """Mapping for ``landsafe.render.DescentSpec`` from ``[descent]``."""
    d = recipe.descent
    out = dict(d.params)
    for key in ("start_altitude", "frame_altitudes"):
        if key in out:
            raise ConfigError(f"descent.params.{key}: set it with descent."
                              f"{'top_altitude_m' if key == 'start_altitude' else 'altitudes_m'}")
    out["start_altitude"] = float(d.top_altitude_m)
    if d.altitudes_m:
        out["frame_altitudes"] = sorted((float(a) for a in d.altitudes_m), reverse=True)
    return out


def _rig(recipe: Recipe):
    from landsafe.render.sensors import SensorRig

    return SensorRig.from_mapping(recipe.rig)


def _lander(recipe: Recipe):
    from landsafe.terrain import LanderSpec

    return from_mapping(LanderSpec, recipe.lander)


def _wrap(section: str, fn):
    try:
        return fn()
    except ConfigError as exc:
        raise ConfigError(f"[{section}] {exc}") from None


def check_recipe(recipe: Recipe) -> None:
    """Validate the pass-through tables with the classes that consume them.

    Terrain spec (with the lowest, highest and every choice of each draw),
    rig, lander and descent parameters. Packages not importable yet are skipped.
    """
    try:
        from landsafe.terrain import TerrainSpec
    except ImportError:
        TerrainSpec = None
    if TerrainSpec is not None:
        vary = flatten_vary(recipe.terrain.vary)
        variants = [{}]
        for key, choice in vary.items():
            numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in choice)
            values = [choice[0], choice[-1]] if numeric and len(choice) == 2 else list(choice)
            variants += [{key: v} for v in values]
        import copy

        for variant in variants:
            spec = copy.deepcopy(recipe.terrain.spec)
            for k, v in variant.items():
                _set_dotted(spec, k, v)
            where = "terrain.spec" + (f" with terrain.vary {variant}" if variant else "")
            _wrap(where, lambda spec=spec: TerrainSpec.from_mapping(spec))
    try:
        import landsafe.render.sensors  # noqa: F401
    except ImportError:
        pass
    else:
        rig = _wrap("rig", lambda: _rig(recipe))
        from landsafe.render.descent import DescentSpec

        _wrap("descent", lambda: from_mapping(DescentSpec, descent_params(recipe)))
        del rig
    try:
        from landsafe.terrain import LanderSpec  # noqa: F401
    except ImportError:
        pass
    else:
        _wrap("lander", lambda: _lander(recipe))


def default_schedule(recipe: Recipe) -> list[tuple[float, int]]:
    """(altitude_m, tier) of the frames of the recipe's trajectory (no explicit schedule)."""
    from landsafe.render.descent import Descent

    rig = _rig(recipe)
    descent = Descent(descent_params(recipe), rig=rig, seed=0)
    return [(float(f.altitude), int(f.tier)) for f in descent.frames]


# -- observation -> sample --------------------------------------------------------

def label_summary(labels) -> dict:
    """Cell counts and fractions of a label set (manifest / card)."""
    layers = label_layers(labels)["labels"]
    safe = layers.get("labels.safe")
    n = int(safe.size) if safe is not None else 0
    out = {"n_cells": n}
    for c, a in layers.items():
        if a.dtype == bool:
            out[f"{c.split('.', 1)[1]}_fraction"] = round(float(a.mean()), 6) if n else 0.0
    return out


def assemble_sample(task: SampleTask, recipe: Recipe, *, observation, labels, grid: dict,
                    extra_meta: dict, truth_meta: dict | None = None,
                    catalogue: dict | None = None) -> SampleData:
    """One sample in the on-disk schema.

    Parameters
    ----------
    task : SampleTask
    recipe : Recipe
    observation : object
        ``camera``, ``camera_counts``, ``lidar_range``, ``lidar_intensity``,
        ``radar_range`` arrays, ``meta`` (onboard dict) and ``truth`` (nested
        mapping of truth arrays and values).
    labels : object or dict
        Cell-level ground truth (``safe``, ``slope``, ``rock``, ``crater``,
        ``roughness``), ``(ny, nx)`` bool.
    grid : dict
        ``SafetyGrid.to_dict()`` of the labels.
    extra_meta : dict
        Further JSON-able metadata (rig, lander, sun, terrain spec, descent).
    truth_meta : dict, optional
        Further true values stored under ``meta["truth"]`` (e.g. the true frame state).
    catalogue : dict or bytes, optional
        The terrain's hazard catalogue (or its JSON), written once per terrain.
    """
    layers = observation_layers(observation)
    t_layers, t_sources, t_meta = truth_layers(getattr(observation, "truth", {}) or {})
    layers.update(t_layers)
    layers.update(label_layers(labels))
    onboard = dict(observation.meta)
    meta = {
        "sample": task.sample_id,
        "split": task.split,
        "terrain": task.terrain_id,
        "descent": task.descent,
        "frame": task.frame,
        "recipe": recipe.name,
        "recipe_hash": recipe.hash,
        "seeds": task.seeds(),
        "tier": int(onboard.get("tier", task.tier)),
        "active": list(onboard.get("active", [])),
        "time_s": onboard.get("time"),
        "altitude_m": task.altitude_m,
        "onboard": onboard,
        "truth": {**t_meta, **(truth_meta or {})},
        "grid": grid,
        "layers": layer_schema(layers, t_sources),
        "summary": label_summary(labels),
        **extra_meta,
    }
    terrain_files = {}
    if isinstance(catalogue, bytes):
        terrain_files["catalogue.json"] = catalogue
    elif catalogue is not None:
        terrain_files["catalogue.json"] = dumps_json(catalogue, indent=None).encode("utf-8")
    return SampleData(layers=layers, meta=meta, terrain_files=terrain_files,
                      summary=meta["summary"])


class MitsubaRenderer:
    """Render samples with :func:`landsafe.render.render_frame` (Mitsuba 3, LLVM).

    Keeps the terrain of the last descent (a shard is one descent) and the
    descent itself, so consecutive frames reuse them.
    """

    def __init__(self, recipe: Recipe):
        from landsafe.render._mitsuba import mitsuba

        mitsuba()
        threads = os.environ.get("LANDSAFE_RENDER_THREADS")
        if threads:
            import drjit as dr

            dr.set_thread_count(int(threads))
        self.recipe = recipe
        self.rig = _rig(recipe)
        self.lander = _lander(recipe)
        self._terrain_key = None
        self._terrain = None
        self._descent_key = None
        self._descent = None
        self._catalogue_done: set[int] = set()

    def terrain(self, task: SampleTask):
        from landsafe.terrain import Terrain, TerrainSpec

        if self._terrain_key != task.terrain:
            spec = TerrainSpec.from_mapping(draw_terrain_spec(self.recipe, task))
            self._terrain = Terrain(spec, seed=task.seeds()["terrain"]["seed"])
            self._terrain_key = task.terrain
        return self._terrain

    def descent(self, task: SampleTask, terrain):
        from landsafe.render.descent import Descent

        key = (task.terrain, task.descent)
        if self._descent_key != key:
            target = draw_target(self.recipe, task)
            ground_z = float(np.asarray(terrain.height(np.array(target[0]),
                                                       np.array(target[1]))))
            seq = np.random.SeedSequence(task.root_seed,
                                         spawn_key=tuple(task.seeds()["trajectory"]["spawn_key"]))
            self._descent = Descent(descent_params(self.recipe), target=target,
                                    ground_z=ground_z, rig=self.rig, seed=seq)
            self._descent_key = key
        return self._descent

    def render(self, task: SampleTask) -> SampleData:
        from landsafe.render import Sun, frame_grid, render_frame
        from landsafe.terrain import ground_truth

        terrain = self.terrain(task)
        descent = self.descent(task, terrain)
        frame = descent.frames[task.frame]
        sun = Sun(*draw_sun(self.recipe, task))
        seq = np.random.SeedSequence(task.root_seed,
                                     spawn_key=tuple(task.seeds()["frame"]["spawn_key"]))
        obs = render_frame(terrain, frame, self.rig, sun, seed=seq)
        grid = frame_grid(obs.meta, cells=self.recipe.grid.cells)
        labels = ground_truth(terrain, grid, self.lander)
        # The catalogue (10^5 rocks: megabytes of JSON) goes with the first sample of a
        # terrain this renderer makes; the writer keeps one copy per terrain.
        catalogue = None
        if hasattr(terrain, "catalogue") and task.terrain not in self._catalogue_done:
            catalogue = terrain.catalogue.to_dict()
            self._catalogue_done.add(task.terrain)
        extra = {
            "rig": self.rig.to_dict(),
            "lander": _plain_dict(self.lander),
            "sun": sun.to_dict(),
            "terrain_spec": terrain.spec.to_dict() if hasattr(terrain, "spec") else {},
            "descent_spec": descent.to_dict(),
        }
        extra["labels_params"] = getattr(labels, "params", {})
        return assemble_sample(task, self.recipe, observation=obs, labels=labels,
                               grid=grid.to_dict(), extra_meta=extra, catalogue=catalogue)


def _plain_dict(obj) -> dict:
    if hasattr(obj, "to_dict"):
        return obj.to_dict()
    from landsafe.terrain.config import to_mapping

    return to_mapping(obj)
